"""Choose a control-stage setting on tuning seeds: each setting's episodes, as the control stage
runs them, on seeds the stage never reports.

    egoframe run scenarios/turn_left_grass.yaml --out runs --run-id t20 --until train
    python experiments/tune_control.py runs/turn_left_grass/t20 --out runs/tune/turn_left.json \\
        --grid stages.control.tilt_cost=0,1,2,4
    python experiments/tune_control.py --table runs/tune/turn_left.json

Each ``--grid KEY=V1,V2,…`` is a scenario override (``egoframe run --set`` syntax; ``tasks.*.KEY``
sets KEY on every task); their product is tried. The run folder gives the gait and the trained models (the train stage's; a setting that
would change them is refused, since it would need another run), its ``scenario.yaml`` the rest.
The episodes are the control stage's (:func:`egoframe.stages.control.build_controller`,
:func:`egoframe.control.run_control_episode`, the scenario's planner, world, randomization and
control terrain), but their seeds come from the **tuning** seed space
(:func:`egoframe.seeding.tuning_seeds`), disjoint from the confirmation seeds the control stage
reports on, and so does the terrain's texture seed. Every setting and controller meets the same
seeds.

The rule that chooses (``--table``), per task: among the settings under which **every** MPC
controller falls in fewer than ``--max-fall-rate`` of its episodes (which controller ends up best
on the confirmation seeds is not known in advance), the one whose best MPC controller has the
highest mean score. A goto task is judged on what its goal asks, success, and without the falls
filter (its goal counts a fall as a miss): the setting whose best controller succeeds most often,
then the mean success over the controllers, then the best score. The chosen setting's
figures are then measured by the scenario itself, on confirmation seeds.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from pathlib import Path

import numpy as np

#: what a grid may vary: settings the episodes below read (the planner, the tasks' configs and these
#: control-stage keys); anything else would need other models or gaits, or is fixed by this script
#: (episodes, steps, controllers and terrain are its own options)
CONTROL_KEYS = ("stages.control.tilt_cost", "stages.control.goal_heading", "stages.control.heading", "stages.control.plan_gaits", "stages.control.score_on",
                "stages.control.plan_precision", "planner.", "tasks.")


def _settings(grid: list[str]) -> list[list[str]]:
    axes = []
    for g in grid:
        key, eq, values = g.partition("=")
        if not eq or not values:
            raise SystemExit(f"--grid {g!r}: use KEY=V1,V2,… (e.g. stages.control.tilt_cost=0,1,2)")
        if not key.startswith(CONTROL_KEYS):
            raise SystemExit(f"--grid {key}: this script can vary only {', '.join(CONTROL_KEYS)} (planner.… and tasks.… any key): "
                             "others would need other models or gaits, or are the script's own options")
        axes.append([f"{key}={v}" for v in values.split(",")])
    return [list(c) for c in itertools.product(*axes)] if axes else [[]]


def _expand(setting: list[str], n_tasks: int) -> list[str]:
    """``tasks.*.KEY=V`` → the same override for every task of the scenario."""
    out = []
    for item in setting:
        if item.startswith("tasks.*."):
            out += [f"tasks.{i}.{item[len('tasks.*.'):]}" for i in range(n_tasks)]
        else:
            out.append(item)
    return out


def load_run(run_dir: Path):
    """(registry, scenario) of a run folder that has its gait and train stages; exits naming what is missing."""
    from egoframe.registry import default_registry
    from egoframe.scenario import load_scenario

    for part in ("scenario.yaml", "gait", "train"):
        if not (run_dir / part).exists():
            sys.exit(f"{run_dir / part} does not exist: run `egoframe run <scenario> --run-id <id> --until train` first")
    reg = default_registry()
    return reg, load_scenario(run_dir / "scenario.yaml", registry=reg)


def planning_model(reg, scn, run_dir: Path, key: str):
    """The run's trained model ``key``, in the arithmetic the control stage plans in (``plan_precision``)."""
    from egoframe.stage_artifacts import load_model

    model = load_model(reg, scn, run_dir / "train", key)
    if model.supports("plan_precision"):
        model.set_plan_precision(scn.stages.control.plan_precision)
    return model


def stage_controller(cname: str, model, reg, scn, task_name: str, task, folder: Path, library: dict, sim):
    """(the controller ``cname`` for ``task`` as the control stage builds it, under the scenario's control
    settings, the task's own gait of the run's gait folder)."""
    from egoframe.stage_artifacts import GAIT_FILE, gait_index
    from egoframe.stages.control import alternative_gaits, build_controller, control_dt

    planner = scn.planner.build(reg) if model is not None else None
    ctrl = build_controller(cname, model, planner, task, scn.stages.control, alternative_gaits(folder, library, task_name),
                            control_dt=control_dt(sim))
    return ctrl, library[gait_index(folder).get(task_name, GAIT_FILE)]


def goto_tasks(run_dir: Path, scn) -> list:
    """The (name, spec) of the scenario's goto tasks; exits when it has none."""
    from egoframe.control_setup import task_names

    tasks = [(n, s) for n, s in task_names(scn) if s.plugin == "goto"]
    if not tasks:
        sys.exit(f"{run_dir / 'scenario.yaml'} has no goto task")
    return tasks


def mpc_controllers(scn, names=None) -> list[str]:
    """``names``, or else MPC with every model the control stage plans with (``mpc+<key>``)."""
    from egoframe.control_setup import offline_only

    return list(names or [f"mpc+{k}" for k, spec in scn.models.items() if not offline_only(spec)])


def goto_diagnostic_main(doc: str, argv, run, table, *, min_episodes: int = 1, add_arguments=None) -> None:
    """The command line of the goto diagnostics (a run folder, ``--controllers``, ``--episodes``,
    ``--steps``, ``--out``, or ``--table`` of earlier outputs; ``add_arguments(parser)`` adds a
    script's own) and its dispatch to ``run(args)`` or ``table(paths)``."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0], formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=doc.split("\n\n", 1)[1])
    ap.add_argument("run", nargs="?", type=Path, help="a goto run folder with its gait and train stages (runs/<scenario>/<id>)")
    ap.add_argument("--controllers", nargs="+", default=None, help="MPC controllers (default: mpc+<every online model>)")
    if add_arguments is not None:
        add_arguments(ap)
    ap.add_argument("--episodes", type=int, default=10, help="tuning episodes per goal and controller (and mode)")
    ap.add_argument("--steps", type=int, default=None, help="steps per episode (default: the scenario's stages.control.steps)")
    ap.add_argument("--out", type=Path, help="where the JSON results go")
    ap.add_argument("--table", type=Path, nargs="+", help="print these results' table instead of running")
    args = ap.parse_args(argv)
    if args.table:
        table(args.table)
        return
    if args.run is None or args.out is None:
        ap.error("give a run folder and --out (or --table)")
    if args.episodes < min_episodes:
        ap.error(f"--episodes: at least {min_episodes}" + (" (an interval needs them)" if min_episodes > 1 else ""))
    run(args)


def write_results(path: Path, data: dict, **dumps) -> None:
    """``data`` as JSON at ``path`` (its folder made), written whole or not at all."""
    from egoframe.pipeline import write_atomic

    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, json.dumps(data, **dumps))


def tuning_world(scn, reg, namespace: str, episodes: int):
    """(world, texture, seeds) for episodes on tuning seeds: the scenario's world, ``episodes`` seeds of
    the tuning seed space under ``namespace`` (a script's own) and a texture seed of its own."""
    from egoframe.control_setup import terrain_label
    from egoframe.seeding import derive_seed, tuning_seeds
    from egoframe.world import WorldSpec

    world = WorldSpec.from_scenario(scn, reg).build()
    label = terrain_label(scn)
    seeds = tuning_seeds(scn.seed, namespace, episodes + 1)
    texture = world.texture_image(label, derive_seed(seeds[-1], "texture") % 2**31) if label else None
    return world, texture, seeds[:-1]


def run(args) -> None:
    from egoframe.control import run_control_episode
    from egoframe.control_setup import offline_only, task_names, terrain_label
    from egoframe.progress import progress_bar
    from egoframe.scenario import load_scenario
    from egoframe.stage_artifacts import GAIT_FILE, gait_index, load_model
    from egoframe.stages.control import alternative_gaits, build_controller, check_plan_gaits, control_dt, gait_library
    from egoframe.stats import mean_interval

    run_dir = args.run
    reg, base = load_run(run_dir)
    settings = _settings(args.grid)
    controllers = args.controllers or ["open_loop"] + [f"mpc+{k}" for k, spec in base.models.items() if not offline_only(spec)]
    models = {c: load_model(reg, base, run_dir / "train", c.split("+", 1)[1]) for c in controllers if c != "open_loop"}
    folder = run_dir / "gait"
    library = gait_library(folder, reg, base.gait)
    world, texture, seeds = tuning_world(base, reg, f"tune_control.{base.name}", args.episodes)
    label = terrain_label(base)
    tasks = task_names(base)
    if args.task:
        tasks = [t for t in tasks if t[0] in args.task]
        if not tasks:
            sys.exit(f"--task {args.task}: the scenario's tasks are {', '.join(t for t, _ in task_names(base))}")
    steps = args.steps or base.stages.control.steps
    # the open loop does not depend on a control setting: run once
    plan = [(s, c, t) for t in tasks for s in settings for c in controllers if c != "open_loop"]
    plan = [([], "open_loop", t) for t in tasks if "open_loop" in controllers] + plan
    rows, scenarios = [], {}
    bar = progress_bar(len(plan) * len(seeds) * steps, "tune_control", unit="step")
    try:
        for setting, cname, (task_name, _) in plan:
            key = tuple(setting)
            if key not in scenarios:  # one load per setting, not per controller
                scenarios[key] = load_scenario(run_dir / "scenario.yaml", _expand(setting, len(base.tasks)), registry=reg)
            scn = scenarios[key]
            spec = dict(task_names(scn))[task_name]
            task = spec.build(reg)
            own = gait_index(folder).get(task_name, GAIT_FILE)
            cfg = scn.stages.control
            planner = scn.planner.build(reg) if cname in models else None
            if planner is not None:
                import logging

                check_plan_gaits(cfg, planner, library, logging.getLogger("tune_control"))
                m = models[cname]
                if m.supports("plan_precision"):  # as the control stage does
                    m.set_plan_precision(cfg.plan_precision)
            ctrl = build_controller(cname, models.get(cname), planner, task, cfg, alternative_gaits(folder, library, task_name),
                                    control_dt=control_dt(world.sim))
            eps = []
            for seed in seeds:
                res = run_control_episode(world.sim, world.schedule, ctrl, library[own], seed=int(seed), steps=steps, task=task,
                                          texture=texture, on_step=lambda _t: bar.update(1))
                bar.update(steps - res.steps)
                eps.append(res)
            scores = np.array([e.score for e in eps])
            m, lo, hi = mean_interval(scores)
            row = {"task": task_name, "setting": setting, "controller": cname, "score_mean": float(m), "score_lo": float(lo),
                   "score_hi": float(hi), "falls": int(sum(e.fell or e.unstable for e in eps)), "episodes": len(eps),
                   "x_mean": float(np.mean([e.x for e in eps])), "y_mean": float(np.mean([e.y for e in eps])),
                   "yaw_mean": float(np.mean([e.yaw for e in eps]))}
            for name in dict.fromkeys(k for e in eps for k in e.metrics):
                row[f"{name}_mean"] = float(np.mean([e.metrics.get(name, np.nan) for e in eps]))
            rows.append(row)
            extra = f", success {row['success_mean']:.0%}" if "success_mean" in row else ""
            bar.write(f"{task_name} {' '.join(setting) or '(scenario)'} {cname}: score {m:.2f} [{lo:.2f}, {hi:.2f}], "
                      f"falls {row['falls']}/{len(eps)}{extra}")
    finally:
        bar.close()
        world.sim.close()
    out = {"run": str(run_dir), "scenario": base.name, "terrain": label, "steps": steps, "seed_space": "tuning",
           "grid": args.grid, "seeds": [int(s) for s in seeds], "rows": rows}
    write_results(args.out, out, indent=1)


def choose(rows: list[dict], max_fall_rate: float) -> tuple[list[str], dict] | None:
    """(the chosen setting, its best MPC row) by the module docstring's rule; None when no setting qualifies."""
    mpc = [r for r in rows if r["controller"] != "open_loop"]
    settings = list(dict.fromkeys(tuple(r["setting"]) for r in mpc))
    goto = any("success_mean" in r for r in mpc)

    def rank(k):
        rs = [r for r in mpc if tuple(r["setting"]) == k]
        best = max(rs, key=lambda r: (r.get("success_mean", 0.0), r["score_mean"]))
        if goto:  # the best success, then the mean success over the controllers, then the best score
            return (best["success_mean"], float(np.mean([r["success_mean"] for r in rs])), best["score_mean"]), best
        return (best["score_mean"],), best

    if not goto:
        settings = [k for k in settings if all(r["falls"] < max_fall_rate * r["episodes"] for r in mpc if tuple(r["setting"]) == k)]
    if not settings:
        return None
    k = max(settings, key=lambda k: rank(k)[0])
    return list(k), rank(k)[1]


def choose_overall(rows: list[dict], max_fall_rate: float) -> list[str] | None:
    """One setting for all the tasks of a scenario (a control-stage setting applies to all): among
    the settings that qualify for every task (falls, as in :func:`choose`; goto tasks: any), the
    one with the highest sum over tasks of its best MPC controller's success (or score)."""
    mpc = [r for r in rows if r["controller"] != "open_loop"]
    settings = list(dict.fromkeys(tuple(r["setting"]) for r in mpc))
    total = {}
    for k in settings:
        parts = []
        for task in dict.fromkeys(r["task"] for r in mpc):
            rs = [r for r in mpc if r["task"] == task and tuple(r["setting"]) == k]
            if not rs or choose(rs, max_fall_rate) is None:
                break
            best = max(rs, key=lambda r: (r.get("success_mean", 0.0), r["score_mean"]))
            parts.append(best.get("success_mean", best["score_mean"]))
        else:
            total[k] = sum(parts)
    return list(max(total, key=total.get)) if total else None


def table(paths: list[Path], max_fall_rate: float) -> None:
    for p in paths:
        data = json.loads(p.read_text())
        print(f"\n{data['scenario']} (terrain {data['terrain']}, {len(data['seeds'])} tuning episodes × {data['steps']} steps; "
              "score mean [95 % CI over episodes])\n")
        has_success = any("success_mean" in r for r in data["rows"])
        head = "| task | setting | controller | score [95 % CI] | falls | x, m | y, m | yaw, rad |" + (" success |" if has_success else "")
        print(head)
        print("|" + "---|" * (head.count("|") - 1))
        for r in data["rows"]:
            line = (f"| {r['task']} | {' '.join(r['setting']) or '–'} | {r['controller']} | {r['score_mean']:+.2f} "
                    f"[{r['score_lo']:+.2f}, {r['score_hi']:+.2f}] | {r['falls']}/{r['episodes']} | {r['x_mean']:+.2f} | "
                    f"{r['y_mean']:+.2f} | {r['yaw_mean']:+.2f} |")
            if has_success:
                line += f" {r.get('success_mean', float('nan')):.0%} |"
            print(line)
        tasks = list(dict.fromkeys(r["task"] for r in data["rows"]))
        for task in tasks:
            got = choose([r for r in data["rows"] if r["task"] == task], max_fall_rate)
            print(f"\n{task}: chosen (the module docstring's rule): "
                  + (f"{' '.join(got[0]) or '(the scenario as it is)'} — {got[1]['controller']}" if got else "no setting tried qualifies"))
        if len(tasks) > 1:
            overall = choose_overall(data["rows"], max_fall_rate)
            print("\nall tasks together (one setting for the scenario: the highest sum over its tasks of the best controller's "
                  "success, or score where no task has one): " + (' '.join(overall) if overall is not None else "no setting qualifies"))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("run", nargs="?", type=Path, help="a run folder with the scenario's gait and train stages (runs/<scenario>/<id>)")
    ap.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2",
                    help="a control setting and the values to try (repeatable: the product is tried)")
    ap.add_argument("--controllers", nargs="+", default=None, help="controllers (default: open_loop and mpc+<every model>)")
    ap.add_argument("--task", nargs="+", default=None, help="only these tasks of the scenario (default: all)")
    ap.add_argument("--episodes", type=int, default=20, help="tuning episodes per setting and controller")
    ap.add_argument("--steps", type=int, default=None, help="steps per episode (default: the scenario's stages.control.steps)")
    ap.add_argument("--out", type=Path, help="where the JSON results go")
    ap.add_argument("--table", type=Path, nargs="+", help="print these results' table and choice instead of running")
    ap.add_argument("--max-fall-rate", type=float, default=0.1, help="the choice rule's fall rate (issue 18: below 10 %%)")
    args = ap.parse_args(argv)
    if args.table:
        table(args.table, args.max_fall_rate)
        return
    if args.run is None or args.out is None:
        ap.error("give a run folder and --out (or --table)")
    run(args)


if __name__ == "__main__":
    main()
