"""What the adapt stage reports: its flat ``adaptation.*`` metric keys (``adapt.json``), its report
section (``adapt.md``), the discrepancy plot (``discrepancy.png``) and the files of its episodes,
calibration, fine-tuning and new gait, all from one :class:`Outcome`."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import attrs
import numpy as np

from ...odometry import Calibration, online_alarms, rmse_per_output
from ...records import MOTION_NAMES
from ...stats import compare_scores, flat_comparison as comparison, ratio_interval, span
from .monitor import MonitoredEpisode, alarms


@attrs.define(eq=False)
class Outcome:
    """Everything the adapt stage measured.

    Episode groups (:class:`~.monitor.MonitoredEpisode`, same seeds): ``cal`` (intact, calibration
    seeds), ``ok_m``/``dmg_m``/``post_m`` (monitored: intact, damaged, damaged with the adapted model),
    ``ok``/``dmg``/``post`` (their MPC scores; the same lists when monitoring runs under the MPC) and
    ``regait_only`` (the new gait with the unadapted model; None without a new gait)."""

    task: str
    cfg: Any  # stages.adapt
    calib: Calibration
    cal: list[MonitoredEpisode]
    ok_m: list[MonitoredEpisode]
    dmg_m: list[MonitoredEpisode]
    post_m: list[MonitoredEpisode]
    ok: list[MonitoredEpisode]
    dmg: list[MonitoredEpisode]
    post: list[MonitoredEpisode]
    regait_only: list[MonitoredEpisode] | None
    regait_info: dict[str, Any] | None
    fine_tune: dict[str, Any]
    odometry_intact: dict[str, Any]  # the odometry stage's test figures
    odometry_damaged: dict[str, float]  # r2.<output> on the adaptation data
    data_episodes: int
    data_steps: int
    heldout_steps: int
    y_held: np.ndarray
    pred_before: np.ndarray
    pred_after: np.ndarray
    #: wall-clock marks (perf_counter): stage, adapt (after control), regait, collected, labelled, tuned
    times: dict[str, float]
    #: the control period, s (delays and false alarms in simulated time)
    control_dt: float = float("nan")

    @property
    def open_loop(self) -> bool:
        return self.cfg.detect.monitor == "open_loop"


def _scores(eps) -> tuple[float, float]:
    s = np.array([e.score for e in eps], np.float64)
    return float(s.mean()), float(s.std())


def _median_steps(eps) -> float:
    return float(np.median([e.steps for e in eps])) if eps else float("nan")


def _step_rate(stats: list[np.ndarray], thr: float) -> float:
    vals = np.concatenate([s[np.isfinite(s)] for s in stats]) if stats else np.zeros(0)
    return float(np.mean(vals > thr)) if vals.size else float("nan")


def _nan_json(o):
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(type(o).__name__)


#: the new gait's info entries copied into ``adaptation.regait.<entry>``
REGAIT_KEYS = ("fitness", "generations", "evaluations", "seconds", "changed", "odometry_before", "odometry_after", "privileged_before",
               "privileged_after", "forward_mm_per_step_before", "forward_mm_per_step_after", "falls_before", "falls_after",
               "fitness_rank_correlation")


def _per_episode(eps) -> np.ndarray:
    return np.array([e.score for e in eps], np.float64)


def _recovered_interval(intact: np.ndarray, damaged: np.ndarray, adapted: np.ndarray) -> dict[str, float]:
    """95 % bootstrap interval of the recovered fraction over the paired episodes (:func:`~egoframe.stats.ratio_interval`)."""
    if len(intact) < 2 or not (len(damaged) == len(adapted) == len(intact)):
        return {"adaptation.recovered_fraction_lo": float("nan"), "adaptation.recovered_fraction_hi": float("nan")}
    _, lo, hi = ratio_interval(adapted, damaged, intact)
    return {"adaptation.recovered_fraction_lo": lo, "adaptation.recovered_fraction_hi": hi}


def _alarms_per_hour(calib: Calibration, episodes, control_dt: float) -> float:
    steps = sum(len(e.errors) for e in episodes)
    if not steps or not np.isfinite(control_dt):
        return float("nan")
    return sum(len(online_alarms(calib, e.errors)) for e in episodes) / (steps * control_dt / 3600.0)


def metric_keys(o: Outcome, now: float) -> dict[str, Any]:
    """The flat ``adaptation.*`` keys (docs/adaptation.md, "Main keys"); ``now``: perf_counter at the end."""
    cfg, calib, t = o.cfg, o.calib, o.times
    stats_ok, alarms_ok = alarms(calib, o.ok_m)
    _, alarms_dmg = alarms(calib, o.dmg_m)
    _, alarms_post = alarms(calib, o.post_m)
    delays = [a + 1 for a in alarms_dmg if a is not None]
    si, sd, sa = _scores(o.ok), _scores(o.dmg), _scores(o.post)
    gap = si[0] - sd[0]
    ok, dmg, post, dmg_m, ok_m = o.ok, o.dmg, o.post, o.dmg_m, o.ok_m
    metrics: dict[str, Any] = {
        "adaptation.task": o.task,
        "adaptation.model": cfg.model,
        "adaptation.damage": json.dumps(cfg.damage, sort_keys=True),
        "adaptation.labels": cfg.fine_tune.labels,
        "adaptation.finetune": cfg.fine_tune.mode,
        "adaptation.episodes": cfg.episodes,
        "adaptation.steps": cfg.steps,
        "adaptation.score.intact": si[0],
        "adaptation.score.intact_std": si[1],
        "adaptation.score.damaged": sd[0],
        "adaptation.score.damaged_std": sd[1],
        "adaptation.score.adapted": sa[0],
        "adaptation.score.adapted_std": sa[1],
        "adaptation.score.calibration": _scores(o.cal)[0],
        "adaptation.recovered_fraction": float((sa[0] - sd[0]) / gap) if abs(gap) > 1e-12 else float("nan"),
        "adaptation.detection_delay_steps": float(np.mean(delays)) if delays else float("nan"),
        "adaptation.detection_delay_steps_max": float(np.max(delays)) if delays else float("nan"),
        "adaptation.detection_delay_seconds": float(np.mean(delays)) * o.control_dt if delays else float("nan"),
        # every alarm the online detector (restarting after each) raises on the intact monitored episodes, per hour walked
        "adaptation.false_alarms_per_hour": _alarms_per_hour(calib, o.ok_m, o.control_dt),
        "adaptation.monitor": cfg.detect.monitor,
        "adaptation.detected_fraction": float(len(delays) / max(len(dmg_m), 1)),
        # a monitored damaged episode that ended in a fall before any alarm (the fall itself is sensed)
        "adaptation.fell_before_alarm_fraction": float(np.mean([e.fell and a is None for e, a in zip(dmg_m, alarms_dmg, strict=True)])) if dmg_m else float("nan"),
        "adaptation.fell_before_alarm_steps_median": _median_steps([e for e, a in zip(dmg_m, alarms_dmg, strict=True) if e.fell and a is None]),
        "adaptation.falls.monitor_intact": int(sum(e.fell for e in ok_m)),
        "adaptation.false_alarm_rate": float(np.mean([a is not None for a in alarms_ok])),
        "adaptation.false_alarm_step_rate": _step_rate(stats_ok, calib.threshold),
        "adaptation.alarm_rate_after_adaptation": float(np.mean([a is not None for a in alarms_post])),
        "adaptation.threshold": calib.threshold,
        "adaptation.detect_window": calib.window,
        "adaptation.statistic": calib.kind,
        "adaptation.cusum_drift": calib.drift,
        "adaptation.calibration_steps": calib.steps,
        "adaptation.data_steps": int(o.data_steps),
        "adaptation.data_episodes": int(o.data_episodes),
        "adaptation.heldout_steps": int(o.heldout_steps),
        "adaptation.wall_time_s": float(t["tuned"] - t["adapt"]),
        # robot time: simulated seconds walked on the damaged robot to adapt (the new gait's rollouts and the new data)
        "adaptation.robot_time_s": float(((o.regait_info or {}).get("steps_walked", 0) + o.data_steps) * o.control_dt),
        "adaptation.trials": int((o.regait_info or {}).get("rollouts", 0)),
        "adaptation.regait_time_s": float(t["regait"] - t["adapt"]),
        "adaptation.collect_time_s": float(t["collected"] - t["regait"]),
        "adaptation.label_time_s": float(t["labelled"] - t["collected"]),
        "adaptation.finetune_time_s": float(t["tuned"] - t["labelled"]),
        "adaptation.finetune_method": o.fine_tune.get("method", ""),
        "adaptation.falls.intact": int(sum(e.fell for e in ok)),
        "adaptation.falls.damaged": int(sum(e.fell for e in dmg)),
        "adaptation.falls.adapted": int(sum(e.fell for e in post)),
        "adaptation.y.intact": float(np.mean([e.y for e in ok])),
        "adaptation.y.damaged": float(np.mean([e.y for e in dmg])),
        "adaptation.y.adapted": float(np.mean([e.y for e in post])),
    }
    metrics.update(compare_scores("adapted", "damaged", _per_episode(post), _per_episode(dmg)).to_flat("adaptation.compare.adapted_vs_damaged"))
    metrics.update(_recovered_interval(_per_episode(ok), _per_episode(dmg), _per_episode(post)))
    metrics["adaptation.regait"] = o.regait_info is not None
    if o.regait_info is not None:
        for k in REGAIT_KEYS:
            metrics[f"adaptation.regait.{k}"] = o.regait_info[k]
        metrics["adaptation.score.regait_only"], metrics["adaptation.score.regait_only_std"] = _scores(o.regait_only)
        metrics["adaptation.falls.regait_only"] = int(sum(e.fell for e in o.regait_only))
        metrics["adaptation.y.regait_only"] = float(np.mean([e.y for e in o.regait_only]))
        # what each half of the adaptation adds, paired over the same seeds: the new gait, then the fine-tuned model
        only = _per_episode(o.regait_only)
        metrics.update(compare_scores("regait_only", "damaged", only, _per_episode(dmg)).to_flat("adaptation.compare.regait_only_vs_damaged"))
        metrics.update(compare_scores("adapted", "regait_only", _per_episode(post), only).to_flat("adaptation.compare.adapted_vs_regait_only"))
    if o.heldout_steps:
        for n, b, a in zip(MOTION_NAMES, rmse_per_output(o.y_held, o.pred_before), rmse_per_output(o.y_held, o.pred_after), strict=True):
            metrics[f"adaptation.prediction_rmse_before.{n}"] = float(b)
            metrics[f"adaptation.prediction_rmse_after.{n}"] = float(a)
    for k, v in o.odometry_intact.items():
        if k.startswith("r2."):
            metrics[f"adaptation.odometry_r2_intact.{k[3:]}"] = float(v)
    for k, v in o.odometry_damaged.items():
        metrics[f"adaptation.odometry_r2_damaged.{k[3:]}"] = float(v)
    # model-vs-truth error during control (privileged, evaluation only)
    for label, eps in (("intact", ok), ("damaged", dmg), ("adapted", post)):
        P = np.concatenate([e.predictions for e in eps]) if eps else np.zeros((0, 6))
        Y = np.concatenate([e.truth for e in eps]) if eps else np.zeros((0, 6))
        if len(P):
            metrics[f"adaptation.control_rmse_{label}.dy"] = float(rmse_per_output(Y, P)[1])
    metrics["adaptation.stage_time_s"] = float(now - t["stage"])
    return metrics


def write(out: Path, o: Outcome, metrics: dict[str, Any], scn) -> None:
    """Every file of the stage but the adapted model: calibration.json, finetune.json, adapted_gait.json (with
    a new gait), adapt.json, episodes.npz, discrepancy.png and adapt.md."""
    out = Path(out)
    (out / "calibration.json").write_text(json.dumps(o.calib.to_json(), indent=1))
    (out / "finetune.json").write_text(json.dumps(o.fine_tune, indent=1, default=float))
    if o.regait_info is not None:
        gait_doc = {"plugin": scn.gait.plugin, "params": o.regait_info["params"], "regait": o.regait_info,
                    "privileged": "only with regait.fitness: privileged does the optimisation read the simulator's truth"}
        (out / "adapted_gait.json").write_text(json.dumps(gait_doc, indent=1))
    (out / "adapt.json").write_text(json.dumps(metrics, indent=1, sort_keys=True, default=_nan_json))
    arrays = {}
    groups = [("calibration", o.cal), ("intact", o.ok), ("damaged", o.dmg), ("adapted", o.post)]
    if o.regait_only is not None:
        groups.append(("regait_only", o.regait_only))
    if o.open_loop:  # the monitored (open-loop) episodes that detection was measured on
        groups += [("monitor_intact", o.ok_m), ("monitor_damaged", o.dmg_m), ("monitor_adapted", o.post_m)]
    for label, eps in groups:
        for k, e in enumerate(eps):
            for field in ("predictions", "odometry", "truth"):
                arrays[f"{label}/{k}/{field}"] = getattr(e, field)
    np.savez_compressed(out / "episodes.npz", **arrays)
    stats = [alarms(o.calib, eps)[0] for eps in (o.ok_m, o.dmg_m, o.post_m)]
    plot(out / "discrepancy.png", *stats, o.calib.threshold, title=f"{o.cfg.model}, damage {metrics['adaptation.damage']}")
    (out / "adapt.md").write_text(markdown(metrics, o, scn))


def plot(path: Path, ok, dmg, post, thr, title: str) -> None:
    """The discrepancy statistic over the steps of every monitored episode (intact, damaged, adapted) and the threshold."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    any_data = False
    for group, colour, label in ((ok, "tab:blue", "intact"), (dmg, "tab:red", "damaged"), (post, "tab:green", "damaged, adapted model")):
        for i, s in enumerate(group):
            s = np.asarray(s, np.float64)
            if not np.isfinite(s).any():
                continue
            any_data = True
            t = np.arange(1, len(s) + 1)
            ax.plot(t, np.maximum(s, 1e-3), color=colour, lw=1.0, alpha=0.75, label=label if i == 0 else None)
    if math.isfinite(thr):
        ax.axhline(thr, color="k", ls="--", lw=1.2, label=f"threshold {thr:.1f}")
    if any_data:
        ax.set_yscale("log")
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, "no episode lasted a full detection window", ha="center", va="center", transform=ax.transAxes)
    ax.set_xlabel("control step (damage present from step 1)")
    ax.set_ylabel("discrepancy statistic")
    ax.set_title(title)
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _f(v, digits=2) -> str:
    return "nan" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.{digits}f}"


def _statistic_words(calib) -> str:
    if calib.kind == "cusum":
        return f"`cusum` statistic (CUSUM of the per-step squared standardised error, reference {_f(calib.cusum_k)} = {calib.drift:g} × the intact mean)"
    return f"`{calib.kind}` statistic over a {calib.window}-step window"


def _regait_lines(r) -> list[str]:
    return [
        f"New gait: {r['generations']} generations of hill climbing on the damaged robot ({r['evaluations']} rollouts of {r['steps']} steps, "
        f"action noise σ {r['sigma']}, {r['seconds']:.0f} s), fitness `{r['fitness']}`"
        + (" (the robot's own odometry; nothing privileged)" if r["fitness"] == "odometry" else " (the simulator's truth: an upper bound)")
        + f". Fitness {_f(r[r['fitness'] + '_before'], 1)} → {_f(r[r['fitness'] + '_after'], 1)}; true forward motion in those rollouts "
        f"{_f(r['forward_mm_per_step_before'], 1)} → {_f(r['forward_mm_per_step_after'], 1)} mm/step "
        f"(falls {r['falls_before']} → {r['falls_after']}); rank correlation of the odometry fitness with the true one over all "
        f"candidates {_f(r['fitness_rank_correlation'])}. The adaptation data below is collected with the new gait.",
        "",
    ]


def markdown(m: dict[str, Any], o: Outcome, scn) -> str:
    """The report section ``adapt.md`` (``m``: :func:`metric_keys`)."""
    cfg, calib, ft, regait_info = o.cfg, o.calib, o.fine_tune, o.regait_info
    odo_test, odo_damaged = o.odometry_intact, o.odometry_damaged
    alarms_ok = alarms(calib, o.ok_m)[1]
    alarms_dmg = alarms(calib, o.dmg_m)[1]
    lines = [
        f"Damage `{m['adaptation.damage']}` on simulator `{scn.simulator.plugin}`, present from step 0; task `{m['adaptation.task']}`, "
        f"monitored model `{cfg.model}`, {cfg.episodes} episodes × {cfg.steps} steps per condition on the same seeds.",
        "",
        "| condition | score (mean ± std) | forward y (m) | falls |",
        "|---|---|---|---|",
    ]
    rows = [("intact", "intact"), ("damaged", "damaged, before adaptation")]
    if regait_info is not None:
        rows += [("regait_only", "damaged, new gait, original model"), ("adapted", "damaged, new gait, adapted model")]
    else:
        rows += [("adapted", "damaged, adapted model")]
    for k, name in rows:
        lines.append(f"| {name} | {_f(m[f'adaptation.score.{k}'])} ± {_f(m[f'adaptation.score.{k}_std'])} | "
                     f"{_f(m[f'adaptation.y.{k}'], 3)} | {m[f'adaptation.falls.{k}']} |")
    lines += [
        "",
        f"Recovered fraction of the gap (adapted − damaged)/(intact − damaged): **{_f(m['adaptation.recovered_fraction'])}** "
        f"[{_f(m['adaptation.recovered_fraction_lo'])}, {_f(m['adaptation.recovered_fraction_hi'])}] (95 % bootstrap over the paired episodes).",
        "",
        "| A − B (paired over the same seeds) | score difference [95 % interval] | verdict |",
        "|---|---|---|",
        *[f"| {a} − {b} | {span(c['diff'], c['lo'], c['hi'], '{:.2f}')} | {c['verdict']} |"
          for a, b in (("adapted", "damaged"), ("regait_only", "damaged"), ("adapted", "regait_only"))
          if (c := comparison(m, "adaptation.compare", a, b)) is not None],
        "",
        f"Detection (monitored under {'the open-loop gait' if o.open_loop else 'the MPC'}; "
        f"scores above from MPC episodes on the same seeds): {_statistic_words(calib)}, threshold {_f(calib.threshold)} "
        f"(quantile {calib.quantile} of {calib.steps} intact calibration steps = {_f(calib.quantile_value)}, × margin {calib.margin}"
        f"{'; raised to the floor κ' if calib.kind == 'cusum' and calib.threshold > calib.quantile_value * calib.margin else ''}). "
        f"Damaged episodes detected: {_f(m['adaptation.detected_fraction'])} "
        f"(first alarm after {', '.join('—' if a is None else str(a + 1) for a in alarms_dmg)} steps; "
        f"mean {_f(m['adaptation.detection_delay_steps'], 1)}). "
        f"False alarms on the intact robot: {sum(a is not None for a in alarms_ok)} of {len(alarms_ok)} episodes "
        f"(step rate {_f(m['adaptation.false_alarm_step_rate'], 3)}). "
        f"Alarms with the adapted model: {_f(m['adaptation.alarm_rate_after_adaptation'])} of the episodes."
        + (f" {_f(m['adaptation.fell_before_alarm_fraction'])} of the damaged monitored episodes ended in a fall before any alarm "
           f"(median after {_f(m['adaptation.fell_before_alarm_steps_median'], 0)} steps; the fall itself is sensed; "
           f"intact monitored episodes that fell: {m['adaptation.falls.monitor_intact']})."
           if m["adaptation.fell_before_alarm_fraction"] > 0 else ""),
        "",
        "Odometry (ridge on frame-shift + IMU features) R² on the intact test split: "
        + ", ".join(f"{n} {_f(odo_test.get('r2.' + n), 2)}" for n in MOTION_NAMES)
        + "; on the damaged adaptation data: "
        + ", ".join(f"{n} {_f(odo_damaged.get('r2.' + n), 2)}" for n in MOTION_NAMES) + ".",
        "",
        *(_regait_lines(regait_info) if regait_info is not None else []),
        f"Robot time spent adapting (simulated seconds walked on the damaged robot): {_f(m['adaptation.robot_time_s'] / 60, 1)} min "
        f"({m['adaptation.trials']} rollouts of candidate gaits and {m['adaptation.data_steps']} steps of new data).",
        "",
        f"Adaptation: {m['adaptation.data_episodes']} episodes, {m['adaptation.data_steps']} steps of the noisy gait on the damaged robot, "
        f"labels `{cfg.fine_tune.labels}`, fine-tuning `{cfg.fine_tune.mode}` ({ft.get('method', '')}, {ft.get('epochs', '?')} epochs, "
        f"stopped by {ft.get('stopped_by', '?')}); time {_f(m['adaptation.wall_time_s'], 1)} s "
        f"({'new gait ' + _f(m['adaptation.regait_time_s'], 1) + ', ' if m['adaptation.regait'] else ''}collect {_f(m['adaptation.collect_time_s'], 1)}, label {_f(m['adaptation.label_time_s'], 1)}, fine-tune {_f(m['adaptation.finetune_time_s'], 1)}).",
        "",
    ]
    if not math.isfinite(calib.threshold):
        lines += [f"**Detection disabled:** no intact calibration episode lasted {calib.window} steps (the robot fell), "
                  "so there was no statistic to calibrate a threshold on.", ""]
    if "adaptation.prediction_rmse_before.dy" in m:
        lines += ["Prediction RMSE on held-out damaged data (true labels):", "", "| output | before | after |", "|---|---|---|"]
        for n in MOTION_NAMES:
            lines.append(f"| {n} | {m[f'adaptation.prediction_rmse_before.{n}']:.4f} | {m[f'adaptation.prediction_rmse_after.{n}']:.4f} |")
        lines.append("")
    lines.append("![discrepancy statistic](plots/adapt_discrepancy.png)")
    return "\n".join(lines) + "\n"


__all__ = ["Outcome", "markdown", "metric_keys", "plot", "write"]
