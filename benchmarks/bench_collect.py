"""Collection and gait-optimisation throughput, and the memory of a long collection.

    python benchmarks/bench_collect.py --steps 2000                 # collection at 1 and 2 workers
    python benchmarks/bench_collect.py --steps 0 --gait-generations 2   # hill climbing only
    python benchmarks/bench_collect.py --steps 20000 --workers 2 --memory-only

Runs the real ``collect`` and ``gait`` stages (``egoframe.pipeline.run_stage``) on a scenario (default
``scenarios/forward_rug.yaml``: the dart robot, 128×128 camera, Table 1 randomizers) with
the ``local`` executor. ``--steps`` is the collection budget in control steps (episodes of
``max_steps`` steps; an episode that falls is shorter, so the row count is reported as
measured). Prints one JSON line per measurement:

* samples/s at each worker count and the scaling efficiency (rate_N / (N · rate_1));
* the CPU time of the whole collection (this process and its workers, user + system,
  ``resource.getrusage``), as CPU-seconds per sample and samples per CPU-second — the
  per-core throughput, which does not depend on how loaded a shared machine is;
* the machine (CPU, cores, versions: ``egoframe.bench.machine_facts``, the harness that
  ``egoframe bench`` runs) and its load average before and after each measurement;
* hill-climbing generations per minute (population and rollout steps of the scenario, or
  ``--gait-population`` / ``--gait-rollout-steps``);
* peak resident memory of the parent and of the largest worker process
  (``resource.getrusage``; the workers are reaped at the end of each run, so
  ``RUSAGE_CHILDREN`` holds the largest worker's peak).
"""

from __future__ import annotations

import argparse
import json
import logging
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path

from egoframe.bench import cpu_seconds, load_avg, machine_facts

HERE = Path(__file__).resolve().parent
REPO = HERE.parent


def machine() -> dict:
    return machine_facts()


def load(scenario_path: str, overrides: list[str], workers: int):
    """The scenario with the local executor of ``workers`` workers."""
    from egoframe.registry import default_registry
    from egoframe.scenario import load_scenario

    return load_scenario(scenario_path, [*overrides, "executor.plugin=local", f"executor.workers={workers}"], registry=default_registry())


def run_one(stage: str, sc, out: Path, inputs: dict):
    """Run ``stage`` of ``sc`` into ``out`` (``egoframe.pipeline.run_stage``; the scenario's own seed,
    as these figures always used); its executor is closed (its workers reaped) when it returns."""
    from egoframe.pipeline import run_stage

    return run_stage(sc, stage, out, inputs=inputs, seed=sc.seed, log=logging.getLogger("bench"))


def maxrss_mib(who) -> float:
    return resource.getrusage(who).ru_maxrss / 1024.0  # Linux: KiB


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default=str(REPO / "scenarios" / "forward_rug.yaml"))
    ap.add_argument("--steps", type=int, default=2000, help="collection budget in control steps (0: skip)")
    ap.add_argument("--max-steps", type=int, default=100, help="steps per episode")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2], help="worker counts to measure")
    ap.add_argument("--gait-generations", type=int, default=0, help="hill-climbing generations to time (0: skip)")
    ap.add_argument("--gait-population", type=int, default=None)
    ap.add_argument("--gait-rollout-steps", type=int, default=None)
    ap.add_argument("--set", action="append", default=[], help="extra scenario overrides (key=value)")
    ap.add_argument("--keep", default=None, help="keep the run folders here")
    args = ap.parse_args()

    tmp = Path(args.keep or tempfile.mkdtemp(prefix="egoframe-bench-"))
    tmp.mkdir(parents=True, exist_ok=True)
    print(json.dumps({"machine": machine(), "scenario": args.scenario}), flush=True)

    # a gait artifact to collect with (generations=0: the built-in hand-tuned gait, verified briefly)
    gait_dir = tmp / "gait"
    gen = args.gait_generations
    gait_over = [*args.set, f"stages.gait.generations={gen}", "stages.gait.verify_episodes=2", "stages.gait.verify_steps=8"]
    if args.gait_population:
        gait_over.append(f"stages.gait.population={args.gait_population}")
    if args.gait_rollout_steps:
        gait_over.append(f"stages.gait.rollout_steps={args.gait_rollout_steps}")
    sc = load(args.scenario, [*gait_over, "stages.collect.max_steps=8"], max(args.workers))
    t0 = time.perf_counter()
    doc = run_one("gait", sc, gait_dir, {})
    if gen:
        cfg = sc.stages.gait
        print(json.dumps({
            "measure": "hill_climbing", "workers": max(args.workers), "generations": len(doc["history"]),
            "population": cfg.population, "rollout_steps": cfg.rollout_steps, "seconds": doc["seconds"],
            "generations_per_min": doc["generations_per_min"], "rollouts_per_s": doc["evaluations"] / doc["seconds"],
            "best_reward": doc["reward"], "stage_seconds": time.perf_counter() - t0,
        }), flush=True)

    if args.steps <= 0:
        return
    episodes = max(1, args.steps // args.max_steps)
    rates = {}
    for w in args.workers:
        out = tmp / f"collect-w{w}"
        shutil.rmtree(out, ignore_errors=True)
        over = [*args.set, f"stages.collect.episodes={episodes}", f"stages.collect.max_steps={args.max_steps}",
                "stages.collect.holdout_episodes=0", f"stages.collect.shards={2 * max(args.workers)}"]
        sc = load(args.scenario, over, w)
        load0 = load_avg()
        t0, c0 = time.perf_counter(), cpu_seconds()
        s = run_one("collect", sc, out, {"gait": gait_dir})  # reaps the workers: their CPU time is in RUSAGE_CHILDREN
        wall, cpu = time.perf_counter() - t0, cpu_seconds() - c0
        size = sum(f.stat().st_size for f in (out / "dataset").glob("*.npy"))
        rates[w] = s["rows"] / wall
        print(json.dumps({
            "measure": "collect", "workers": w, "episodes": s["episodes"], "rows": s["rows"], "falls": s["falls"],
            "mean_forward_mm_per_step": s["mean_forward_mm_per_step"],
            "collect_seconds": s["seconds"], "stage_seconds": wall, "samples_per_s": rates[w],
            "samples_per_s_per_worker": rates[w] / w, "cpu_seconds": cpu,
            "cpu_ms_per_sample": 1000 * cpu / max(s["rows"], 1), "samples_per_cpu_s": s["rows"] / cpu if cpu > 0 else None,
            "load_before": load0, "load_after": load_avg(), "dataset_mib": size / 2**20,
            "peak_rss_parent_mib": maxrss_mib(resource.RUSAGE_SELF),
            "peak_rss_largest_worker_mib": maxrss_mib(resource.RUSAGE_CHILDREN),
        }), flush=True)
        if not args.keep:
            shutil.rmtree(out, ignore_errors=True)
    if 1 in rates and len(rates) > 1:
        for w, r in rates.items():
            if w > 1:
                print(json.dumps({"measure": "scaling", "workers": w, "efficiency": r / (w * rates[1])}), flush=True)
    if not args.keep:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
