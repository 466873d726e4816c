"""What could greedy sampling MPC achieve with a *perfect* self-model?

  python experiments/oracle_mpc.py [--runs runs] [--scenario scenarios/forward_grass.yaml]
                                  [--episodes 5] [--lookahead 1 2] [--sigma 0.2] [--candidates 50]

A diagnostic, privileged by design: the "oracle" scores each candidate action by simulating it
from an exact copy of the current physics state (camera off, randomizations frozen) and reading
the true step motion; the candidate with the best task reward is then executed for real. With
``--lookahead 2`` each candidate is followed by the gait's nominal action for one more step and
the reward of both steps counts (a slow servo spends part of an action's effect in the next
step). Compared with the open-loop gait on the same seeds, this bounds what a learned model could
give the reference's planner, and separates "the model is not good enough" from "greedy one-step
selection itself is harmful". Needs the cached gait of the scenario's run (runs/.cache).
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
from pathlib import Path

import numpy as np

from egoframe.control import net_motion
from egoframe.interfaces import TaskState
from egoframe.pipeline import Pipeline
from egoframe.registry import default_registry
from egoframe.scenario import load_scenario
from egoframe.seeding import derive_seed, rng_for, tuning_seeds
from egoframe.world import WorldSpec, texture_labels


class DartSnapshot:
    """The exact mutable state of a ``dart`` simulator and its randomization schedule."""

    def __init__(self, sim, schedule):
        sk = sim._robot.skeleton
        self.q, self.v = sk.getPositions().copy(), sk.getVelocities().copy()
        self.time = sim._world.getTime()
        self.sim_attrs = {k: copy.deepcopy(getattr(sim, k)) for k in ("_cmd", "_imu", "_rng", "_step_index", "_done_obs", "knobs")}
        self.limits = None if sim._applied_limits is None else sim._applied_limits.copy()
        self.sched = {k: copy.deepcopy(v) for k, v in vars(schedule).items() if k != "sim"} if schedule else {}

    def restore(self, sim, schedule):
        sk = sim._robot.skeleton
        sk.setPositions(self.q)
        sk.setVelocities(self.v)
        sim._world.setTime(self.time)
        for k, v in self.sim_attrs.items():
            setattr(sim, k, copy.deepcopy(v))
        sim._apply_torque_limits(None if self.limits is None else self.limits)
        sim._applied_limits = None if self.limits is None else self.limits.copy()
        for k, v in self.sched.items():
            setattr(schedule, k, copy.deepcopy(v))


def true_return(sim, schedule, snap, actions, task, state) -> float:
    """Sum of the task's rewards of the true motions of ``actions`` from the snapshot."""
    snap.restore(sim, schedule)
    camera, hook = sim._camera, sim.frame_hook
    sim._camera, sim.frame_hook = None, None
    total = 0.0
    try:
        for a in actions:
            obs = sim.step(a)
            total += float(task.reward(np.asarray(obs.motion)[None], state)[0])
            state = state.advance(np.asarray(obs.motion))
            if obs.done:
                total -= 10.0  # a fall ends the episode
                break
    finally:
        sim._camera, sim.frame_hook = camera, hook
        snap.restore(sim, schedule)
    return total


def episode(sim, schedule, gait, task, texture, seed, steps, mode, args) -> dict:
    sim.set_texture(texture)
    schedule.begin_episode(seed)
    obs = sim.reset(seed)
    poses = [np.array(obs.base_pose)]
    rng = rng_for(seed, "control", "planner")
    state = TaskState()
    fell = False
    for t in range(steps):
        nominal = np.clip(gait.action(t), -1, 1)
        action = nominal
        if mode != "open_loop":
            snap = DartSnapshot(sim, schedule)
            cands = np.clip(nominal + rng.normal(0.0, args.sigma, (args.candidates, nominal.size)), -1, 1)
            cands = np.concatenate([nominal[None], cands]) if args.include_nominal else cands
            follow = [np.clip(gait.action(t + h), -1, 1) for h in range(1, mode)]
            r = [true_return(sim, schedule, snap, [c, *follow], task, state) for c in cands]
            action = cands[int(np.argmax(r))]
        obs = sim.step(action)
        state = state.advance(np.asarray(obs.motion))
        poses.append(np.array(obs.base_pose))
        if obs.done:
            fell = True
            break
    x, y, yaw = net_motion(np.stack(poses))
    return {"score": task.score(x, y, yaw), "y": y, "fell": fell, "steps": len(poses) - 1}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", default="runs", help="runs root whose .cache holds the scenario's gait")
    ap.add_argument("--scenario", default="scenarios/forward_grass.yaml")
    ap.add_argument("--episodes", type=int, default=5)
    ap.add_argument("--steps", type=int, default=None, help="control steps per episode (default: the scenario's)")
    ap.add_argument("--lookahead", type=int, nargs="+", default=[1, 2], help="steps simulated per candidate")
    ap.add_argument("--sigma", type=float, default=0.2)
    ap.add_argument("--candidates", type=int, default=50)
    ap.add_argument("--include-nominal", action="store_true")
    args = ap.parse_args()

    scn = load_scenario(args.scenario)
    reg = default_registry()
    pipe = Pipeline(scn, runs_root=Path(args.runs))
    gait_dir = Path(args.runs) / ".cache" / f"gait-{pipe.stage_key(pipe.stage('gait'))}"
    if not gait_dir.exists():
        sys.exit(f"no cached gait at {gait_dir}: run `egoframe run {args.scenario} --until gait` first")
    gait = reg.build("gait", scn.gait.plugin, scn.gait.config)
    gait.with_params(np.array(json.loads((gait_dir / "gait.json").read_text())["params"]))
    world = WorldSpec.from_scenario(scn, reg).build()
    labels = texture_labels(scn.textures)
    want = scn.stages.control.terrain
    label = want if want in labels else labels[0]
    seed0 = tuning_seeds(scn.seed, "oracle_mpc", 1)[0]  # a settings-choosing script: tuning seeds
    texture = world.texture_image(label, derive_seed(seed0, "texture") % 2**31)
    task = reg.build("task", scn.tasks[0].plugin, scn.tasks[0].config)
    steps = args.steps or scn.stages.control.steps
    seeds = [derive_seed(seed0, "episode", k) for k in range(args.episodes)]
    print(f"{scn.name}: task {task.name}, terrain {label}, {args.episodes} episodes × {steps} steps, "
          f"{args.candidates} candidates σ={args.sigma}, include nominal: {args.include_nominal}")
    for mode in ["open_loop", *args.lookahead]:
        res = [episode(world.sim, world.schedule, gait, task, texture, s, steps, mode, args) for s in seeds]
        sc = np.array([r["score"] for r in res])
        name = mode if mode == "open_loop" else f"oracle lookahead {mode}"
        print(f"{name:>20}: score {sc.mean():6.2f} ± {sc.std():5.2f}  y {np.mean([r['y'] for r in res]):.3f} m  "
              f"falls {sum(r['fell'] for r in res)}/{len(res)}", flush=True)


if __name__ == "__main__":
    main()
