"""What computing the stage keys costs: every stage of a scenario, in a fresh process (the
first computation hashes the plugins' sources) and again (files only stat-ed), and the part
spent on the plugins' code identities (egoframe.code_identity).

    python benchmarks/bench_stage_keys.py [scenarios/forward_rug.yaml] [--repeat 20]
"""

from __future__ import annotations

import argparse
import statistics
import time


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default="scenarios/forward_rug.yaml")
    ap.add_argument("--repeat", type=int, default=20)
    args = ap.parse_args()

    from egoframe.pipeline import Pipeline
    from egoframe.registry import default_registry
    from egoframe.scenario import load_scenario

    reg = default_registry()
    scn = load_scenario(args.scenario, registry=reg)
    pipe = Pipeline(scn, runs_root="/tmp/bench_stage_keys", run_id="bench", registry=reg)

    def all_keys() -> float:
        t = time.perf_counter()
        pipe.keys.clear()
        for s in pipe.stages:
            pipe.keys[s.name] = pipe.stage_key(s)
        return time.perf_counter() - t

    def identities() -> float:
        t = time.perf_counter()
        for s in pipe.stages:
            pipe.code_identities(s)
        return time.perf_counter() - t

    first = all_keys()
    again = [all_keys() for _ in range(args.repeat)]
    ident = [identities() for _ in range(args.repeat)]
    from egoframe.bench import machine_line

    print(machine_line())
    print(f"{args.scenario}: {len(pipe.stages)} stage keys")
    print(f"  first computation in this process: {1000 * first:.1f} ms (hashes the plugins' sources)")
    print(f"  later computations: median {1000 * statistics.median(again):.1f} ms (max {1000 * max(again):.1f})")
    print(f"  of which the plugins' code identities: median {1000 * statistics.median(ident):.1f} ms")


if __name__ == "__main__":
    main()
