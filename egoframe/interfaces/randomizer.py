"""Randomizer: draws and applies one perturbation (physics or observation) at a moment.

A randomizer never touches a simulator's internals: physics and texture randomizers set
fields of the :class:`WorldKnobs` a simulator exposes; frame randomizers transform one
camera frame. The core's :class:`egoframe.randomization.RandomizationSchedule` calls them at
their declared moment, applies each randomizer's probability, gives each its own seeded
generator and records every draw in the episode record.
"""

from __future__ import annotations

import abc
from typing import Any, Literal

import attrs
import numpy as np

Moment = Literal["episode", "step", "frame"]

_TAKES_INDEX: dict[type, bool] = {}


def takes_frame_index(randomizer: Any) -> bool:
    """Whether ``randomizer.apply_frame`` accepts ``index=`` (or ``**kwargs``); cached per class."""
    cls = type(randomizer)
    hit = _TAKES_INDEX.get(cls)
    if hit is None:
        import inspect

        try:
            params = inspect.signature(randomizer.apply_frame).parameters.values()
        except (TypeError, ValueError):
            params = ()
        hit = any(p.name == "index" or p.kind is inspect.Parameter.VAR_KEYWORD for p in params)
        _TAKES_INDEX[cls] = hit
    return hit


def apply_frame_at(randomizer: Any, frame: np.ndarray, values: dict[str, Any], index: int | None) -> np.ndarray:
    """``randomizer.apply_frame(frame, values, index=index)``, or without ``index`` for a
    randomizer whose ``apply_frame`` does not take one (written before it existed)."""
    if takes_frame_index(randomizer):
        return randomizer.apply_frame(frame, values, index=index)
    return randomizer.apply_frame(frame, values)


@attrs.define
class WorldKnobs:
    """The settable physical and visual parameters of a world, with their defaults.

    A simulator reads these at the moments they can change: texture and friction at reset,
    torque limit and position noise every control step. ``None`` means "the simulator's
    own default". Randomizers write them; a simulator plugin must honour every field.
    """

    #: Ground friction coefficient (the simulator's default when None). On a ground of
    #: materials (a texture with ``labels``) it scales every material's friction by its
    #: ratio to the simulator's default, keeping what each patch looks like tied to how it grips.
    friction: float | None = None
    #: Per-joint motor torque limit, N·m: a scalar or an array of n_joints.
    torque_limit: Any = None
    #: Multiplier of the robot's own torque limits (after ``torque_limit``): a scalar or an
    #: array of n_joints; the form that carries over between robots of different sizes.
    torque_scale: Any = None
    #: Std of Gaussian noise added to every joint target each step, rad.
    position_noise_std: float = 0.0
    #: Texture placement: the fraction of the texture (side length ratio) that is used,
    #: the rotation (rad) and translation (m) of the texture in the world.
    texture_crop: float = 1.0
    texture_rotation: float = 0.0
    texture_translation: tuple[float, float] = (0.0, 0.0)

    def reset(self) -> None:
        """Restore every field to its default (done before each episode's draws)."""
        for f in attrs.fields(type(self)):
            setattr(self, f.name, f.default)


class Randomizer(abc.ABC):
    """One row of a randomization table.

    Construct with the plugin's config instance; the config should carry ``probability``
    (chance that a draw is applied at each moment) and the distribution's parameters.
    """

    name: str = ""
    #: When the randomizer acts: once per episode, once per control step, or per frame.
    moment: Moment = "episode"
    #: Chance in [0, 1] that a draw is applied at each moment.
    probability: float = 1.0
    #: True when the randomizer belongs to training-time augmentation of the images
    #: (it then is applied when a model is trained, not when data is collected).
    training_augmentation: bool = False

    @abc.abstractmethod
    def sample(self, rng: np.random.Generator) -> dict[str, Any]:
        """Draw the values of one application (plain floats/ints/lists, JSON-serialisable)."""

    def apply(self, knobs: WorldKnobs, values: dict[str, Any]) -> None:
        """Apply drawn values to the world (episode and step randomizers)."""
        raise NotImplementedError(f"{type(self).__name__} does not act on the world")

    def apply_frame(self, frame: np.ndarray, values: dict[str, Any], index: int | None = None) -> np.ndarray:
        """Return a transformed copy of one uint8 (H, W) frame (frame randomizers).

        ``values`` are the step's draw (the same for every frame of the step); ``index`` says
        which frame of the control step this is (0 … ``frames_per_step`` − 1, in capture order),
        so a randomizer may act differently on each frame (a flicker, a rolling exposure) —
        never by counting calls. The result must depend only on ``frame``, ``values`` and
        ``index``. ``index`` is None where no step is being captured. A randomizer written
        before ``index`` existed (``apply_frame(self, frame, values)``) keeps working: egoframe
        calls every randomizer through :func:`apply_frame_at`, which passes ``index`` only to
        those that take it."""
        raise NotImplementedError(f"{type(self).__name__} does not act on frames")
