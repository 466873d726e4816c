"""Report stage: gathers every stage's figures into ``metrics.json``, ``report.md`` and ``report.html``.

report.md leads with the answer (:func:`report_parts`): the scenario in one sentence, then a
summary — R² per model over all terrains with intervals, the best model and whether it beats
the runner-up, each controller's score with its interval, falls and motion, the best controller,
Fig. 2, the top-down trajectories and the episode video — then the details (the study's
comparisons, gait, dataset, prediction and control tables, plots, time per stage) and the
resolved configuration last, as YAML. report.html (:mod:`egoframe.report_html`) is the same
text as one self-contained page (figures and video embedded as ``data:`` URIs, nothing fetched).
The report's own plots (:mod:`egoframe.report_plots`: RMSE per terrain, scores per controller,
with intervals) are drawn from the study entries. ``egoframe report RUN`` reruns this stage on a
finished run folder (:func:`egoframe.runs.regenerate_report`).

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
from pathlib import Path
from typing import Any

from ..errors import EgoframeError
from ..pipeline_context import StageContext
from ..scenario import scenario_to_data
from ..stats import flat_comparison as comparison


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
    files = dict.fromkeys((gait.get("gaits") or {}).values()) if isinstance(gait.get("gaits"), dict) else {}
    if len(files) > 1:  # a gait per task: each one's result under gait.task.<name>.…
        for file in files:
            doc = _load(inputs["gait"] / file)
            name = doc.get("name") or file
            for k in ("reward", "evaluations", "seconds"):
                if k in doc:
                    metrics[f"gait.task.{name}.{k}"] = doc[k]
            _flatten(f"gait.task.{name}.verify", doc.get("verify", {}), metrics)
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


def report_copies(stage: str, folder: Path) -> tuple[list[tuple[Path, str]], list[tuple[Path, str]]]:
    """What the report copies from stage ``stage``'s artifact ``folder`` into the run folder, as
    (source, name) pairs: its figures (named ``<stage>_<path>`` in ``plots/``) and its videos."""
    pngs = [(png, "_".join((stage, *png.relative_to(folder).parts))) for png in sorted(folder.rglob("*.png"))]
    vids = [(vid, vid.name) for vid in sorted(list(folder.glob("*.mp4")) + list(folder.glob("*.gif")))]
    return pngs, vids


def _plots_folder(run_dir: Path) -> Path:
    """``run_dir/plots``, made when missing; a symbolic link or a file there is refused, never written through."""
    plots = run_dir / "plots"
    if plots.is_symlink() or (plots.exists() and not plots.is_dir()):
        kind = "a symbolic link" if plots.is_symlink() else "not a folder"
        raise EgoframeError(f"refusing to write the report's plots into {plots}: it is {kind} (egoframe makes that folder "
                            "itself); move it away and run the command again")
    plots.mkdir(exist_ok=True)
    return plots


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
    from ..pipeline import copy_atomic, write_atomic

    plots = _plots_folder(run_dir)
    copied: dict[str, list[str]] = {}
    videos: dict[str, list[str]] = {}
    for stage, folder in ctx.inputs.items():
        pngs, vids = report_copies(stage, folder)
        for src, name in pngs:
            copy_atomic(src, plots / name)
            copied.setdefault(stage, []).append(name)
        for src, name in vids:
            copy_atomic(src, run_dir / name)
            videos.setdefault(stage, []).append(name)
    own = report_figures(ctx, metrics, plots)
    write_atomic(run_dir / "metrics.json", json.dumps(metrics, indent=1, sort_keys=True))
    write_atomic(run_dir / "study.md", study_md)
    parts = report_parts(ctx, metrics, copied, timings, study_md, limited, videos=videos, own_plots=own)
    write_atomic(run_dir / "report.md", "\n".join(md for _sid, md in parts))
    from ..report_html import page

    write_atomic(run_dir / "report.html", page(f"egoframe report: {ctx.scenario.name}", parts, run_dir))
    ctx.log.info("report: %d metrics", len(metrics))


# ------------------------------------------------------------------ the summary
def model_order(ctx: StageContext, metrics: dict[str, Any]) -> list[str]:
    """The scenario's models that have study R² entries over all terrains, in scenario order."""
    return [m for m in ctx.scenario.models if f"study.prediction.all.{m}.r2.dy.mean" in metrics]


def task_order(ctx: StageContext, metrics: dict[str, Any]) -> list[str]:
    """The control tasks with results, in scenario order (names as the control stage gives them)."""
    from ..scenario_schema import task_labels

    return [name for name in task_labels(ctx.scenario.tasks)
            if any(k.startswith(f"study.control.{name}.") or k.startswith(f"control.{name}.") for k in metrics)]


def controllers_of(metrics: dict[str, Any], task: str) -> list[str]:
    pre, post = f"control.{task}.", ".score_mean"
    return [k[len(pre) : -len(post)] for k in metrics if k.startswith(pre) and k.endswith(post)]


def _iv(m: float, lo: float, hi: float, fmt: str = "{:.3f}") -> str:
    return f"{fmt.format(m)} [{fmt.format(lo)}, {fmt.format(hi)}]"


def _verdict_words(c: dict[str, Any], fmt: str) -> str:
    from ..stats import span

    v = c["verdict"]
    word = {"better": "**better**", "worse": "**worse**"}.get(v, v)
    return f"{span(c['diff'], c['lo'], c['hi'], fmt)}, {word}"


def _against(verdict: str) -> str:
    """How the best stands against the runner-up, by the verdict of their comparison."""
    from ..stats import VERDICTS

    words = {VERDICTS[0]: "it beats", VERDICTS[1]: "it is worse than", VERDICTS[2]: "it does not detectably beat"}
    return words.get(verdict, "it cannot be ranked against")


def best_model(metrics: dict[str, Any], models: list[str]) -> tuple[str, str | None] | None:
    """(best, runner-up) by mean R² of dy over all terrains (the headline output)."""
    ranked = sorted(models, key=lambda m: -_num(metrics.get(f"study.prediction.all.{m}.r2.dy.mean")))
    if not ranked:
        return None
    return ranked[0], ranked[1] if len(ranked) > 1 else None


def best_controller(metrics: dict[str, Any], task: str) -> tuple[str, str | None] | None:
    """(best, runner-up) by the study's mean score on ``task``."""
    ctrls = [c for c in controllers_of(metrics, task) if f"study.control.{task}.{c}.score.mean" in metrics]
    ranked = sorted(ctrls, key=lambda c: -_num(metrics.get(f"study.control.{task}.{c}.score.mean")))
    if not ranked:
        return None
    return ranked[0], ranked[1] if len(ranked) > 1 else None


def _num(v: Any) -> float:
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) else -math.inf


def scenario_sentence(ctx: StageContext, metrics: dict[str, Any]) -> str:
    """The scenario in one sentence."""
    from ..world import texture_labels

    scn = ctx.scenario
    from ..training_plan import trained_keys

    models = trained_keys(scn)
    tasks = task_order(ctx, metrics) or [t.plugin for t in scn.tasks]
    n_ctrl = len({c for t in tasks for c in controllers_of(metrics, t)})
    terrains = texture_labels(scn.textures)
    sim = f"the `{scn.simulator.plugin}` robot"
    text = (f"Scenario `{scn.name}`{f' ({scn.description.rstrip(chr(46))})' if scn.description else ''}: {sim} learns "
            f"{len(models)} self-model{'s' if len(models) != 1 else ''} ({', '.join(models)}) from "
            f"{scn.stages.collect.episodes} episodes on {len(terrains)} terrain{'s' if len(terrains) != 1 else ''} "
            f"({', '.join(terrains)}), then walks the {', '.join(tasks)} task{'s' if len(tasks) != 1 else ''}"
            + (f" with {n_ctrl} controllers, {scn.stages.control.episodes} episodes each" if n_ctrl else ""))
    if scn.stages.adapt.enabled:
        text += ", is damaged and adapts"
    reps = scn.study.replicates
    return text + f"; seed {scn.seed}, {reps} replicate{'s' if reps != 1 else ''} on {scn.study.seed_space} seeds."


def damage_summary(metrics: dict[str, Any]) -> list[str]:
    """For a damage scenario, detection and recovery first: what a reader of one asks."""
    if "adaptation.score.intact" not in metrics:
        return []

    def f(key: str, fmt: str = "{:.2f}") -> str:
        v = metrics.get(key)
        return fmt.format(v) if isinstance(v, int | float) and math.isfinite(v) else "—"

    lines = [f"### Damage: detection and recovery (`{metrics.get('adaptation.damage', '?')}`, model `{metrics.get('adaptation.model', '?')}`)", "",
             "| intact score | damaged score | adapted score | recovered fraction | damaged episodes detected | mean delay (steps) | "
             "intact episodes with a false alarm |", "|---|---|---|---|---|---|---|"]
    cells = [f"{f(f'adaptation.score.{c}')} ± {f(f'adaptation.score.{c}_std')}" for c in ("intact", "damaged", "adapted")]
    cells += [f("adaptation.recovered_fraction"), f("adaptation.detected_fraction"), f("adaptation.detection_delay_steps", "{:.1f}"),
              f("adaptation.false_alarm_rate")]
    lines += ["| " + " | ".join(cells) + " |", "",
              "Scores: mean ± standard deviation over the adapt stage's episodes; recovered fraction = (adapted − damaged) / "
              "(intact − damaged). Details in *Damage detection and adaptation* below.", ""]
    return lines


def summary_md(ctx: StageContext, metrics: dict[str, Any], plots: dict[str, list[str]], videos: dict[str, list[str]]) -> str:
    """The report's first section: headline tables, the best model and controller, two figures, the video."""
    from ..comparisons import OUTPUTS

    level = ctx.scenario.study.level
    pct = f"{100 * level:g} %"
    lines = ["## Summary", ""]
    lines += damage_summary(metrics)
    models = model_order(ctx, metrics)
    if models:
        lines += [f"### Prediction accuracy: R² over all terrains (test split), mean [{pct} interval]", "",
                  "| model | R² dx | R² dy | R² dyaw |", "|---|---|---|---|"]
        best = best_model(metrics, models)
        for m in models:
            cells = [_iv(*(metrics[f"study.prediction.all.{m}.r2.{o}.{f}"] for f in ("mean", "lo", "hi")))
                     for o in OUTPUTS]
            name = f"**{m}**" if best and m == best[0] else m
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
        lines.append("")
        if best:
            b, r = best
            m, lo, hi = (metrics[f"study.prediction.all.{b}.r2.dy.{f}"] for f in ("mean", "lo", "hi"))
            text = f"**Best model: `{b}`**, R² dy {_iv(m, lo, hi)} (ranked by R² of dy, the forward motion per step)"
            if r is not None:
                cmps = {o: comparison(metrics, "compare.prediction.all", b, r, f".r2.{o}") for o in OUTPUTS}
                if cmps["dy"] is not None:
                    beats = _against(cmps["dy"]["verdict"])
                    text += (f"; {beats} the runner-up `{r}`: R² difference dy {_verdict_words(cmps['dy'], '{:+.3f}')}"
                             + "".join(f"; {o} {_verdict_words(c, '{:+.3f}')}" for o, c in cmps.items() if o != "dy" and c))
                else:
                    text += f"; runner-up `{r}` (no comparison recorded)"
            lines += [text + ".", ""]
    else:
        lines += ["No prediction results (the evaluate stage did not run).", ""]
    tasks = task_order(ctx, metrics)
    rows = []
    for task in tasks:
        for c in controllers_of(metrics, task):
            p, sp = f"control.{task}.{c}", f"study.control.{task}.{c}.score"
            score = _iv(*(metrics[f"{sp}.{f}"] for f in ("mean", "lo", "hi")), fmt="{:.2f}") if f"{sp}.mean" in metrics else "—"
            falls = f"{metrics.get(f'{p}.falls', '—')} / {metrics.get(f'{p}.episodes', '—')}"
            motion = [f"{metrics[f'{p}.{k}']:+.3f}" if isinstance(metrics.get(f"{p}.{k}"), int | float) else "—"
                      for k in ("x_mean", "y_mean", "yaw_mean")]
            rows.append(f"| {task} | {c} | {score} | {falls} | " + " | ".join(motion) + " |")
    if rows:
        lines += [f"### Control: score per controller, mean over episodes and replicates [{pct} interval]", "",
                  "Falls and motion (net lateral x, forward y in m and heading change yaw in rad, true, start heading frame) "
                  "are means over the episodes of replicate 0.", "",
                  "| task | controller | score | falls / episodes | x (m) | y (m) | yaw (rad) |", "|---|---|---|---|---|---|---|"]
        lines += rows + [""]
        from ..control_tables import goal_table

        goals = goal_table(metrics, tasks, tuple(dict.fromkeys(c for t in tasks for c in controllers_of(metrics, t))))
        if goals:
            lines += ["### Goal reaching: success, final distance and odometry drift per controller (replicate 0)", "", *goals[1:], ""]
        for task in tasks:
            best = best_controller(metrics, task)
            if not best:
                continue
            b, r = best
            sp = f"study.control.{task}.{b}.score"
            text = f"**Best controller on {task}: `{b}`**, score {_iv(*(metrics[f'{sp}.{f}'] for f in ('mean', 'lo', 'hi')), fmt='{:.2f}')}"
            if r is not None:
                c = comparison(metrics, f"compare.control.{task}", b, r)
                if c is not None:
                    beats = _against(c["verdict"])
                    text += f"; {beats} the runner-up `{r}`: paired difference {_verdict_words(c, '{:+.2f}')}"
            lines += [text + ".", ""]
    else:
        lines += ["No control results (the control stage did not run).", ""]
    figs = []
    if "evaluate_fig2.png" in plots.get("evaluate", []):
        figs.append("![Fig. 2: predicted and true lateral velocity, forward velocity and yaw rate along a test trajectory, "
                    "per terrain](plots/evaluate_fig2.png)")
    for task in tasks:
        name = f"control_trajectories_{task}.png"
        if name in plots.get("control", []):
            figs.append(f"![Top-down true torso paths on {task}, every controller and episode (start heading frame)](plots/{name})")
    if figs:
        lines += ["### Figures", ""] + figs + [""]
    for name in videos.get("control", [])[:1]:
        lines += [f"[Episode video: the egocentric camera beside the robot seen from outside (`{name}`)]({name})", ""]
    return "\n".join(lines)


#: file names of the report's own plots (in the run's plots/)
OWN_PLOTS = {"rmse": "report_prediction_rmse.png", "scores": "report_control_scores.png"}


def report_figures(ctx: StageContext, metrics: dict[str, Any], plots: Path) -> list[str]:
    """Draw the report's own figures (:mod:`egoframe.report_plots`) into ``plots``; their names."""
    from .. import report_plots

    out = []
    level = ctx.scenario.study.level
    models = model_order(ctx, metrics)
    if models and report_plots.prediction_rmse_plot(plots / OWN_PLOTS["rmse"], metrics, models, level):
        out.append(OWN_PLOTS["rmse"])
    tasks = task_order(ctx, metrics)
    if tasks and report_plots.control_score_plot(plots / OWN_PLOTS["scores"], metrics, tasks, level):
        out.append(OWN_PLOTS["scores"])
    return out


def _section_file(ctx: StageContext, stage: str, name: str) -> str:
    folder = ctx.inputs.get(stage)
    if folder is None or not (folder / name).is_file():
        return ""
    return (folder / name).read_text().strip()


def report_parts(ctx: StageContext, metrics: dict[str, Any], plots: dict[str, list[str]], timings: dict[str, dict],
                 study_md: str = "", limited: list[str] | None = None, *, videos: dict[str, list[str]] | None = None,
                 own_plots: list[str] | None = None) -> list[tuple[str, str]]:
    """report.md in three parts, (id, markdown): ``header`` (title, the scenario in one sentence,
    the budget banner), ``summary`` (what a reader wants first) and ``details`` (every section,
    the resolved configuration last). report.html shows the same parts."""
    import yaml

    scn = ctx.scenario
    data = scenario_to_data(scn)
    head = [f"# egoframe report: {scn.name}", "", scenario_sentence(ctx, metrics), ""]
    if limited:
        head += [f"**Budget-limited: not reproducible.** These trainings stopped on a wall-clock cap, so their result depends "
                 f"on the machine's speed and load: {', '.join(limited)}. Use epoch budgets (`max_seconds: null`).", ""]
    summary = summary_md(ctx, metrics, plots, videos or {})
    lines: list[str] = []
    if study_md.strip():
        lines += ["## Comparisons with their uncertainty", "", study_md.strip(), ""]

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
    shown = {"evaluate_fig2.png"} | {f"control_trajectories_{t}.png" for t in task_order(ctx, metrics)}
    if plots or own_plots:
        lines += ["## Plots", ""]
        captions = {OWN_PLOTS["rmse"]: "prediction error (RMSE) per terrain and model, with intervals",
                    OWN_PLOTS["scores"]: "control score per controller, with intervals"}
        lines.extend(f"![report: {captions.get(n, n)}](plots/{n})" for n in own_plots or [])
        lines.extend(f"![{stage}: {n}](plots/{n})" for stage, names in plots.items() for n in names if n not in shown)
        lines.append("")
        if any(n in shown for names in plots.values() for n in names):
            lines += ["Fig. 2 and the trajectories are in the summary above (`plots/evaluate_fig2.png`, "
                      "`plots/control_trajectories_<task>.png`).", ""]
    lines += ["## Time per stage", "", "| stage | seconds | cached |", "|---|---|---|"]
    for stage, t in timings.items():
        lines.append(f"| {stage} | {t.get('seconds', 0.0):.1f} | {'yes' if t.get('cached') else 'no'} |")
    lines.append("")
    lines += ["## Configuration", ""]
    lines.append(f"- scenario file: `{scn.source}`; seed {scn.seed}; seed space {scn.study.seed_space}; "
                 f"{scn.study.replicates} replicate{'s' if scn.study.replicates != 1 else ''}")
    lines.append(f"- simulator: `{scn.simulator.plugin}`; textures: {', '.join(t.plugin for t in scn.textures)}")
    lines.append(f"- randomizers: {', '.join(r.plugin for r in scn.randomizers) or 'none'}")
    lines.append(f"- gait: `{scn.gait.plugin}`; planner: `{scn.planner.plugin}`; tasks: {', '.join(t.plugin for t in scn.tasks)}")
    lines.append(f"- models: {', '.join(f'{k} (`{v.plugin}`)' for k, v in scn.models.items())}")
    lines.append(f"- executor: `{scn.executor.plugin}`")
    resolved = ctx.run_dir / "scenario.yaml" if ctx.run_dir is not None else None
    text = resolved.read_text() if resolved is not None and resolved.is_file() else yaml.safe_dump(data, sort_keys=False)
    lines += ["", "The resolved scenario (every default filled in; the run folder's `scenario.yaml`):", "",
              "```yaml", text.rstrip(), "```", ""]
    return [("header", "\n".join(head)), ("summary", summary), ("details", "\n".join(lines))]


def _report_md(ctx: StageContext, metrics: dict[str, Any], plots: dict[str, list[str]], timings: dict[str, dict],
               study_md: str = "", limited: list[str] | None = None) -> str:
    """report.md (see :func:`report_parts`)."""
    return "\n".join(md for _sid, md in report_parts(ctx, metrics, plots, timings, study_md, limited))
