"""The damaged robot's new data: collected with the shared sharded collection
(:mod:`egoframe.collection`), split into fine-tuning, validation and held-out rows, and
relabelled with the robot's own odometry estimate (``stages.adapt.fine_tune``).

``fine_tune.episodes`` episodes of the noisy gait (σ and episode length from
``stages.collect``) on the damaged robot on the control terrain, then
``fine_tune.heldout_episodes`` more whose true labels measure the prediction error before and
after fine-tuning. Of the first, :data:`TRAIN_SHARE` train and the rest validate (checkpoint
selection, on the same kind of labels as the training rows).
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import attrs
import numpy as np

from ... import __version__
from ...accuracy import r2_per_output
from ...collection import EpisodePlan, collect_shards, default_shards, merge_shards
from ...dataset import Dataset
from ...odometry import Odometry
from ...records import MOTION_NAMES
from ...seeding import derive_seed
from ...world import WorldSpec, texture_labels

#: share of the adaptation episodes used for training (the rest validates)
TRAIN_SHARE = 0.8


def collect_damaged(ctx, world_spec: WorldSpec, gait, terrain: str | None, n_train: int, n_heldout: int, out: Path) -> Dataset:
    """``n_train + n_heldout`` noisy-gait episodes on ``world_spec`` (the damaged robot) into the
    dataset ``out``; episode ``i``'s seeds are ``derive_seed(stage seed, "adapt", "collect"|"texture", i)``."""
    scn = ctx.scenario
    cc = scn.stages.collect
    plans = []
    for i in range(n_train + n_heldout):
        ts = derive_seed(ctx.seed, "adapt", "texture", i) % (2**31) if terrain else 0
        plans.append(EpisodePlan(i, terrain or "", ts, derive_seed(ctx.seed, "adapt", "collect", i), heldout=i >= n_train))
    ex = ctx.executor()
    shard_root = out.with_name(out.name + "_shards")
    if shard_root.exists():
        shutil.rmtree(shard_root)
    shard_root.mkdir(parents=True)
    prov = {"egoframe_version": __version__, "damaged": True, "sigma": float(cc.sigma), "max_steps": int(cc.max_steps)}
    results = collect_shards(ex, world_spec, gait, plans, default_shards(cc, ex), shard_root, sigma=cc.sigma, max_steps=cc.max_steps,
                             textures=texture_labels(scn.textures), provenance=prov, key="adapt-collect")
    ds = merge_shards(results, out, prov)  # with the damaged simulator's own timing
    shutil.rmtree(shard_root, ignore_errors=True)
    return ds


@attrs.frozen(eq=False)
class Rows:
    """Rows of the damaged dataset: fine-tuning (``fit``), validation, held-out (true labels) and
    every row of the adaptation episodes (``adapt``: fit and validation)."""

    fit: np.ndarray
    val: np.ndarray
    heldout: np.ndarray
    adapt: np.ndarray


def split_rows(ds: Dataset, n_train: int, n_heldout: int) -> Rows:
    """The rows of :class:`Rows` (module docstring: :data:`TRAIN_SHARE` of the adaptation episodes train;
    a single episode both trains and validates)."""
    train_eps = list(range(n_train))
    n_fit = max(1, int(round(TRAIN_SHARE * n_train))) if n_train > 1 else 1
    fit_rows = ds.rows_of_episodes(train_eps[:n_fit])
    val_rows = ds.rows_of_episodes(train_eps[n_fit:]) if n_train > 1 else fit_rows
    held_rows = ds.rows_of_episodes(range(n_train, n_train + n_heldout))
    adapt_rows = np.flatnonzero(np.asarray(ds.episode) < n_train)
    return Rows(fit_rows, val_rows, held_rows, adapt_rows)


def odometry_estimates(odo: Odometry, ds: Dataset, rows: np.ndarray) -> tuple[np.ndarray, dict[str, float]]:
    """The odometry estimate of ``rows`` (zeros elsewhere, (len(ds), 6)) and its R² per output against
    the true motion of those rows (``r2.<output>``; privileged, evaluation only)."""
    est = np.zeros((len(ds), 6))
    est[rows] = odo.estimate_rows(ds, rows)
    y = np.asarray(ds.motion[rows])
    r2 = r2_per_output(y, est[rows]) if len(y) else np.full(6, np.nan)
    return est, {f"r2.{n}": float(v) for n, v in zip(MOTION_NAMES, r2, strict=True)}


def relabelled(ds: Dataset, labels: np.ndarray, out: Path) -> Dataset:
    """A view of ``ds`` whose motion labels are ``labels`` (other arrays linked, not copied)."""
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    for f in ds.path.iterdir():
        if f.name in ("motion.npy", "prev_motion.npy"):
            continue
        os.symlink(os.path.relpath(f.resolve(), out), out / f.name)
    motion = np.asarray(labels, np.float32)
    prev = np.zeros_like(motion)
    valid = np.asarray(ds.prev_valid, bool)
    prev[1:] = motion[:-1]
    prev[~valid] = 0.0
    np.save(out / "motion.npy", motion)
    np.save(out / "prev_motion.npy", prev)
    return Dataset(out)


def training_data(ds: Dataset, labels: str, estimates: np.ndarray, rows: Rows, out: Path) -> Dataset:
    """The dataset fine-tuning reads: ``ds`` itself (``labels: privileged``) or, with ``labels:
    odometry``, ``ds`` relabelled with the odometry ``estimates`` on the adaptation rows (the
    held-out rows keep their true labels)."""
    if labels != "odometry":
        return ds
    y = np.asarray(ds.motion, np.float64).copy()
    y[rows.adapt] = estimates[rows.adapt]
    return relabelled(ds, y, out)


__all__ = ["TRAIN_SHARE", "Rows", "collect_damaged", "odometry_estimates", "relabelled", "split_rows", "training_data"]
