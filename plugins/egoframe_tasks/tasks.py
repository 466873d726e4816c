"""The four tasks of the supplement (§4): rewards eqs. (4)-(7), scores eqs. (8)-(11); and beyond
the paper, ``sidestep_left`` / ``sidestep_right`` (the walking rewards turned sideways) and
``goto`` (reach a goal given in the start frame, steering with the controller's own odometry)."""

from __future__ import annotations

import math

import numpy as np

from egoframe import planar
from egoframe.interfaces import Task, TaskState

from .config import GotoConfig, TaskConfig


def _motions(motion: np.ndarray) -> np.ndarray:
    m = np.asarray(motion, dtype=np.float64)
    if m.ndim != 2 or m.shape[1] != 6:
        raise ValueError(f"task reward expects motions of shape (N, 6), got {m.shape}")
    return m


class _BaseTask(Task):
    vectorised_state = True  # the rewards broadcast a state of arrays (one pose per motion row)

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


class SidestepLeft(_BaseTask):
    """Walk sideways to the left: reward −2δx − |δy| (the forward reward turned a quarter to the
    left: ``progress_weight`` on the leftward step, ``lateral_weight`` on |δy|); score −a·x − b·|yaw|."""

    name = "sidestep_left"
    direction = -1.0  # left is −x
    reward_signs = {"dx": -1.0, "dy": 0.0}
    score_signs = {"x": -1.0, "yaw": 0.0}

    def reward(self, motion: np.ndarray, state: TaskState) -> np.ndarray:
        m = _motions(motion)
        c = self.config
        r = self.direction * c.progress_weight * m[:, 0] - c.lateral_weight * np.abs(m[:, 1])
        if c.heading_weight:
            r = r - c.heading_weight * np.abs(state.yaw + m[:, 5])
        return r

    def score(self, x: float, y: float, yaw: float) -> float:
        return float(self.direction * self.config.a * x - self.config.b * abs(yaw))


class SidestepRight(SidestepLeft):
    """Walk sideways to the right: reward 2δx − |δy|; score a·x − b·|yaw|."""

    name = "sidestep_right"
    direction = 1.0
    reward_signs = {"dx": 1.0, "dy": 0.0}
    score_signs = {"x": 1.0, "yaw": 0.0}


class Goto(Task):
    """Reach a goal in the start heading frame (:class:`~egoframe_tasks.config.GotoConfig`).

    The reward is the progress toward the goal of a step taken from ``state``: in a control
    episode ``state`` is the controller's own pose estimate (integrated from its self-model's
    predictions), so the robot steers by its own odometry; the simulator's pose only scores the
    episode afterwards."""

    name = "goto"
    vectorised_state = True

    def __init__(self, config: GotoConfig | None = None):
        self.config = c = config or GotoConfig()
        if c.goal is not None:
            ahead, left = (float(v) for v in c.goal)
        else:
            b = math.radians(c.bearing)
            ahead, left = c.distance * math.cos(b), c.distance * math.sin(b)
        #: the goal (x lateral right, y forward) in the start heading frame
        self.goal = (-left, ahead)
        self.start_distance = math.hypot(*self.goal)
        ux, uy = self.goal[0] / self.start_distance, self.goal[1] / self.start_distance
        # from the start: a step toward the goal is rewarded, one across the line to it is not
        self.reward_directions = [({"dx": ux, "dy": uy}, 1.0), ({"dx": uy, "dy": -ux}, 0.0)]
        # the score grows along the line to the goal up to twice its distance (the contract probes ±0.5 m)
        self.score_directions = [({"x": uy, "y": -ux}, 0.0)] + ([({"x": ux, "y": uy}, 1.0)] if self.start_distance > 0.25 else [])

    def __repr__(self) -> str:
        return f"Goto({self.config})"

    def _distance(self, x, y):
        return np.hypot(self.goal[0] - x, self.goal[1] - y)

    def reward(self, motion: np.ndarray, state: TaskState) -> np.ndarray:
        m = _motions(motion)
        x1, y1, _ = planar.advance(state.x, state.y, state.yaw, m[:, 0], m[:, 1], m[:, 5])  # = TaskState.advance, vectorised
        before = self._distance(np.asarray(state.x, np.float64), np.asarray(state.y, np.float64))  # a scalar, or one per row
        return self.config.progress_weight * (before - self._distance(x1, y1))

    def score(self, x: float, y: float, yaw: float) -> float:
        return float(self.config.a * (self.start_distance - float(self._distance(x, y))))

    def arrived(self, state: TaskState) -> bool:
        """The estimate is within ``stop_distance`` of the goal (the robot then stands: walking on
        past the goal only loses what was gained)."""
        return bool(self._distance(float(state.x), float(state.y)) <= self.config.stop_distance)

    def settled(self, state: TaskState, planned: TaskState) -> bool:
        """Within ``settle_distance`` of the goal by the estimate, and the planned step leads away
        from it: the estimate has made its closest approach (walking on only loses what was gained)."""
        d = float(self._distance(float(state.x), float(state.y)))
        return bool(d <= self.config.settle_distance and float(self._distance(float(planned.x), float(planned.y))) >= d)

    def episode_metrics(self, x: float, y: float, yaw: float, path: np.ndarray | None = None) -> dict[str, float]:
        final = float(self._distance(x, y))
        closest = final
        if path is not None and len(path):
            p = np.asarray(path, np.float64)
            closest = min(final, float(np.min(self._distance(p[:, 0], p[:, 1]))))
        r = self.config.radius
        return {"final_distance": final, "success": float(final <= r), "closest_distance": closest, "reached": float(closest <= r)}
