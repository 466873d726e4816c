"""SelfModel: learns (recent observation, previous action, candidate action) → next-step motion.

Two ways to use a model, which must agree:

* **offline**, on a :class:`egoframe.dataset.Dataset`: :meth:`SelfModel.fit` and
  :meth:`SelfModel.predict_rows` (vectorised; any state a model keeps through an episode,
  such as a filter, is recomputed causally from the episode's earlier rows);
* **online**, in a control loop: :meth:`start_episode`, then after every observation
  :meth:`observe`, then :meth:`predict` for a batch of candidate actions.

Predictions are in physical units (see :data:`egoframe.records.MOTION_NAMES`). A model reads
only what the robot senses (frames, IMU, joint positions) and the actions; never the
privileged ``base_pose`` or ``motion`` of an observation.
"""

from __future__ import annotations

import abc
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import attrs
import numpy as np

from ..records import Observation

if TYPE_CHECKING:
    from ..dataset import Dataset


@attrs.frozen
class FitReport:
    """What training did: best validation loss (normalised MSE), epochs, samples, time."""

    best_val_loss: float
    epochs: float
    samples_seen: int
    train_seconds: float
    samples_per_s: float
    #: learning curve rows: (samples_seen, seconds, train_loss, val_loss)
    curve: tuple[tuple[float, float, float, float], ...] = ()
    info: dict[str, Any] = attrs.field(factory=dict)


class SelfModel(abc.ABC):
    """Construct with the plugin's config: ``SelfModel(config)``."""

    name: str = ""

    # ---------------------------------------------------------------- offline
    @abc.abstractmethod
    def fit(
        self,
        dataset: Dataset,
        train_rows: np.ndarray,
        val_rows: np.ndarray,
        *,
        seed: int,
        progress: Callable[[dict[str, float]], None] | None = None,
        log_dir: Path | None = None,
    ) -> FitReport:
        """Train on ``train_rows``, select the checkpoint on ``val_rows``."""

    @abc.abstractmethod
    def predict_rows(self, dataset: Dataset, rows: np.ndarray) -> np.ndarray:
        """Predicted motion (len(rows), 6) for dataset rows, using their recorded actions."""

    # ----------------------------------------------------------------- online
    @abc.abstractmethod
    def start_episode(self) -> None:
        """Forget everything about the previous episode."""

    @abc.abstractmethod
    def observe(self, obs: Observation, action: np.ndarray) -> None:
        """Take in the observation just received and the action that produced it
        (zeros after a reset)."""

    @abc.abstractmethod
    def predict(self, candidates: np.ndarray) -> np.ndarray:
        """Predicted motion (N, 6) of the next step for each of N candidate actions (N, n_joints)."""

    # ------------------------------------------------- optional: span motion
    #: Control steps covered by :meth:`predict_span` (1: the model predicts the next step only).
    span: int = 1

    def predict_span(self, candidates: np.ndarray) -> np.ndarray:
        """Predicted motion (N, 6) over the next :attr:`span` steps, starting with each candidate
        action and continuing as the training data did (egoframe/learn/span.py). A model with
        ``span == 1`` returns :meth:`predict`."""
        if self.span != 1:
            raise NotImplementedError(f"{type(self).__name__} declares span {self.span} but does not implement predict_span")
        return self.predict(candidates)

    def predict_span_rows(self, dataset: Dataset, rows: np.ndarray) -> np.ndarray:
        """:meth:`predict_span` for dataset rows, using their recorded actions."""
        if self.span != 1:
            raise NotImplementedError(f"{type(self).__name__} declares span {self.span} but does not implement predict_span_rows")
        return self.predict_rows(dataset, rows)

    # ------------------------------------------------------------ persistence
    @abc.abstractmethod
    def save(self, path: Path) -> None:
        """Write a checkpoint (config, normalisation and weights) to ``path``."""

    @classmethod
    @abc.abstractmethod
    def load(cls, path: Path) -> SelfModel:
        """Read a checkpoint written by :meth:`save`; never executes pickled code."""
