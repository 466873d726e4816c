"""The Table-1 randomizers. Each draws from the generator it is given (never a global one),
returns plain JSON-serialisable values (kept in the episode record) and applies them either
to the world's :class:`~egoframe.interfaces.WorldKnobs` or to one camera frame.

========================  ========  =================================  =========================
name                      moment    draw (default)                     acts on
========================  ========  =================================  =========================
texture_crop              episode   U[0.1, 1]                          knobs.texture_crop
texture_rotation          episode   U[-π, π] rad                       knobs.texture_rotation
texture_translation       episode   U[-3, 3] m, x and y                knobs.texture_translation
brightness                frame     factor U[0.1, 10], p 0.5           each frame: clip(f·I)
blur                      frame     odd k U{3..41}, σ U[0.1, 5], p 0.5 each frame: GaussianBlur
torque_limit              step      U[1.5, 2] N·m per joint            knobs.torque_limit
torque_scale              step      U[0.833, 1.111] per joint          knobs.torque_scale
position_noise            step      N(0, 0.05) rad (the std is set)    knobs.position_noise_std
friction                  episode   U[0.5, 0.99]                       knobs.friction
========================  ========  =================================  =========================

Frame randomizers draw once per control step (the schedule's rule); the same values then
transform each frame of the step separately, in 2-D — never across frames. They are told which
frame of the step they transform (``apply_frame(frame, values, index)``); these two act the
same on every frame.
"""

from __future__ import annotations

import math

from typing import Any

import numpy as np

from egoframe.interfaces import Randomizer, WorldKnobs


class _Base(Randomizer):
    def __init__(self, config):
        self.config = config
        self.probability = float(config.probability)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.config!r})"


class _Uniform(_Base):
    """One U[low, high] value written to one knob."""

    knob: str = ""

    def sample(self, rng: np.random.Generator) -> dict[str, Any]:
        return {"value": float(rng.uniform(self.config.low, self.config.high))}

    def apply(self, knobs: WorldKnobs, values: dict[str, Any]) -> None:
        setattr(knobs, self.knob, float(values["value"]))


class TextureCrop(_Uniform):
    """Use a random square part of the texture (side ratio in [low, high]), stretched over the tile."""

    moment = "episode"
    knob = "texture_crop"


class TextureRotation(_Uniform):
    moment = "episode"
    knob = "texture_rotation"


class TextureTranslation(_Base):
    moment = "episode"

    def sample(self, rng):
        x, y = rng.uniform(self.config.low, self.config.high, 2)
        return {"x": float(x), "y": float(y)}

    def apply(self, knobs, values):
        knobs.texture_translation = (float(values["x"]), float(values["y"]))


class Friction(_Uniform):
    moment = "episode"
    knob = "friction"


class TorqueLimit(_Base):
    moment = "step"

    def sample(self, rng):
        n = self.config.n_joints
        if n == 0:
            return {"value": float(rng.uniform(self.config.low, self.config.high))}
        return {"value": [float(v) for v in rng.uniform(self.config.low, self.config.high, n)]}

    def apply(self, knobs, values):
        v = values["value"]
        knobs.torque_limit = float(v) if np.isscalar(v) else np.asarray(v, dtype=np.float64)


class TorqueScale(TorqueLimit):
    """Table 1's torque range as a multiplier of the robot's own limits (its URDF efforts),
    for robots whose motors are not the built-in robot's 1.8 N·m."""

    def apply(self, knobs, values):
        v = values["value"]
        knobs.torque_scale = float(v) if np.isscalar(v) else np.asarray(v, dtype=np.float64)


class PositionNoise(_Base):
    """Sets the std of the N(0, std) noise the simulator adds to every joint target each step.

    The per-joint noise values themselves are drawn by the simulator from its own seeded
    generator (the knob carries only the std), so they are reproducible but not recorded.
    """

    moment = "step"

    def sample(self, rng):  # noqa: ARG002 - the distribution's parameter is the draw
        return {"std": float(self.config.std)}

    def apply(self, knobs, values):
        knobs.position_noise_std = float(values["std"])


class _Frame(_Base):
    moment = "frame"

    def __init__(self, config):
        super().__init__(config)
        self.training_augmentation = config.at == "train"

    @staticmethod
    def _check(frame: np.ndarray) -> np.ndarray:
        frame = np.asarray(frame)
        if frame.dtype != np.uint8 or frame.ndim != 2:
            raise ValueError(f"a frame randomizer takes one uint8 (H, W) frame, got {frame.dtype} {frame.shape}")
        return frame


class Brightness(_Frame):
    """Multiplies pixel values by a factor and clips to [0, 255] (torchvision's brightness)."""

    def sample(self, rng):
        c = self.config
        if c.distribution == "log_uniform":
            f = float(np.exp(rng.uniform(np.log(c.low), np.log(c.high))))
        else:
            f = float(rng.uniform(c.low, c.high))
        return {"factor": f}

    def apply_frame(self, frame, values, index=None):  # noqa: ARG002 - the same factor on every frame of the step
        import cv2

        frame = self._check(frame)
        # convertScaleAbs rounds and saturates: |f·I| with f > 0, I >= 0
        return cv2.convertScaleAbs(frame, alpha=float(values["factor"]))


def effective_kernel(kernel: int, sigma: float) -> int:
    """The kernel side that computes a Gaussian blur of side ``kernel``: cut to ±5σ, where the
    weights left out sum to < 6e-7 of the total, far below one grey level of a uint8 frame (no
    pixel changed on 300 draws of the default ranges on recorded frames), at 2-3x less cost for
    the wide kernels the default range draws (sides up to 41 at σ ≤ 5)."""
    return min(int(kernel), 2 * int(math.ceil(5.0 * sigma)) + 1)


class Blur(_Frame):
    """Gaussian blur of one frame with an odd square kernel and sigma (σx = σy)."""

    def sample(self, rng):
        c = self.config
        k = 2 * int(rng.integers((c.kernel_min - 1) // 2, (c.kernel_max - 1) // 2 + 1)) + 1
        return {"kernel": k, "sigma": float(rng.uniform(c.sigma_min, c.sigma_max))}

    def apply_frame(self, frame, values, index=None):  # noqa: ARG002 - the same blur on every frame of the step
        import cv2

        frame = self._check(frame)
        sigma = float(values["sigma"])
        return cv2.GaussianBlur(frame, (effective_kernel(int(values["kernel"]), sigma),) * 2, sigma, borderType=cv2.BORDER_REFLECT_101)
