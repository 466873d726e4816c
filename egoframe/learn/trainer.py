"""The one training loop of the torch self-models: fitting from scratch and fine-tuning.

The trainer knows nothing about self-models. The model hands it a :class:`TrainingJob`
(what to train: the module whose best state is kept, the parameters the optimiser updates,
the training rows, the per-batch loss and the validation loss) and the trainer runs it under
a :class:`Recipe` (how: optimiser, learning-rate schedule, batch order, budget in epochs with
an optional wall-clock cap, validation cadence, early stopping)::

    result = Trainer(recipe).run(make_job, seed=seed, progress=progress)

Protocol of :meth:`Trainer.run` (fixed; the recipe only chooses among the options below):

1. torch's RNG is forked (the caller's state is left untouched) and seeded with ``seed``;
   then ``make_job()`` is called — a fresh network built there draws its initial weights
   from that seed;
2. the optimiser is built on ``job.parameters`` and the batch-order generator is seeded with
   ``(seed, recipe.seed_tag)``;
3. validation before any step (candidate 0: training can only keep or improve it);
4. per batch: the learning rate for the fraction of the budget spent, ``job.train_mode()``,
   ``job.loss``, backward, step; ``job.prepare`` (e.g. reading and augmenting frames) runs in a
   loader thread one batch ahead;
5. validation every ``eval_every`` training samples, when the budget is spent and when the
   wall clock runs out; the module's state at the best validation loss is kept;
6. early stopping after ``patience`` validations without improvement (``None``: never);
7. the best state is restored and the module left in eval mode.

Deterministic on CPU for a given seed, thread count and recipe when ``max_seconds`` is None.

The two callers' recipes (:meth:`Recipe.for_fit`, :meth:`Recipe.for_fine_tune`) differ where
the two loops that preceded this one differed; each difference is a named option here so
that fitting and fine-tuning keep their results bit for bit (tests/test_trainer.py).
"""

from __future__ import annotations

import concurrent.futures
import copy
import math
import time
from collections.abc import Callable, Iterator
from typing import Any

import attrs
import numpy as np

from .batches import epoch_batches

#: seed tags of the batch-order generators (``SeedSequence([seed, tag])``), kept from the two
#: loops that preceded the trainer so that their batch orders are unchanged
FIT_STREAM = 0x464954  # "FIT"
FINE_TUNE_STREAM = 0x46544E  # "FTN"


@attrs.frozen
class Recipe:
    """How the trainer trains (see the module docstring for the protocol)."""

    #: budget in passes over the training rows (fractional: stop mid-epoch)
    epochs: float
    lr: float
    batch_size: int
    #: wall-clock cap in seconds (None: off; when hit the result depends on the machine's speed)
    max_seconds: float | None = None
    #: "cosine" (from ``lr`` to 0 over the budget: samples, or time when the cap is nearer) or "constant"
    lr_schedule: str = "cosine"
    #: "adamw" (decoupled ``weight_decay``) or "adam" (no weight decay)
    optimizer: str = "adamw"
    weight_decay: float = 0.0
    #: "chunks": :func:`~egoframe.learn.batches.epoch_batches` (shuffled chunks of ``chunk_rows``
    #: consecutive rows: bounded reads of a memory-mapped dataset), "permutation": a fresh
    #: permutation of all rows each epoch
    batch_order: str = "chunks"
    chunk_rows: int = 4096
    #: validate every this many training samples (None: once per epoch)
    eval_every: int | None = None
    #: stop after this many validations without improvement (None: never stop early)
    patience: int | None = None
    #: a non-finite training loss raises ValueError (False: train on; the best state, at worst
    #: candidate 0, is still what is restored)
    raise_on_nonfinite: bool = True
    #: tag of the batch-order generator's seed (FIT_STREAM, FINE_TUNE_STREAM)
    seed_tag: int = FIT_STREAM

    def __attrs_post_init__(self):
        if self.lr_schedule not in ("cosine", "constant"):
            raise ValueError(f"lr_schedule must be 'cosine' or 'constant', got {self.lr_schedule!r}")
        if self.optimizer not in ("adamw", "adam"):
            raise ValueError(f"optimizer must be 'adamw' or 'adam', got {self.optimizer!r}")
        if self.batch_order not in ("chunks", "permutation"):
            raise ValueError(f"batch_order must be 'chunks' or 'permutation', got {self.batch_order!r}")
        if self.optimizer == "adam" and self.weight_decay:
            raise ValueError("optimizer 'adam' takes no weight_decay (use 'adamw')")

    @classmethod
    def for_fit(cls, config: Any, n_rows: int) -> Recipe:
        """Fitting from scratch (:meth:`TorchSelfModel.fit`), from the model's
        :class:`~egoframe.learn.config.TrainFields`: AdamW with the config's weight decay, the
        config's schedule (cosine by default), chunked batch order, fractional epochs,
        validation every ``eval_every_samples`` (default: once per epoch, at most every 20k),
        early stopping after ``patience``, a non-finite loss is an error."""
        return cls(
            epochs=float(config.max_epochs),
            lr=float(config.lr),
            batch_size=int(config.batch_size),
            max_seconds=config.max_seconds,
            lr_schedule=config.lr_schedule,
            optimizer="adamw",
            weight_decay=float(config.weight_decay),
            batch_order="chunks",
            chunk_rows=int(config.chunk_rows),
            eval_every=int(config.eval_every_samples or min(n_rows, 20000)),
            patience=int(config.patience),
            raise_on_nonfinite=True,
            seed_tag=FIT_STREAM,
        )

    @classmethod
    def for_fine_tune(cls, config: Any, *, epochs: float, max_seconds: float | None, lr: float | None) -> Recipe:
        """Fine-tuning a fitted model (:meth:`TorchSelfModel.fine_tune`): plain Adam (no weight
        decay) at a constant learning rate (``lr``, default the config's), a fresh permutation
        each epoch, whole epochs (``epochs`` rounded up), validation once per epoch, no early
        stopping (the best epoch is kept), and a non-finite loss leaves the best state (at
        worst the model as it was) instead of raising."""
        return cls(
            epochs=float(max(0, math.ceil(epochs))),
            lr=float(lr if lr is not None else getattr(config, "lr", 1e-3)),
            batch_size=int(getattr(config, "batch_size", 128)),
            max_seconds=max_seconds,
            lr_schedule="constant",
            optimizer="adam",
            batch_order="permutation",
            eval_every=None,
            patience=None,
            raise_on_nonfinite=False,
            seed_tag=FINE_TUNE_STREAM,
        )


@attrs.define
class TrainingJob:
    """What the trainer trains, supplied by the model (``make_job`` of :meth:`Trainer.run`).

    * ``module`` — the torch module whose state is checkpointed (best validation state kept
      and restored; left in eval mode);
    * ``parameters`` — the parameters the optimiser updates (a subset when fine-tuning a head);
    * ``rows`` — the training rows, sorted; batches are sorted subsets of them;
    * ``loss(rows, positions, prepared)`` — ``(reported, minimised)`` losses of a batch
      (``positions``: the batch's indices into ``rows``; ``prepared``: what ``prepare``
      returned for it, or None); ``reported`` feeds the learning curve;
    * ``validate()`` — the validation loss (lower is better), computed in eval mode;
    * ``prepare(rows)`` — optional per-batch preparation run in a loader thread one batch
      ahead (reading, augmenting and pooling frames);
    * ``train_mode()`` — puts the module in training mode (default ``module.train()``; a
      fine-tuned head keeps its frozen encoder in eval mode);
    * ``name`` — used in error messages.
    """

    module: Any
    parameters: list
    rows: np.ndarray
    loss: Callable[[np.ndarray, np.ndarray, Any], tuple[Any, Any]]
    validate: Callable[[], float]
    prepare: Callable[[np.ndarray], Any] | None = None
    train_mode: Callable[[], None] | None = None
    name: str = "model"


@attrs.frozen
class TrainResult:
    """What a run did. ``curve`` rows: (samples_seen, seconds, train_loss, val_loss), the first
    the candidate-0 validation (train_loss NaN)."""

    initial_val_loss: float
    best_val_loss: float
    samples_seen: int
    epochs: float
    seconds: float
    #: seconds spent in the training steps (for samples/s)
    train_seconds: float
    stopped_by: str  # "epochs", "early_stopping" or "wall_clock"
    curve: tuple[tuple[float, float, float, float], ...]


def _permutation_batches(rows: np.ndarray, batch_size: int, rng: np.random.Generator) -> Iterator[np.ndarray]:
    perm = rng.permutation(len(rows))
    for lo in range(0, len(perm), batch_size):
        yield rows[np.sort(perm[lo : lo + batch_size])]


class Trainer:
    """Runs a :class:`TrainingJob` under a :class:`Recipe` (see the module docstring)."""

    def __init__(self, recipe: Recipe):
        self.recipe = recipe

    def _optimizer(self, params):
        import torch

        r = self.recipe
        if r.optimizer == "adam":
            return torch.optim.Adam(params, lr=r.lr)
        return torch.optim.AdamW(params, lr=r.lr, weight_decay=r.weight_decay)

    def _batches(self, rows: np.ndarray, rng: np.random.Generator) -> Iterator[np.ndarray]:
        r = self.recipe
        while True:
            if r.batch_order == "chunks":
                yield from epoch_batches(rows, r.batch_size, r.chunk_rows, rng)
            else:
                yield from _permutation_batches(rows, r.batch_size, rng)

    def run(self, make_job: Callable[[], TrainingJob], *, seed: int,
            progress: Callable[[dict[str, float]], None] | None = None) -> TrainResult:
        import torch

        r = self.recipe
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(int(seed) % (2**63))
            job = make_job()
            module = job.module
            opt = self._optimizer(job.parameters)
            rng = np.random.default_rng(np.random.SeedSequence([int(seed) % (2**32), int(r.seed_tag)]))
            rows = np.asarray(job.rows, np.int64)
            n = len(rows)
            total = int(math.ceil(r.epochs * n)) if r.epochs > 0 else 0
            eval_every = int(r.eval_every or max(n, 1))
            train_mode = job.train_mode or module.train
            t0 = time.perf_counter()
            train_time = 0.0
            seen = 0
            best = job.validate()
            initial = best
            best_state = copy.deepcopy(module.state_dict())
            curve: list[tuple[float, float, float, float]] = [(0.0, 0.0, float("nan"), best)]
            bad = 0
            stopped = "epochs"
            run_loss, run_n = 0.0, 0
            next_eval = eval_every
            done = total == 0 or n == 0
            pool = concurrent.futures.ThreadPoolExecutor(1) if (job.prepare is not None and not done) else None
            gen = self._batches(rows, rng)
            if not done:
                b = next(gen)
                fut = pool.submit(job.prepare, b) if pool else None
            while not done:
                prepared = fut.result() if pool else None
                rows_b = b
                b = next(gen)
                if pool:
                    fut = pool.submit(job.prepare, b)
                pos = np.searchsorted(rows, rows_b)
                ts = time.perf_counter()
                frac = seen / total
                if r.max_seconds:
                    frac = max(frac, (ts - t0) / r.max_seconds)
                lr = r.lr * (0.5 * (1 + math.cos(math.pi * min(frac, 1.0))) if r.lr_schedule == "cosine" else 1.0)
                for g in opt.param_groups:
                    g["lr"] = lr
                train_mode()
                reported, minimised = job.loss(rows_b, pos, prepared)
                opt.zero_grad(set_to_none=True)
                minimised.backward()
                opt.step()
                train_time += time.perf_counter() - ts
                seen += len(rows_b)
                run_loss += float(reported.detach()) * len(rows_b)
                if r.raise_on_nonfinite and not math.isfinite(float(minimised.detach())):
                    raise ValueError(f"{job.name}: non-finite training loss at epoch {seen / max(n, 1):.2f} ({seen} samples seen); "
                                     "check the dataset's labels and the learning rate")
                run_n += len(rows_b)
                out_of_time = r.max_seconds is not None and time.perf_counter() - t0 >= r.max_seconds
                if seen >= next_eval or seen >= total or out_of_time:
                    next_eval += eval_every
                    v = job.validate()
                    el = time.perf_counter() - t0
                    curve.append((float(seen), el, run_loss / max(run_n, 1), v))
                    run_loss, run_n = 0.0, 0
                    if v < best:
                        best, bad = v, 0
                        best_state = copy.deepcopy(module.state_dict())
                    else:
                        bad += 1
                    if progress is not None:
                        progress({"samples": float(seen), "seconds": el, "train_loss": curve[-1][2], "val_loss": v, "best_val_loss": best,
                                  "fraction": min(1.0, max(seen / total, el / r.max_seconds if r.max_seconds else 0))})
                    if r.patience is not None and bad >= r.patience:
                        stopped, done = "early_stopping", True
                if seen >= total:
                    done = True
                elif out_of_time:
                    stopped, done = "wall_clock", True
            if pool:
                fut.result()
                pool.shutdown()
            module.load_state_dict(best_state)
            module.eval()
        return TrainResult(
            initial_val_loss=float(initial),
            best_val_loss=float(best),
            samples_seen=int(seen),
            epochs=seen / max(n, 1),
            seconds=time.perf_counter() - t0,
            train_seconds=train_time,
            stopped_by=stopped,
            curve=tuple(curve),
        )
