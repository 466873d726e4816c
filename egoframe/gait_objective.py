"""The gait objective through a task: shared by the gait stage and the gait re-optimisation of
the adapt stage (:mod:`egoframe.stages.gait` explains the objective; :mod:`egoframe.stages.adapt.regait`)."""

from __future__ import annotations

import numpy as np

from .interfaces import Task, TaskState


def task_step_reward(task: Task, motion: np.ndarray, x: float, y: float, scale: float = 1.0) -> float:
    """One step's gait objective through the task: ``scale ×`` the task's reward of the step motion
    ``(dx, dy, dz, droll, dpitch, dyaw)`` — (dx, dy) in the start heading frame — taken from the
    true position (x, y) (the :mod:`egoframe.stages.gait` docstring)."""
    row = np.asarray(motion, np.float64).reshape(1, 6)
    return scale * float(np.asarray(task.reward(row, TaskState(float(x), float(y), 0.0)), np.float64)[0])


__all__ = ["task_step_reward"]
