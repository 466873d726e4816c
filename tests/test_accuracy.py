"""egoframe.accuracy: the one RMSE/R² per output, equal bit for bit to the two it replaced (the
evaluate stage's and the odometry's, kept here as references)."""

from __future__ import annotations

import numpy as np
import pytest

from egoframe import accuracy, odometry
from egoframe.records import MOTION_NAMES
from egoframe.stages.evaluate import metrics


def ref_evaluate_metrics(pred, y):  # egoframe.stages.evaluate.metrics
    pred, y = np.asarray(pred, np.float64), np.asarray(y, np.float64)
    err = pred - y
    rmse = np.sqrt(np.mean(err**2, axis=0))
    sst = np.sum((y - y.mean(axis=0)) ** 2, axis=0)
    r2 = 1 - np.sum(err**2, axis=0) / np.where(sst > 0, sst, np.nan)
    return {"rmse": dict(zip(MOTION_NAMES, map(float, rmse))), "r2": dict(zip(MOTION_NAMES, map(float, r2)))}


def ref_r2_per_output(y, pred):  # egoframe.odometry.r2_per_output
    y, pred = np.asarray(y, np.float64), np.asarray(pred, np.float64)
    ss_res = ((y - pred) ** 2).sum(axis=0)
    ss_tot = ((y - y.mean(axis=0)) ** 2).sum(axis=0)
    return 1.0 - ss_res / np.maximum(ss_tot, 1e-12)


def ref_rmse_per_output(y, pred):  # egoframe.odometry.rmse_per_output
    return np.sqrt(((np.asarray(y, np.float64) - np.asarray(pred, np.float64)) ** 2).mean(axis=0))


def data(seed, n):
    rng = np.random.default_rng(seed)
    y = rng.normal(0, [0.01, 0.03, 0.002, 0.02, 0.02, 0.1], size=(n, 6))
    y[:, 3] = 0.0  # an output that does not vary
    y[:, 4] = 1e-8 * rng.normal(size=n)  # one that hardly varies (SST below the odometry's floor)
    pred = (y + rng.normal(0, 0.01, size=y.shape)).astype(np.float32)  # float32 predictions, as models return
    return y, pred


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("n", [1, 2, 17, 500])
def test_the_shared_metrics_are_the_old_ones(seed, n):
    y, pred = data(seed, n)
    assert np.array_equal(accuracy.rmse_per_output(y, pred), ref_rmse_per_output(y, pred))
    assert np.array_equal(accuracy.r2_per_output(y, pred), ref_r2_per_output(y, pred))
    assert odometry.r2_per_output is accuracy.r2_per_output and odometry.rmse_per_output is accuracy.rmse_per_output
    got, ref = metrics(pred, y), ref_evaluate_metrics(pred, y)
    assert np.array_equal(list(got["rmse"].values()), list(ref["rmse"].values()))
    assert np.array_equal(list(got["r2"].values()), list(ref["r2"].values()), equal_nan=True)


def test_constant_targets_have_no_r2_in_reports_and_a_finite_one_for_the_ridge_selection():
    y, pred = data(0, 50)
    assert np.isnan(accuracy.r2_per_output(y, pred, min_sst=None)[3])
    assert np.isfinite(accuracy.r2_per_output(y, pred)).all()
    assert accuracy.r2_per_output(y, y)[0] == 1.0 and accuracy.rmse_per_output(y, y).max() == 0.0
