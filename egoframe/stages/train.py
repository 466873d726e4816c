"""Train stage: fit every self-model of the scenario on the collected dataset.

Inputs: ``ctx.inputs["collect"]`` holds ``dataset/`` (see :mod:`egoframe.dataset`) and
``split.npz`` (row arrays ``train``, ``val``, ``test``, ``heldout_texture``).
Output, per model key of ``models:`` (bases such as ``imu_ekf`` before the residual models
that name them with ``base:``)::

    models/<key>/model.pt     checkpoint (config, normalisation and weights inside)
    models/<key>/fit.json     FitReport + plugin + key
    models/<key>/curve.csv|png  learning curve
    train.json                summary of all models

Frame randomizers of the scenario marked ``training_augmentation`` are handed to the models
(``set_training_augmentation``), which apply them per frame to training batches only.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import attrs
import numpy as np

from ..errors import ConfigError
from ..seeding import derive_seed
from ..stage_artifacts import CHECKPOINT, FINITE_ARRAYS, load_model, load_split  # noqa: F401 - re-exported
from ..training_plan import base_of, trained_keys, training_order  # noqa: F401 - re-exported

def _augmenters(ctx) -> list[Any]:
    out = []
    for spec in ctx.scenario.randomizers:
        r = ctx.build(spec)
        if getattr(r, "training_augmentation", False):
            out.append(r)
    return out


def set_determinism(threads: int | None) -> int:
    """Fix torch's CPU thread count (``threads`` or the core count, never the environment's
    OMP setting) and ask for deterministic kernels; returns the thread count."""
    import os

    import torch

    n = int(threads or os.cpu_count() or 1)
    torch.set_num_threads(n)
    torch.use_deterministic_algorithms(True, warn_only=True)
    # deterministic mode also fills every new tensor with NaN to expose reads of uninitialised
    # memory: a debugging aid that changes no result and cost ~10 % of a cnn training step
    torch.utils.deterministic.fill_uninitialized_memory = False
    return n


def check_split(split) -> None:
    """A ConfigError naming stages.collect.episodes when the split leaves nothing to train on,
    to validate on or to test on (fewer than 3 episodes on the training textures)."""
    empty = [part for part in ("train", "val", "test") if not len(getattr(split, part))]
    if empty:
        raise ConfigError(f"stages.collect.episodes: the collected episodes leave the {' and '.join(empty)} part of the split "
                          "empty; training and evaluation need at least 3 (one each to train, validate and test)")


def frames_seen(ds, rows, probes: int = 64) -> bool:
    """Whether the camera frames of ``rows`` show anything: ``probes`` transitions, evenly spaced,
    hold a non-zero pixel (a disabled camera records zeros)."""
    rows = np.asarray(rows, np.int64)
    if not len(rows):
        return True
    pick = rows[np.unique(np.linspace(0, len(rows) - 1, min(probes, len(rows))).astype(np.int64))]
    return bool(np.any(ds.context_frames(pick)))


def run(ctx) -> None:
    cfg = ctx.scenario.stages.train
    threads = set_determinism(cfg.threads)
    ds, split = load_split(ctx.inputs["collect"])
    check_split(split)
    order = training_order(ctx.scenario.models, cfg.models)
    aug = _augmenters(ctx) if ctx.scenario.randomizers else []
    summary: dict[str, Any] = {}
    models_dir = Path(ctx.out) / "models"
    for key in order:
        spec = ctx.scenario.models[key]
        model = ctx.build(spec)
        if getattr(model, "uses_frames", False) and not frames_seen(ds, split.train):
            raise ConfigError(f"models.{key}: plugin '{spec.plugin}' learns from the camera frames, but every frame of the "
                              "training data is blank (all zeros: is the simulator's camera off, e.g. simulator.camera.enabled: "
                              "false?); turn the camera on, or train only models that do not read frames (stages.train.models)")
        b = base_of(spec)
        if b is not None:
            if not model.supports("set_base"):
                raise ConfigError(f"models.{key}: plugin '{spec.plugin}' names a base model but is not a residual model "
                                  "(it does not support set_base)")
            model.set_base(load_model(ctx.registry, ctx.scenario, ctx.out, b))
        if aug and model.supports("training_augmentation"):
            model.set_training_augmentation(aug)
        out = models_dir / key
        out.mkdir(parents=True, exist_ok=True)
        ctx.log.info("training %s (%s) on %d rows, validating on %d", key, spec.plugin, len(split.train), len(split.val))
        bar = ctx.progress(100, f"train {key}", unit="%")
        last = [0]

        def progress(d: dict[str, float], bar=bar, last=last) -> None:
            pct = int(100 * d.get("fraction", 0.0))
            if pct > last[0]:
                bar.update(pct - last[0])
                last[0] = pct
            bar.set_postfix(val=f"{d.get('val_loss', float('nan')):.4f}")

        t0 = time.perf_counter()
        report = model.fit(ds, split.train, split.val, seed=derive_seed(ctx.seed, "train", key), progress=progress, log_dir=out)
        bar.close()
        model.save(out / CHECKPOINT)
        fit = attrs.asdict(report)
        fit.update({"key": key, "plugin": spec.plugin, "wall_seconds": time.perf_counter() - t0, "base": b})
        (out / "fit.json").write_text(json.dumps(fit, indent=1, default=float))
        summary[key] = {k: fit[k] for k in ("plugin", "best_val_loss", "epochs", "samples_seen", "train_seconds", "samples_per_s")}
        summary[key]["budget_limited"] = report.info.get("stopped_by") == "wall_clock"
        summary[key]["threads"] = threads
        ctx.log.info("%s: best validation loss %.4f after %.1f epochs (%.0f samples/s)", key, report.best_val_loss, report.epochs, report.samples_per_s)
    (Path(ctx.out) / "train.json").write_text(json.dumps(summary, indent=1))
