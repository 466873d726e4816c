"""Where collection's time goes: ``cProfile`` around the ``collect`` item of ``egoframe bench``.

    python benchmarks/profile_collect.py [--episodes 20] [--steps 100] [--top 25]

Runs the real collect stage (one worker, in this process: the dart robot, 128² camera, the
Table 1 randomizers on one texture, egoframe.bench.bench_scenario) under the profiler with one
torch and one OpenCV thread, prints the collection rate (samples per CPU-second), the machine,
and the functions with the most own time (DART's ``World.step``, the simulator's sub-step loop,
the camera's ``warpPerspective``, …). docs/performance.md, "Collection", reads one such profile.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import tempfile
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--steps", type=int, default=100, help="steps per episode")
    ap.add_argument("--top", type=int, default=25, help="functions listed")
    args = ap.parse_args()
    import cv2
    import torch

    from egoframe.bench import Suite, machine_line

    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    print(machine_line())
    with tempfile.TemporaryDirectory(prefix="egoframe-profile-") as d:
        suite = Suite(quick=True, scratch=Path(d))
        suite.size["collect"] = (args.episodes, args.steps)
        prof = cProfile.Profile()
        prof.enable()
        (result,) = suite.collect()
        prof.disable()
    print(f"{result.name}: {result.value:,.0f} {result.unit} — {result.notes}")
    pstats.Stats(prof).sort_stats("tottime").print_stats(args.top)


if __name__ == "__main__":
    main()
