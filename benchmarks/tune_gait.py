"""Hand-tuning aid for the cpg gait's built-in initial parameters on the dart robot.

Random search, then hill climbing, over one cpg layout with the action noise switched on,
scoring  min(clean speed, noisy speed) − lateral drift − falls  (all measured with the true
torso pose). The result is a starting point that the hill climbing of the gait stage then
refines; it is printed, not written anywhere.

    python benchmarks/tune_gait.py --layout trot --random 120 --rounds 10 --workers 2
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def score(world_spec, gait, params, seeds, sigma) -> dict:
    from egoframe.stages.gait import gait_episode, summarize

    clean = summarize([gait_episode(world_spec, gait, params, seeds[0], 56, "forward", 0.0, False)])
    noisy = summarize([gait_episode(world_spec, gait, params, s, 100, "forward", sigma, False) for s in seeds[1:]])
    s = min(clean["forward_speed_mps"], noisy["forward_speed_mps"]) - 0.5 * clean["lateral_drift_m"] / 14.0
    s -= 0.3 * max(0.0, noisy["fall_rate"] - 0.15) + (0.3 if clean["fall_rate"] else 0.0)
    return {"score": s, "clean": clean["forward_speed_mps"], "lat": clean["lateral_drift_m"],
            "noisy": noisy["forward_speed_mps"], "falls": noisy["fall_rate"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--layout", default="trot")
    ap.add_argument("--random", type=int, default=120)
    ap.add_argument("--rounds", type=int, default=10)
    ap.add_argument("--children", type=int, default=8)
    ap.add_argument("--noisy-episodes", type=int, default=3)
    ap.add_argument("--sigma", type=float, default=0.2)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--period", type=float, default=8.0)
    ap.add_argument("--initial", default=None, help="JSON list: starting parameters")
    ap.add_argument("--sim", default="{}", help="dart config overrides (JSON)")
    args = ap.parse_args()

    from egoframe.interfaces import Job
    from egoframe.registry import default_registry
    from egoframe.world import BuiltSpec, WorldSpec, resolve_spec
    from egoframe.scenario_schema import ComponentSpec
    from egoframe_cpg.config import CPGConfig
    from egoframe_cpg.gait import CPGGait
    from egoframe_local.config import LocalConfig
    from egoframe_local.executor import LocalExecutor

    reg = default_registry()
    sim_cfg = {"camera": {"enabled": False}, **json.loads(args.sim)}
    ws = WorldSpec(resolve_spec(ComponentSpec("simulator", "dart", sim_cfg), reg))
    init = tuple(json.loads(args.initial)) if args.initial else None
    gait = CPGGait(CPGConfig(layout=args.layout, period=args.period, initial=init))
    rng = np.random.default_rng(args.seed)
    seeds = list(range(1000, 1001 + args.noisy_episodes))
    ex = LocalExecutor(LocalConfig(workers=args.workers))
    lo, hi = gait.layout.low, gait.layout.high

    def evaluate(cands):
        return ex.map([Job(score, (ws, gait, c, seeds, args.sigma)) for c in cands])

    t0 = time.time()
    cands = [gait.params.copy()] + [gait.random_params(rng) for _ in range(args.random)]
    res = evaluate(cands)
    order = np.argsort([-r["score"] for r in res])
    parents = [(cands[i], res[i]) for i in order[:4]]
    print(f"random search {time.time() - t0:.0f} s; best {parents[0][1]}", flush=True)
    for rnd in range(args.rounds):
        kids = []
        for p, _ in parents:
            for _ in range(args.children // len(parents) or 1):
                kids.append(np.clip(p + rng.normal(0, 0.08, p.shape) * (hi - lo), lo, hi))
        kres = evaluate(kids)
        pool = parents + list(zip(kids, kres, strict=True))
        pool.sort(key=lambda x: -x[1]["score"])
        parents = pool[:4]
        print(f"round {rnd}: {time.time() - t0:.0f} s best {parents[0][1]}", flush=True)
    best = parents[0]
    print(json.dumps({"layout": args.layout, "period": args.period, "sim": sim_cfg, "params": [round(float(v), 4) for v in best[0]], **best[1]}))
    ex.close()


if __name__ == "__main__":
    main()
