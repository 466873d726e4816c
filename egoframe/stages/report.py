"""Report stage: gathers every stage's figures into ``metrics.json`` and ``report.md``.

``metrics.json`` is flat: ``gait.*``, ``collect.*``, ``prediction.<terrain>.<model>.<rmse|r2>.<output>``,
``control.<task>.<controller>.<score_mean|score_std|episodes>``, ``adaptation.*`` and
``timings_s.<stage>``. Every number comes from an artifact a stage measured; nothing is
written by hand.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path
from typing import Any

from ..pipeline_context import StageContext
from ..scenario import scenario_to_data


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
    write_atomic(run_dir / "report.md", _report_md(ctx, metrics, copied, timings))
    ctx.log.info("report: %d metrics", len(metrics))


def _section_file(ctx: StageContext, stage: str, name: str) -> str:
    folder = ctx.inputs.get(stage)
    if folder is None or not (folder / name).is_file():
        return ""
    return (folder / name).read_text().strip()


def _report_md(ctx: StageContext, metrics: dict[str, Any], plots: dict[str, list[str]], timings: dict[str, dict]) -> str:
    scn = ctx.scenario
    data = scenario_to_data(scn)
    lines = [f"# egoframe report: {scn.name}", ""]
    if scn.description:
        lines += [scn.description, ""]
    lines += ["## Configuration", ""]
    lines.append(f"- scenario file: `{scn.source}`; seed {scn.seed}")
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
