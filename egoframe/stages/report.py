"""Report stage: gathers every stage's figures into ``metrics.json`` and ``report.md``.

``metrics.json`` is flat: ``gait.*``, ``collect.*``, ``prediction.<terrain>.<model>.<rmse|r2>.<output>``,
``control.<task>.<controller>.<score_mean|score_std|episodes>``, ``adaptation.*`` and
``timings_s.<stage>``, and from every study (one replicate or more, :mod:`egoframe.comparisons`)
``study.prediction.<terrain>.<model>.<rmse|r2>.<output>.<mean|lo|hi>``,
``study.control.<task>.<controller>.score.<mean|lo|hi|iqm|episodes>`` and the paired comparisons
``compare.prediction.<terrain>.<A>_vs_<B>.<rmse|r2>.<output>.<diff|lo|hi|verdict|n|replicates>`` and
``compare.control.<task>.<A>_vs_<B>.<diff|lo|hi|verdict|p_improvement|…>``; ``budget_limited`` is
true when any training stopped on a wall-clock cap (then the run is not reproducible).
Every number comes from an artifact a stage measured; nothing is written by hand.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path
from typing import Any

from ..pipeline_context import StageContext
from ..scenario import scenario_to_data


#: last key parts of metrics that measure time or speed: the only metrics that may differ between
#: two runs of one scenario and seed on one machine (with epoch budgets, see docs/results.md)
TIMING_PARTS = ("seconds", "samples_per_s", "plan_ms_mean", "generations_per_min", "wall_time_s")


def is_timing(key: str) -> bool:
    """Whether metrics.json entry ``key`` is a timing (excepted from reproducibility)."""
    return key.startswith("timings_s.") or key.rsplit(".", 1)[-1] in TIMING_PARTS


def _load(path: Path) -> dict[str, Any]:
    return json.loads(path.read_text()) if path.is_file() else {}


def _flatten(prefix: str, data: Any, out: dict[str, Any]) -> None:
    if isinstance(data, dict):
        for k, v in data.items():
            _flatten(f"{prefix}.{k}" if prefix else str(k), v, out)
    elif isinstance(data, bool):
        out[prefix] = data
    elif isinstance(data, int | float):
        out[prefix] = data


def collect_metrics(inputs: dict[str, Path], timings: dict[str, dict]) -> dict[str, Any]:
    metrics: dict[str, Any] = {}
    gait = _load(inputs["gait"] / "gait.json") if "gait" in inputs else {}
    for k in ("reward", "evaluations", "seconds"):
        if k in gait:
            metrics[f"gait.{k}"] = gait[k]
    _flatten("gait.verify", gait.get("verify", {}), metrics)
    if "collect" in inputs:
        _flatten("collect", _load(inputs["collect"] / "summary.json"), metrics)
    if "evaluate" in inputs:
        metrics.update({k: v for k, v in _load(inputs["evaluate"] / "prediction.json").items() if isinstance(v, int | float)})
    if "control" in inputs:
        metrics.update({k: v for k, v in _load(inputs["control"] / "control.json").items() if isinstance(v, int | float)})
    if "adapt" in inputs:
        adapt = _load(inputs["adapt"] / "adapt.json")
        metrics.update({k: v for k, v in adapt.items() if k.startswith("adaptation.") and isinstance(v, int | float | bool)})
    for stage, t in timings.items():
        if stage != "report":
            metrics[f"timings_s.{stage}"] = round(float(t.get("seconds", 0.0)), 3)
    return metrics


def budget_limits(replicates: list[dict[str, Path]]) -> list[str]:
    """'r<k> train <model>' for every training that stopped on its wall-clock cap."""
    out = []
    for r, inputs in enumerate(replicates):
        if "train" in inputs:
            for key, info in _load(inputs["train"] / "train.json").items():
                if isinstance(info, dict) and info.get("budget_limited"):
                    out.append(f"r{r} train {key}")
    return out


def study(ctx: StageContext, replicates: list[dict[str, Path]]) -> tuple[dict[str, Any], str]:
    """The study's ``study.*`` / ``compare.*`` metrics and its markdown section."""
    from .. import comparisons as cmp

    cfg = ctx.scenario.study
    pred_summary, pred_cmp, ctrl_summary, ctrl_cmp = {}, [], {}, []
    models: list[str] = []
    if all("evaluate" in r and (r["evaluate"] / "predictions.npz").is_file() for r in replicates):
        preds = [cmp.load_predictions(r["evaluate"]) for r in replicates]
        models = [m for m in ctx.scenario.models if all(m in p.preds for p in preds)]
        if models:
            pred_summary, pred_cmp = cmp.prediction_study(preds, models, n_boot=cfg.bootstrap, level=cfg.level, seed=ctx.seed)
    if all("control" in r and (r["control"] / "control.json").is_file() for r in replicates):
        scores = [cmp.load_scores(r["control"])[1] for r in replicates]
        ctrl_summary, ctrl_cmp = cmp.control_study(scores, n_boot=cfg.bootstrap, level=cfg.level, seed=ctx.seed)
    flat = cmp.flatten(pred_summary, pred_cmp, ctrl_summary, ctrl_cmp)
    text = cmp.markdown(pred_summary, pred_cmp, ctrl_summary, ctrl_cmp, replicates=len(replicates), level=cfg.level,
                        n_boot=cfg.bootstrap, models=models, space=cfg.seed_space)
    return flat, text


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        return f"{v:.4g}"
    return str(v)


def run(ctx: StageContext, timings: dict[str, dict] | None = None) -> None:
    timings = dict(timings or {})
    run_dir = ctx.run_dir or ctx.out
    metrics = collect_metrics(ctx.inputs, timings)
    replicates = list(ctx.replicates) or [dict(ctx.inputs)]
    limited = budget_limits(replicates)
    metrics["budget_limited"] = bool(limited)
    metrics["study.replicates"] = len(replicates)
    metrics["study.seed_space"] = ctx.scenario.study.seed_space
    study_flat, study_md = study(ctx, replicates)
    metrics.update(study_flat)
    plots = run_dir / "plots"
    plots.mkdir(exist_ok=True)
    copied: dict[str, list[str]] = {}
    for stage, folder in ctx.inputs.items():
        for png in sorted(folder.rglob("*.png")):
            dst = plots / "_".join((stage, *png.relative_to(folder).parts))
            shutil.copyfile(png, dst)
            copied.setdefault(stage, []).append(dst.name)
        for vid in sorted(list(folder.glob("*.mp4")) + list(folder.glob("*.gif"))):
            shutil.copyfile(vid, run_dir / vid.name)
    from ..pipeline import write_atomic

    write_atomic(run_dir / "metrics.json", json.dumps(metrics, indent=1, sort_keys=True))
    write_atomic(run_dir / "study.md", study_md)
    write_atomic(run_dir / "report.md", _report_md(ctx, metrics, copied, timings, study_md, limited))
    ctx.log.info("report: %d metrics", len(metrics))


def _section_file(ctx: StageContext, stage: str, name: str) -> str:
    folder = ctx.inputs.get(stage)
    if folder is None or not (folder / name).is_file():
        return ""
    return (folder / name).read_text().strip()


def _report_md(ctx: StageContext, metrics: dict[str, Any], plots: dict[str, list[str]], timings: dict[str, dict],
               study_md: str = "", limited: list[str] | None = None) -> str:
    scn = ctx.scenario
    data = scenario_to_data(scn)
    lines = [f"# egoframe report: {scn.name}", ""]
    if scn.description:
        lines += [scn.description, ""]
    if limited:
        lines += [f"**Budget-limited: not reproducible.** These trainings stopped on a wall-clock cap, so their result depends "
                  f"on the machine's speed and load: {', '.join(limited)}. Use epoch budgets (`max_seconds: null`).", ""]
    if study_md.strip():
        lines += ["## Comparisons with their uncertainty", "", study_md.strip(), ""]
    lines += ["## Configuration", ""]
    lines.append(f"- scenario file: `{scn.source}`; seed {scn.seed}; seed space {scn.study.seed_space}; "
                 f"{scn.study.replicates} replicate{'s' if scn.study.replicates != 1 else ''}")
    lines.append(f"- simulator: `{scn.simulator.plugin}`; textures: {', '.join(t.plugin for t in scn.textures)}")
    lines.append(f"- randomizers: {', '.join(r.plugin for r in scn.randomizers) or 'none'}")
    lines.append(f"- gait: `{scn.gait.plugin}`; planner: `{scn.planner.plugin}`; tasks: {', '.join(t.plugin for t in scn.tasks)}")
    lines.append(f"- models: {', '.join(f'{k} (`{v.plugin}`)' for k, v in scn.models.items())}")
    lines.append(f"- executor: `{scn.executor.plugin}`")
    lines.append(f"- stages: `{json.dumps(data['stages'], sort_keys=True)}`")
    lines.append("")

    def table(prefix: str, title: str) -> None:
        rows = {k[len(prefix) + 1 :]: v for k, v in metrics.items() if k.startswith(prefix + ".")}
        if not rows:
            return
        lines.extend([f"## {title}", "", "| metric | value |", "|---|---|"])
        lines.extend(f"| {k} | {_fmt(v)} |" for k, v in sorted(rows.items()))
        lines.append("")

    table("gait", "Gait")
    table("collect", "Dataset")
    pred = _section_file(ctx, "evaluate", "table.md")
    if pred:
        lines += ["## Prediction accuracy (held-out)", "", pred, ""]
    scores = _section_file(ctx, "control", "scores.md")
    if scores:
        lines += ["## Control scores", "", scores, ""]
    adapt = _section_file(ctx, "adapt", "adapt.md")
    if adapt:
        lines += ["## Damage detection and adaptation", "", adapt, ""]
    elif any(k.startswith("adaptation.") for k in metrics):
        table("adaptation", "Damage detection and adaptation")
    if plots:
        lines += ["## Plots", ""]
        for stage, names in plots.items():
            lines.extend(f"![{stage}: {n}](plots/{n})" for n in names)
        lines.append("")
    lines += ["## Time per stage", "", "| stage | seconds | cached |", "|---|---|---|"]
    for stage, t in timings.items():
        lines.append(f"| {stage} | {t.get('seconds', 0.0):.1f} | {'yes' if t.get('cached') else 'no'} |")
    lines.append("")
    return "\n".join(lines)
