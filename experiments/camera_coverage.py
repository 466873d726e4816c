"""Which ground the egocentric camera sees, relative to the feet, and how many control steps
ahead of them that ground is at a given walking speed.

    python experiments/camera_coverage.py                   # the built-in robot, default mount
    python experiments/camera_coverage.py --robot a1 --speed 0.2

Prints the ground distance ahead of the torso centre and the width of the bottom, centre and
top image rows, the feet's positions, and the steps until the front and hind feet reach the
nearest and farthest ground in view (robot standing at its neutral stance after reset).
"""

from __future__ import annotations

import argparse

import numpy as np

from egoframe.registry import default_registry
from egoframe.sensors.ground_camera import intrinsics


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robot", default="dart", help="simulator plugin (default: dart, the built-in robot)")
    ap.add_argument("--speed", type=float, default=0.1, help="walking speed, m/s (default 0.1: the main job's gait with noise)")
    args = ap.parse_args()
    sim = default_registry().build("simulator", args.robot, {})
    sim.reset(0)
    c = sim.config.camera
    cam_body = sim._robot.camera_body.getWorldTransform().matrix()
    T = cam_body @ sim._T_bc
    Ki = np.linalg.inv(intrinsics(c.width, c.height, c.vfov_deg))
    R_fwd = sim._R_fwd if sim._R_fwd is not None else np.eye(3)
    base = sim._robot.base.getWorldTransform()
    R_wb = base.rotation() @ R_fwd
    origin = base.translation()

    def ahead(u, v):
        d = T[:3, :3] @ (Ki @ np.array([u, v, 1.0]))
        p = T[:3, 3] + (-T[2, 3] / d[2]) * d
        return R_wb.T @ (p - origin)  # robot frame: x right, y forward

    feet = np.array([R_wb.T @ (sn.getWorldTransform().translation() - origin) for sn in sim._feet])
    front, hind = feet[:, 1].max(), feet[:, 1].min()
    step_m = args.speed * sim.control_dt
    print(f"robot {args.robot}: camera {T[2, 3]:.3f} m above the ground, pitched {c.pitch_down_deg:g}° down, vfov {c.vfov_deg:g}°; "
          f"feet at y = {', '.join(f'{y:+.3f}' for y in feet[:, 1])} m; {args.speed:g} m/s = {1000 * step_m:.1f} mm per {sim.control_dt:g} s step")
    for v, name in ((c.height - 1, "bottom"), ((c.height - 1) / 2, "centre"), (0, "top")):
        mid, left, right = ahead((c.width - 1) / 2, v), ahead(0, v), ahead(c.width - 1, v)
        print(f"  {name:>6} row: {mid[1]:.3f} m ahead of the torso centre ({mid[1] - front:.3f} m ahead of the front feet), "
              f"{right[0] - left[0]:.3f} m wide; front feet reach it in {(mid[1] - front) / step_m:.0f} steps, hind feet in "
              f"{(mid[1] - hind) / step_m:.0f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
