"""The gait objective through a task: shared by the gait stage and the gait re-optimisation of
the adapt stage (:mod:`egoframe.stages.gait` explains the objective; :mod:`egoframe.stages.adapt.regait`)."""

from __future__ import annotations

import math

import numpy as np

from .errors import PluginError
from .interfaces import Task, TaskState


def task_step_reward(task: Task, motion: np.ndarray, x: float, y: float, scale: float = 1.0) -> float:
    """One step's gait objective through the task: ``scale ×`` the task's reward of the step motion
    ``(dx, dy, dz, droll, dpitch, dyaw)`` — (dx, dy) in the start heading frame — taken from the
    true position (x, y) (the :mod:`egoframe.stages.gait` docstring)."""
    row = np.asarray(motion, np.float64).reshape(1, 6)
    return scale * float(np.asarray(task.reward(row, TaskState(float(x), float(y), 0.0)), np.float64)[0])


def finite_objectives(values, task_plugin: str, what: str = "motion") -> list[float]:
    """``values`` as floats, or a PluginError when one is NaN or infinite: a hill climbing would
    rank such a candidate arbitrarily (NaN compares false with every reward). A task's reward of
    a finite motion is checked where it is summed (:class:`egoframe.stages.gait._Tracker`), so a
    non-finite objective here comes from the rollout's ``what`` (the simulator's, or an estimate)."""
    out = [float(v) for v in values]
    bad = [k for k, v in enumerate(out) if not math.isfinite(v)]
    if bad:
        raise PluginError(f"gait objective of task {task_plugin!r}: candidate {bad[0]} scored {out[bad[0]]!r} ({len(bad)} of "
                          f"{len(out)} candidates not finite): the {what} of a rollout, or the task's reward of it, was not finite")
    return out


__all__ = ["finite_objectives", "task_step_reward"]
