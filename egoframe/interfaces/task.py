"""Task: a reward on a predicted step motion and a score for a whole episode."""

from __future__ import annotations

import abc

import attrs
import numpy as np


@attrs.frozen
class TaskState:
    """What a task may know beyond the step: the pose integrated from the model's own
    predictions since the episode started (never the simulator's true pose)."""

    x: float = 0.0  # lateral, m, in the episode's start heading frame
    y: float = 0.0  # forward, m
    yaw: float = 0.0  # rad

    def advance(self, motion: np.ndarray) -> TaskState:
        """Integrate one step's (predicted) motion (dx, dy, …, dyaw)."""
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        dx, dy = float(motion[0]), float(motion[1])
        # heading frame: x right, y forward; yaw positive turns left (counter-clockwise)
        return TaskState(
            x=self.x + c * dx - s * dy,
            y=self.y + s * dx + c * dy,
            yaw=self.yaw + float(motion[5]),
        )


class Task(abc.ABC):
    """Construct with the plugin's config: ``Task(config)``.

    A task declares which way it wants the robot to move, so the contract suite
    (:func:`egoframe.testing.check_task`) can check its reward and score have that direction:

    * ``reward_signs``: motion name (:data:`egoframe.records.MOTION_NAMES`: ``dx``, ``dy``,
      ``dz``, ``droll``, ``dpitch``, ``dyaw``) → ``+1`` (the reward grows with it), ``-1`` (it
      shrinks with it) or ``0`` (a step that way, either sign, is worse than none);
    * ``score_signs``: ``x``, ``y`` or ``yaw`` (the episode's net displacement and heading
      change) → the same signs for :meth:`score`.

    E.g. walking forward: ``reward_signs = {"dy": 1, "dx": 0}``, ``score_signs = {"y": 1, "yaw": 0}``.
    None (the default): undeclared, the suite cannot check the direction (and says so).
    """

    name: str = ""
    reward_signs: dict[str, float] | None = None
    score_signs: dict[str, float] | None = None

    @abc.abstractmethod
    def reward(self, motion: np.ndarray, state: TaskState) -> np.ndarray:
        """Rewards (N,) for predicted step motions (N, 6) taken from ``state``."""

    @abc.abstractmethod
    def score(self, x: float, y: float, yaw: float) -> float:
        """Episode score from the net displacement (x lateral, y forward, m) and heading
        change (rad) in the episode's start heading frame."""
