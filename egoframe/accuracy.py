"""Prediction accuracy per output — RMSE and R² — defined once.

Used by the evaluate stage (``prediction.json``), the odometry (its ridge-strength selection and
:meth:`~egoframe.odometry.Odometry.evaluate`) and the adapt stage (errors before/after
fine-tuning). Rows are samples, columns outputs; both functions return one value per column.

R² is ``1 − SSE/SST`` with SST about the targets' own mean. An output whose targets do not vary
(SST = 0) has no R²: ``min_sst`` says what to do then. The default floors SST at 1e-12, so a mean over
outputs stays finite (the odometry picks its ridge strength on that mean); ``min_sst=None`` gives NaN
where SST = 0 (the evaluate stage reports that, rather than a huge negative number).
"""

from __future__ import annotations

import numpy as np


def rmse_per_output(y: np.ndarray, pred: np.ndarray) -> np.ndarray:
    """Root mean squared error of every column of predictions ``pred`` against targets ``y`` (n, d) → (d,)."""
    return np.sqrt(((np.asarray(y, np.float64) - np.asarray(pred, np.float64)) ** 2).mean(axis=0))


def r2_per_output(y: np.ndarray, pred: np.ndarray, *, min_sst: float | None = 1e-12) -> np.ndarray:
    """R² of every column (module docstring: ``min_sst`` for targets that do not vary) → (d,)."""
    y, pred = np.asarray(y, np.float64), np.asarray(pred, np.float64)
    ss_res = ((y - pred) ** 2).sum(axis=0)
    ss_tot = ((y - y.mean(axis=0)) ** 2).sum(axis=0)
    return 1.0 - ss_res / (np.where(ss_tot > 0, ss_tot, np.nan) if min_sst is None else np.maximum(ss_tot, min_sst))


__all__ = ["r2_per_output", "rmse_per_output"]
