"""Samples that support no verdict -- one pair, non-finite values -- on every path a verdict takes:
:mod:`egoframe.stats`, the study's tables and metrics (:mod:`egoframe.comparisons`), the report's
summary sentences and ``egoframe compare``; and an ordinary sample's verdict and interval as before."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from egoframe import comparisons as cmp
from egoframe import stats
from egoframe.stages import report
from egoframe.stats import NOT_COMPARABLE, compare_predictions, compare_scores, verdict
from tests.test_study import _fake_run

ONE_PAIR = "too few pairs (n=1) for an interval"
READINGS = ("better", "worse", "**better**", "**worse**", "no detectable difference")


def _no_reading(text: str) -> bool:
    return not any(w in text for w in READINGS)


@pytest.mark.parametrize(
    ("lo", "hi", "kw", "expected"),
    [
        (0.1, 0.3, {"pairs": 1}, ONE_PAIR),
        (0.1, 0.3, {"pairs": 0}, "too few pairs (n=0) for an interval"),
        (0.1, 0.3, {"diff": math.nan}, NOT_COMPARABLE),
        (0.1, 0.3, {"diff": math.inf}, NOT_COMPARABLE),
        (math.nan, 0.3, {}, NOT_COMPARABLE),
        (0.1, math.inf, {}, NOT_COMPARABLE),
        (math.nan, math.nan, {"pairs": 1}, ONE_PAIR),
    ],
)
def test_verdict_gives_no_reading_for_one_pair_or_non_finite_values(lo, hi, kw, expected):
    assert verdict(lo, hi, True, **kw) == expected == verdict(lo, hi, False, **kw)
    assert expected not in stats.VERDICTS
    assert stats.flipped(expected) == expected


def test_one_episode_pair_has_no_interval_and_no_verdict():
    for a, b in (([3.0], [1.0]), ([[3.0]], [[1.0]])):
        c = compare_scores("a", "b", a, b, n_boot=200)
        assert (c.diff, c.n, c.replicates, c.p_improvement) == (2.0, 1, 1, 1.0)
        assert c.verdict == ONE_PAIR and math.isnan(c.lo) and math.isnan(c.hi)
        assert c.describe() == f"+2 → {ONE_PAIR}"
        flat = c.to_flat("k")
        assert flat["k.verdict"] == ONE_PAIR and flat["k.diff"] == 2.0 and "k.lo" not in flat and "k.hi" not in flat


def test_one_test_row_has_no_interval_and_no_verdict():
    y = np.array([[1.0, 2.0]])
    for c in compare_predictions("a", "b", np.full((1, 2), 0.1), np.full((1, 2), 0.5), y, metric="rmse", outputs=("dx", "dy"), n_boot=50):
        assert c.verdict == ONE_PAIR and c.diff == pytest.approx(-0.4) and math.isnan(c.lo) and math.isnan(c.hi)


def test_a_one_episode_study_says_so_in_its_tables_metrics_and_report_sentence():
    reps = [{("forward", "open_loop"): np.array([1.18]), ("forward", "mpc+m"): np.array([1.0])}]
    summary, cmps = cmp.control_study(reps, n_boot=200, level=0.95)
    (_, c), = cmps
    assert c.verdict == ONE_PAIR
    assert cmp.find(cmps, "forward", c.b, c.a).verdict == ONE_PAIR
    md = cmp.markdown({}, [], summary, cmps, replicates=1, level=0.95, n_boot=200, models=[], space="test")
    row = next(line for line in md.splitlines() if " vs " in line and line.startswith("| forward"))
    assert ONE_PAIR in row and _no_reading(row) and "nan" not in row
    flat = cmp.flatten({}, [], summary, cmps)
    assert flat[f"compare.control.forward.{c.a}_vs_{c.b}.verdict"] == ONE_PAIR
    got = report.comparison(flat, "compare.control.forward", "open_loop", "mpc+m")
    assert got["verdict"] == ONE_PAIR and got["diff"] == pytest.approx(0.18)
    words = report._verdict_words(got, "{:+.2f}")
    assert words == f"+0.18, {ONE_PAIR}"
    assert report._against(got["verdict"]) == "it cannot be ranked against"


def _nan_model_predictions(rng, n=60):
    y = rng.normal(size=(n, 6))
    preds = {"a": y + 0.3 * rng.normal(size=y.shape), "b": y + rng.normal(size=y.shape)}
    preds["b"][:, 1] = np.nan  # dy: b predicts NaN everywhere
    return cmp.Predictions(np.arange(n), y, {"all": np.arange(n)}, preds)


def test_a_model_predicting_nan_is_not_comparable_and_no_numpy_warning_leaks():
    rng = np.random.default_rng(0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        summary, cmps = cmp.prediction_study([_nan_model_predictions(rng)], ["a", "b"], n_boot=100, level=0.95)
    by_metric = {c.metric: c for _, c in cmps}
    for met in ("rmse", "r2"):
        c = by_metric[f"{met}.dy"]
        assert c.verdict == NOT_COMPARABLE and math.isnan(c.diff) and math.isnan(c.lo) and math.isnan(c.hi)
        assert by_metric[f"{met}.dx"].verdict in stats.VERDICTS
    flat = cmp.flatten(summary, cmps, {}, [])
    assert flat["compare.prediction.all.a_vs_b.r2.dy.verdict"] == NOT_COMPARABLE
    got = report.comparison(flat, "compare.prediction.all", "b", "a", ".r2.dy")
    assert got["verdict"] == NOT_COMPARABLE and _no_reading(report._verdict_words(got, "{:+.3f}"))


def test_compare_runs_reports_nan_predictions_as_not_comparable(tmp_path):
    rng = np.random.default_rng(1)
    y = rng.normal(size=(80, 6))
    nan_pred = y + rng.normal(size=y.shape)
    nan_pred[:, 1] = np.nan
    a = _fake_run(tmp_path, "A", np.arange(80), y, {"m": y + 0.2 * rng.normal(size=y.shape)}, [1, 2, 3], {"mpc+m": np.ones(3)})
    b = _fake_run(tmp_path, "B", np.arange(80), y, {"m": nan_pred}, [1, 2, 3], {"mpc+m": np.zeros(3)})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        text = cmp.compare_runs([a, b], n_boot=100)
    rows = [line for line in text.splitlines() if line.startswith("| m |")]
    assert len(rows) == 2
    for row in rows:
        dx, dy, dyaw = row.split(" | ")[-3:]
        assert NOT_COMPARABLE in dy and _no_reading(dy) and "[" not in dy
        assert "**better**" in dx


def test_an_ordinary_sample_keeps_its_interval_and_verdict():
    rng = np.random.default_rng(7)
    a = rng.normal(10, 3, size=(2, 12))
    b = a - 0.5 + 0.4 * rng.normal(size=a.shape)
    c = compare_scores("a", "b", a, b, n_boot=500, seed=3)
    assert c.verdict == "better" and (c.n, c.replicates) == (12, 2)
    assert (round(c.diff, 6), round(c.lo, 6), round(c.hi, 6)) == (0.60984, 0.414024, 0.807522)  # as computed before the degenerate cases
    assert c.describe() == "+0.61 [95 % CI +0.414, +0.808] → better"
    same = compare_scores("a", "b", a, a, n_boot=500, seed=3)
    assert (same.lo, same.hi, same.verdict) == (0.0, 0.0, "no detectable difference")
    two = compare_scores("a", "b", [3.0, 3.0], [1.0, 1.0], n_boot=200)
    assert (two.lo, two.hi, two.verdict) == (2.0, 2.0, "better")  # n = 2: the interval is read, as before
