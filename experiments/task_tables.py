"""Tables of the terrain × task scenarios and the goto scenarios, from their run outputs.

    python experiments/task_tables.py --runs runs --run-id t18 > tables.md

Reads ``<runs>/<task>_<terrain>/<run-id>/`` for the four tasks (forward, backward, turn_left,
turn_right) and goto on the four terrains (the scenarios of ``scenarios/``; run each with
``egoframe run scenarios/<task>_<terrain>.yaml --out <runs> --run-id <run-id>``) and prints:

1. **What each task asks for**, per terrain and controller: the true motion along the task's
   direction (y metres for forward/backward, yaw radians for the turns; start heading frame, end
   of the episode) with its 95 % interval over episodes, and the falls (falls and unstable
   physics, as the control stage counts them);
2. **The goal of issue 18** per task and terrain: the best controller (highest mean score),
   whether it meets the goal (backward ≥ 1.5 m back, turns ≥ 1.8 rad the asked way, each with
   < 10 % falls; forward: the open-loop gait ≥ 0.14 m/s without noise), and the paired score
   difference of the best MPC controller against the task's own open-loop gait. "Best" is the
   highest mean episode score (the task's own eqs. 8–11), which is what the controllers compete on;
3. **goto**: per terrain, goal and controller, the success rate (final true distance ≤ the
   task's radius) with a 95 % interval, the median and range of the final distance, and the
   mean drift of the controller's own odometry at the end of the episode; and the best
   controller's success against every other MPC controller's, paired by episode;
4. the gaits (no noise, the gait stage's verification episodes).

Intervals: percentile bootstrap over the episodes (2000 resamples, :mod:`egoframe.stats`);
every controller of a scenario met the same episode seeds, so differences are paired.
Nothing here is written by hand: rerun the command on new runs to refresh a table.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from egoframe.stats import compare_scores, mean_interval

TERRAINS = ("rug", "grids", "color_dots", "grass")
TASKS = ("forward", "backward", "turn_left", "turn_right")
OPEN_LOOP = "open_loop"
#: task → (the metric it asks for, its sign: the asked direction, its unit, issue 18's threshold or None)
ASKED = {
    "forward": ("y", +1, "m", None),
    "backward": ("y", -1, "m", 1.5),
    "turn_left": ("yaw", +1, "rad", 1.8),
    "turn_right": ("yaw", -1, "rad", 1.8),
}
MAX_FALLS = 0.10  # "< 10 % falls"
GOTO_SUCCESS = 0.80  # "within 0.3 m in at least 80 % of episodes"
FORWARD_SPEED = 0.14  # m/s, the open-loop forward gait without noise


def _control(run: Path) -> dict:
    return json.loads((run / "control" / "control.json").read_text())


def _controllers(ctrl: dict, task: str) -> list[str]:
    names = [k[len(f"control.{task}."): -len(".scores")] for k in ctrl if k.startswith(f"control.{task}.") and k.endswith(".scores")]
    return sorted(names, key=lambda n: (n != OPEN_LOOP, n))


def _episodes(run: Path, ctrl: dict, task: str, name: str) -> dict[str, np.ndarray]:
    """Per-episode true x, y, yaw and fell (a fall or unstable physics) of one controller."""
    p = f"control.{task}.{name}"
    if f"{p}.y_episodes" not in ctrl:
        raise SystemExit(f"{run}/control/control.json has no per-episode motion ({p}.y_episodes): it was written by an older "
                         "egoframe; rerun the scenario with --force control")
    return {k: np.asarray(ctrl[f"{p}.{k}_episodes"], np.float64) for k in ("x", "y", "yaw", "fell")}


def _meets(e: dict[str, np.ndarray], metric: str, sign: float, threshold: float) -> bool:
    """Issue 18's goal for one controller: the mean motion the asked way at least ``threshold``
    with fewer than 10 % of the episodes falling."""
    return sign * float(np.mean(e[metric])) >= threshold and float(np.mean(e["fell"])) < MAX_FALLS


def _mean_score(ctrl: dict, task: str, name: str) -> float:
    v = float(np.mean(ctrl[f"control.{task}.{name}.scores"]))
    return v if np.isfinite(v) else -np.inf


def _ci(v: np.ndarray, fmt: str = "{:+.2f}") -> str:
    m, lo, hi = mean_interval(v)
    return f"{fmt.format(m)} [{fmt.format(lo)}, {fmt.format(hi)}]"


#: task → run id, where a task's runs have an id of their own (--task-run)
RUN_IDS: dict[str, str] = {}


def _run(runs: Path, scenario: str, run_id: str) -> Path | None:
    task = scenario.rsplit("_", 1)[0] if not scenario.endswith("color_dots") else scenario[: -len("_color_dots")]
    run = runs / scenario / RUN_IDS.get(task, run_id)
    return run if (run / "control" / "control.json").exists() else None


def asked_tables(runs: Path, run_id: str) -> tuple[list[str], list[str]]:
    motion, goals = [], []
    goals += ["| task | terrain | best controller (score) | asked motion of the best [95 % CI] | falls | goal met by the best; by any |"
              " best MPC − open loop, score [95 % CI] |", "|---|---|---|---|---|---|---|"]
    for task in TASKS:
        metric, sign, unit, threshold = ASKED[task]
        cells_of: dict[str, dict[str, str]] = {}
        for terrain in TERRAINS:
            run = _run(runs, f"{task}_{terrain}", run_id)
            if run is None:
                continue
            ctrl = _control(run)
            names = _controllers(ctrl, task)
            if not names:
                continue
            cells_of[terrain] = {}
            for n in names:
                e = _episodes(run, ctrl, task, n)
                cells_of[terrain][n] = f"{_ci(e[metric])} · {int(e['fell'].sum())}/{len(e['fell'])}"
            best = max(names, key=lambda n: _mean_score(ctrl, task, n))
            e = _episodes(run, ctrl, task, best)
            falls = float(np.mean(e["fell"]))
            if threshold is not None:
                met = sign * float(np.mean(e[metric])) >= threshold and falls < MAX_FALLS
                meeting = [n for n in names if _meets(_episodes(run, ctrl, task, n), metric, sign, threshold)]
                goal = (f"{'yes' if met else 'no'}; met by: {', '.join(meeting) or 'none'} "
                        f"(≥ {threshold} {unit} the asked way, < 10 % falls)")
            else:
                v = json.loads((run / "gait" / "gait.json").read_text())["verify"]
                speed = float(v["forward_speed_mps"])
                goal = f"{'yes' if speed >= FORWARD_SPEED else 'no'} (open loop {speed:.3f} m/s without noise, ≥ {FORWARD_SPEED})"
            mpc = [n for n in names if n != OPEN_LOOP]
            versus = "–"
            if mpc and OPEN_LOOP in names:
                best_mpc = max(mpc, key=lambda n: _mean_score(ctrl, task, n))
                c = compare_scores(best_mpc, OPEN_LOOP, ctrl[f"control.{task}.{best_mpc}.scores"], ctrl[f"control.{task}.{OPEN_LOOP}.scores"])
                versus = f"{best_mpc}: {c.diff:+.2f} [{c.lo:+.2f}, {c.hi:+.2f}] {c.verdict}"
            goals.append(f"| {task} | {terrain} | {best} | {_ci(e[metric])} {unit} | {int(e['fell'].sum())}/{len(e['fell'])} | {goal} | {versus} |")
        if cells_of:
            columns = sorted({n for c in cells_of.values() for n in c}, key=lambda n: (n != OPEN_LOOP, n))
            rows = [f"| {t} | " + " | ".join(c.get(n, "–") for n in columns) + " |" for t, c in cells_of.items()]
            motion += [f"**{task}**: the true {metric} ({unit}) at the end of the episode (start heading frame), "
                       "mean [95 % CI] · falls / episodes", "", "| terrain | " + " | ".join(columns) + " |",
                       "|---|" + "---|" * len(columns), *rows, ""]
    return motion, goals


def _goto_cells(runs: Path, run_id: str):
    """(terrain, the run's control.json, goal) of every goal of every goto run found."""
    for terrain in TERRAINS:
        run = _run(runs, f"goto_{terrain}", run_id)
        if run is None:
            continue
        ctrl = _control(run)
        for task in sorted({k.split(".")[1] for k in ctrl if k.endswith(".success_episodes")}):
            yield terrain, ctrl, task


def _best_goto(ctrl: dict, task: str, names: list[str]) -> str:
    """The controller of ``names`` that succeeds most often at ``task`` (ties: the higher mean score)."""
    return max(names, key=lambda n: (float(np.mean(ctrl[f"control.{task}.{n}.success_episodes"])), _mean_score(ctrl, task, n)))


def goto_table(runs: Path, run_id: str) -> list[str]:
    lines = ["| terrain | goal | controller | success [95 % CI] | final distance median (min–max), m | odometry drift at the end, m | "
             "heading error at the end, rad (mean abs) | steps planned on another goal's gait |",
             "|---|---|---|---|---|---|---|---|"]
    for terrain, ctrl, task in _goto_cells(runs, run_id):
        for n in _controllers(ctrl, task):
            p = f"control.{task}.{n}"
            succ = np.asarray(ctrl[f"{p}.success_episodes"], np.float64)
            dist = np.asarray(ctrl[f"{p}.final_distance_episodes"], np.float64)
            m, lo, hi = mean_interval(succ)
            drift, yaw_err = ctrl.get(f"{p}.drift_m_mean"), ctrl.get(f"{p}.drift_yaw_abs_mean")
            share = ctrl.get(f"{p}.alternative_gait_share")
            lines.append(f"| {terrain} | {task} | {n} | {m:.0%} [{lo:.0%}, {hi:.0%}] | {np.median(dist):.2f} ({dist.min():.2f}–{dist.max():.2f}) | "
                         f"{'–' if drift is None else f'{drift:.2f}'} | {'–' if yaw_err is None else f'{yaw_err:.2f}'} | "
                         f"{'–' if share is None else f'{share:.0%}'} |")
    return lines


def goto_goals(runs: Path, run_id: str) -> list[str]:
    """Issue 18's goto goal per terrain and goal: the controller with the highest success rate, and
    whether it succeeds in at least 80 % of the episodes."""
    lines = ["| terrain | goal | best controller (success) | success [95 % CI] | goal met (≥ 80 %) |", "|---|---|---|---|---|"]
    for terrain, ctrl, task in _goto_cells(runs, run_id):
        best = _best_goto(ctrl, task, _controllers(ctrl, task))
        m, lo, hi = mean_interval(np.asarray(ctrl[f"control.{task}.{best}.success_episodes"], np.float64))
        lines.append(f"| {terrain} | {task} | {best} | {m:.0%} [{lo:.0%}, {hi:.0%}] | {'yes' if m >= GOTO_SUCCESS else 'no'} |")
    return lines


def goto_pairs(runs: Path, run_id: str) -> list[str]:
    """Per terrain and goal, the best controller's success (as :func:`goto_goals` picks it) against
    every other MPC controller's, paired by episode: the difference with its 95 % interval and verdict."""
    lines = []
    for terrain, ctrl, task in _goto_cells(runs, run_id):
        names = [n for n in _controllers(ctrl, task) if n != OPEN_LOOP]
        if not lines:
            lines = ["| terrain | goal | best | " + " | ".join(f"best − {n}" for n in names) + " |", "|---|---|---|" + "---|" * len(names)]
        succ = {n: np.asarray(ctrl[f"control.{task}.{n}.success_episodes"], np.float64) for n in names}
        best = _best_goto(ctrl, task, names)
        cells = []
        for n in names:
            if n == best:
                cells.append("–")
                continue
            c = compare_scores(best, n, succ[best], succ[n])
            cells.append(f"{c.diff:+.0%} [{c.lo:+.0%}, {c.hi:+.0%}] {c.verdict}")
        lines.append(f"| {terrain} | {task} | {best} | " + " | ".join(cells) + " |")
    return lines


#: control settings shown per scenario (dotted path in the run's scenario.yaml → its default)
SETTINGS = {"stages.control.tilt_cost": 0.0, "stages.control.goal_heading": 0.0, "stages.control.heading": "model",
            "stages.control.plan_gaits": "task", "planner.sigma": None,
            "planner.action_cost": None, "stages.control.steps": None}


def settings_table(runs: Path, run_id: str) -> list[str]:
    """The control settings each task's scenarios ran with (from the grass run's scenario.yaml),
    and goto's settle_distance / stop_distance."""
    import yaml

    def get(doc, path):
        for part in path.split("."):
            doc = doc.get(part) if isinstance(doc, dict) else None
        return doc

    lines = ["| scenario | " + " | ".join(k.rsplit(".", 1)[1] for k in SETTINGS) + " | goto stop / settle distance, m |",
             "|---|" + "---|" * (len(SETTINGS) + 1)]
    for scen in [f"{t}_grass" for t in TASKS + ("goto",)]:
        run = _run(runs, scen, run_id)
        if run is None:
            continue
        if not (run / "scenario.yaml").exists():
            lines.append(f"| {scen} | " + " | ".join("?" for _ in SETTINGS) + " | (the run's scenario.yaml was not kept) |")
            continue
        doc = yaml.safe_load((run / "scenario.yaml").read_text())
        cells = []
        for k, default in SETTINGS.items():
            v = get(doc, k)
            cells.append(f"{default if v is None else v}")
        # a run's scenario.yaml is resolved: every task lists its whole config, defaults included
        stops = sorted({(t["stop_distance"], t["settle_distance"]) for t in doc.get("tasks") or [] if t.get("plugin") == "goto"})
        lines.append(f"| {scen} | " + " | ".join(cells) + f" | {'; '.join(f'{a} / {b}' for a, b in stops) or '–'} |")
    return lines


def gait_table(runs: Path, run_id: str, goto: bool = True) -> list[str]:
    lines = ["| scenario | gait | forward (m/s) | lateral (m) | yaw (rad) | falls |", "|---|---|---|---|---|---|"]
    for scen in [f"{t}_grass" for t in TASKS + (("goto",) if goto else ())]:
        run = _run(runs, scen, run_id)
        if run is None:
            continue
        for f in sorted((run / "gait").glob("gait*.json")):
            g = json.loads(f.read_text())
            v = g.get("verify") or {}
            if not v:
                continue
            lines.append(f"| {scen} | {g.get('name') or g.get('objective_task')} | {v['forward_speed_mps']:+.3f} | {v['lateral_m_mean']:+.2f} | "
                         f"{v['yaw_rad_mean']:+.2f} | {v['fall_rate']:.0%} |")
    return lines


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=Path, default=Path("runs"), help="runs root of the scenarios")
    ap.add_argument("--run-id", default="t18", help="run folder name inside each scenario's folder")
    ap.add_argument("--task-run", action="append", default=[], metavar="TASK=ID", help="another run id for one task's scenarios")
    ap.add_argument("--tasks", nargs="+", default=None, help="only these tasks (default: all, goto included)")
    args = ap.parse_args()
    for item in args.task_run:
        task, _, rid = item.partition("=")
        RUN_IDS[task] = rid
    global TASKS
    if args.tasks:
        TASKS = tuple(t for t in TASKS if t in args.tasks)
    cmd = " ".join(["python experiments/task_tables.py", "--runs", str(args.runs), "--run-id", args.run_id,
                    *(f"--task-run {t}" for t in args.task_run), *(["--tasks", *args.tasks] if args.tasks else [])])
    motion, goals = asked_tables(args.runs, args.run_id)
    if not motion:
        print(f"no control results under {args.runs}/<task>_<terrain>/{args.run_id}/ — run the scenarios first", file=sys.stderr)
        return 2
    out = [f"<!-- generated by `{cmd}` -->", "", "#### The goals, per task and terrain", "", *goals, "",
           "#### What each controller did", "", *motion]
    goto = goto_table(args.runs, args.run_id) if not args.tasks or "goto" in args.tasks else []
    if len(goto) > 2:
        out += ["#### goto: the goal per terrain and goal", "", *goto_goals(args.runs, args.run_id), "",
                "#### goto: the best controller's success against the other models', paired by episode [95 % CI]", "",
                *goto_pairs(args.runs, args.run_id), "",
                "#### goto: success within the radius, final distance, odometry drift", "", *goto, ""]
    out += ["#### The control settings of each task's scenarios (as run)", "", *settings_table(args.runs, args.run_id), ""]
    out += ["#### The task gaits (the gait stage's verification episodes: no noise, no randomization)", "", *gait_table(args.runs, args.run_id, goto=not args.tasks or "goto" in args.tasks), ""]
    print("\n".join(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
