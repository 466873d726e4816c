"""Is model A better than model B, and does it make the robot walk better?

Small, numpy-only statistics for comparing two self-models (or the controllers built on them),
after rliable (Agarwal et al., NeurIPS 2021, *Deep RL at the edge of the statistical precipice*):
report an interval estimate of the difference, not a single number, and let the interval
decide.

**Paired units.** Both models are scored on the *same* units: the same episode seeds for
closed-loop scores (:func:`compare_scores`), the same held-out test rows for prediction errors
(:func:`compare_predictions`). Working with per-unit differences removes the unit-to-unit
variance both models share, so a real but small improvement is much easier to see.

**Replicates.** A training run is itself random (initialisation, data order, collected data), so
each model is usually trained ``R`` times ("replicates", e.g. training seeds), and every
replicate is scored on ``K`` episodes or ``n`` rows. Two sources of variation therefore matter:
between replicates and between units within a replicate.

**Two-level bootstrap.** The interval is a percentile bootstrap interval of the statistic. One
bootstrap draw resamples the ``R`` replicates with replacement and then, within each drawn
replicate (the strata, as rliable stratifies runs by task), resamples its units with
replacement; the statistic of the draw is the mean of the resampled paired differences. With
``R == 1`` this is the plain paired bootstrap. Resampling at both levels is deliberately
conservative: when replicates agree (are exchangeable), the interval is wider than it needs to
be, by a factor ``sqrt(2 - 1/R)`` (up to √2), and when they disagree, the replicate level widens
it, as it should. With very few replicates (2–3) the replicate level can only be estimated roughly;
train more replicates for a firmer answer.

For prediction metrics (RMSE, R²) the statistic is not a mean over rows, so each draw carries
multinomial row counts ``W`` (shared by A, B and every replicate of the draw, which keeps the
comparison paired) and computes the metrics from weighted sums: ``SSE = W @ err**2``, and ``SST``
about the resample's own mean from ``W @ y`` and ``W @ y**2``; no resampled copy of the data is
ever built (see :func:`weighted_metric`).

**Verdict.** At ``level`` (default 95 %), an interval entirely on the good side of zero reads
"better", entirely on the bad side "worse", and one that contains zero "no detectable
difference" -- not "equal": with more episodes or replicates a small difference may yet show.
Two samples support no reading, and their interval is reported as undefined (NaN bounds): fewer
than :data:`MIN_PAIRS` paired observations (one pair resamples to itself, a zero-width interval
that would read "better" for any non-zero difference), "too few pairs (n=1) for an interval"; and
a non-finite difference or bound (a model that predicts NaN, an R² of constant targets), "not
comparable (non-finite values)". :meth:`Comparison.judged` builds every comparison this way.

**Other summaries.** :func:`iqm` is rliable's interquartile mean (the mean of the middle 50 %
of scores, robust to a few failed episodes yet less noisy than the median).
``p_improvement`` is the probability of improvement taken over paired units -- the fraction of
episodes on which A beats B, ties counting half. (rliable's version compares unpaired runs,
Mann–Whitney style; with paired episodes the paired fraction is the natural counterpart.)

Everything is deterministic for a given ``seed`` (``numpy.random.default_rng(seed)``).
"""

from __future__ import annotations

from collections.abc import Sequence

import attrs
import numpy as np

LEVEL = 0.95
N_BOOT = 2000
VERDICTS = ("better", "worse", "no detectable difference")
NOT_COMPARABLE = "not comparable (non-finite values)"
MIN_PAIRS = 2  # fewest paired observations (units × replicates) whose bootstrap interval is read

_CHUNK = 250  # bootstrap draws per chunk in compare_predictions (bounds memory)
_MAX_GATHER = 1 << 22  # most elements gathered at once by the two-level bootstrap of means
_PREDICTION_METRICS = {"rmse": False, "r2": True}  # metric -> higher_is_better


@attrs.frozen
class Comparison:
    """Model (or controller) ``a`` relative to ``b`` on one metric."""

    a: str
    b: str
    metric: str
    diff: float  # point estimate of stat(A) - stat(B)
    lo: float  # percentile bootstrap interval of the difference at `level`
    hi: float
    level: float
    higher_is_better: bool
    verdict: str  # A relative to B: one of VERDICTS, or why there is none (see `verdict`)
    n: int  # paired units (episodes or test rows) per replicate
    replicates: int
    p_improvement: float | None = None  # P(A beats B) over paired units; None for prediction metrics

    def to_flat(self, prefix: str) -> dict[str, float | str]:
        """Flat ``{f"{prefix}.diff": ..., ...}`` entries for a metrics table; a difference or bound
        that is not finite (an undefined interval) is left out rather than written as NaN."""
        flat: dict[str, float | str] = {
            f"{prefix}.{k}": v for k, v in (("diff", self.diff), ("lo", self.lo), ("hi", self.hi)) if np.isfinite(v)}
        flat |= {
            f"{prefix}.verdict": self.verdict,
            f"{prefix}.n": self.n,
            f"{prefix}.replicates": self.replicates,
        }
        if self.p_improvement is not None:
            flat[f"{prefix}.p_improvement"] = self.p_improvement
        return flat

    @classmethod
    def judged(cls, *, diff: float, lo: float, hi: float, higher_is_better: bool, n: int, replicates: int, **fields) -> Comparison:
        """The comparison with its verdict read from the interval (:func:`verdict`); an interval that
        supports no reading (too few pairs, non-finite values) is reported as undefined, NaN bounds."""
        v = verdict(lo, hi, higher_is_better, diff=diff, pairs=n * replicates)
        if v not in VERDICTS:
            lo = hi = float("nan")
        return cls(diff=float(diff), lo=float(lo), hi=float(hi), higher_is_better=bool(higher_is_better), verdict=v, n=n,
                   replicates=replicates, **fields)

    def describe(self, fmt: str = "{:.3g}") -> str:
        """E.g. ``"+0.12 [95 % CI +0.03, +0.21] → better"``; without the bracket when the interval is undefined."""

        def signed(v: float) -> str:
            s = fmt.format(v)
            return s if s[:1] in "+-" or not np.isfinite(v) else "+" + s

        if not (np.isfinite(self.lo) and np.isfinite(self.hi)):
            return f"{signed(self.diff)} → {self.verdict}"
        return f"{signed(self.diff)} [{self.level * 100:g} % CI {signed(self.lo)}, {signed(self.hi)}] → {self.verdict}"


def too_few_pairs(pairs: int) -> str:
    """The verdict on fewer than MIN_PAIRS paired observations."""
    return f"too few pairs (n={pairs}) for an interval"


def verdict(lo: float, hi: float, higher_is_better: bool, *, diff: float = 0.0, pairs: int = MIN_PAIRS) -> str:
    """Read an interval of A - B: entirely above 0, entirely below 0, or containing 0 -- one of
    VERDICTS; or, when it supports no reading, why: :func:`too_few_pairs` for fewer than MIN_PAIRS
    paired observations, NOT_COMPARABLE for a non-finite difference or bound."""
    if pairs < MIN_PAIRS:
        return too_few_pairs(pairs)
    if not np.isfinite([diff, lo, hi]).all():
        return NOT_COMPARABLE
    if lo > 0:
        return VERDICTS[0] if higher_is_better else VERDICTS[1]
    if hi < 0:
        return VERDICTS[1] if higher_is_better else VERDICTS[0]
    return VERDICTS[2]


def flipped(v: str) -> str:
    """The verdict of B vs A, given A vs B's: better and worse swap, every other verdict holds."""
    return {VERDICTS[0]: VERDICTS[1], VERDICTS[1]: VERDICTS[0]}.get(v, v)


def flat_comparison(metrics: dict, prefix: str, a: str, b: str, suffix: str = "") -> dict | None:
    """``compare.…`` entry ``<prefix>.<a>_vs_<b><suffix>`` stated as a vs b, whichever order it
    was computed in: {diff, lo, hi, verdict}, a bound that :meth:`Comparison.to_flat` left out
    (an undefined interval) NaN; None when absent. Every reader of a flat comparison goes
    through this (the report, the adapt report, the docs-table scripts)."""
    for x, y, sign in ((a, b, 1.0), (b, a, -1.0)):
        key = f"{prefix}.{x}_vs_{y}{suffix}"
        if f"{key}.verdict" in metrics:
            d, lo, hi = (metrics.get(f"{key}.{f}", float("nan")) for f in ("diff", "lo", "hi"))
            v = metrics[f"{key}.verdict"]
            if sign < 0:
                d, lo, hi = -d, -hi, -lo
                v = flipped(v)
            return {"diff": d, "lo": lo, "hi": hi, "verdict": v}
    return None


def span(diff: float, lo: float, hi: float, fmt: str = "{:+.3f}") -> str:
    """``diff [lo, hi]`` in ``fmt``; the difference alone when the interval is undefined (not finite)."""
    d = fmt.format(diff) if np.isfinite(diff) else str(float(diff))
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return d
    return f"{d} [{fmt.format(lo)}, {fmt.format(hi)}]"


def _check_boot(n_boot: int, level: float) -> None:
    if int(n_boot) < 1:
        raise ValueError(f"n_boot must be at least 1, got {n_boot}")
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must lie strictly between 0 and 1, got {level}")


def _as_array(x, name: str, ndims: tuple[int, ...]) -> np.ndarray:
    arr = np.asarray(x, dtype=float)
    if arr.ndim not in ndims:
        raise ValueError(f"{name} must have {' or '.join(map(str, ndims))} dimensions, got shape {arr.shape}")
    if arr.size == 0:
        raise ValueError(f"{name} is empty (shape {arr.shape})")
    if np.isnan(arr).any():
        raise ValueError(f"{name} contains NaN")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} contains an infinite value")
    return arr


def _scores(x, name: str) -> np.ndarray:
    arr = _as_array(x, name, (1, 2))
    return arr[None, :] if arr.ndim == 1 else arr


def _interval(stats: np.ndarray, level: float) -> tuple[float, float]:
    alpha = (1.0 - level) / 2.0
    lo, hi = np.quantile(stats, [alpha, 1.0 - alpha], axis=0)
    return lo, hi


def _two_level_means(x: np.ndarray, n_boot: int, rng: np.random.Generator) -> np.ndarray:
    """Bootstrap distribution (n_boot,) of the mean of ``x`` (R, K): replicates, then units within each."""
    r, k = x.shape
    chunk = max(1, _MAX_GATHER // (r * k))
    out = np.empty(n_boot)
    for start in range(0, n_boot, chunk):
        c = min(chunk, n_boot - start)
        reps = rng.integers(r, size=(c, r, 1))
        units = rng.integers(k, size=(c, r, k))
        out[start : start + c] = x[reps, units].mean(axis=(1, 2))
    return out


def mean_interval(x, *, n_boot: int = N_BOOT, level: float = LEVEL, seed=0) -> tuple[float, float, float]:
    """``(mean, lo, hi)`` of a (R, K) or 1-D score array, by the two-level bootstrap -- one controller's score."""
    _check_boot(n_boot, level)
    arr = _scores(x, "x")
    lo, hi = _interval(_two_level_means(arr, int(n_boot), np.random.default_rng(seed)), level)
    return float(arr.mean()), float(lo), float(hi)


def compare_scores(
    a: str,
    b: str,
    scores_a,
    scores_b,
    *,
    higher_is_better: bool = True,
    metric: str = "score",
    n_boot: int = N_BOOT,
    level: float = LEVEL,
    seed=0,
) -> Comparison:
    """Compare per-episode scores (R replicates × K episodes, paired elementwise; 1-D means R = 1)."""
    _check_boot(n_boot, level)
    sa, sb = _scores(scores_a, "scores_a"), _scores(scores_b, "scores_b")
    if sa.shape != sb.shape:
        raise ValueError(f"scores_a and scores_b must be paired elementwise, but their shapes differ: {sa.shape} vs {sb.shape}")
    d = sa - sb
    lo, hi = _interval(_two_level_means(d, int(n_boot), np.random.default_rng(seed)), level)
    signed = d if higher_is_better else -d
    p_improvement = float(np.mean((signed > 0) + 0.5 * (signed == 0)))
    return Comparison.judged(
        a=a,
        b=b,
        metric=metric,
        diff=float(d.mean()),
        lo=float(lo),
        hi=float(hi),
        level=float(level),
        higher_is_better=higher_is_better,
        n=d.shape[1],
        replicates=d.shape[0],
        p_improvement=p_improvement,
    )


def weighted_metric(err, y, weights, metric: str) -> np.ndarray:
    """Per-output ``metric`` of errors ``err`` (R, n, d) on targets ``y`` (n, d) with row weights ``weights`` (c, n).

    Returns (c, R, d). Integer weights are bootstrap counts: the result equals the metric on the
    resample holding row ``i`` ``weights[j, i]`` times, computed without building it. R² uses the
    sum of squares about the (weighted) resample's own mean.
    """
    err = np.asarray(err, dtype=float)
    y = np.asarray(y, dtype=float)
    w = np.atleast_2d(np.asarray(weights, dtype=float))
    r, n, d = err.shape
    sw = w.sum(axis=1)[:, None, None]  # (c, 1, 1)
    sse = (w @ (err**2).transpose(1, 0, 2).reshape(n, r * d)).reshape(-1, r, d)
    if metric == "rmse":
        return np.sqrt(sse / sw)
    if metric == "r2":
        yc = y - y.mean(axis=0)  # shift for numerical stability; SST does not depend on it
        s1 = (w @ yc)[:, None, :]
        sst = (w @ yc**2)[:, None, :] - s1**2 / sw
        with np.errstate(divide="ignore", invalid="ignore"):
            return 1.0 - sse / sst
    raise ValueError(f"unknown prediction metric {metric!r}; expected one of {sorted(_PREDICTION_METRICS)}")


def compare_predictions(
    a: str,
    b: str,
    err_a,
    err_b,
    y,
    *,
    metric: str,
    outputs: Sequence[str],
    n_boot: int = N_BOOT,
    level: float = LEVEL,
    seed=0,
) -> list[Comparison]:
    """Compare prediction errors (pred - truth) of A and B on the same test rows, one Comparison per output.

    ``err_a``, ``err_b``: (R, n, d), one slice per replicate (2-D means R = 1); ``y``: (n, d)
    targets, the same rows for every replicate. ``metric``: "rmse" (lower is better) or "r2"
    (higher is better). Each bootstrap draw resamples rows (counts shared by A, B and all
    replicates) and replicates, both with replacement.
    """
    if metric not in _PREDICTION_METRICS:
        raise ValueError(f"unknown prediction metric {metric!r}; expected one of {sorted(_PREDICTION_METRICS)}")
    _check_boot(n_boot, level)
    ea, eb = _as_array(err_a, "err_a", (2, 3)), _as_array(err_b, "err_b", (2, 3))
    ea, eb = (e[None] if e.ndim == 2 else e for e in (ea, eb))
    if ea.shape != eb.shape:
        raise ValueError(f"err_a and err_b must cover the same rows and outputs, but their shapes differ: {ea.shape} vs {eb.shape}")
    r, n, d = ea.shape
    yy = _as_array(y, "y", (1, 2))
    yy = yy[:, None] if yy.ndim == 1 else yy
    if yy.shape != (n, d):
        raise ValueError(f"y must have shape (n, d) = {(n, d)} to match the errors, got {yy.shape}")
    outputs = list(outputs)
    if len(outputs) != d:
        raise ValueError(f"{len(outputs)} output names given for {d} outputs")
    higher = _PREDICTION_METRICS[metric]

    ones = np.ones((1, n))
    with np.errstate(divide="ignore", invalid="ignore"):
        point = (weighted_metric(ea, yy, ones, metric) - weighted_metric(eb, yy, ones, metric))[0].mean(axis=0)

    rng = np.random.default_rng(seed)
    n_boot = int(n_boot)
    stats = np.empty((n_boot, d))
    for start in range(0, n_boot, _CHUNK):
        c = min(_CHUNK, n_boot - start)
        rows = rng.integers(n, size=(c, n)) + (np.arange(c) * n)[:, None]
        w = np.bincount(rows.ravel(), minlength=c * n).reshape(c, n).astype(float)  # multinomial row counts
        reps = rng.integers(r, size=(c, r, 1))
        with np.errstate(divide="ignore", invalid="ignore"):
            diff = weighted_metric(ea, yy, w, metric) - weighted_metric(eb, yy, w, metric)  # (c, R, d)
            stats[start : start + c] = np.take_along_axis(diff, reps, axis=1).mean(axis=1)
    lo, hi = _interval(stats, level)

    return [
        Comparison.judged(
            a=a,
            b=b,
            metric=f"{metric}.{name}",
            diff=float(point[j]),
            lo=float(lo[j]),
            hi=float(hi[j]),
            level=float(level),
            higher_is_better=higher,
            n=n,
            replicates=r,
        )
        for j, name in enumerate(outputs)
    ]


def ratio_interval(adapted, damaged, intact, *, n_boot: int = N_BOOT, level: float = LEVEL, seed=0) -> tuple[float, float, float]:
    """``(mean(adapted) − mean(damaged)) / (mean(intact) − mean(damaged))`` (a recovered fraction) and its
    percentile bootstrap interval, resampling the paired episodes (one index draw for all three);
    draws whose gap vanishes are dropped (NaN bounds when all do)."""
    _check_boot(n_boot, level)
    a, d, i = (np.asarray(v, np.float64).ravel() for v in (adapted, damaged, intact))
    if not (len(a) == len(d) == len(i)) or len(a) < 2:
        raise ValueError(f"ratio_interval needs paired scores of at least 2 episodes, got {len(a)}, {len(d)}, {len(i)}")
    gap0 = i.mean() - d.mean()
    point = float((a.mean() - d.mean()) / gap0) if abs(gap0) > 1e-9 else float("nan")
    idx = np.random.default_rng(seed).integers(0, len(a), (int(n_boot), len(a)))
    gap = i[idx].mean(axis=1) - d[idx].mean(axis=1)
    ok = np.abs(gap) > 1e-9
    r = (a[idx].mean(axis=1) - d[idx].mean(axis=1))[ok] / gap[ok]
    if not len(r):
        return point, float("nan"), float("nan")
    lo, hi = _interval(r, level)
    return point, float(lo), float(hi)


def iqm(x) -> float:
    """Interquartile mean: trim 25 % of the (flattened) values from each end and average the rest.

    Same semantics as ``scipy.stats.trim_mean(x, 0.25, axis=None)``: ``int(0.25 * n)`` values
    are cut from each side.
    """
    arr = np.sort(_as_array(x, "x", tuple(range(1, 33))).ravel())
    cut = int(0.25 * arr.size)
    return float(arr[cut : arr.size - cut].mean())
