"""Paired comparisons of self-models and controllers over a study's replicates (or across runs).

Reads what the stages wrote — ``evaluate/predictions.npz`` (every model's prediction on the
same test rows) and ``control/control.json`` (every controller's per-episode scores on the same
episode seeds) — and turns them into :class:`egoframe.stats.Comparison` records:

* **prediction** — for every pair of models, per terrain and pooled, the difference in RMSE and
  R² of dx, dy and dyaw: the mean over replicates of metric(A) − metric(B), with a bootstrap
  interval that resamples test rows (the same rows for both models, and for every replicate
  when they share the dataset) and replicates;
* **control** — for every pair of controllers and every task, the paired per-episode score
  difference pooled over replicates, with the two-level bootstrap of
  :func:`egoframe.stats.compare_scores`.

Every interval is a percentile bootstrap at ``study.level`` (95 % by default); a verdict is
"better"/"worse" only when the interval excludes zero, and there is none (an undefined interval
and the reason) for a single pair or non-finite values (:meth:`egoframe.stats.Comparison.judged`).
"""

from __future__ import annotations

import itertools
import json
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import attrs
import numpy as np

from .errors import ArtifactError
from .records import MOTION_NAMES
from .stats import Comparison, compare_scores, flipped, iqm, mean_interval, span

#: the outputs every comparison reports (the supplement's Fig. 2 quantities)
OUTPUTS = ("dx", "dy", "dyaw")
METRICS = ("rmse", "r2")
#: draws of the row bootstrap computed at once (bounds memory: draws × rows floats)
_CHUNK = 200


@attrs.frozen
class Predictions:
    """One replicate's evaluate-stage output."""

    rows: np.ndarray
    motion: np.ndarray
    subsets: dict[str, np.ndarray]  # terrain → positions into rows
    preds: dict[str, np.ndarray]


def load_predictions(evaluate_dir: Path) -> Predictions:
    p = Path(evaluate_dir) / "predictions.npz"
    try:
        with np.load(p, allow_pickle=False) as z:
            rows = np.asarray(z["rows"], np.int64)
            motion = np.asarray(z["motion"], np.float64)
            tid = np.asarray(z["texture_id"], np.int64)
            held = np.asarray(z["heldout"], bool)
            names = [str(t) for t in z["textures"]]
            preds = {k[5:]: np.asarray(z[k], np.float64) for k in z.files if k.startswith("pred/")}
    except (OSError, KeyError, ValueError) as exc:
        raise ArtifactError(f"{p}: missing or corrupt predictions ({exc}); rerun with --force evaluate") from exc
    subsets: dict[str, np.ndarray] = {}
    for i, name in enumerate(names):
        pos = np.flatnonzero((tid == i) & ~held)
        if len(pos):
            subsets[name] = pos
    if held.any():
        subsets["heldout_texture"] = np.flatnonzero(held)
    subsets["all"] = np.flatnonzero(~held)
    return Predictions(rows, motion, subsets, preds)


def load_scores(control_dir: Path) -> tuple[list[int], dict[tuple[str, str], np.ndarray]]:
    """(episode seeds, (task, controller) → per-episode scores) of one control stage."""
    p = Path(control_dir) / "control.json"
    try:
        data = json.loads(p.read_text())
        seeds = [int(s) for s in data["control.seeds"]]
    except (OSError, KeyError, ValueError, TypeError) as exc:
        raise ArtifactError(f"{p}: missing or corrupt control results ({exc}); rerun with --force control") from exc
    scores = {}
    for k, v in data.items():
        if k.endswith(".scores") and isinstance(v, list):
            task, cname = k[len("control.") : -len(".scores")].split(".", 1)
            scores[(task, cname)] = np.asarray(v, np.float64)
    return seeds, scores


# ----------------------------------------------------------------- prediction
def _row_weights(rng: np.random.Generator, n: int, draws: int) -> np.ndarray:
    return rng.multinomial(n, np.full(n, 1.0 / n), size=draws).astype(np.float64)


def _metric_draws(err2: np.ndarray, y: np.ndarray, w: np.ndarray, metric: str) -> np.ndarray:
    """Per draw, per column: RMSE or R² of the weighted rows. err2 (n, c) squared errors, y (n, c)."""
    sw = w.sum(axis=1, keepdims=True)
    sse = w @ err2
    if metric == "rmse":
        return np.sqrt(sse / sw)
    sy, syy = w @ y, w @ (y * y)
    sst = syy - sy * sy / sw
    return 1.0 - sse / np.where(sst > 0, sst, np.nan)


def _point(err2: np.ndarray, y: np.ndarray, metric: str) -> np.ndarray:
    return _metric_draws(err2, y, np.ones((1, len(y))), metric)[0]


def _nan_interval(draws: np.ndarray, alpha: float) -> tuple[np.ndarray, np.ndarray]:
    """Percentile bounds over axis 0 ignoring NaN draws (an R² whose resample has constant targets);
    NaN, without numpy's all-NaN warning, where every draw is NaN."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        qlo, qhi = np.nanquantile(draws, [alpha, 1 - alpha], axis=0)
    return qlo, qhi


def prediction_study(
    reps: Sequence[Predictions], models: Sequence[str], *, n_boot: int, level: float, seed: int = 0,
    labels: Sequence[str] | None = None,
) -> tuple[dict[str, dict[str, tuple[float, float, float]]], list[tuple[str, Comparison]]]:
    """Model summaries and every pairwise comparison, per terrain.

    ``reps``: one :class:`Predictions` per replicate (or per run); ``models``: the keys compared;
    ``labels`` (default: the keys) name them in the output. Returns (summary, comparisons):
    summary[terrain][f"{label}.{metric}.{output}"] = (mean over replicates, lo, hi); comparisons:
    (terrain, Comparison) for every pair (a before b in ``models`` order).
    """
    labels = list(labels or models)
    shared = all(np.array_equal(r.rows, reps[0].rows) for r in reps)
    for r in reps:
        for m in models:
            if m not in r.preds:
                raise ArtifactError(f"model '{m}' has no predictions in every replicate")
    cols = [MOTION_NAMES.index(o) for o in OUTPUTS]
    R, M, d = len(reps), len(models), len(OUTPUTS)
    rng = np.random.default_rng(seed)
    summary: dict[str, dict[str, tuple[float, float, float]]] = {}
    out: list[tuple[str, Comparison]] = []
    terrains = [t for t in reps[0].subsets if all(t in r.subsets for r in reps)]
    alpha = (1 - level) / 2
    for terrain in terrains:
        # per replicate: squared errors (n, M·d) and targets (n, M·d)
        per = []
        for r in reps:
            pos = r.subsets[terrain]
            y = r.motion[pos][:, cols]
            e2 = np.concatenate([(r.preds[m][pos][:, cols] - y) ** 2 for m in models], axis=1)
            per.append((e2, np.tile(y, (1, M))))
        point = {met: np.mean([_point(e2, yy, met) for e2, yy in per], axis=0).reshape(M, d) for met in METRICS}
        draws = {met: np.empty((n_boot, M, d)) for met in METRICS}
        for lo in range(0, n_boot, _CHUNK):
            b = min(_CHUNK, n_boot - lo)
            w_shared = _row_weights(rng, len(per[0][0]), b) if shared else None
            vals = {met: np.empty((R, b, M * d)) for met in METRICS}
            for i, (e2, yy) in enumerate(per):
                w = w_shared if shared else _row_weights(rng, len(e2), b)
                for met in METRICS:
                    vals[met][i] = _metric_draws(e2, yy, w, met)
            pick = rng.integers(0, R, size=(b, R))  # replicates drawn with replacement, per draw
            for met in METRICS:
                v = vals[met][pick, np.arange(b)[:, None]]  # (b, R, M·d)
                draws[met][lo : lo + b] = v.mean(axis=1).reshape(b, M, d)
        summ: dict[str, tuple[float, float, float]] = {}
        for met in METRICS:
            qlo, qhi = _nan_interval(draws[met], alpha)
            for i, lab in enumerate(labels):
                for j, o in enumerate(OUTPUTS):
                    summ[f"{lab}.{met}.{o}"] = (float(point[met][i, j]), float(qlo[i, j]), float(qhi[i, j]))
        summary[terrain] = summ
        n_rows = len(per[0][0])
        for ia, ib in itertools.combinations(range(M), 2):
            for met in METRICS:
                diff = draws[met][:, ia] - draws[met][:, ib]
                qlo, qhi = _nan_interval(diff, alpha)
                for j, o in enumerate(OUTPUTS):
                    est = float(point[met][ia, j] - point[met][ib, j])
                    out.append((terrain, Comparison.judged(
                        a=labels[ia], b=labels[ib], metric=f"{met}.{o}", diff=est, lo=float(qlo[j]), hi=float(qhi[j]), level=level,
                        higher_is_better=met == "r2", n=n_rows, replicates=R,
                    )))
    return summary, out


# ----------------------------------------------------------------- control
def control_study(
    reps: Sequence[dict[tuple[str, str], np.ndarray]], *, n_boot: int, level: float, seed: int = 0,
) -> tuple[dict[str, dict[str, float]], list[tuple[str, Comparison]]]:
    """Controller summaries (mean with interval, IQM) and every pairwise paired comparison, per task.

    ``reps``: per replicate, (task, controller) → per-episode scores on that replicate's seeds.
    """
    keys = [k for k in reps[0] if all(k in r for r in reps)]
    tasks = list(dict.fromkeys(t for t, _ in keys))
    summary: dict[str, dict[str, float]] = {}
    out: list[tuple[str, Comparison]] = []
    for task in tasks:
        ctrls = [c for t, c in keys if t == task]
        for c in ctrls:
            x = np.stack([r[(task, c)] for r in reps])
            mean, lo, hi = mean_interval(x, n_boot=n_boot, level=level, seed=seed)
            summary[f"{task}.{c}"] = {"mean": mean, "lo": lo, "hi": hi, "iqm": iqm(x.ravel()), "episodes": int(x.size)}
        for a, b in itertools.combinations(ctrls, 2):
            xa = np.stack([r[(task, a)] for r in reps])
            xb = np.stack([r[(task, b)] for r in reps])
            out.append((task, compare_scores(a, b, xa, xb, n_boot=n_boot, level=level, seed=seed)))
    return summary, out


# ----------------------------------------------------------------- the headline
#: (a, b, what the comparison asks) — shown first in reports when both models exist
HEADLINE_MODELS = (
    ("cnn", "action_only", "does vision add to the actions?"),
    ("cnn", "cnn_shuffled", "…because of the frames of this episode (shuffled-frames control)?"),
    ("cnn", "cnn_blank", "…and not the extra training and parameters (blank-frames control)?"),
    ("cnn", "cnn_noaug", "does training-time frame augmentation help?"),
    ("cnn", "proprio", "vision vs joint encoders"),
    ("cnn", "ridge", "vision vs a linear floor"),
    ("cnn", "imu_ekf", "vision vs the IMU"),
    ("cnn_imu", "imu_ekf", "does vision add to the IMU?"),
)


def flatten(pred_summary, pred_cmp, ctrl_summary, ctrl_cmp) -> dict[str, Any]:
    """metrics.json entries: ``study.*`` summaries and ``compare.*`` comparisons."""
    flat: dict[str, Any] = {}
    for terrain, summ in pred_summary.items():
        for k, (m, lo, hi) in summ.items():
            p = f"study.prediction.{terrain}.{k}"
            flat[f"{p}.mean"], flat[f"{p}.lo"], flat[f"{p}.hi"] = m, lo, hi
    for terrain, c in pred_cmp:
        flat.update(c.to_flat(f"compare.prediction.{terrain}.{c.a}_vs_{c.b}.{c.metric}"))
    for k, v in ctrl_summary.items():
        for f, x in v.items():
            flat[f"study.control.{k}.score.{f}"] = x
    for task, c in ctrl_cmp:
        flat.update(c.to_flat(f"compare.control.{task}.{c.a}_vs_{c.b}"))
    return flat


def _oriented(c: Comparison, a: str, b: str) -> Comparison:
    """``c`` stated as a vs b (flips a comparison computed as b vs a)."""
    if (c.a, c.b) == (a, b):
        return c
    p = None if c.p_improvement is None else 1.0 - c.p_improvement
    return attrs.evolve(c, a=a, b=b, diff=-c.diff, lo=-c.hi, hi=-c.lo, verdict=flipped(c.verdict), p_improvement=p)


def find(cmps: Sequence[tuple[str, Comparison]], group: str, a: str, b: str, metric: str | None = None) -> Comparison | None:
    for g, c in cmps:
        if g == group and {c.a, c.b} == {a, b} and (metric is None or c.metric == metric):
            return _oriented(c, a, b)
    return None


def _cell(c: Comparison | None, fmt: str = "{:+.3f}") -> str:
    if c is None:
        return "—"
    word = {"better": "**better**", "worse": "**worse**"}.get(c.verdict, c.verdict)
    return f"{span(c.diff, c.lo, c.hi, fmt)} {word}"


def markdown(pred_summary, pred_cmp, ctrl_summary, ctrl_cmp, *, replicates: int, level: float, n_boot: int,
             models: Sequence[str], space: str) -> str:
    """The study's tables: headline model comparisons, model summaries, controller summaries and pairs."""
    pct = f"{100 * level:g} %"
    lines = [
        f"{replicates} replicate{'s' if replicates != 1 else ''} (independent training seeds and fresh control episodes each); "
        f"seed space: **{space}**. Every interval is a {pct} percentile bootstrap ({n_boot} resamples) over test rows and "
        "replicates (prediction) or over episodes within replicates and replicates (control); a verdict says "
        "better / worse only when the interval excludes zero.",
        "",
    ]
    if "all" in pred_summary:
        lines += [f"### Headline: R² difference A − B over all terrains (test split), {pct} interval and verdict", "",
                  "| A vs B | question | dx | dy | dyaw |", "|---|---|---|---|---|"]
        for a, b, q in HEADLINE_MODELS:
            if a in models and b in models:
                cells = [_cell(find(pred_cmp, "all", a, b, f"r2.{o}")) for o in OUTPUTS]
                lines.append(f"| {a} vs {b} | {q} | " + " | ".join(cells) + " |")
        lines += ["", f"### R² per model over all terrains: mean over replicates [{pct} interval]", "",
                  "| model | dx | dy | dyaw |", "|---|---|---|---|"]
        s = pred_summary["all"]
        for m in models:
            lines.append(f"| {m} | " + " | ".join("{:.3f} [{:.3f}, {:.3f}]".format(*s[f"{m}.r2.{o}"]) for o in OUTPUTS) + " |")
        lines.append("")
    if ctrl_summary:
        lines += [f"### Control score per controller: mean over episodes and replicates [{pct} interval], IQM", "",
                  "| task | controller | score | IQM | episodes |", "|---|---|---|---|---|"]
        for k, v in ctrl_summary.items():
            task, c = k.split(".", 1)
            lines.append(f"| {task} | {c} | {v['mean']:.2f} [{v['lo']:.2f}, {v['hi']:.2f}] | {v['iqm']:.2f} | {v['episodes']} |")
        lines += ["", f"### Controller pairs: paired score difference A − B [{pct} interval], P(A > B)", "",
                  "| task | A vs B | difference | P(A > B) |", "|---|---|---|---|"]
        for task, c in ctrl_cmp:
            lines.append(f"| {task} | {c.a} vs {c.b} | {_cell(c, '{:+.2f}')} | {c.p_improvement:.2f} |")
        lines.append("")
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------- across runs
def _run_replicates(run_dir: Path) -> list[dict[str, Path]]:
    run_dir = Path(run_dir)
    if not (run_dir / "stages.json").is_file():
        raise ArtifactError(f"{run_dir}: not a finished run folder (no stages.json); give folders like runs/<scenario>/<run-id>")
    reps = [{s: run_dir / s for s in ("evaluate", "control") if (run_dir / s).exists()}]
    rdir = run_dir / "replicates"
    k = 1
    while (rdir / f"r{k}").is_dir():
        reps.append({s: rdir / f"r{k}" / s for s in ("evaluate", "control") if (rdir / f"r{k}" / s).exists()})
        k += 1
    return reps


def compare_runs(run_dirs: Sequence[Path], *, n_boot: int = 2000, level: float = 0.95, terrain: str = "all") -> str:
    """Paired tables comparing the same-named models and controllers of runs that share their
    test rows and episode seeds (replicate by replicate); refuses runs that do not."""
    from .errors import EgoframeError

    if len(run_dirs) < 2:
        raise EgoframeError("compare needs at least two run folders")
    resolved = [Path(d).resolve() for d in run_dirs]
    if len(set(resolved)) != len(resolved):
        twice = sorted({str(d) for d in resolved if resolved.count(d) > 1})
        raise EgoframeError(f"compare got the same run folder twice ({', '.join(twice)}): every difference would be zero; "
                            "give two different runs")
    labels = [f"{Path(d).parent.name}/{Path(d).name}" for d in run_dirs]
    if len(set(labels)) != len(labels):
        labels = [str(d) for d in run_dirs]
    runs = [_run_replicates(Path(d)) for d in run_dirs]
    n_rep = {len(r) for r in runs}
    if len(n_rep) != 1:
        counts = ", ".join(f"{lab}: {len(r)}" for lab, r in zip(labels, runs))
        raise EgoframeError(f"the runs have different numbers of replicates ({counts}); "
                            "compare runs of studies with the same replicates")
    R = n_rep.pop()
    lines = [f"# Paired comparison of {len(runs)} runs ({R} replicate{'s' if R > 1 else ''} each), {100 * level:g} % intervals", ""]
    lines += [f"- `{lab}`: {Path(d)}" for lab, d in zip(labels, run_dirs)] + [""]
    # prediction: same rows and targets in every run, replicate by replicate
    if all("evaluate" in rep for run in runs for rep in run):
        per_run = [[load_predictions(rep["evaluate"]) for rep in run] for run in runs]
        merged = []
        for k in range(R):
            base = per_run[0][k]
            for lab, run in zip(labels[1:], per_run[1:]):
                if not (np.array_equal(run[k].rows, base.rows) and np.array_equal(run[k].motion, base.motion)):
                    raise EgoframeError(
                        f"runs {labels[0]} and {lab} do not share their test rows (replicate {k}): they were evaluated on different "
                        "datasets, so their predictions cannot be paired; compare runs that share the gait and collect stages")
            preds = {f"{lab}:{m}": p for lab, run in zip(labels, per_run) for m, p in run[k].preds.items()}
            merged.append(Predictions(base.rows, base.motion, base.subsets, preds))
        common = [m for m in per_run[0][0].preds if all(m in run[0].preds for run in per_run[1:])]
        keys = [f"{lab}:{m}" for m in common for lab in labels]
        if common:
            terrains = [t for t in merged[0].subsets if all(t in p.subsets for p in merged)]
            if terrain not in terrains:
                raise EgoframeError(f"--terrain: unknown terrain {terrain!r}; these runs have {', '.join(terrains)}")
            _, cmps = prediction_study(merged, keys, n_boot=n_boot, level=level)
            same = [(t, c) for t, c in cmps if t == terrain and c.a.split(":", 1)[1] == c.b.split(":", 1)[1]]
            lines += [f"## Prediction on `{terrain}`: metric(A) − metric(B) of the same model key", "",
                      "| model | A vs B | metric | " + " | ".join(OUTPUTS) + " |", "|---|---|---|" + "---|" * len(OUTPUTS)]
            for m in common:
                for ia, ib in itertools.combinations(range(len(labels)), 2):
                    a, b = f"{labels[ia]}:{m}", f"{labels[ib]}:{m}"
                    for met in METRICS:
                        cells = [_cell(find(same, terrain, a, b, f"{met}.{o}"), "{:+.4f}") for o in OUTPUTS]
                        lines.append(f"| {m} | {labels[ia]} vs {labels[ib]} | {met} | " + " | ".join(cells) + " |")
            lines.append("")
        else:
            lines += ["No model key is common to every run.", ""]
    # control: same seeds in every run, replicate by replicate
    if all("control" in rep for run in runs for rep in run):
        merged_s = []
        for k in range(R):
            loaded = [load_scores(run[k]["control"]) for run in runs]
            for lab, (seeds, _) in zip(labels[1:], loaded[1:]):
                if seeds != loaded[0][0]:
                    raise EgoframeError(
                        f"runs {labels[0]} and {lab} did not control on the same episode seeds (replicate {k}), so their scores "
                        "cannot be paired; compare runs with the same seed, seed space and control episodes")
            merged_s.append({(t, f"{lab}:{c}"): v for lab, (_, sc) in zip(labels, loaded) for (t, c), v in sc.items()})
        _, ccmp = control_study(merged_s, n_boot=n_boot, level=level)
        same = [(t, c) for t, c in ccmp if c.a.split(":", 1)[1] == c.b.split(":", 1)[1]]
        if same:
            lines += ["## Control: paired score difference A − B of the same controller", "",
                      "| task | controller | A vs B | difference | P(A > B) |", "|---|---|---|---|---|"]
            for t, c in same:
                lines.append(f"| {t} | {c.a.split(':', 1)[1]} | {c.a.split(':', 1)[0]} vs {c.b.split(':', 1)[0]} | "
                             f"{_cell(c, '{:+.2f}')} | {c.p_improvement:.2f} |")
            lines.append("")
    return "\n".join(lines) + "\n"
