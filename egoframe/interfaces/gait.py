"""GaitGenerator: a parameterised open-loop gait that can be optimised and sampled."""

from __future__ import annotations

import abc
from collections.abc import Callable, Sequence
from typing import Any

import attrs
import numpy as np

#: Scores a batch of parameter vectors (one rollout each, run by the caller, possibly in
#: parallel on an Executor) and returns one reward per vector.
EvaluateFn = Callable[[Sequence[np.ndarray]], Sequence[float]]


@attrs.frozen(eq=False)
class GaitResult:
    """Outcome of an optimisation: the best parameters, their reward and the history."""

    params: np.ndarray
    reward: float
    history: tuple[float, ...] = ()  # best reward after each generation
    evaluations: int = 0
    info: dict[str, Any] = attrs.field(factory=dict)


class GaitGenerator(abc.ABC):
    """Construct with the plugin's config: ``GaitGenerator(config)``.

    ``params`` holds the current gait parameters (a flat float vector); ``action(t)`` is
    the gait's normalised action at control step ``t`` and always lies in [-1, 1]^n_joints.
    """

    name: str = ""
    n_joints: int = 12
    params: np.ndarray

    @property
    @abc.abstractmethod
    def n_params(self) -> int: ...

    @abc.abstractmethod
    def action(self, t: int, params: np.ndarray | None = None) -> np.ndarray:
        """The gait action at control step ``t`` (with ``params`` or the current ones)."""

    @abc.abstractmethod
    def random_params(self, rng: np.random.Generator) -> np.ndarray:
        """Parameters drawn from scratch."""

    def sample(self, t: int, rng: np.random.Generator, sigma: float) -> np.ndarray:
        """A noisy action near the gait: N(action(t), sigma), clipped to [-1, 1].

        The returned array is exactly what is executed, stored and later proposed.
        """
        a = self.action(t)
        return np.clip(a + rng.normal(0.0, sigma, size=a.shape), -1.0, 1.0)

    @abc.abstractmethod
    def optimize(
        self,
        evaluate: EvaluateFn,
        rng: np.random.Generator,
        *,
        generations: int,
        wall_time_s: float | None = None,
        progress: Callable[[int, float], None] | None = None,
    ) -> GaitResult:
        """Improve ``params`` using ``evaluate``; set ``params`` to the best and return it.

        ``progress(generation, best_reward)`` is called after every generation.
        """

    def with_params(self, params: np.ndarray) -> GaitGenerator:
        """Set the parameters (returns self for chaining)."""
        params = np.asarray(params, dtype=np.float64)
        if params.shape != (self.n_params,):
            raise ValueError(f"expected {self.n_params} gait parameters, got shape {params.shape}")
        self.params = params
        return self
