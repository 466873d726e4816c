"""Online damage detection and the protective reflex, measured on confirmation seeds.

    python experiments/online_damage.py --run runs/forward_grass/<run> --out /tmp/online \\
        scenarios/damage_shank50_forward.yaml scenarios/damage_shank35_forward.yaml \\
        scenarios/damage_frozen_joint_forward.yaml scenarios/damage_weak_motor_forward.yaml
    python experiments/online_damage.py --table docs/data/adaptation/online_damage.json --doc docs/adaptation.md

Everything the robot decides on is sensed: the monitored model's prediction of each executed
action, the odometry estimate of the motion then observed (frames + IMU, or frames alone) and the
IMU for the reflex. The true pose only scores episodes and marks falls.

1. **Odometry**: the adapt stage's ridge (egoframe.odometry) on ``--odometry-rows`` rows of the intact
   dataset, once from frames and IMU and once from the frames alone (the paper's detector input),
   the same rows for both; their test R² is reported.
2. **Tuning** (tuning seed space): ``--cal-episodes`` intact episodes of ``--cal-steps`` steps
   under the monitoring controller (the scenario's ``stages.adapt.detect.monitor``: the open-loop
   gait, whose every action the model predicts, or the MPC). They calibrate the detector — the
   scenario's ``stages.adapt.detect`` statistic, quantile and margin, one calibration per odometry —
   and the reflex (``--lead``, ``--reflex-margin`` on the largest intact precursor). Nothing below
   changes a setting.
3. **Intact hours** (confirmation seeds): ``--hour-episodes`` episodes of ``--hour-steps`` steps on the
   intact robot, the detector running online (egoframe.odometry.OnlineDetector: an alarm restarts
   it, so every alarm of a long run is counted) → false alarms per hour of intact walking, and the
   steps at which the reflex's precursor crossed its threshold (each would have stopped the robot)
   → false trips per hour.
4. **Per damage** (confirmation seeds, ``--episodes`` episodes of the scenario's
   ``stages.adapt.steps``, the damage present from step 0): detection rate and delay (steps executed
   at the first alarm, and simulated seconds), falls, falls before the first alarm; the same seeds
   again with the reflex → falls with the reflex, its trip step, the distance walked; the intact robot
   on the same seeds with the reflex → false trips in short episodes.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np


def episodes(world, ctrl, gait, seeds, steps, task, texture, bar=None):
    """Run ``ctrl`` for each seed; per episode its result, the monitor's records and the reflex's."""
    from egoframe.control import run_control_episode

    out = []
    for seed in seeds:
        res = run_control_episode(world.sim, world.schedule, ctrl, gait, seed=int(seed), steps=int(steps), task=task, texture=texture)
        mon = getattr(ctrl, "inner", ctrl) if hasattr(ctrl, "calibration") else ctrl
        n = len(mon.odometry)
        out.append({
            "seed": int(seed), "steps": int(res.steps), "fell": bool(res.fell or res.unstable), "y": float(res.y),
            "yaw": float(res.yaw), "score": float(res.score),
            "predictions": np.asarray(mon.predictions[:n], np.float64).reshape(-1, 6),
            "features": np.stack(mon.features) if n else np.zeros((0, 0)), "imu": list(mon.imu),
            "alarms": list(mon.detector.alarms) if mon.detector is not None else [],
            "tripped_at": getattr(ctrl, "tripped_at", None),
        })
        if bar is not None:
            bar.update(1)
    return out


class StanceFrom:
    """The open-loop gait until step ``at``, the neutral stance from there: a reflex that trips at
    ``at`` whatever it senses (the best any precursor could do when it trips then)."""

    name, horizon = "stance_from", 1
    estimate = (float("nan"),) * 3
    last_plan_seconds = float("nan")

    def __init__(self, at: int):
        self.at = int(at)

    def start_episode(self):
        pass

    def observe(self, obs, action):
        pass

    def act(self, t, nominal, rng):
        return np.zeros(np.shape(nominal)[-1]) if t >= self.at else np.clip(np.asarray(nominal, np.float64)[0], -1, 1)


def replay(calib, errors):
    """The online detector fed one episode's recorded errors: its alarms (steps executed)."""
    from egoframe.odometry import OnlineDetector

    det = OnlineDetector(calib)
    for e in errors:
        det.update(e)
    return det.alarms


def bootstrap_mean(x, n_boot=4000, seed=0):
    x = np.asarray(x, np.float64)
    if not len(x):
        return [float("nan")] * 3
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, len(x), (n_boot, len(x)))].mean(axis=1)
    return [float(x.mean()), float(np.quantile(means, 0.025)), float(np.quantile(means, 0.975))]


def render(doc) -> str:
    """The docs block (markdown) from the results file."""
    m = doc["settings"]
    dt = m["control_dt"]
    lines = [
        f"Generated by `python experiments/online_damage.py --table {doc['path']} --doc docs/adaptation.md` (run `{doc['run']}`, "
        f"{doc['wall_seconds'] / 60:.0f} min wall on the 2-core machine). Monitoring under `{m['monitor']}`, model `{m['model']}`, "
        f"statistic `{m['statistic']}` (margin {m['margin']}); reflex lead {m['lead']} s, margin {m['reflex_margin']}. "
        f"Calibrated on {m['cal_episodes']} tuning episodes × {m['cal_steps']} steps; everything below on confirmation seeds.",
        "",
        "| odometry | test R² dx / dy / dyaw | threshold | intact walking | false alarms | per hour |",
        "|---|---|---|---|---|---|",
    ]
    for name, o in doc["odometry"].items():
        r2 = o["test"]
        h = doc["intact_hours"]
        lines.append(f"| {name} | {r2['r2.dx']:.2f} / {r2['r2.dy']:.2f} / {r2['r2.dyaw']:.2f} | {o['threshold']:.1f} | "
                     f"{h['hours']:.2f} h ({h['episodes']} × {h['steps']} steps, {h['falls']} falls) | {h['alarms'][name]} | "
                     f"{h['alarms'][name] / h['hours']:.2f} |")
    h = doc["intact_hours"]
    lines += ["", f"Reflex on the intact hours: its precursor crossed the threshold {h['trips']} times ({h['trips'] / h['hours']:.2f} "
              "per hour; each would have stopped the robot); "
              f"threshold {doc['reflex']['threshold'] * 180 / np.pi:.1f}° (largest intact precursor "
              f"{doc['reflex']['quantile_value'] * 180 / np.pi:.1f}°); the first {len(doc['reflex']['early'])} steps of an episode: "
              + ", ".join(f"{v * 180 / np.pi:.1f}°" for v in doc["reflex"]["early"]) + ".", "",
              f"Per damage ({m['episodes']} episodes of {m['steps']} steps = {m['steps'] * dt:.1f} s, damage from step 0); delay: "
              "steps executed at the first alarm, median [min, max] over the detected episodes; falls / episodes; "
              "y: mean metres forward [95 % bootstrap interval over episodes].", "",
              "| damage | odometry | detected | delay (steps) | delay (s) | falls | falls before the alarm |",
              "|---|---|---|---|---|---|---|"]
    for dmg, d in doc["damages"].items():
        for name, r in d["detection"].items():
            dl = r["delays"]
            delay = f"{np.median(dl):.0f} [{min(dl)}, {max(dl)}]" if dl else "—"
            delay_s = f"{np.median(dl) * dt:.2f}" if dl else "—"
            lines.append(f"| {dmg} | {name} | {r['detected']} / {r['episodes']} | {delay} | {delay_s} | {d['falls']} / {r['episodes']} | "
                         f"{r['fell_before_alarm']} |")
    lines += ["", "| robot | falls without the reflex | falls with it | trips | trip step, median [min, max] | y without (m) | y with (m) |",
              "|---|---|---|---|---|---|---|"]
    for dmg, d in [("intact", doc["intact_short"])] + list(doc["damages"].items()):
        r = d["reflex"]
        ts = r["trip_steps"]
        trip = f"{np.median(ts):.0f} [{min(ts)}, {max(ts)}]" if ts else "—"
        lines.append(f"| {dmg} | {d['falls']} / {r['episodes']} | {r['falls']} / {r['episodes']} | {len(ts)} | {trip} | "
                     f"{d['y'][0]:+.2f} [{d['y'][1]:+.2f}, {d['y'][2]:+.2f}] | {r['y'][0]:+.2f} [{r['y'][1]:+.2f}, {r['y'][2]:+.2f}] |")
    ats = list(doc["intact_short"].get("stance_from", {}))
    if ats:
        lines += ["", "The reflex's window: falls / episodes when the neutral stance starts at a fixed step whatever the robot senses "
                  "(the same seeds; the open-loop gait before it, the controller the rows above walk under with `detect.monitor: "
                  "open_loop`; the best a precursor that trips at that step could do):", "",
                  "| robot | " + " | ".join(f"stance from step {a}" for a in ats) + " |", "|---|" + "---|" * len(ats)]
        for dmg, d in [("intact", doc["intact_short"])] + list(doc["damages"].items()):
            lines.append(f"| {dmg} | " + " | ".join(f"{d['stance_from'][a]} / {m['episodes']}" for a in ats) + " |")
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scenarios", nargs="*", type=Path, help="damage scenarios (stages.adapt.damage); the first sets the intact world")
    ap.add_argument("--run", type=Path, help="the intact run folder (its gait/, collect/ and train/ stages)")
    ap.add_argument("--out", type=Path, help="output folder (odometry models, online_damage.json, online_damage.md)")
    ap.add_argument("--table", type=Path, help="only print the docs block of an online_damage.json")
    ap.add_argument("--doc", type=Path, help="with --table: write the block between <!-- online:begin --> and <!-- online:end --> of this file")
    ap.add_argument("--odometry-rows", type=int, default=8000)
    ap.add_argument("--cal-episodes", type=int, default=20)
    ap.add_argument("--cal-steps", type=int, default=300)
    ap.add_argument("--hour-episodes", type=int, default=60)
    ap.add_argument("--hour-steps", type=int, default=600)
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--lead", type=float, default=0.1, help="the reflex's extrapolation of the tilt, s")
    ap.add_argument("--reflex-margin", type=float, default=1.2, help="reflex threshold = largest intact precursor × this")
    ap.add_argument("--reflex-early", type=int, default=4, help="first steps of an episode with thresholds of their own")
    ap.add_argument("--stance-from", default="0,1,2,3", help="steps at which a forced stance starts (the reflex's window)")
    args = ap.parse_args()
    if args.table is not None:
        doc = json.loads(args.table.read_text())
        doc["path"] = str(args.table)
        if args.doc is not None:
            sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
            from experiments.study_tables import replace_block

            replace_block(args.doc, "online", render(doc))
            print(f"wrote the online block of {args.doc}")
        else:
            sys.stdout.write(render(doc))
        return 0
    if not args.scenarios or args.run is None or args.out is None:
        ap.error("give damage scenarios, --run and --out (or --table)")

    from egoframe.control import MPCController, run_control_episode
    from egoframe.control_setup import task_names, terrain_label
    from egoframe.dataset import Split
    from egoframe.odometry import Calibration, Odometry, OnlineDetector
    from egoframe.progress import progress_bar
    from egoframe.registry import default_registry
    from egoframe.scenario import damaged_simulator, load_scenario
    from egoframe.seeding import derive_seed, stage_seed
    from egoframe.stage_artifacts import load_gait, load_model, load_split
    from egoframe.stages.adapt.monitor import GaitPlanner, MonitoredController
    from egoframe.stages.adapt.odometry import cap_rows, fit, fit_frames_only
    from egoframe.stages.adapt.reflex import ReflexCalibration, ReflexController
    from egoframe.world import WorldSpec

    for what, path in (("--run", args.run / "gait"), ("--run", args.run / "collect" / "split.npz"), ("--run", args.run / "train")):
        if not path.exists():
            raise SystemExit(f"{what}: {path} does not exist (the intact run needs its gait, collect and train stages)")
    t_start = time.perf_counter()
    reg = default_registry()
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    scn0 = load_scenario(args.scenarios[0], registry=reg)
    acfg = scn0.stages.adapt
    task_name, task_spec = task_names(scn0)[0]
    task = task_spec.build(reg)
    gait = load_gait(args.run / "gait", reg, scn0.gait, task=task_name)
    model = load_model(reg, scn0, args.run / "train", acfg.model)
    tuning = stage_seed(scn0.seed, "adapt", space="tuning")
    confirm = stage_seed(scn0.seed, "adapt", space="confirmation")
    terrain = terrain_label(scn0)

    # 1. the two odometries (the same rows)
    odo_file, frames_file = out / "odometry.npz", out / "odometry_frames.npz"
    if odo_file.exists() and frames_file.exists():
        odo, odo_f = Odometry.load(odo_file), Odometry.load(frames_file)
    else:
        ds, split = load_split(args.run / "collect")
        capped = Split(cap_rows(split.train, args.odometry_rows), cap_rows(split.val, max(args.odometry_rows // 6, 1)),
                             cap_rows(split.test, max(args.odometry_rows // 4, 1)))
        odo = fit(ds, capped)
        odo_f = fit_frames_only(ds, capped, max_train=args.odometry_rows)
        odo.save(odo_file)
        odo_f.save(frames_file)
    odometries = {"frames + IMU": odo, "frames only": odo_f}

    intact_ws = WorldSpec.from_scenario(scn0, reg)
    intact = intact_ws.build()
    tseed = derive_seed(scn0.seed, "adapt", "control-texture", terrain) % (2**31) if terrain else 0
    texture = intact.texture_image(terrain, tseed) if terrain else None
    dt = float(intact.sim.sensor_timing()["control_dt"])
    det = acfg.detect

    def monitor(detector=None):
        planner = GaitPlanner() if det.monitor == "open_loop" else scn0.planner.build(reg)
        return MonitoredController(MPCController(model, planner, task, name="monitor", stop_on_arrival=False), odo, detector)

    n_window = len([v for v in args.stance_from.split(",") if v.strip()])
    total = args.cal_episodes + args.hour_episodes + (2 + n_window) * args.episodes * (1 + len(args.scenarios))
    bar = progress_bar(total, "online damage: episodes", unit="episode")

    # 2. tuning: calibrate detector (per odometry) and reflex
    cal = episodes(intact, monitor(), gait, [derive_seed(tuning, "online", "calibration", k) for k in range(args.cal_episodes)],
                   args.cal_steps, task, texture, bar)

    def errors_with(o, ep):
        """Prediction − odometry estimate, every step both exist (under the reflex the model stops predicting)."""
        n = min(len(ep["predictions"]), len(ep["features"]))
        return ep["predictions"][:n] - o.estimate_features(ep["features"][:n]) if n else np.zeros((0, 6))

    calibs = {name: Calibration.from_episodes([errors_with(o, e) for e in cal], window=det.window, quantile=det.calibration_quantile,
                                              margin=det.threshold_margin, kind=det.statistic, drift=det.cusum_drift)
              for name, o in odometries.items()}
    reflex = ReflexCalibration.from_imu([e["imu"] for e in cal], lead=args.lead, quantile=1.0, margin=args.reflex_margin,
                                        early_steps=args.reflex_early)
    print(f"calibration: thresholds {({k: round(c.threshold, 2) for k, c in calibs.items()})}; reflex {np.degrees(reflex.threshold):.1f}°",
          file=sys.stderr)

    # 3. intact hours
    hours = episodes(intact, monitor(OnlineDetector(calibs["frames + IMU"])), gait,
                     [derive_seed(confirm, "online", "intact-hour", k) for k in range(args.hour_episodes)], args.hour_steps, task, texture, bar)
    walked = sum(e["steps"] for e in hours)

    def trips(ep):
        above = np.array([reflex.signal(s) > reflex.threshold_at(k) for k, s in enumerate(ep["imu"])], bool)
        return int(np.sum(above[1:] & ~above[:-1]) + (above[0] if len(above) else 0))

    hour_doc = {"episodes": len(hours), "steps": args.hour_steps, "hours": walked * dt / 3600, "falls": sum(e["fell"] for e in hours),
                "alarms": {name: sum(len(replay(calibs[name], errors_with(o, e))) for e in hours) for name, o in odometries.items()},
                "online_alarms": sum(len(e["alarms"]) for e in hours), "trips": sum(trips(e) for e in hours)}
    assert hour_doc["online_alarms"] == hour_doc["alarms"]["frames + IMU"], "online and replayed detector disagree"

    # 4. per damage, and the intact robot on the same seeds
    seeds = [derive_seed(confirm, "online", "episode", k) for k in range(args.episodes)]
    stance_from = [int(v) for v in args.stance_from.split(",") if v.strip()]

    def condition(world):
        plain = episodes(world, monitor(), gait, seeds, acfg.steps, task, texture, bar)
        with_reflex = episodes(world, ReflexController(monitor(), reflex), gait, seeds, acfg.steps, task, texture, bar)
        detection = {}
        for name, o in odometries.items():
            firsts = [(replay(calibs[name], errors_with(o, e)) or [None])[0] for e in plain]
            detection[name] = {"episodes": len(plain), "detected": sum(a is not None for a in firsts),
                               "delays": [int(a) for a in firsts if a is not None],
                               "fell_before_alarm": sum(e["fell"] and (a is None or a >= e["steps"]) for e, a in zip(plain, firsts, strict=True))}
        window = {str(at): sum(bool(r.fell or r.unstable) for r in (
            run_control_episode(world.sim, world.schedule, StanceFrom(at), gait, seed=int(sd), steps=acfg.steps, task=task, texture=texture)
            for sd in seeds)) for at in stance_from}
        bar.update(len(stance_from) * len(seeds))
        return {"falls": sum(e["fell"] for e in plain), "y": bootstrap_mean([e["y"] for e in plain]), "detection": detection,
                "stance_from": window,
                "reflex": {"episodes": len(with_reflex), "falls": sum(e["fell"] for e in with_reflex),
                           "trip_steps": [int(e["tripped_at"]) for e in with_reflex if e["tripped_at"] is not None],
                           "y": bootstrap_mean([e["y"] for e in with_reflex])}}

    doc = {"run": str(args.run), "settings": {
        "monitor": det.monitor, "model": acfg.model, "statistic": det.statistic, "margin": det.threshold_margin, "lead": args.lead,
        "reflex_margin": args.reflex_margin, "reflex_early": args.reflex_early, "cal_episodes": args.cal_episodes, "cal_steps": args.cal_steps, "episodes": args.episodes,
        "steps": acfg.steps, "control_dt": dt},
        "odometry": {name: {"test": o.info.get("test", {}), "threshold": calibs[name].threshold} for name, o in odometries.items()},
        "reflex": {"threshold": reflex.threshold, "quantile_value": reflex.quantile_value, "mu": reflex.mu, "early": list(reflex.early)},
        "intact_hours": hour_doc, "intact_short": condition(intact), "damages": {}}
    for path in args.scenarios:
        scn = load_scenario(path, registry=reg)
        world = WorldSpec.from_scenario(scn, reg, simulator=damaged_simulator(scn, reg, scn.stages.adapt.damage)).build()
        try:
            doc["damages"][path.stem.removeprefix("damage_").removesuffix("_forward")] = condition(world)
        finally:
            world.close()
    bar.close()
    intact.close()
    doc["wall_seconds"] = time.perf_counter() - t_start
    (out / "online_damage.json").write_text(json.dumps(doc, indent=1))
    doc["path"] = str(out / "online_damage.json")
    (out / "online_damage.md").write_text(render(doc))
    sys.stdout.write(render(doc))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
