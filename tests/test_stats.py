"""egoframe.stats on synthetic data with known answers (shift, null, coverage, replicates, metrics)."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

from egoframe import stats
from egoframe.stats import Comparison, compare_predictions, compare_scores, iqm, mean_interval, verdict, weighted_metric

# ---------------------------------------------------------------------------------------------
# verdict, Comparison


@pytest.mark.parametrize(
    ("lo", "hi", "higher", "expected"),
    [
        (0.1, 0.3, True, "better"),
        (0.1, 0.3, False, "worse"),
        (-0.3, -0.1, True, "worse"),
        (-0.3, -0.1, False, "better"),
        (-0.1, 0.3, True, "no detectable difference"),
        (0.0, 0.3, True, "no detectable difference"),
        (0.0, 0.0, False, "no detectable difference"),
    ],
)
def test_verdict(lo, hi, higher, expected):
    assert verdict(lo, hi, higher) == expected
    assert expected in stats.VERDICTS


def _comparison(**kw) -> Comparison:
    base = dict(a="A", b="B", metric="score", diff=0.12, lo=0.03, hi=0.21, level=0.95, higher_is_better=True, verdict="better", n=40, replicates=3)
    base.update(kw)
    return Comparison(**base)


def test_describe():
    assert _comparison().describe() == "+0.12 [95 % CI +0.03, +0.21] → better"
    c = _comparison(diff=-0.5, lo=-0.7, hi=-0.3, level=0.9, verdict="worse")
    assert c.describe() == "-0.5 [90 % CI -0.7, -0.3] → worse"
    assert _comparison(diff=0.123456).describe("{:.2f}").startswith("+0.12 [95 % CI +0.03, +0.21]")


def test_to_flat_keys():
    common = {"m.diff", "m.lo", "m.hi", "m.verdict", "m.n", "m.replicates"}
    flat = _comparison().to_flat("m")
    assert set(flat) == common
    assert flat["m.verdict"] == "better" and flat["m.diff"] == 0.12 and flat["m.n"] == 40 and flat["m.replicates"] == 3
    assert set(_comparison(p_improvement=0.8).to_flat("m")) == common | {"m.p_improvement"}


# ---------------------------------------------------------------------------------------------
# compare_scores


def test_known_shift_is_detected():
    rng = np.random.default_rng(1)
    b = rng.normal(size=(3, 40))
    a = b + 0.5 + 0.1 * rng.normal(size=b.shape)
    c = compare_scores("A", "B", a, b, metric="distance")
    assert c.verdict == "better"
    assert c.lo > 0 and c.lo < c.diff < c.hi
    assert c.diff == pytest.approx(0.5, abs=0.05)
    assert c.n == 40 and c.replicates == 3 and c.metric == "distance" and c.level == stats.LEVEL
    assert c.p_improvement == 1.0

    # the same numbers read as a cost (lower is better): A is worse; B relative to A is better
    cost = compare_scores("A", "B", a, b, higher_is_better=False)
    assert cost.verdict == "worse" and cost.p_improvement == 0.0
    assert (cost.diff, cost.lo, cost.hi) == (c.diff, c.lo, c.hi)
    assert compare_scores("B", "A", b, a, higher_is_better=False).verdict == "better"
    assert compare_scores("B", "A", b, a).verdict == "worse"


def test_p_improvement_counts_ties_half():
    a = np.array([1.0, 2.0, 3.0, 4.0])
    b = np.array([0.0, 2.0, 5.0, 3.0])  # A wins, tie, loses, wins
    assert compare_scores("A", "B", a, b, n_boot=10).p_improvement == pytest.approx(0.625)
    assert compare_scores("A", "B", a, b, n_boot=10, higher_is_better=False).p_improvement == pytest.approx(0.375)


@pytest.mark.parametrize("shape", [(100,), (3, 20)])
def test_null_is_not_detected(shape):
    rng = np.random.default_rng(2)
    verdicts = [compare_scores("A", "B", rng.normal(size=shape), rng.normal(size=shape), n_boot=500, seed=i).verdict for i in range(200)]
    false_positive_rate = 1.0 - verdicts.count("no detectable difference") / len(verdicts)
    assert false_positive_rate <= 0.10


def test_interval_coverage():
    rng = np.random.default_rng(3)
    true_diff, trials, covered = 0.3, 300, 0
    for i in range(trials):
        b = rng.normal(size=60)
        a = b + true_diff + rng.normal(size=60)  # paired: the episode's own difficulty cancels
        c = compare_scores("A", "B", a, b, n_boot=500, seed=i)
        covered += c.lo <= true_diff <= c.hi
    assert 0.90 <= covered / trials <= 0.99


def test_two_level_bootstrap_widens_when_replicates_disagree():
    rng = np.random.default_rng(4)
    b = rng.normal(size=(4, 50))
    noise = 0.5 * rng.normal(size=(4, 50))
    offsets = np.array([-1.5, -0.5, 0.5, 1.5])[:, None]  # mean zero: the point estimate is unchanged
    agree = compare_scores("A", "B", b + 0.3 + noise, b)
    disagree = compare_scores("A", "B", b + 0.3 + noise + offsets, b)
    assert disagree.diff == pytest.approx(agree.diff)
    assert agree.verdict == "better"
    assert disagree.hi - disagree.lo > 3 * (agree.hi - agree.lo)
    assert disagree.verdict == "no detectable difference"
    # pooling the episodes as if they came from one replicate would hide the disagreement
    pooled = compare_scores("A", "B", (b + 0.3 + noise + offsets).ravel(), b.ravel())
    assert pooled.verdict == "better" and pooled.replicates == 1 and pooled.n == 200


def test_scores_refuse_bad_input():
    a = np.zeros((3, 10))
    with pytest.raises(ValueError, match="shapes differ"):
        compare_scores("A", "B", a, np.zeros((3, 11)))
    with pytest.raises(ValueError, match="shapes differ"):
        compare_scores("A", "B", a, np.zeros((2, 10)))
    bad = a.copy()
    bad[1, 4] = np.nan
    with pytest.raises(ValueError, match="scores_b contains NaN"):
        compare_scores("A", "B", a, bad)
    with pytest.raises(ValueError, match="dimensions"):
        compare_scores("A", "B", np.zeros((2, 3, 4)), np.zeros((2, 3, 4)))
    with pytest.raises(ValueError, match="empty"):
        compare_scores("A", "B", [], [])
    with pytest.raises(ValueError, match="level"):
        compare_scores("A", "B", a, a, level=95)
    with pytest.raises(ValueError, match="n_boot"):
        compare_scores("A", "B", a, a, n_boot=0)


def test_scores_deterministic_under_seed():
    rng = np.random.default_rng(5)
    a, b = rng.normal(size=(3, 30)), rng.normal(size=(3, 30))
    assert compare_scores("A", "B", a, b, seed=7) == compare_scores("A", "B", a, b, seed=7)
    assert compare_scores("A", "B", a, b, seed=7).lo != compare_scores("A", "B", a, b, seed=8).lo
    # 1-D input is one replicate
    assert compare_scores("A", "B", a[0], b[0], seed=7) == compare_scores("A", "B", a[:1], b[:1], seed=7)


# ---------------------------------------------------------------------------------------------
# mean_interval


def test_mean_interval():
    rng = np.random.default_rng(6)
    x = 2.0 + rng.normal(size=(3, 80))
    m, lo, hi = mean_interval(x)
    assert m == pytest.approx(x.mean())
    assert lo < m < hi and lo < 2.0 < hi
    assert mean_interval(x, seed=3) == mean_interval(x, seed=3)
    assert mean_interval(x[0], seed=3) == mean_interval(x[:1], seed=3)
    # the same interval as compare_scores of x against zeros
    c = compare_scores("A", "0", x, np.zeros_like(x), seed=3)
    assert mean_interval(x, seed=3) == (c.diff, c.lo, c.hi)
    with pytest.raises(ValueError, match="NaN"):
        mean_interval([1.0, np.nan])


# ---------------------------------------------------------------------------------------------
# compare_predictions


def _regression(rng, n=400, d=2, r=3, scale_a=0.5, scale_b=1.0):
    y = rng.normal(size=(n, d)) * np.arange(1, d + 1)
    return y, scale_a * rng.normal(size=(r, n, d)), scale_b * rng.normal(size=(r, n, d))


def test_half_the_error_is_better():
    y, ea, eb = _regression(np.random.default_rng(7))
    for metric, sign in (("rmse", -1), ("r2", +1)):
        comps = compare_predictions("A", "B", ea, eb, y, metric=metric, outputs=["x", "yaw"])
        assert [c.metric for c in comps] == [f"{metric}.x", f"{metric}.yaw"]
        for c in comps:
            assert c.verdict == "better", c.describe()
            assert np.sign(c.diff) == sign and c.higher_is_better == (metric == "r2")
            assert c.n == 400 and c.replicates == 3 and c.p_improvement is None
            assert ".p_improvement" not in "".join(c.to_flat("p"))
        back = compare_predictions("B", "A", eb, ea, y, metric=metric, outputs=["x", "yaw"])
        assert [c.verdict for c in back] == ["worse", "worse"]


def test_pairing_detects_a_small_consistent_improvement():
    rng = np.random.default_rng(17)
    # scores: A beats B by 0.1 on every episode, while episodes vary by 1.0; only pairing sees it
    b = rng.normal(size=(2, 60))
    assert compare_scores("A", "B", b + 0.1 + 0.05 * rng.normal(size=b.shape), b).verdict == "better"
    # predictions: A's error is 95 % of B's on every row; the rows are resampled together for A and B
    y, _, eb = _regression(rng, n=200, d=1, r=2)
    c = compare_predictions("A", "B", 0.95 * eb, eb, y, metric="rmse", outputs=["x"])[0]
    assert c.verdict == "better" and c.hi - c.lo < 0.02


def test_rmse_point_estimate_is_mean_over_replicates():
    y, ea, eb = _regression(np.random.default_rng(8))
    comps = compare_predictions("A", "B", ea, eb, y, metric="rmse", outputs="xy", n_boot=50)
    direct = (np.sqrt((ea**2).mean(axis=1)) - np.sqrt((eb**2).mean(axis=1))).mean(axis=0)
    np.testing.assert_allclose([c.diff for c in comps], direct, rtol=1e-12)


def test_against_itself_is_exactly_zero():
    y, ea, _ = _regression(np.random.default_rng(9))
    for metric in ("rmse", "r2"):
        for c in compare_predictions("A", "A", ea, ea.copy(), y, metric=metric, outputs="xy", n_boot=200):
            assert c.diff == 0.0 and c.lo == 0.0 and c.hi == 0.0
            assert c.verdict == "no detectable difference"


def test_r2_point_estimate_is_one_minus_sse_over_sst():
    rng = np.random.default_rng(10)
    y, ea, _ = _regression(rng, r=1)
    sst = ((y - y.mean(axis=0)) ** 2).sum(axis=0)
    r2_a = 1.0 - (ea[0] ** 2).sum(axis=0) / sst
    np.testing.assert_allclose(weighted_metric(ea, y, np.ones((1, len(y))), "r2")[0, 0], r2_a, rtol=1e-12)
    # B predicts the mean of y: its R² is 0, so the difference is R²(A) itself (2-D input: one replicate)
    mean_predictor = y.mean(axis=0) - y
    comps = compare_predictions("A", "mean", ea[0], mean_predictor, y, metric="r2", outputs="xy", n_boot=50)
    np.testing.assert_allclose([c.diff for c in comps], r2_a, rtol=1e-10)
    assert all(c.replicates == 1 for c in comps)


def test_weighted_metric_equals_naive_resample():
    rng = np.random.default_rng(11)
    y, ea, _ = _regression(rng, n=300, d=3, r=2)
    rows = rng.integers(len(y), size=len(y))
    counts = np.bincount(rows, minlength=len(y))[None, :]
    e, yy = ea[:, rows], y[rows]
    naive_rmse = np.sqrt((e**2).mean(axis=1))
    naive_r2 = 1.0 - (e**2).sum(axis=1) / ((yy - yy.mean(axis=0)) ** 2).sum(axis=0)
    np.testing.assert_allclose(weighted_metric(ea, y, counts, "rmse")[0], naive_rmse, rtol=1e-10)
    np.testing.assert_allclose(weighted_metric(ea, y, counts, "r2")[0], naive_r2, rtol=1e-10)
    with pytest.raises(ValueError, match="unknown prediction metric"):
        weighted_metric(ea, y, counts, "mae")


def test_prediction_null_and_coverage():
    rng = np.random.default_rng(12)
    n, trials, false_pos, covered = 200, 300, 0, 0
    y = rng.normal(size=(n, 1))
    for i in range(trials):
        same = compare_predictions("A", "B", rng.normal(size=(n, 1)), rng.normal(size=(n, 1)), y, metric="rmse", outputs=["x"], n_boot=300, seed=i)[0]
        false_pos += same.verdict != "no detectable difference"
        # true RMSE difference 1.0 - 1.2; errors share a per-row component, so pairing matters
        shared = rng.normal(size=(n, 1))
        ea, eb = 0.6 * shared + 0.8 * rng.normal(size=(n, 1)), 1.2 * (0.6 * shared + 0.8 * rng.normal(size=(n, 1)))
        c = compare_predictions("A", "B", ea, eb, y, metric="rmse", outputs=["x"], n_boot=300, seed=i)[0]
        covered += c.lo <= -0.2 <= c.hi
    assert false_pos / trials <= 0.10
    assert 0.90 <= covered / trials <= 0.99


def test_predictions_refuse_bad_input():
    y, ea, eb = _regression(np.random.default_rng(13), n=50)
    with pytest.raises(ValueError, match="shapes differ"):
        compare_predictions("A", "B", ea, eb[:2], y, metric="rmse", outputs="xy")
    with pytest.raises(ValueError, match="y must have shape"):
        compare_predictions("A", "B", ea, eb, y[:40], metric="rmse", outputs="xy")
    with pytest.raises(ValueError, match="output names"):
        compare_predictions("A", "B", ea, eb, y, metric="rmse", outputs=["x"])
    with pytest.raises(ValueError, match="unknown prediction metric"):
        compare_predictions("A", "B", ea, eb, y, metric="mse", outputs="xy")
    bad = ea.copy()
    bad[0, 3, 1] = np.nan
    with pytest.raises(ValueError, match="err_a contains NaN"):
        compare_predictions("A", "B", bad, eb, y, metric="r2", outputs="xy")


def test_predictions_deterministic_under_seed():
    y, ea, eb = _regression(np.random.default_rng(14), n=100)
    first = compare_predictions("A", "B", ea, eb, y, metric="r2", outputs="xy", n_boot=300, seed=1)
    assert first == compare_predictions("A", "B", ea, eb, y, metric="r2", outputs="xy", n_boot=300, seed=1)
    assert first[0].lo != compare_predictions("A", "B", ea, eb, y, metric="r2", outputs="xy", n_boot=300, seed=2)[0].lo


# ---------------------------------------------------------------------------------------------
# iqm, module hygiene


def test_iqm_hand_computed():
    # sorted: -50 1 2 3 4 5 6 100; 25 % of 8 = 2 cut from each side -> mean(2, 3, 4, 5)
    assert iqm([100, 1, 2, 3, 4, 5, 6, -50]) == pytest.approx(3.5)
    # 10 values: int(2.5) = 2 cut each side -> mean of 3..8
    assert iqm(np.arange(1, 11)[::-1].reshape(2, 5)) == pytest.approx(5.5)
    assert iqm([7.0]) == 7.0
    with pytest.raises(ValueError, match="NaN"):
        iqm([1.0, np.nan, 2.0])


def test_iqm_matches_scipy_trim_mean():
    scipy_stats = pytest.importorskip("scipy.stats")
    rng = np.random.default_rng(16)
    for size in (1, 2, 3, 4, 5, 7, 10, 13, 100):
        x = rng.standard_cauchy(size=size)
        assert iqm(x) == pytest.approx(scipy_stats.trim_mean(x, 0.25, axis=None))


def test_module_does_not_import_scipy():
    tree = ast.parse(Path(stats.__file__).read_text())
    imported = {alias.name.split(".")[0] for node in ast.walk(tree) if isinstance(node, ast.Import) for alias in node.names}
    imported |= {node.module.split(".")[0] for node in ast.walk(tree) if isinstance(node, ast.ImportFrom) and node.module}
    assert "scipy" not in imported


def test_ratio_interval_is_the_recovered_fraction_with_a_paired_bootstrap():
    from egoframe.stats import ratio_interval

    rng = np.random.default_rng(0)
    intact, damaged = 10 + rng.normal(0, 1, 20), rng.normal(0, 1, 20)
    adapted = damaged + 0.5 * (intact - damaged)  # half of every episode's gap back
    point, lo, hi = ratio_interval(adapted, damaged, intact)
    assert point == pytest.approx(0.5) and lo == pytest.approx(0.5) and hi == pytest.approx(0.5)
    noisy = damaged + 0.5 * (intact - damaged) + rng.normal(0, 2, 20)
    point, lo, hi = ratio_interval(noisy, damaged, intact)
    assert lo < point < hi and hi - lo > 0.05
    assert np.isnan(ratio_interval(damaged, damaged, damaged)[0])  # no gap: no fraction
    with pytest.raises(ValueError, match="paired"):
        ratio_interval(adapted[:5], damaged, intact)
