"""How much of goto's miss is the odometry? The same MPC controllers, seeds and models, steering
once with their own estimate (as the control stage does) and once with part or all of it replaced
by the truth.

    egoframe run scenarios/goto_grass.yaml --out runs --run-id t20 --until train
    python experiments/goto_oracle_pose.py runs/goto_grass/t20 --out runs/tune/goto_oracle.json
    python experiments/goto_oracle_pose.py --table runs/tune/goto_oracle.json

A diagnostic, privileged by design (never a controller the pipeline runs). After every executed
step the controller's pose estimate — the state its task reward, ``Task.arrived`` and
``Task.settled`` read — is overwritten according to the mode:

* ``prediction``: nothing is overwritten: the controller of the control stage;
* ``true_yaw``: the heading is the true one; the position is still integrated from the model's
  predicted steps (a robot with a perfect compass);
* ``true_pose``: position and heading are the true ones (perfect odometry).

The planner still chooses with the model's predicted motion in every mode. The drift reported is
the recorded estimate's at the end, as the control stage records it: before the last overwrite,
so with the truth overwritten it is one predicted step's error, or, once the robot stands (its
estimate frozen at the last true pose written), how far it swayed while it settled. Where ``true_pose``
succeeds and ``prediction`` does not, the odometry decides the miss; where both miss, the
planner, the gaits or the time do. Episodes come from the **tuning** seed space (a namespace of
their own) and the scenario's world, randomization, planner and control terrain, as
``tune_control.py``'s do; every mode and controller meets the same seeds. Success differences are
paired per seed, with a 95 % bootstrap interval over the episodes (``egoframe.stats``).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # experiments.tune_control from a source checkout

MODES = ("prediction", "true_yaw", "true_pose")


class _Overwritten:
    """Wraps a stage-built :class:`~egoframe.control.MPCController`; after each step it replaces
    the controller's estimate by the truth as ``mode`` says (reading the privileged pose on purpose)."""

    def __init__(self, inner, mode: str):
        self.inner, self.mode, self._poses = inner, mode, []

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def start_episode(self):
        self._poses = []
        self.inner.start_episode()

    def observe(self, obs, action):
        from egoframe.control import true_path
        from egoframe.interfaces import TaskState

        self.inner.observe(obs, action)
        if self.mode == "prediction":
            return
        self._poses.append(np.array(obs._obs.base_pose, dtype=np.float64))  # privileged: the diagnostic's point
        if len(self._poses) == 1 or self.inner.holding:
            return
        x, y, yaw = true_path(np.stack(self._poses))[-1]
        s = self.inner.state
        self.inner.state = TaskState(x, y, yaw) if self.mode == "true_pose" else TaskState(s.x, s.y, yaw)

    def act(self, t, nominal, rng):
        return self.inner.act(t, nominal, rng)

    @property
    def last_plan_seconds(self):
        return self.inner.last_plan_seconds

    @last_plan_seconds.setter
    def last_plan_seconds(self, value):  # the loop resets it before every act
        self.inner.last_plan_seconds = value

    @property
    def estimate(self):
        return self.inner.estimate


def run(args) -> None:
    from egoframe.control import run_control_episode
    from egoframe.control_setup import terrain_label
    from egoframe.progress import progress_bar
    from egoframe.stages.control import gait_library
    from experiments.tune_control import goto_tasks, load_run, mpc_controllers, planning_model, stage_controller, tuning_world, write_results

    run_dir = args.run
    reg, scn = load_run(run_dir)
    tasks = goto_tasks(run_dir, scn)
    controllers = mpc_controllers(scn, args.controllers)
    models = {c: planning_model(reg, scn, run_dir, c.split("+", 1)[1]) for c in controllers}
    folder = run_dir / "gait"
    library = gait_library(folder, reg, scn.gait)
    world, texture, seeds = tuning_world(scn, reg, f"goto_oracle_pose.{scn.name}", args.episodes)
    label = terrain_label(scn)
    cfg = scn.stages.control
    steps = args.steps or cfg.steps
    rows = []
    plan = [(t, c, m) for t in tasks for c in controllers for m in args.modes]
    bar = progress_bar(len(plan) * len(seeds) * steps, "goto_oracle_pose", unit="step")
    try:
        for (task_name, spec), cname, mode in plan:
            task = spec.build(reg)
            inner, gait = stage_controller(cname, models[cname], reg, scn, task_name, task, folder, library, world.sim)
            ctrl = _Overwritten(inner, mode)
            eps = []
            for seed in seeds:
                res = run_control_episode(world.sim, world.schedule, ctrl, gait, seed=int(seed), steps=steps, task=task,
                                          texture=texture, on_step=lambda _t: bar.update(1))
                bar.update(steps - res.steps)
                eps.append({"seed": int(seed), "success": res.metrics["success"], "final_distance": res.metrics["final_distance"],
                            "fell": bool(res.fell or res.unstable), "drift": res.drift[0]})
            rows.append({"task": task_name, "controller": cname, "mode": mode, "episodes": eps})
            bar.write(f"{task_name} {cname} {mode}: success {np.mean([e['success'] for e in eps]):.0%}, final distance median "
                      f"{np.median([e['final_distance'] for e in eps]):.2f} m")
    finally:
        bar.close()
        world.sim.close()
    out = {"run": str(run_dir), "scenario": scn.name, "terrain": label, "steps": steps, "seed_space": "tuning",
           "seeds": [int(s) for s in seeds], "rows": rows}
    write_results(args.out, out, indent=1)


def table(paths: list[Path]) -> None:
    from egoframe.stats import compare_scores, mean_interval

    for p in paths:
        data = json.loads(p.read_text())
        print(f"\n{data['scenario']}, run `{data['run']}` (terrain {data['terrain']}, {len(data['seeds'])} tuning episodes × {data['steps']} steps; "
              "success [95 % CI over episodes]; the change against `prediction`, paired by seed [95 % CI])\n")
        print("| goal | controller | estimate | success | change | final distance, m: median (10–90 %) | drift at the end, m (median) | falls |")
        print("|---|---|---|---|---|---|---|---|")
        base = {(r["task"], r["controller"]): r for r in data["rows"] if r["mode"] == "prediction"}
        for r in data["rows"]:
            s = np.array([e["success"] for e in r["episodes"]])
            m, lo, hi = mean_interval(s)
            change = "–"
            b = base.get((r["task"], r["controller"]))
            if r["mode"] != "prediction" and b is not None:
                assert [e["seed"] for e in r["episodes"]] == [e["seed"] for e in b["episodes"]], "episodes not paired by seed"
                c = compare_scores(r["mode"], "prediction", s, np.array([e["success"] for e in b["episodes"]]))
                change = f"{c.diff:+.0%} [{c.lo:+.0%}, {c.hi:+.0%}]"
            d = np.array([e["final_distance"] for e in r["episodes"]])
            drift = np.median([e["drift"] for e in r["episodes"]])
            falls = sum(e["fell"] for e in r["episodes"])
            print(f"| {r['task']} | {r['controller']} | {r['mode']} | {m:.0%} [{lo:.0%}, {hi:.0%}] | {change} | "
                  f"{np.median(d):.2f} ({np.quantile(d, 0.1):.2f}–{np.quantile(d, 0.9):.2f}) | {drift:.2f} | {falls}/{len(s)} |")


def main(argv=None) -> None:
    from experiments.tune_control import goto_diagnostic_main

    def modes(ap):
        ap.add_argument("--modes", nargs="+", choices=MODES, default=list(MODES), help="which estimates to try (default: all)")

    goto_diagnostic_main(__doc__, argv, run, table, min_episodes=2, add_arguments=modes)


if __name__ == "__main__":
    main()
