"""The four tasks of the supplement (§4): rewards eqs. (4)-(7), scores eqs. (8)-(11)."""

from __future__ import annotations

import numpy as np

from egoframe.interfaces import Task, TaskState

from .config import TaskConfig


def _motions(motion: np.ndarray) -> np.ndarray:
    m = np.asarray(motion, dtype=np.float64)
    if m.ndim != 2 or m.shape[1] != 6:
        raise ValueError(f"task reward expects motions of shape (N, 6), got {m.shape}")
    return m


class _BaseTask(Task):
    def __init__(self, config: TaskConfig | None = None):
        self.config = config or TaskConfig()

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.config})"


class Forward(_BaseTask):
    """Walk forward: reward 2δy − |δx| (eq. 4); score a·y − b·|yaw| (eq. 8)."""

    name = "forward"
    direction = 1.0
    # (the heading term, when heading_weight > 0, depends on the state, not only on the step)
    reward_signs = {"dy": 1.0, "dx": 0.0}
    score_signs = {"y": 1.0, "yaw": 0.0}

    def reward(self, motion: np.ndarray, state: TaskState) -> np.ndarray:
        m = _motions(motion)
        c = self.config
        r = self.direction * c.progress_weight * m[:, 1] - c.lateral_weight * np.abs(m[:, 0])
        if c.heading_weight:
            r = r - c.heading_weight * np.abs(state.yaw + m[:, 5])
        return r

    def score(self, x: float, y: float, yaw: float) -> float:
        return float(self.direction * self.config.a * y - self.config.b * abs(yaw))


class Backward(Forward):
    """Walk backward: reward −2δy − |δx| (eq. 7); score −a·y − b·|yaw| (eq. 11)."""

    name = "backward"
    direction = -1.0
    reward_signs = {"dy": -1.0, "dx": 0.0}
    score_signs = {"y": -1.0, "yaw": 0.0}


class TurnLeft(_BaseTask):
    """Turn left (counter-clockwise, positive yaw): reward δyaw (eq. 5); score a + b·yaw (eq. 9)."""

    name = "turn_left"
    sign = 1.0
    reward_signs = {"dyaw": 1.0}
    score_signs = {"yaw": 1.0}

    def reward(self, motion: np.ndarray, state: TaskState) -> np.ndarray:
        return self.sign * self.config.turn_weight * _motions(motion)[:, 5]

    def score(self, x: float, y: float, yaw: float) -> float:
        return float(self.config.a + self.sign * self.config.b * yaw)


class TurnRight(TurnLeft):
    """Turn right (clockwise): reward −δyaw (eq. 6); score a − b·yaw (eq. 10)."""

    name = "turn_right"
    sign = -1.0
    reward_signs = {"dyaw": -1.0}
    score_signs = {"yaw": -1.0}
