"""Recovery from damage with a behaviour repertoire (egoframe.stages.adapt.repertoire), measured.

    python experiments/repertoire_recovery.py --collect runs/forward_grass/<run>/collect \\
        --gait runs/forward_grass/<run>/gait/gait.json --out /tmp/repertoire \\
        scenarios/damage_shank50_forward.yaml scenarios/damage_shank35_forward.yaml \\
        scenarios/damage_frozen_joint_forward.yaml scenarios/damage_weak_motor_forward.yaml

1. **Odometry** (the robot's own motion estimate, as the odometry stage fits it: a ridge from each
   step's frames and IMU) on up to ``--odometry-rows`` training rows of the intact dataset, and a
   second one from the frames alone (the gaming guard's independent estimate).
2. **Standing**: ``--stand-episodes`` episodes of the intact robot holding its neutral stance; the
   95th percentile of the frames-only forward progress they read is the guard's threshold.
3. **Repertoire** (MAP-Elites, before any damage, on the intact robot, true motion — offline gait
   design like the gait stage): the scenario's gait plus ``--batches`` × ``--batch-size`` varied
   gaits (the gait plugin's own ``propose``: one coefficient redrawn, some from scratch), each one
   rollout of ``--steps`` steps with action noise σ; descriptor = (forward speed, yaw rate) on a
   grid; fitness = the task's gait objective (the gait stage's reward) on the true motion, and, as
   the search's prior, the same objective on the robot's own odometry through the guard (what a
   trial on the robot will measure).
4. **Per damage**: the search (intelligent trial and error) on the damaged robot, every trial one
   rollout scored by the odometry's objective through the guard; at most ``--budget`` trials.
   Robot time = trials × steps × the control period.
5. **Confirmation**: ``--episodes`` episodes (confirmation seed space, the scenario's randomization
   and control terrain) of the open-loop gait: intact robot with the original gait, damaged robot
   with the original gait, damaged robot with the chosen elite. Recovered fraction = (adapted −
   damaged) / (intact − damaged) of the mean task score, with a 95 % bootstrap interval over the
   paired episodes.

The repertoire and the odometry are written to ``--out`` and reused when present (delete them to
rebuild). Seeds: the repertoire, the standing episodes and the trials come from the tuning seed
space, the confirmation episodes from the confirmation space (egoframe.seeding.stage_seed).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np


class SensingGait:
    """Walks ``gait`` (action noise σ from the episode's generator) and keeps each step's odometry
    features (frames and IMU: what the robot senses, nothing privileged)."""

    name = "sensing_gait"
    horizon = 1
    estimate = (float("nan"),) * 3
    last_plan_seconds = float("nan")

    def __init__(self, sigma: float, control_dt: float, stand: bool = False):
        self.sigma, self.dt, self.stand = float(sigma), float(control_dt), stand

    def start_episode(self):
        self.features, self._prev = [], None

    def observe(self, obs, action):
        from egoframe.odometry import step_features

        if self._prev is not None:
            self.features.append(step_features(obs.frames, obs.imu, self._prev, self.dt))
        self._prev = np.asarray(obs.frames[-1])

    def act(self, t, nominal, rng):
        a = np.zeros(np.shape(nominal)[-1]) if self.stand else np.asarray(nominal, np.float64)[0]
        return np.clip(a + rng.normal(0.0, self.sigma, a.shape), -1, 1) if self.sigma > 0 and not self.stand else a


def rollout(world, gait, params, seed, steps, sigma, task, texture, *, stand=False, schedule=None):
    import copy

    from egoframe.control import run_control_episode
    from egoframe.records import step_motions

    g = copy.deepcopy(gait).with_params(np.asarray(params, np.float64))
    ctrl = SensingGait(sigma, float(world.sim.sensor_timing()["control_dt"]), stand=stand)
    res = run_control_episode(world.sim, schedule, ctrl, g, seed=int(seed), steps=int(steps), task=task, texture=texture)
    truth = step_motions(res.poses)
    feats = np.asarray(ctrl.features, np.float64)
    return res, truth[: len(feats)] if len(feats) else truth[:0], feats


def fitness_of(motions, task, scale, fell, penalty):
    from egoframe.stages.adapt.regait import objective_of_motions

    return objective_of_motions(motions, task, scale) - (penalty if fell else 0.0) if len(motions) else -penalty


def progress_along(motions, task) -> float:
    """Net progress (m) along the task's direction from step motions (forward: y; backward: −y)."""
    from egoframe.planar import integrate

    if not len(motions):
        return 0.0
    path = integrate(np.vstack([motions, np.zeros((1, 6))]))
    y = float(path[-1, 1])
    return -y if getattr(task, "name", "") == "backward" else y


def render(rows, path) -> str:
    """The docs table of one run's rows (``recovery.json``)."""
    lines = [f"Generated by `python experiments/repertoire_recovery.py --table {path}`.", "",
             "| damage | intact | damaged (original gait) | adapted (chosen gait) | recovered [95 % CI] | trials | robot time | falls intact; damaged; adapted |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        s = {c: np.mean(v) for c, v in r["scores"].items()}
        f = r["falls"]
        lines.append(f"| {r['damage']} | {s['intact']:.2f} | {s['damaged']:.2f} | {s['adapted']:.2f} | {r['recovered'][0]:.2f} "
                     f"[{r['recovered'][1]:.2f}, {r['recovered'][2]:.2f}] | {r['trials']} ({r['stopped_by']}{'; kept' if r['chosen'] is None else ''}) | "
                     f"{r['robot_time_s'] / 60:.1f} min | {f['intact']}; {f['damaged']}; {f['adapted']} |")
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scenarios", nargs="*", type=Path, help="damage scenarios (stages.adapt.damage)")
    ap.add_argument("--collect", type=Path, help="the intact collect stage folder (dataset/, split.npz)")
    ap.add_argument("--gait", type=Path, help="the intact gait (gait.json) the repertoire starts from")
    ap.add_argument("--out", type=Path)
    ap.add_argument("--table", type=Path, help="only print the docs table of a recovery.json")
    ap.add_argument("--odometry-rows", type=int, default=8000)
    ap.add_argument("--stand-episodes", type=int, default=10)
    ap.add_argument("--batches", type=int, default=20)
    ap.add_argument("--batch-size", type=int, default=20)
    ap.add_argument("--steps", type=int, default=56, help="steps per rollout, trial and confirmation episode (14 s)")
    ap.add_argument("--sigma", type=float, default=0.1, help="action noise of the repertoire rollouts and the trials")
    ap.add_argument("--budget", type=int, default=20)
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--length", type=float, default=0.4, help="the search's kernel length (descriptors scaled to [0, 1])")
    ap.add_argument("--alpha", type=float, default=0.9,
                    help="the search stops once its best trial reaches this share of the best expected fitness (inf: spend the whole budget)")
    ap.add_argument("--incumbent", action=argparse.BooleanOptionalAction, default=True,
                    help="try the gait walking when the damage struck first, and keep it unless an elite's trial beats it")
    args = ap.parse_args()
    if args.table is not None:
        sys.stdout.write(render(json.loads(args.table.read_text())["rows"], args.table))
        return 0
    if not args.scenarios or args.collect is None or args.gait is None or args.out is None:
        ap.error("give damage scenarios, --collect, --gait and --out (or --table)")

    from egoframe.control_setup import task_names, terrain_label
    from egoframe.odometry import Odometry, dataset_features, n_frame_features
    from egoframe.registry import default_registry
    from egoframe.scenario import damaged_simulator, load_scenario
    from egoframe.seeding import derive_seed, stage_seed
    from egoframe.stage_artifacts import load_gait, load_split
    from egoframe.stages.adapt.odometry import cap_rows
    from egoframe.stats import ratio_interval
    from egoframe.stages.adapt.repertoire import Axis, Elite, build_repertoire, guarded_fitness, search_repertoire
    from egoframe.world import WorldSpec

    for what, path in (("--collect", args.collect / "split.npz"), ("--gait", args.gait)):
        if not path.exists():
            raise SystemExit(f"{what}: {path} does not exist (a collect stage folder with dataset/ and split.npz; a gait.json)")
    reg = default_registry()
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    scn0 = load_scenario(args.scenarios[0], registry=reg)
    task_name, task_spec = task_names(scn0)[0]
    task = task_spec.build(reg)
    if getattr(task, "name", "") not in ("forward", "backward"):
        raise SystemExit(f"{args.scenarios[0]}: the guard measures progress forward or backward; task {task_name!r} is neither")
    if args.budget < 1 + bool(args.incumbent):
        raise SystemExit(f"--budget {args.budget}: at least {1 + bool(args.incumbent)} trials (the incumbent's and one elite's)")
    gait = load_gait(args.gait, reg, scn0.gait)
    gcfg = scn0.stages.gait
    tuning = stage_seed(scn0.seed, "adapt", space="tuning")
    confirm = stage_seed(scn0.seed, "adapt", space="confirmation")
    terrain = terrain_label(scn0)
    t_start = time.perf_counter()

    # 1. odometry, all features and frames only
    odo_file, frames_file = out / "odometry.npz", out / "odometry_frames.npz"
    if odo_file.exists() and frames_file.exists():
        odo, odo_f = Odometry.load(odo_file), Odometry.load(frames_file)
    else:
        ds, split = load_split(args.collect)
        tr, va = cap_rows(split.train, args.odometry_rows), cap_rows(split.val, max(args.odometry_rows // 4, 1))
        dt = ds.control_dt
        Xtr, Xva = dataset_features(ds, tr, control_dt=dt), dataset_features(ds, va, control_dt=dt)
        Ytr, Yva = np.asarray(ds.motion[tr], np.float64), np.asarray(ds.motion[va], np.float64)
        nf = n_frame_features(int(ds.frames.shape[1]))
        odo = Odometry.fit_features(Xtr, Ytr, Xva, Yva, n_frames=int(ds.frames.shape[1]), control_dt=dt)
        odo_f = Odometry.fit_features(Xtr[:, :nf], Ytr, Xva[:, :nf], Yva, n_frames=int(ds.frames.shape[1]), control_dt=dt)
        odo.save(odo_file)
        odo_f.save(frames_file)
    nf = odo_f.x_mean.shape[0]

    intact_ws = WorldSpec.from_scenario(scn0, reg)
    intact = intact_ws.world(randomize=False)
    tseed = derive_seed(scn0.seed, "adapt", "control-texture", terrain) % (2**31) if terrain else 0
    texture = intact.texture_image(terrain, tseed) if terrain else None

    def sensed(feats):
        return (odo.estimate_features(feats) if len(feats) else np.zeros((0, 6)),
                odo_f.estimate_features(feats[:, :nf]) if len(feats) else np.zeros((0, 6)))

    def self_sensed(feats, fell):
        """A rollout's fitness as the robot measures it: the gait objective on its own odometry,
        through the gaming guard."""
        full, frames = sensed(feats)
        return guarded_fitness(fitness_of(full, task, gcfg.reward_scale, fell, gcfg.fall_penalty), progress_along(frames, task), standing)

    # 2. standing still: what the frames-only odometry reads when nothing moves
    stand_file = out / "standing.json"
    if stand_file.exists():
        standing = json.loads(stand_file.read_text())["threshold_m"]
    else:
        reads = []
        for k in range(args.stand_episodes):
            _, _, feats = rollout(intact, gait, gait.params, derive_seed(tuning, "stand", k), args.steps, 0.0, task, texture, stand=True)
            reads.append(progress_along(sensed(feats)[1], task))
        standing = float(np.percentile(reads, 95))
        stand_file.write_text(json.dumps({"threshold_m": standing, "reads_m": reads}, indent=1))
    print(f"guard: frames-only progress of a standing robot, 95th percentile of {args.stand_episodes}: {standing:.3f} m")

    # 3. the repertoire
    dt = odo.control_dt
    duration = args.steps * dt
    axes = (Axis("forward speed (m/s)", -0.05, 0.25, 10), Axis("yaw rate (rad/s)", -0.25, 0.25, 10))
    rep_file = out / "repertoire.json"
    if rep_file.exists():
        doc = json.loads(rep_file.read_text())
        elites = [Elite(np.asarray(e["params"]), tuple(e["descriptor"]), e["fitness"], tuple(e["cell"]), e["prior"]) for e in doc["elites"]]
        info = doc["info"]
    else:
        n_eval = [0]

        def evaluate(batch):
            res = []
            for p in batch:
                r, truth, feats = rollout(intact, gait, p, derive_seed(tuning, "repertoire", n_eval[0]), args.steps, args.sigma, task, texture)
                n_eval[0] += 1
                fell = bool(r.fell or r.unstable)
                res.append((fitness_of(truth, task, gcfg.reward_scale, fell, gcfg.fall_penalty),  # the archive: the truth (offline design)
                            (float(r.y) / duration, float(r.yaw) / duration),
                            self_sensed(feats, fell)))  # the search's prior: as a trial will measure it
            return res

        def vary(p, rng):
            # one coefficient redrawn (the gait plugin's own mutation: the first of its proposals), or
            # now and then a gait from scratch
            if not hasattr(gait, "propose") or rng.random() < 0.2:
                return gait.random_params(rng)
            population = int(getattr(getattr(gait, "config", None), "from_scratch", 0)) + 2
            return np.asarray(gait.propose(np.asarray(p, np.float64), rng, population)[0], np.float64)

        t0 = time.perf_counter()
        elites, info = build_repertoire(evaluate, [np.asarray(gait.params)], vary, axes, batches=args.batches,
                                        batch_size=args.batch_size, rng=np.random.default_rng(derive_seed(tuning, "map-elites")),
                                        min_fitness=0.0)
        info["seconds"] = time.perf_counter() - t0
        rep_file.write_text(json.dumps({"info": info, "elites": [
            {"params": e.params.tolist(), "descriptor": list(e.descriptor), "fitness": e.fitness, "cell": list(e.cell), "prior": e.prior}
            for e in elites]}, indent=1))
    print(f"repertoire: {len(elites)} elites in {info['cells']} cells from {info['evaluations']} intact rollouts "
          f"({info['evaluations'] * duration / 60:.0f} min of simulated walking, {info.get('seconds', float('nan')):.0f} s)")

    # 4-5. per damage
    rows = []
    for path in args.scenarios:
        scn = load_scenario(path, registry=reg)
        damaged_ws = WorldSpec.from_scenario(scn, reg, simulator=damaged_simulator(scn, reg, scn.stages.adapt.damage))
        damaged = damaged_ws.world(randomize=False)
        t0 = time.perf_counter()
        log = []

        def trial(i, params, damaged=damaged, log=log):
            r, _, feats = rollout(damaged, gait, params, derive_seed(tuning, "trial", path.stem, len(log)), args.steps, args.sigma, task, texture)
            fell = bool(r.fell or r.unstable)  # sensed: the body's tilt past the limit
            f = self_sensed(feats, fell)
            log.append({"elite": i, "fitness": f, "true_y": float(r.y), "fell": fell})
            return f

        incumbent = None
        if args.incumbent:  # the gait walking when the damage struck: one trial, and the bar to beat
            incumbent = trial(-1, gait.params)
        found = search_repertoire(elites, axes, trial, budget=args.budget - bool(args.incumbent), length=args.length, incumbent=incumbent,
                                  alpha=args.alpha)
        search_s = time.perf_counter() - t0
        chosen = gait.params if found.chosen is None else elites[found.chosen].params
        n_trials = len(found.trials) + bool(args.incumbent)
        scores = {"intact": [], "damaged": [], "adapted": []}
        falls = {k: 0 for k in scores}
        worlds = {"intact": (intact_ws.build(), gait.params), "damaged": (damaged_ws.build(), gait.params), "adapted": (None, chosen)}
        worlds["adapted"] = (worlds["damaged"][0], chosen)
        for k in range(args.episodes):
            seed = derive_seed(confirm, "episode", k)
            for cond, (w, params) in worlds.items():
                r, _, _ = rollout(w, gait, params, seed, args.steps, 0.0, task, texture, schedule=w.schedule)
                scores[cond].append(float(r.score))
                falls[cond] += bool(r.fell or r.unstable)
        for w in (worlds["intact"][0], worlds["damaged"][0]):
            w.close()
        frac = ratio_interval(scores["adapted"], scores["damaged"], scores["intact"])
        robot_s = n_trials * duration
        rows.append({"damage": scn.name, "trials": n_trials, "robot_time_s": robot_s, "search_wall_s": search_s,
                     "stopped_by": found.stopped_by, "chosen": found.chosen, "incumbent_fitness": incumbent,
                     "chosen_descriptor": None if found.chosen is None else list(elites[found.chosen].descriptor),
                     "scores": scores, "falls": falls, "recovered": frac, "trial_log": log})
        m = {c: np.mean(v) for c, v in scores.items()}
        print(f"{scn.name}: {n_trials} trials ({robot_s / 60:.1f} min robot time, {found.stopped_by}; "
              f"{'kept the incumbent gait' if found.chosen is None else f'elite {found.chosen}'}); "
              f"intact {m['intact']:.2f}, damaged {m['damaged']:.2f}, adapted {m['adapted']:.2f}; "
              f"recovered {frac[0]:.2f} [{frac[1]:.2f}, {frac[2]:.2f}]", flush=True)
    (out / "recovery.json").write_text(json.dumps({"rows": rows, "standing_threshold_m": standing, "repertoire": info,
                                                    "args": {k: str(v) for k, v in vars(args).items()},
                                                    "seconds": time.perf_counter() - t_start}, indent=1))
    print()
    sys.stdout.write(render(rows, out / "recovery.json"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
