"""Fine-tuning the monitored self-model on the damaged robot's new data (``stages.adapt.fine_tune``)."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from ...dataset import Dataset


def fine_tune(model, dataset: Dataset, train_rows: np.ndarray, val_rows: np.ndarray, *, mode: str, seconds: float | None,
              epochs: float, seed: int, lr: float | None = None, log=None) -> dict[str, Any]:
    """Fine-tune ``model`` in place on dataset rows, starting from its current weights.

    * a model with the ``fine_tune`` ability (``fine_tune(dataset, train_rows, val_rows, *, mode,
      max_seconds, max_epochs, seed, lr)``; every torch self-model: see
      :func:`egoframe.learn.fine_tune.fine_tune`) continues from its current weights;
    * anything else is re-fitted from scratch on the new rows (``SelfModel.fit``).
    """
    t0 = time.perf_counter()
    if model.supports("fine_tune"):
        info = model.fine_tune(dataset, train_rows, val_rows, mode=mode, max_seconds=seconds, max_epochs=epochs, seed=seed, lr=lr)
        out = {"method": "model.fine_tune", **(info if isinstance(info, dict) else {})}
    else:
        rep = model.fit(dataset, train_rows, val_rows, seed=seed)
        out = {"method": "refit", "best_val_loss": float(rep.best_val_loss), "epochs": float(rep.epochs)}
    out["seconds"] = time.perf_counter() - t0
    if log is not None:
        log.info("fine-tune: %s", {k: v for k, v in out.items() if k != "curve"})
    return out


__all__ = ["fine_tune"]
