"""Noise-aware search for the dart robot's default trot (servo gain, joint speed, period and
the cpg ``trot`` layout), as the earlier feasibility trial did: random candidates × a few noisy episodes,
then hill climbing with more episodes, every candidate scored WITH σ action noise on every
joint and the Table-1 physics randomizers (friction U[0.5, 0.99], per-joint torque limit
U[1.5, 2] N·m per step, joint position noise N(0, 0.05) rad per step).

Score (m/s): min(clean speed, noisy distance / nominal noisy time) − 0.5·clean lateral speed
− 0.4·max(0, fall rate − 0.05) − 5·max(0, 0.13 m − mean torso z). A torso lower than
``--min-z`` (0.08 m: the body box would be near the ground) counts as a fall, so belly
crawling cannot win. Noisy distance is divided by the *nominal* episode time, so an early
fall also costs speed.

The result (JSON on the last line) is a starting point: put ``params`` into
``LAYOUTS["trot"].initial`` (plugins/egoframe_cpg/gait.py), ``period`` into ``CPGConfig``
and ``kv``/``max_joint_speed`` into ``DartConfig``; then verify with
experiments/verify_gait.py (the real gait stage with the scenario's randomizers).

    python experiments/tune_gait.py --random 160 --rounds 8 --workers 2
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from egoframe.seeding import tuning_seeds

# searched: name, low, high
SPACE = (
    ("kv", 1.0, 4.0),
    ("max_joint_speed", 1.0, 3.0),
    ("period", 3.5, 8.0),
    ("inner_splay", 0.0, 0.6),
    ("inner_amp", -0.2, 0.2),
    ("middle_off", -0.5, 0.5),
    ("middle_amp", 0.2, 1.0),
    ("middle_front_hind", 0.15, 0.5),  # front feet ahead, hind feet behind: the pitch margin
    ("outer_off", -0.6, 0.6),
    ("outer_amp", 0.0, 0.8),
    ("outer_lag", 0.0, 2 * math.pi),
    ("body_com_z", -0.04, 0.0),
)
LOW = np.array([s[1] for s in SPACE])
HIGH = np.array([s[2] for s in SPACE])


def trot_params(x) -> list[float]:
    """The cpg trot layout's 10 parameters of a search vector (pair phase π, no trim)."""
    return [float(v) for v in x[3:11]] + [math.pi, 0.0]


_SIMS: dict = {}


def _sim(kv, vmax, robot_over):
    from egoframe_dart.config import CameraConfig, DartConfig, RobotSpec
    from egoframe_dart.simulator import DartSimulator

    key = (round(kv, 6), round(vmax, 6), json.dumps(robot_over, sort_keys=True))
    if key not in _SIMS:
        robot = RobotSpec(**{k: tuple(v) if isinstance(v, list) else v for k, v in robot_over.items()})
        _SIMS.clear()
        _SIMS[key] = DartSimulator(DartConfig(kv=kv, max_joint_speed=vmax, robot=robot, camera=CameraConfig(enabled=False)))
    return _SIMS[key]


def episode(x, seed, steps, sigma, randomize, robot_over=None, min_z=0.08) -> dict:
    """One episode of search vector x; displacement in the start heading frame."""
    from egoframe_cpg.gait import _expand_trot

    x = np.asarray(x, float)
    robot_over = dict(robot_over or {})
    if len(x) > 11:
        robot_over["body_com_z"] = round(float(x[11]), 4)
    sim = _sim(float(x[0]), float(x[1]), robot_over)
    period = float(x[2])
    a, b, c = _expand_trot(np.asarray(trot_params(x)))
    rng = np.random.default_rng(np.random.SeedSequence([seed, 77]))
    k = sim.knobs
    if randomize:
        k.friction = float(rng.uniform(0.5, 0.99))
        k.position_noise_std = 0.05
    else:
        k.friction, k.position_noise_std, k.torque_limit = None, None, None
    obs = sim.reset(seed)
    p0 = np.asarray(obs.base_pose[:2])
    zs, fell, n = [], False, 0
    for t in range(steps):
        if randomize:
            k.torque_limit = rng.uniform(1.5, 2.0, 12)
        act = a * np.sin(2 * np.pi * (t % period) / period + b) + c
        act = np.clip(act, -1, 1)
        if sigma > 0:
            act = np.clip(act + rng.normal(0, sigma, 12), -1, 1)
        obs = sim.step(act)
        n += 1
        zs.append(obs.base_pose[2])
        if obs.fallen or obs.unstable or obs.base_pose[2] < min_z:
            fell = True
            break
    d = np.asarray(obs.base_pose[:2]) - p0  # start heading is +y (spawned straight)
    return {"dx": float(d[0]), "dy": float(d[1]), "fell": fell, "steps": n, "z": float(np.mean(zs)), "zmin": float(np.min(zs))}


def score(x, seeds, sigma, steps=100, robot_over=None) -> dict:
    clean = episode(x, seeds[0], 56, 0.0, False, robot_over)
    noisy = [episode(x, s, steps, sigma, True, robot_over) for s in seeds[1:]]
    dt = 0.25
    v_clean = clean["dy"] / (56 * dt)
    lat_clean = abs(clean["dx"]) / (56 * dt)
    v_noisy = sum(e["dy"] for e in noisy) / (len(noisy) * steps * dt)
    falls = float(np.mean([e["fell"] for e in noisy]))
    z = float(np.mean([clean["z"]] + [e["z"] for e in noisy]))
    s = min(v_clean, v_noisy) - 0.5 * lat_clean - 0.4 * max(0.0, falls - 0.05) - 5 * max(0.0, 0.13 - z)
    s -= 0.3 if clean["fell"] else 0.0
    return {"score": s, "clean": v_clean, "lat": lat_clean, "noisy": v_noisy, "falls": falls, "z": z}


def _job(args):
    return score(*args)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--random", type=int, default=160)
    ap.add_argument("--step", type=float, default=0.06, help="hill-climbing mutation std, relative to each range")
    ap.add_argument("--rounds", type=int, default=8)
    ap.add_argument("--children", type=int, default=8)
    ap.add_argument("--noisy-episodes", type=int, default=3)
    ap.add_argument("--climb-episodes", type=int, default=6)
    ap.add_argument("--sigma", type=float, default=0.2)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--start", default=None, help="JSON list of search vectors to include")
    ap.add_argument("--robot", default="{}", help="RobotSpec overrides (JSON)")
    args = ap.parse_args()
    import multiprocessing as mp

    robot_over = json.loads(args.robot)
    rng = np.random.default_rng(args.seed)
    pool = mp.get_context("fork").Pool(args.workers)
    t0 = time.time()
    starts = [np.asarray(v, float) for v in json.loads(args.start)] if args.start else []
    cands = starts + [rng.uniform(LOW, HIGH) for _ in range(args.random)]
    seeds = tuning_seeds(args.seed, "tune_gait", args.noisy_episodes + 1)
    res = pool.map(_job, [(c, seeds, args.sigma, 100, robot_over) for c in cands], chunksize=1)
    order = np.argsort([-r["score"] for r in res])
    print(f"random search {time.time() - t0:.0f} s", flush=True)
    for i in order[:6]:
        print(" ", {k: round(float(v), 3) for k, v in res[i].items()}, np.round(cands[i], 3).tolist(), flush=True)
    # re-score the top 4 with more episodes, then climb
    calls = [0]

    def rescore(xs):
        calls[0] += 1
        sd = tuning_seeds(args.seed, f"tune_gait.rescore{calls[0]}", args.climb_episodes + 1)
        return pool.map(_job, [(x, sd, args.sigma, 100, robot_over) for x in xs], chunksize=1)

    top = [cands[i] for i in order[: min(4, len(cands))]]
    parents = list(zip(top, rescore(top), strict=True))
    for rnd in range(args.rounds):
        parents.sort(key=lambda p: -p[1]["score"])
        kids = []
        for j in range(args.children):
            p = parents[j % len(parents)][0] if j < args.children - 2 else parents[0][0]
            kids.append(np.clip(p + rng.normal(0, args.step, p.shape) * (HIGH - LOW), LOW, HIGH))
        allx = [p for p, _ in parents] + kids  # parents re-scored on fresh seeds (no lucky survivors)
        allr = rescore(allx)
        pool_ = list(zip(allx, allr, strict=True))
        pool_.sort(key=lambda p: -p[1]["score"])
        parents = pool_[:4]
        b = parents[0]
        print(f"round {rnd}: {time.time() - t0:.0f} s best {({k: round(v, 3) for k, v in b[1].items()})} {np.round(b[0], 3).tolist()}", flush=True)
    best = parents[0]
    x = best[0]
    print(json.dumps({"kv": float(x[0]), "max_joint_speed": float(x[1]), "period": float(x[2]), "params": [round(v, 4) for v in trot_params(x)],
                      "x": [round(float(v), 4) for v in x], **best[1], "seconds": time.time() - t0}))
    pool.close()


if __name__ == "__main__":
    main()
