"""Where goto's odometry drift comes from: the self-model's error on every executed step.

    python experiments/goto_step_errors.py runs/goto_grass/<run-id> --out runs/tune/goto_step_errors.json
    python experiments/goto_step_errors.py --table runs/tune/goto_step_errors.json

A diagnostic, privileged by design (the true motion of each step is read after the episode, never
by the controller). The control stage's MPC controllers (its settings, the run's gaits and models)
walk to each goal on episodes of the **tuning** seed space. For every step the controller planned,
the script keeps

* ``chosen``: the one-step prediction of the executed action — what the controller's estimate
  integrates (the model's own heading too, under ``stages.control.heading: model``);
* ``candidates``: the mean one-step prediction of the candidates the planner drew around the gait
  the executed step was planned on (the planner's calls are watched through the score function's
  span predictions);
* ``true``: the step's true motion (``egoframe.records.motion_target`` of the torso poses).

The table answers two questions per goal and controller:

* **Does choosing bias the estimate?** A planner that takes the candidate its model rates best
  also takes the one whose gain the model over-rates most (the winner's curse), if the model's
  differences between candidates are mostly error. Per output: the mean error (prediction − truth)
  of the executed step; the predicted gain of the executed step over the candidates' mean; and the
  least-squares slope (with an intercept, which takes up a bias common to all candidates) of the
  true step, less the candidates' mean prediction, on that predicted gain: 1 when the model's
  differences between candidates are real, 0 when they are all error. The curse is then about
  (1 − slope) × the predicted gain per step.
* **How does the error add up?** The per-step RMS error, and the RMS over episodes of its sum over
  the episode's planned steps (what the estimate carries at the end): white per-step noise adds up
  as √steps, a bias linearly.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # experiments.tune_control from a source checkout

#: the outputs compared: (index in the motion vector, name, unit)
OUTPUTS = ((1, "dy", "m"), (0, "dx", "m"), (5, "dyaw", "rad"))


class _Watched:
    """A self-model whose span predictions (the planner's candidate batches) are remembered."""

    def __init__(self, model):
        self.model, self.batches = model, []

    def __getattr__(self, name):
        return getattr(self.model, name)

    def predict_span(self, actions):
        self.batches.append(np.array(actions, dtype=np.float64))
        return self.model.predict_span(actions)


def _watch(ctrl, watched: _Watched, rec: list):
    """Wrap ``ctrl.act`` to record, per planned step, the chosen and the candidates' one-step predictions."""
    act = ctrl.act

    def recorded(t, nominal, rng):
        watched.batches = []
        n = len(ctrl.gait_choices)
        action = act(t, nominal, rng)
        if len(ctrl.gait_choices) == n:  # standing: nothing planned
            rec.append(None)
            return action
        n_gaits = 1 + len(ctrl.alternatives)  # greedy: one score call per gait, then one comparing the plans
        if len(watched.batches) != (n_gaits + 1 if n_gaits > 1 else 1):
            raise SystemExit(f"goto_step_errors expected one scored batch per gait (greedy planner, span scoring), "
                             f"saw {len(watched.batches)} for {n_gaits} gaits")
        cands = watched.batches[ctrl.gait_choices[-1]]  # the task's own gait first, then the alternatives
        rec.append({"chosen": np.asarray(watched.model.predict(action[None]), np.float64)[0],
                    "candidates": np.asarray(watched.model.predict(cands), np.float64).mean(axis=0)})
        return action

    ctrl.act = recorded


def _rounded(motion) -> list[float]:
    """A motion (6,) as a list rounded to 1e-6 (m, rad): far below every figure of the table."""
    return [round(float(v), 6) for v in motion]


def run(args) -> None:
    from egoframe.control import run_control_episode
    from egoframe.control_setup import terrain_label
    from egoframe.progress import progress_bar
    from egoframe.records import motion_target
    from egoframe.stages.control import gait_library
    from experiments.tune_control import goto_tasks, load_run, mpc_controllers, planning_model, stage_controller, tuning_world, write_results

    reg, scn = load_run(args.run)
    tasks = goto_tasks(args.run, scn)
    cfg = scn.stages.control
    mode = getattr(scn.planner.config, "mode", None)
    if cfg.score_on != "span" or mode != "greedy":
        sys.exit(f"{args.run / 'scenario.yaml'}: this script watches the greedy planner's one scored batch per gait under span "
                 f"scoring; the run has stages.control.score_on {cfg.score_on!r}, planner mode {mode!r}")
    controllers = mpc_controllers(scn, args.controllers)
    folder = args.run / "gait"
    library = gait_library(folder, reg, scn.gait)
    world, texture, seeds = tuning_world(scn, reg, f"goto_step_errors.{scn.name}", args.episodes)
    steps = args.steps or cfg.steps
    rows = []
    bar = progress_bar(len(controllers) * len(tasks) * len(seeds) * steps, "goto_step_errors", unit="step")
    try:
        for cname in controllers:
            watched = _Watched(planning_model(reg, scn, args.run, cname.split("+", 1)[1]))
            for task_name, spec in tasks:
                task = spec.build(reg)
                ctrl, gait = stage_controller(cname, watched, reg, scn, task_name, task, folder, library, world.sim)
                rec: list = []
                _watch(ctrl, watched, rec)
                for seed in seeds:
                    rec.clear()
                    res = run_control_episode(world.sim, world.schedule, ctrl, gait, seed=int(seed), steps=steps, task=task,
                                              texture=texture, on_step=lambda _t: bar.update(1))
                    bar.update(steps - res.steps)
                    planned = [(t, r) for t, r in enumerate(rec) if r is not None and t < res.steps and not (res.unstable and t == res.steps - 1)]
                    true = [motion_target(res.poses[t], res.poses[t + 1]) for t, _ in planned]
                    rows.append({"task": task_name, "controller": cname, "seed": int(seed), "success": res.metrics["success"],
                                 "chosen": [_rounded(r["chosen"]) for _, r in planned],
                                 "candidates": [_rounded(r["candidates"]) for _, r in planned],
                                 "true": [_rounded(m) for m in true]})
    finally:
        bar.close()
        world.sim.close()
    out = {"run": str(args.run), "scenario": scn.name, "terrain": terrain_label(scn), "steps": steps, "seed_space": "tuning",
           "heading": cfg.heading, "seeds": [int(s) for s in seeds], "rows": rows}
    write_results(args.out, out, separators=(",", ":"))


#: bootstrap resamples of the episodes for the selection slope's interval
BOOTSTRAP = 1000


def _slope(chosen: np.ndarray, cands: np.ndarray, true: np.ndarray) -> float:
    """Least squares slope, with an intercept, of (true − candidates' mean) on (chosen − candidates' mean)."""
    d = chosen - cands
    dc = d - d.mean()
    return float(dc @ (true - cands) / (dc @ dc)) if dc @ dc > 0 else float("nan")


def summary(rows: list[dict]) -> dict:
    """Per output: the chosen step's mean error, its predicted gain over the candidates' mean, the
    selection slope with a 95 % percentile bootstrap interval over the episodes, the per-step RMS
    error and the RMS over episodes of the error summed over each episode."""
    chosen = np.concatenate([np.asarray(r["chosen"], np.float64).reshape(-1, 6) for r in rows])
    cands = np.concatenate([np.asarray(r["candidates"], np.float64).reshape(-1, 6) for r in rows])
    true = np.concatenate([np.asarray(r["true"], np.float64).reshape(-1, 6) for r in rows])
    sums = np.array([(np.asarray(r["chosen"], np.float64).reshape(-1, 6) - np.asarray(r["true"], np.float64).reshape(-1, 6)).sum(axis=0)
                     for r in rows])
    out = {"steps": len(true), "episodes": len(rows), "success": float(np.mean([r["success"] for r in rows]))}
    per_episode = [tuple(np.asarray(r[k], np.float64).reshape(-1, 6) for k in ("chosen", "candidates", "true")) for r in rows]
    rng = np.random.default_rng(0)
    draws = [rng.integers(0, len(rows), len(rows)) for _ in range(BOOTSTRAP)]
    for i, name, _ in OUTPUTS:
        d = chosen[:, i] - cands[:, i]
        boot = []
        for idx in draws:
            c, m, t = (np.concatenate([per_episode[j][k][:, i] for j in idx]) for k in range(3))
            boot.append(_slope(c, m, t))
        lo, hi = np.nanpercentile(boot, [2.5, 97.5])
        out[name] = {"true_mean": float(true[:, i].mean()), "bias_chosen": float((chosen[:, i] - true[:, i]).mean()),
                     "predicted_gain": float(d.mean()), "slope": _slope(chosen[:, i], cands[:, i], true[:, i]),
                     "slope_lo": float(lo), "slope_hi": float(hi),
                     "rmse": float(np.sqrt(np.mean((chosen[:, i] - true[:, i]) ** 2))),
                     "episode_sum_rms": float(np.sqrt(np.mean(sums[:, i] ** 2)))}
    return out


def table(paths: list[Path]) -> None:
    for p in paths:
        data = json.loads(p.read_text())
        print(f"\n{data['scenario']}, run `{data['run']}` (terrain {data['terrain']}, heading {data['heading']}, "
              f"{len(data['seeds'])} tuning episodes × {data['steps']} steps per goal and controller; planned steps only)\n")
        print("| goal | controller | planned steps | output | true mean per step | mean error per step | predicted gain over the "
              "candidates' mean | selection slope [95 % CI over episodes] | RMS error per step | RMS over episodes of the summed error |")
        print("|---|---|---|---|---|---|---|---|---|---|")
        keys = list(dict.fromkeys((r["task"], r["controller"]) for r in data["rows"]))
        for task, cname in keys:
            s = summary([r for r in data["rows"] if (r["task"], r["controller"]) == (task, cname)])
            for _, name, unit in OUTPUTS:
                o = s[name]
                print(f"| {task} | {cname} | {s['steps']} | {name}, {unit} | {o['true_mean']:+.4f} | {o['bias_chosen']:+.4f} | "
                      f"{o['predicted_gain']:+.4f} | {o['slope']:.2f} [{o['slope_lo']:.2f}, {o['slope_hi']:.2f}] | {o['rmse']:.4f} | "
                      f"{o['episode_sum_rms']:.3f} |")


def main(argv=None) -> None:
    from experiments.tune_control import goto_diagnostic_main

    goto_diagnostic_main(__doc__, argv, run, table, min_episodes=1)


if __name__ == "__main__":
    main()
