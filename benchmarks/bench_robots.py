"""Robot benchmark: the CPU cost of a full control step (physics, 128² camera, IMU, every
randomizer's knobs) for the built-in robot and each URDF preset, walking the cpg trot, and the
cost of a reset (URDF parse or clone, settle).

    python benchmarks/bench_robots.py                 # every robot whose URDF is installed
    python benchmarks/bench_robots.py --steps 50 a1   # fewer steps, one robot (and the built-in)

Prints one row per robot with its ratio to the built-in robot, the machine, its load and the
versions. One process, one core. Nothing here is a test.
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import cv2  # noqa: E402

cv2.setNumThreads(1)

from egoframe.bench import Timer, load_avg, machine_line  # noqa: E402
from egoframe.registry import default_registry  # noqa: E402

ROBOTS = ("dart", "a1", "laikago", "mini_cheetah")


def measure(reg, robot: str, steps: int, texture) -> dict:
    sim = reg.build("simulator", robot, {})
    sim.set_texture(texture)
    gait = reg.build("gait", "cpg", {})
    with Timer() as first:
        sim.reset(0)
    with Timer() as again:
        sim.reset(1)
    falls = 0
    with Timer() as tm:
        for t in range(steps):
            o = sim.step(gait.action(t))
            if o.fallen:
                falls += 1
                sim.reset(2 + t)
    return {"robot": robot, "first_reset_s": first.cpu, "reset_s": again.cpu, "step_ms": 1000 * tm.cpu / steps, "falls": falls,
            "detector": sim.config.collision_detector}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("robots", nargs="*", help=f"robots to time besides the built-in one (default: {', '.join(ROBOTS[1:])})")
    ap.add_argument("--steps", type=int, default=200, help="control steps per robot (default 200)")
    args = ap.parse_args(argv)
    reg = default_registry()
    texture = reg.build("texture", "grass", {"size": 512}).generate(0)
    robots = ["dart", *[r for r in (args.robots or ROBOTS[1:]) if r != "dart"]]
    print(machine_line())
    base = None
    for robot in robots:
        try:
            r = measure(reg, robot, args.steps, texture)
        except Exception as exc:  # noqa: BLE001 - e.g. the robots extra is not installed: say so, go on
            print(f"{robot:>13}: skipped ({type(exc).__name__}: {exc})")
            continue
        base = base or r["step_ms"]
        print(f"{robot:>13}: {r['step_ms']:6.1f} ms CPU per control step ({1000 / r['step_ms']:5.1f} steps per CPU-second, "
              f"{r['step_ms'] / base:4.2f}x the built-in robot), reset {r['reset_s']:.2f} s (first {r['first_reset_s']:.2f} s), "
              f"detector {r['detector']}, falls {r['falls']} in {args.steps} steps")
    print(f"load average at the end: {(load_avg() or ['?'])[0]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
