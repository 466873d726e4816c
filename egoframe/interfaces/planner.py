"""Planner: chooses the next action from candidates scored by a scoring function.

The planner never sees a model: it receives ``score(sequences) -> rewards`` built by the
core from a SelfModel and a Task (as in mbrl-lib's trajectory optimisers).
"""

from __future__ import annotations

import abc
from collections.abc import Callable

import numpy as np

#: Scores a batch of action sequences, shape (N, H, n_joints), returning (N,) rewards.
ScoreFn = Callable[[np.ndarray], np.ndarray]


class Planner(abc.ABC):
    """Construct with the plugin's config: ``Planner(config)``."""

    name: str = ""
    #: Planning horizon in control steps (1 = greedy one-step).
    horizon: int = 1

    def reset(self) -> None:  # noqa: B027 - optional
        """Forget warm-start state at the start of an episode."""

    @abc.abstractmethod
    def plan(self, score: ScoreFn, nominal: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Return the action (n_joints,) to execute now.

        ``nominal`` (H, n_joints) is the gait's action for the next H steps; candidates are
        drawn around it and must lie in [-1, 1].
        """
