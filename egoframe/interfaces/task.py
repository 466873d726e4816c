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
    """Construct with the plugin's config: ``Task(config)``."""

    name: str = ""

    @abc.abstractmethod
    def reward(self, motion: np.ndarray, state: TaskState) -> np.ndarray:
        """Rewards (N,) for predicted step motions (N, 6) taken from ``state``."""

    @abc.abstractmethod
    def score(self, x: float, y: float, yaw: float) -> float:
        """Episode score from the net displacement (x lateral, y forward, m) and heading
        change (rad) in the episode's start heading frame."""
