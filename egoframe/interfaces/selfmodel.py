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

**Optional abilities** (:data:`ABILITIES`): beyond the required methods a model may have
``set_base`` (a residual on a frozen base model), ``fine_tune`` (continue training on new
rows), ``span`` (predict the motion over several steps), ``training_augmentation`` (frame
randomizers on training batches), ``plan_precision`` (plan in bfloat16), ``memory`` (frames of
earlier steps) and ``offline_only``
(reads something a live robot cannot sense, e.g. ``uses_ground``). Callers ask
:meth:`SelfModel.supports` instead of probing with ``hasattr``/``getattr``; the contract kit
(:func:`egoframe.testing.selfmodel.check_self_model`) checks that a model honours every ability
it declares. Each method ability is declared here with a placeholder: on a model whose class
does not implement it, reading the attribute raises :class:`AbilityNotSupported` (an
``AttributeError``, so ``hasattr(model, "fine_tune")`` is False for it) with a message that
says so.
"""

from __future__ import annotations

import abc
import inspect
from collections.abc import Callable, Sequence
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


#: The optional abilities of a self-model (:meth:`SelfModel.supports`): name → what it means.
ABILITIES: dict[str, str] = {
    "set_base": "a residual on a trained, frozen base model given with set_base(base) before fit; the base travels in "
                "its checkpoint",
    "fine_tune": "fine_tune(dataset, train_rows, val_rows, ...) continues training the fitted model from its current "
                 "state on new rows, in place",
    "span": "span > 1: predict_span / predict_span_rows give the motion over the next `span` steps (not the next step)",
    "training_augmentation": "set_training_augmentation(randomizers) applies frame randomizers to training batches, "
                             "never at prediction",
    "memory": "memory (non-empty): the newest frames of the observations that many steps back join the context, the "
              "same frames offline and online",
    "plan_precision": "set_plan_precision('bf16' or 'fp32') sets the arithmetic of predictions of many candidates from one "
                      "context at once (planning); single-candidate and offline predictions are unaffected",
    "offline_only": "the model reads something a live robot cannot sense (uses_ground: the privileged ground under the "
                    "feet; a control such as shuffled frames): offline accuracy only, observe() refuses",
}

#: The method each method-ability is reached through.
ABILITY_METHODS: dict[str, str] = {
    "set_base": "set_base",
    "fine_tune": "fine_tune",
    "training_augmentation": "set_training_augmentation",
    "plan_precision": "set_plan_precision",
}

#: the arithmetic a model with the ``plan_precision`` ability may be asked to plan in
PLAN_PRECISIONS = ("fp32", "bf16")


class AbilityNotSupported(AttributeError, NotImplementedError):
    """An optional ability's method used on a model that does not implement it."""


class _OptionalMethod:
    """A documented optional method of the interface. On a model whose class does not implement
    it, reading the attribute raises :class:`AbilityNotSupported` (so ``hasattr`` is False);
    on the class it returns the placeholder itself (its docstring documents the method)."""

    def __init__(self, ability: str, fn: Callable):
        self.ability = ability
        self.fn = fn
        self.__doc__ = fn.__doc__
        self.__name__ = fn.__name__
        self.__wrapped__ = fn

    def __set_name__(self, owner, name):
        self.name = name

    def __get__(self, obj, owner=None):
        if obj is None:
            return self
        raise AbilityNotSupported(
            f"{type(obj).__name__} does not support the optional ability {self.ability!r} "
            f"(model.supports({self.ability!r}) is False): it has no {self.name}(); {ABILITIES[self.ability]}"
        )


def optional(ability: str) -> Callable[[Callable], _OptionalMethod]:
    """Decorator: declare ``fn`` as the placeholder of an optional ability's method."""
    if ability not in ABILITIES:
        raise ValueError(f"unknown ability {ability!r}")
    return lambda fn: _OptionalMethod(ability, fn)


def implements(cls_or_model: Any, method: str) -> bool:
    """Whether a model class (or a model's class) implements ``method`` instead of inheriting
    the interface's placeholder."""
    cls = cls_or_model if isinstance(cls_or_model, type) else type(cls_or_model)
    try:
        return not isinstance(inspect.getattr_static(cls, method), _OptionalMethod)
    except AttributeError:
        return False


class SelfModel(abc.ABC):
    """Construct with the plugin's config: ``SelfModel(config)``."""

    name: str = ""

    # ------------------------------------------------------- declared inputs
    #: Which sensed inputs the model reads (information for callers, e.g. a visual residual
    #: that refuses a base reading the IMU). ``uses_ground`` is PRIVILEGED — the friction under
    #: the feet that a dataset on a ground of materials records (``foot_friction``) — and makes
    #: the model offline-only.
    uses_frames: bool = False
    uses_imu: bool = False
    uses_joints: bool = False
    uses_ground: bool = False

    # ------------------------------------------------ optional abilities
    def supports(self, ability: str) -> bool:
        """Whether this model has the optional ability ``ability`` (a key of :data:`ABILITIES`).

        The default answers from the declarations: ``span`` — :attr:`span` > 1; ``memory`` —
        :attr:`memory` is not empty; ``offline_only`` — :attr:`offline_only`; a method ability
        (``set_base``, ``fine_tune``, ``training_augmentation``, ``plan_precision``) — the model's class implements
        its method. A model whose ability depends on its configuration overrides this (e.g.
        a visual model is residual only when its config names a base). An unknown name is a
        ValueError.
        """
        if ability not in ABILITIES:
            raise ValueError(f"unknown self-model ability {ability!r}; known: {', '.join(ABILITIES)}")
        if ability == "span":
            return int(self.span) > 1
        if ability == "memory":
            return len(tuple(self.memory)) > 0
        if ability == "offline_only":
            return bool(self.offline_only)
        return implements(self, ABILITY_METHODS[ability])

    def abilities(self) -> tuple[str, ...]:
        """The optional abilities this model has (:meth:`supports`), in :data:`ABILITIES` order."""
        return tuple(a for a in ABILITIES if self.supports(a))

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
        (zeros after a reset). An ``offline_only`` model raises (RuntimeError) saying it is
        offline only and why."""

    @abc.abstractmethod
    def predict(self, candidates: np.ndarray) -> np.ndarray:
        """Predicted motion (N, 6) of the next step for each of N candidate actions (N, n_joints)."""

    # ------------------------------------------------- ability: span motion
    #: Control steps covered by :meth:`predict_span` (1: the model predicts the next step only;
    #: > 1 declares the ``span`` ability).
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

    # ------------------------------------------------ ability: frame memory
    #: Past steps ``k`` whose newest frame joins the context (empty: no memory; non-empty
    #: declares the ``memory`` ability). Offline the frame of the observation ``k`` before the
    #: row's context observation (the episode's first when the episode is shorter), online
    #: the same frames from the episode seen so far: the two paths must agree.
    memory: Sequence[int] = ()

    # ---------------------------------------------- ability: offline only
    @property
    def offline_only(self) -> bool:
        """Whether the model cannot run in a live episode (the ``offline_only`` ability):
        it reads something a robot cannot sense there. Default: :attr:`uses_ground`."""
        return bool(self.uses_ground)

    # ----------------------------------------------- ability: residual base
    #: A residual model's base (set by :meth:`set_base`; None otherwise).
    base: SelfModel | None = None

    @optional("set_base")
    def set_base(self, base: SelfModel) -> None:
        """Give a residual model its trained, frozen base model, before :meth:`fit` (the
        ``set_base`` ability). The model's predictions build on the base's, and its checkpoint
        carries the base (:meth:`load` needs no base). A model that is not residual for its
        configuration raises :class:`~egoframe.errors.ConfigError`."""

    # ---------------------------------------------------- ability: fine-tune
    @optional("fine_tune")
    def fine_tune(self, dataset: Dataset, train_rows: np.ndarray, val_rows: np.ndarray, *, mode: str = "full",
                  max_seconds: float | None = None, max_epochs: float = 30.0, seed: int = 0,
                  lr: float | None = None) -> dict[str, Any]:
        """Continue training the fitted model, in place and from its current state, on
        ``train_rows`` of ``dataset`` (e.g. data of a damaged robot), selecting on ``val_rows``
        (the ``fine_tune`` ability); the budget is ``max_epochs`` passes with an optional
        ``max_seconds`` cap, ``lr`` the learning rate (None: the model's own), ``mode`` ``"full"``
        or ``"head"`` (only the part after the sensor encoders). Returns a JSON-able summary
        with at least ``method``. A model without the ability is re-fitted by callers instead."""

    # ------------------------------------- ability: training augmentation
    @optional("training_augmentation")
    def set_training_augmentation(self, randomizers: list[Any]) -> None:
        """Frame randomizers (``moment == "frame"``) to apply to the frames of training batches,
        per frame, never at prediction (the ``training_augmentation`` ability)."""

    @optional("plan_precision")
    def set_plan_precision(self, precision: str) -> None:
        """Compute predictions of many candidates from one context (:meth:`predict` and
        :meth:`predict_span` with N > 1 rows, what a planner asks) in ``precision``, one of
        :data:`PLAN_PRECISIONS` (the ``plan_precision`` ability): ``"bf16"`` trades a little
        precision for speed where the hardware has bfloat16 units; one-row and offline
        predictions are unaffected. A residual model passes the setting to its base."""

    # ------------------------------------------------------------ persistence
    @abc.abstractmethod
    def save(self, path: Path) -> None:
        """Write a checkpoint (config, normalisation and weights) to ``path``."""

    @classmethod
    @abc.abstractmethod
    def load(cls, path: Path) -> SelfModel:
        """Read a checkpoint written by :meth:`save`; never executes pickled code."""
