"""World benchmark: physics sub-steps/s, camera frames/s, full control steps/s, and the
hand-written trot used to show the robot can walk.

    python benchmarks/bench_world.py            # all sections
    python benchmarks/bench_world.py --quick    # fewer repetitions

Prints the figures (one process, one core) with the machine, its load and the versions; the
timer, the camera workload and the machine facts are the harness's (egoframe/bench.py, which
``egoframe bench`` runs as a fixed suite). Nothing here is a test.
"""

from __future__ import annotations

import argparse
import math
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

cv2.setNumThreads(1)

from egoframe.bench import Timer, load_avg, machine_line, noise_texture, time_camera  # noqa: E402
from egoframe.randomization import RandomizationSchedule  # noqa: E402
from egoframe.registry import Registry  # noqa: E402
from egoframe_dart.config import CameraConfig, DartConfig, ImuConfig  # noqa: E402
from egoframe_dart.simulator import DartSimulator  # noqa: E402

#: Hand-written trot (see docs/world.md): T (control steps), hip amplitude, knee amplitude,
#: knee phase, front hip offset, hind hip offset, knee offset, abduction offset (rad).
TROT = dict(T=4, hip_a=0.676, knee_a=0.297, knee_phase=0.723, hip_c_front=0.005, hip_c_hind=-0.155, knee_c=-0.172, abd_c=0.3)
#: A faster gait found without a body-height term: a belly crawl (torso at z ~ 0.06 m, legs
#: splayed ~0.87 rad) — kept to show the pitfall, not as a gait to use.
CRAWL = dict(T=6, hip_a=0.758, knee_a=0.193, knee_phase=1.332, hip_c_front=0.357, hip_c_hind=0.109, knee_c=0.169, abd_c=0.696)


def rate(n, t: Timer) -> str:
    return t.rate(n)


def trot_action(t: int, p=TROT) -> np.ndarray:
    q = np.zeros(12)
    for leg in range(4):  # diagonal pairs in phase: legs 0 (LH) & 2 (RF), 1 (LF) & 3 (RH)
        ph = 2 * math.pi * t / p["T"] + (0.0 if leg in (0, 2) else math.pi)
        q[3 * leg] = p["abd_c"]
        q[3 * leg + 1] = (p["hip_c_front"] if leg in (1, 2) else p["hip_c_hind"]) + p["hip_a"] * math.sin(ph)
        q[3 * leg + 2] = p["knee_c"] + p["knee_a"] * math.sin(ph + p["knee_phase"])
    return np.clip(q / (math.pi / 3), -1, 1)


def bench_physics(n_steps):
    sim = DartSimulator(DartConfig(camera=CameraConfig(enabled=False), imu=ImuConfig(preset="ideal")))
    sim.reset(0)
    with Timer() as tm:
        for t in range(n_steps):
            sim.step(trot_action(t))
    return tm


def bench_camera(n_frames, antialias=True):
    return rate(n_frames, time_camera(n_frames, noise_texture(), antialias=antialias))


def bench_full(n_steps):
    reg = Registry.from_entry_points()
    sim = DartSimulator(DartConfig())
    sim.set_texture(noise_texture())
    rands = [reg.build("randomizer", name) for name in reg.names("randomizer")]
    sched = RandomizationSchedule(sim, rands, include_training_augmentation=True)
    rng = np.random.default_rng(0)
    steps, ep = 0, 0
    t0 = time.perf_counter()
    sched.begin_episode(ep)
    sim.reset(ep)
    t_first = time.perf_counter() - t0
    tm = Timer().__enter__()
    for t in range(n_steps):
        o = sim.step(np.clip(trot_action(t) + rng.normal(0, 0.2, 12), -1, 1))
        steps += 1
        if o.done or steps >= 100:
            ep += 1
            steps = 0
            sched.begin_episode(ep)
            sim.reset(ep)
    tm.__exit__()
    return tm, [r.name for r in rands], t_first


def trot_speed(seeds, steps=100, sigma=0.0, friction=None, gait=TROT):
    out = []
    for s in seeds:
        sim = DartSimulator(DartConfig(camera=CameraConfig(enabled=False)))
        if friction is not None:
            sim.knobs.friction = friction
        rng = np.random.default_rng(s)
        o = sim.reset(s)
        p0 = o.base_pose.copy()
        n = 0
        zs = []
        for t in range(steps):
            o = sim.step(np.clip(trot_action(t, gait) + rng.normal(0, sigma, 12), -1, 1))
            zs.append(o.base_pose[2])
            n += 1
            if o.done:
                break
        from egoframe.records import heading_of, quat_to_matrix

        d = o.base_pose[:3] - p0[:3]
        yaw = heading_of(quat_to_matrix(o.base_pose[3:]))
        out.append((d[1] / (n * 0.25), d[0] / (n * 0.25), math.degrees(yaw), o.done, n, float(np.mean(zs))))
    return out


def nan_check(n_steps):
    """Random actions in [-1, 1]^12 for n_steps control steps (episodes of at most 100
    steps, new seed each): count observations with a NaN/inf and unstable flags."""
    sim = DartSimulator(DartConfig(camera=CameraConfig(enabled=False)))
    rng = np.random.default_rng(0)
    sim.reset(0)
    bad = unstable = falls = 0
    ep, steps = 0, 0
    for _ in range(n_steps):
        o = sim.step(rng.uniform(-1, 1, 12))
        steps += 1
        bad += int(not all(np.isfinite(getattr(o, k)).all() for k in ("imu", "joint_positions", "base_pose", "motion")))
        unstable += int(o.unstable)
        falls += int(o.fallen)
        if o.done or steps >= 100:
            ep += 1
            steps = 0
            sim.reset(ep)
    return bad, unstable, falls, ep


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--walk-only", action="store_true", help="only the gait section")
    ap.add_argument("--nan-check", type=int, default=0, metavar="N", help="only run N random-action control steps")
    args = ap.parse_args()
    if args.nan_check:
        bad, unstable, falls, eps = nan_check(args.nan_check)
        print(f"{args.nan_check} random-action control steps, {eps + 1} episodes: {bad} observations with NaN/inf, "
              f"{unstable} flagged unstable, {falls} episodes ended by a fall")
        return
    k = 0.25 if args.quick else 1.0
    print(machine_line())
    print("(wall-clock figures drop when other processes share the cores; per CPU-second figures do not)")
    n = int(400 * k)
    if args.walk_only:
        return walk(k)
    tm = bench_physics(n)
    print(f"physics (trot, SERVO, IMU read, no camera): sub-steps {rate(n * 60, tm)}; control steps {rate(n, tm)}")
    print(f"camera 128x128, 4096^2 texture, anti-aliased: frames {bench_camera(int(4000 * k))}")
    print(f"camera 128x128, 4096^2 texture, no anti-aliasing: frames {bench_camera(int(4000 * k), antialias=False)}")
    tm, names, t_first = bench_full(n)
    print(f"full control steps (camera 5 frames/step + IMU mpu6050 + randomizers {names}): {rate(n, tm)}")
    print(f"  first reset incl. texture pyramid: {t_first * 1000:.0f} ms")
    print(f"load average at the end: {(load_avg() or ['?'])[0]}")
    walk(k)


def walk(k):
    for gname, gait in (("TROT", TROT), ("CRAWL", CRAWL)):
        print(f"{gname} = {gait}")
        for sigma in (0.0, 0.2):
            res = trot_speed(range(int(8 * k) or 2), sigma=sigma, gait=gait)
            v = np.array([r[0] for r in res])
            falls = sum(r[3] for r in res)
            yaw = np.array([r[2] for r in res])
            print(f"  sigma {sigma}, {len(res)} episodes x 100 steps: forward {v.mean():.3f} m/s (min {v.min():.3f}), lateral "
                  f"{np.mean([r[1] for r in res]):.3f} m/s, |heading| at the end {np.abs(yaw).mean():.1f} deg, falls {falls}/{len(res)}, mean torso z {np.mean([r[5] for r in res]):.3f} m")
        for mu in (0.5, 0.99):
            res = trot_speed(range(2), sigma=0.2, friction=mu, gait=gait)
            print(f"  sigma 0.2, friction {mu}: forward {np.mean([r[0] for r in res]):.3f} m/s, falls {sum(r[3] for r in res)}/{len(res)}")


if __name__ == "__main__":
    main()
