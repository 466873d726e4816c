"""A small quadruped URDF written by the tests (not the built-in robot: other link lengths, a
fixed camera link, asymmetric knee limits), with variants: a base that faces +x, a camera link
offset and yawed, a mesh foot named through ``package://``."""

from __future__ import annotations

import math
from pathlib import Path

LEG = """
  <link name="{leg}_hip"><inertial><mass value="0.05"/><inertia ixx="1e-5" iyy="1e-5" izz="1e-5" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="{hx} 0 0"/><geometry><box size="{l0} 0.02 0.02"/></geometry></collision></link>
  <link name="{leg}_thigh"><inertial><origin xyz="0 0 -{h1}"/><mass value="0.06"/><inertia ixx="2e-5" iyy="2e-5" izz="1e-5" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 -{h1}"/><geometry><box size="0.02 0.02 {l1}"/></geometry></collision></link>
  <link name="{leg}_shank"><inertial><origin xyz="0 0 -{h2}"/><mass value="0.05"/><inertia ixx="2e-5" iyy="2e-5" izz="1e-5" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 -{h2}"/><geometry><box size="0.02 0.02 {l2}"/></geometry></collision>
    <collision><origin xyz="0 0 -{l2}"/><geometry>{foot}</geometry></collision></link>
  <joint name="{leg}_abd" type="revolute"><parent link="{base}"/><child link="{leg}_hip"/><origin xyz="{x} {y} 0"/>
    <axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="{effort}" velocity="5"/></joint>
  <joint name="{leg}_hip_pitch" type="revolute"><parent link="{leg}_hip"/><child link="{leg}_thigh"/><origin xyz="{ex} 0 0" rpy="0.6 0 0"/>
    <axis xyz="1 0 0"/><limit lower="-1.2" upper="1.2" effort="{effort}" velocity="5"/></joint>
  <joint name="{leg}_knee" type="revolute"><parent link="{leg}_thigh"/><child link="{leg}_shank"/><origin xyz="0 0 -{l1}" rpy="-1.1 0 0"/>
    <axis xyz="1 0 0"/><limit lower="-0.3" upper="0.3" effort="{effort}" velocity="5"/></joint>
"""

LEGS = ("lh", "lf", "rf", "rh")
JOINTS = tuple(f"{leg}_{j}" for leg in LEGS for j in ("abd", "hip_pitch", "knee"))
SPHERE_FOOT = '<sphere radius="0.012"/>'
#: an octahedron of "radius" 0.012 m, the mesh foot's shape
OCTAHEDRON_OBJ = """v 0.012 0 0
v -0.012 0 0
v 0 0.012 0
v 0 -0.012 0
v 0 0 0.012
v 0 0 -0.012
f 1 3 5
f 3 2 5
f 2 4 5
f 4 1 5
f 3 1 6
f 2 3 6
f 4 2 6
f 1 4 6
"""


def write_urdf(path: Path, *, facing_x: bool = False, camera_offset=(0.0, 0.15, 0.03), camera_yaw: float = 0.0,
               effort: float = 2.0, mesh_foot: str | None = None) -> tuple[str, ...]:
    """Write the robot to ``path``; returns its joints in action order.

    ``facing_x``: the root link is a frame whose +x is the robot's forward (the legged body is
    welded to it turned by −90° about z), as the URDFs of real quadrupeds are written.
    ``mesh_foot``: a mesh filename (e.g. ``package://quadpkg/meshes/foot.obj``) for the feet."""
    l0, l1, l2 = 0.05, 0.1, 0.14
    foot = f'<mesh filename="{mesh_foot}"/>' if mesh_foot else SPHERE_FOOT
    legs = "".join(
        LEG.format(leg=leg, base="base", x=0.08 * sx, y=0.13 * sy, hx=sx * l0 / 2, ex=sx * l0, l0=l0, l1=l1, h1=l1 / 2,
                   l2=l2, h2=l2 / 2, foot=foot, effort=effort)
        for leg, (sx, sy) in zip(LEGS, ((-1, -1), (-1, 1), (1, 1), (1, -1)), strict=True))
    root = ""
    if facing_x:
        root = ('<link name="frame_x"><inertial><mass value="0.001"/><inertia ixx="1e-8" iyy="1e-8" izz="1e-8" ixy="0" ixz="0" iyz="0"/>'
                '</inertial></link>\n  <joint name="frame_to_base" type="fixed"><parent link="frame_x"/><child link="base"/>'
                f'<origin rpy="0 0 {-math.pi / 2}"/></joint>')
    cx, cy, cz = camera_offset
    text = f"""<?xml version="1.0"?>
<robot name="other_quad">
  {root}
  <link name="base"><inertial><mass value="1.2"/><inertia ixx="0.005" iyy="0.003" izz="0.007" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><geometry><box size="0.16 0.3 0.05"/></geometry></collision></link>
  <link name="cam"/>
  <joint name="cam_mount" type="fixed"><parent link="base"/><child link="cam"/><origin xyz="{cx} {cy} {cz}" rpy="0 0 {camera_yaw}"/></joint>
  {legs}
</robot>"""
    path.write_text(text)
    return JOINTS


def write_package_robot(root: Path) -> Path:
    """The robot as a ROS-style package ``<root>/quadpkg`` (``urdf/q.urdf``, its feet the mesh
    ``package://quadpkg/meshes/foot.obj``); returns the URDF's path."""
    pkg = root / "quadpkg"
    (pkg / "meshes").mkdir(parents=True)
    (pkg / "urdf").mkdir()
    (pkg / "meshes" / "foot.obj").write_text(OCTAHEDRON_OBJ)
    urdf = pkg / "urdf" / "q.urdf"
    write_urdf(urdf, mesh_foot="package://quadpkg/meshes/foot.obj")
    return urdf
