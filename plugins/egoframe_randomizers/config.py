"""Configuration of the built-in randomizers. Defaults are the rows of the supplement's Table 1.

``probability`` is the chance that a draw is applied at each moment (1 for the physics and
texture rows; 0.5 for brightness and blur, as the reference applied them).

Frame randomizers (brightness, blur) have ``at``: ``"train"`` (default) leaves the collected
data clean and lets a model's training apply the augmentation (what the reference did, so the
same recorded episode can be augmented differently every epoch); ``"collect"`` bakes it into
the recorded frames. Physics and texture-placement randomizers always act at collection time:
they change the world, which cannot be redone after the fact.
"""

from __future__ import annotations

import math

import attrs

from egoframe.config import field


def _range_check(low_name: str = "low", high_name: str = "high"):
    def check(inst, attribute, value):
        if getattr(inst, low_name) > getattr(inst, high_name):
            raise ValueError(f"'{low_name}' must be <= '{high_name}': {getattr(inst, low_name)!r} > {getattr(inst, high_name)!r}")

    return check


def _p(default: float) -> object:
    return field(default, "chance in [0, 1] that a draw is applied at each moment", ge=0, le=1)


@attrs.frozen
class TextureCropConfig:
    probability: float = _p(1.0)
    low: float = field(0.1, "smallest crop ratio (side length of the used part / tile side)", gt=0, le=1)
    high: float = field(1.0, "largest crop ratio", gt=0, le=1)

    def __attrs_post_init__(self):
        _range_check()(self, None, None)


@attrs.frozen
class TextureRotationConfig:
    probability: float = _p(1.0)
    low: float = field(-math.pi, "smallest rotation of the texture about the vertical, rad")
    high: float = field(math.pi, "largest rotation, rad")

    def __attrs_post_init__(self):
        _range_check()(self, None, None)


@attrs.frozen
class TextureTranslationConfig:
    probability: float = _p(1.0)
    low: float = field(-3.0, "smallest offset of the texture on each horizontal axis, m")
    high: float = field(3.0, "largest offset on each axis, m")

    def __attrs_post_init__(self):
        _range_check()(self, None, None)


@attrs.frozen
class BrightnessConfig:
    probability: float = _p(0.5)
    low: float = field(0.1, "smallest brightness factor (pixel values are multiplied by it, then clipped)", gt=0)
    high: float = field(10.0, "largest brightness factor", gt=0)
    distribution: str = field(
        "uniform",
        "'uniform' on [low, high] (Table 1; most factors > 1 saturate) or 'log_uniform' (as many darker as brighter)",
        choices=("uniform", "log_uniform"),
    )
    at: str = field("train", "'train': applied by model training (data stays clean); 'collect': baked into recorded frames", choices=("train", "collect"))

    def __attrs_post_init__(self):
        _range_check()(self, None, None)


@attrs.frozen
class BlurConfig:
    probability: float = _p(0.5)
    kernel_min: int = field(3, "smallest Gaussian kernel side (odd), px", ge=1, le=1025)
    kernel_max: int = field(41, "largest kernel side (odd), px; sides are uniform over the odd numbers in range", ge=1, le=1025)
    sigma_min: float = field(0.1, "smallest Gaussian sigma, px", gt=0)
    sigma_max: float = field(5.0, "largest Gaussian sigma, px", gt=0)
    at: str = field("train", "'train': applied by model training (data stays clean); 'collect': baked into recorded frames", choices=("train", "collect"))

    def __attrs_post_init__(self):
        for name in ("kernel_min", "kernel_max"):
            if getattr(self, name) % 2 == 0:
                raise ValueError(f"'{name}' must be odd: {getattr(self, name)!r}")
        _range_check("kernel_min", "kernel_max")(self, None, None)
        _range_check("sigma_min", "sigma_max")(self, None, None)


@attrs.frozen
class TorqueLimitConfig:
    probability: float = _p(1.0)
    low: float = field(1.5, "smallest motor torque limit, N·m", gt=0)
    high: float = field(2.0, "largest motor torque limit, N·m", gt=0)
    n_joints: int = field(12, "number of joints: one limit is drawn per joint (0: one limit shared by all)", ge=0, le=1000)

    def __attrs_post_init__(self):
        _range_check()(self, None, None)


@attrs.frozen
class TorqueScaleConfig:
    probability: float = _p(1.0)
    low: float = field(0.833, "smallest multiplier of the robot's own torque limits (default: 1.5/1.8, Table 1's low end on the built-in robot)", gt=0)
    high: float = field(1.111, "largest multiplier (default: 2.0/1.8)", gt=0)
    n_joints: int = field(12, "number of joints: one multiplier is drawn per joint (0: one shared by all)", ge=0, le=1000)

    def __attrs_post_init__(self):
        _range_check()(self, None, None)


@attrs.frozen
class PositionNoiseConfig:
    probability: float = _p(1.0)
    std: float = field(
        0.05, "std of the zero-mean Gaussian noise the simulator adds to every joint target each step, rad", ge=0
    )


@attrs.frozen
class FrictionConfig:
    probability: float = _p(1.0)
    low: float = field(0.5, "smallest ground friction coefficient (> 0: a world without friction cannot be simulated)", gt=0)
    high: float = field(0.99, "largest ground friction coefficient", gt=0)

    def __attrs_post_init__(self):
        _range_check()(self, None, None)
