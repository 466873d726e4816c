"""Simulator: owns the physics, the robot and its sensors."""

from __future__ import annotations

import abc
from typing import Any

import numpy as np

from ..records import Observation
from .randomizer import WorldKnobs
from .texture import TextureImage


class Simulator(abc.ABC):
    """A robot world stepped one control step at a time.

    Construct with the plugin's config instance: ``Simulator(config)``. A simulator must be
    picklable *before* its first ``reset`` (so executors can ship it to worker processes)
    and must be deterministic: the same ``reset`` seed and the same actions give the same
    observations on the same machine.

    Randomization: the world exposes :attr:`knobs`; the caller (normally
    :class:`egoframe.randomization.RandomizationSchedule`) sets them and the simulator
    honours them — texture placement and friction at ``reset``, torque limit and position
    noise at every ``step``. Frame randomizers are applied through :attr:`frame_hook`.
    """

    name: str = ""
    #: Number of actuated joints (= action dimension).
    n_joints: int = 12
    #: Control period, seconds.
    control_dt: float = 0.25
    #: Camera frames per observation (F) and IMU samples per observation (S).
    frames_per_step: int = 5
    imu_samples_per_step: int = 60
    #: Frame size (H, W).
    frame_shape: tuple[int, int] = (128, 128)

    knobs: WorldKnobs
    #: Optional callable ``(frame, step_index, frame_index) -> frame`` applied to every
    #: captured frame (the randomization schedule installs it).
    frame_hook = None
    #: Optional callable ``(step_index) -> None`` called at the start of every control step,
    #: before the torque limit and position noise are read (the schedule installs it).
    step_hook = None

    @abc.abstractmethod
    def set_texture(self, texture: TextureImage | None) -> None:
        """Use this ground image from the next ``reset`` on (None: a plain gray ground)."""

    @abc.abstractmethod
    def reset(self, seed: int) -> Observation:
        """Start an episode. The observation's frames/IMU come from the settling period;
        its ``motion`` is zeros."""

    @abc.abstractmethod
    def step(self, action: np.ndarray) -> Observation:
        """Apply a normalised action in [-1, 1]^n_joints for one control step. The zero action
        holds the neutral stance the robot settles in at ``reset`` (a controller that has arrived
        stands so: :meth:`egoframe.interfaces.Task.arrived`)."""

    def sensor_timing(self) -> dict[str, Any]:
        """When the sensors sample, recorded in every dataset at collection time (readers take
        the control period from there: :func:`egoframe.dataset.control_dt_of`).

        Always ``control_dt`` (s), ``frames_per_step`` and ``imu_samples_per_step``; a
        simulator that knows more adds ``substeps`` (physics steps per control step),
        ``physics_dt`` (s), ``frame_times`` and ``imu_times`` (s after the start of the control
        step at which each frame / IMU sample is taken; lists of F and S numbers). Values must
        be plain JSON numbers. Override to add the optional entries (call ``super()``)."""
        return {
            "control_dt": float(self.control_dt),
            "frames_per_step": int(self.frames_per_step),
            "imu_samples_per_step": int(self.imu_samples_per_step),
        }

    def close(self) -> None:  # noqa: B027 - optional
        """Release resources."""
