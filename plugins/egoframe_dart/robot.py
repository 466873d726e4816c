"""Robot builders for the ``dart`` simulator: the parametric 12-DOF quadruped and URDF loading.

Imported only when a simulator is built (it imports dartpy).

Built-in robot (modelled on the reference system's V000_cam): a box torso, four legs
each with a lateral hip link (inner joint, axis along body y = abduction), a thigh (middle
joint, axis x = hip pitch) and a shank (outer joint, axis x = knee) ending in a sphere foot.
All collision geometry is boxes and spheres, which every DART collision detector handles
(dart_proto.md §1: FCL has no capsule).
"""

from __future__ import annotations

from pathlib import Path

import attrs
import dartpy as dart
import numpy as np

from egoframe.errors import ConfigError

from .config import DamageConfig, RobotSpec
from .urdf_info import read_urdf, resolve_urdf

#: Leg names in leg-major order (reference control.py).
LEG_NAMES = ("left_hind", "left_front", "right_front", "right_hind")
#: (side_x, side_y): -1 left / +1 right, -1 hind / +1 front.
LEG_SIDES = ((-1, -1), (-1, 1), (1, 1), (1, -1))
JOINT_KINDS = ("inner", "middle", "outer")


@attrs.define
class RobotModel:
    """A built robot: its skeleton and the handles the simulator needs."""

    skeleton: object
    base: object  # BodyNode whose pose and IMU are reported
    camera_body: object  # BodyNode the camera is mounted on
    joints: list  # 12 Joint objects in action order
    dof_indices: np.ndarray  # skeleton DOF index of each action joint
    collision_shape_nodes: list  # every ShapeNode with a collision aspect (friction is set on these)
    #: URDF effort limit of each action joint, N·m (NaN: none given); None for the built-in robot
    efforts: np.ndarray | None = None
    #: whether any collision shape is a mesh (slow with the ``dart`` collision detector)
    mesh_collisions: bool = False


def iso(translation=(0.0, 0.0, 0.0), rotation=None):
    T = dart.math.Isometry3()
    T.set_identity()
    if rotation is not None:
        T.set_rotation(np.asarray(rotation, dtype=float))
    T.set_translation(np.asarray(translation, dtype=float))
    return T


def axis_rotation(axis, angle: float) -> np.ndarray:
    """Rotation matrix about a unit axis (Rodrigues)."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * (K @ K)


def box_inertia(mass: float, size) -> np.ndarray:
    x, y, z = size
    return mass / 12.0 * np.diag([y * y + z * z, x * x + z * z, x * x + y * y])


def _add_box(body, size, offset, mass, color, collide=True):
    shape = dart.dynamics.BoxShape(np.asarray(size, dtype=float))
    sn = body.createShapeNode(shape)
    sn.setRelativeTransform(iso(offset))
    sn.createVisualAspect().setColor(np.asarray(color, dtype=float))
    if collide:
        sn.createCollisionAspect()
        sn.createDynamicsAspect()
    body.setInertia(dart.dynamics.Inertia(mass, np.asarray(offset, dtype=float), box_inertia(mass, size)))
    return sn


def _revolute(skel, parent, name, axis, T_parent, limit, mass_body_name):
    props = dart.dynamics.RevoluteJointProperties()
    props.mName = name
    props.mAxis = np.asarray(axis, dtype=float)
    props.mT_ParentBodyToJoint = T_parent
    props.mT_ChildBodyToJoint = iso()
    props.mPositionLowerLimits = np.array([-limit])
    props.mPositionUpperLimits = np.array([limit])
    props.mIsPositionLimitEnforced = True
    joint, body = skel.createRevoluteJointAndBodyNodePair(parent, props)
    body.setName(mass_body_name)
    return joint, body


def build_quadruped(spec: RobotSpec, damage: DamageConfig | None = None) -> RobotModel:
    """The built-in quadruped. ``damage.shank_scale`` shortens one shank; its mass and
    inertia are those of the shortened box (mass proportional to length)."""
    skel = dart.dynamics.Skeleton("egoframe_quadruped")
    _fj, torso = skel.createFreeJointAndBodyNodePair()
    torso.setName("torso")
    shapes = [_add_box(torso, spec.body_size, (0, 0, 0), spec.body_mass, (0.3, 0.3, 0.35))]
    if spec.body_com_z:  # the same box inertia about a lowered (or raised) centre of mass
        torso.setInertia(dart.dynamics.Inertia(spec.body_mass, np.array([0.0, 0.0, spec.body_com_z]),
                                               box_inertia(spec.body_mass, spec.body_size)))
    L0, L1, L2 = spec.link_lengths
    m0, m1, m2 = spec.link_masses
    w, r = spec.link_width, spec.foot_radius
    joints = []
    for leg, (sx, sy) in enumerate(LEG_SIDES):
        shank_len, shank_mass = L2, m2
        if damage is not None and damage.shank_scale is not None and damage.shank_scale.leg == leg:
            shank_len, shank_mass = L2 * damage.shank_scale.factor, m2 * damage.shank_scale.factor
        hip_xyz = (sx * spec.hip_position[0], sy * spec.hip_position[1], 0.0)
        # inner: abduction about ±y so that +q moves the foot outward on both sides
        ax0 = (0.0, -float(sx), 0.0)
        j0, b0 = _revolute(skel, torso, f"{LEG_NAMES[leg]}_inner", ax0,
                           iso(hip_xyz, axis_rotation(ax0, spec.neutral_abduction)), spec.joint_limit, f"{LEG_NAMES[leg]}_hip")
        shapes.append(_add_box(b0, (L0, w, w), (sx * L0 / 2, 0, 0), m0, (0.6, 0.6, 0.6)))
        ax1 = (1.0, 0.0, 0.0)  # +q swings the foot forward
        j1, b1 = _revolute(skel, b0, f"{LEG_NAMES[leg]}_middle", ax1,
                           iso((sx * L0, 0, 0), axis_rotation(ax1, spec.neutral_hip)), spec.joint_limit, f"{LEG_NAMES[leg]}_thigh")
        shapes.append(_add_box(b1, (w, w, L1), (0, 0, -L1 / 2), m1, (0.7, 0.5, 0.3)))
        ax2 = (-1.0, 0.0, 0.0)  # +q bends the knee (shank swings back)
        j2, b2 = _revolute(skel, b1, f"{LEG_NAMES[leg]}_outer", ax2,
                           iso((0, 0, -L1), axis_rotation(ax2, spec.neutral_knee)), spec.joint_limit, f"{LEG_NAMES[leg]}_shank")
        box_len = max(shank_len - r, 1e-3)
        shapes.append(_add_box(b2, (w, w, box_len), (0, 0, -box_len / 2), shank_mass, (0.3, 0.5, 0.7)))
        # inertia of the whole shank: a box of the (possibly shortened) full length
        b2.setInertia(dart.dynamics.Inertia(shank_mass, np.array([0, 0, -shank_len / 2]), box_inertia(shank_mass, (w, w, shank_len))))
        foot = b2.createShapeNode(dart.dynamics.SphereShape(r))
        foot.setRelativeTransform(iso((0, 0, -shank_len)))
        foot.createVisualAspect().setColor(np.array([0.1, 0.1, 0.1]))
        foot.createCollisionAspect()
        foot.createDynamicsAspect()
        shapes.append(foot)
        joints += [j0, j1, j2]
    dofs = np.array([j.getIndexInSkeleton(0) for j in joints], dtype=np.int64)
    return RobotModel(skel, torso, torso, joints, dofs, shapes)


#: parsed URDFs (path, size, mtime, and those of each mesh it names) → the skeleton as loaded;
#: each reset clones it instead of parsing the file and its meshes again (a mesh robot's parse
#: costs more than its settle), and an edited mesh is parsed afresh
_PARSED: dict[tuple, object] = {}


def _stamp(path: Path) -> tuple:
    st = path.stat()
    return str(path.resolve()), st.st_size, st.st_mtime_ns


def _parsed(p: Path, info):
    key = (_stamp(p), *sorted({_stamp(m.path) for m in info.meshes if m.path is not None}))
    skel = _PARSED.get(key)
    if skel is None:
        loader = dart.utils.DartLoader()
        loader.addPackageDirectory("", str(p.parent))
        for name, folder in info.packages.items():
            loader.addPackageDirectory(name, str(folder))
        skel = loader.parseSkeleton(dart.common.Uri("file://" + str(p.resolve())))
        if skel is None:
            raise ConfigError(f"dart: urdf: DART could not parse {p} (its XML reads, so look for an unsupported element or a broken mesh)")
        if len(_PARSED) >= 8:
            _PARSED.pop(next(iter(_PARSED)))
        _PARSED[key] = skel
    return skel


def load_urdf(path: str, joint_map, camera_link: str | None = None, base_link: str | None = None) -> RobotModel:
    """Any legged robot from a URDF (``path`` as :func:`~egoframe_dart.urdf_info.resolve_urdf`
    reads it). ``joint_map`` names the movable joints in action order. Position limits are
    switched on (DART leaves them off after loading), every collision shape gets a dynamics
    aspect (so friction can be set on it), and each joint's URDF effort limit is kept
    (``RobotModel.efforts``). A missing mesh, and a link mass or inertia DART cannot simulate
    (:meth:`~egoframe_dart.urdf_info.UrdfInfo.inertia_problems`), are named before DART is asked to parse."""
    if not joint_map:
        raise ConfigError("dart: urdf given without joint_map: list the robot's joints in action order")
    info = read_urdf(resolve_urdf(path))
    p = info.path
    missing = info.missing_meshes()
    if missing:
        m = missing[0]
        raise ConfigError(f"dart: urdf: {p.name}: mesh file {m.filename!r} (link {m.link}) not found; looked for {m.path}"
                          + (f" (and {len(missing) - 1} more missing)" if len(missing) > 1 else ""))
    inertia = info.inertia_problems()
    if inertia:
        raise ConfigError(f"dart: urdf: {inertia[0]}")
    skel = _parsed(p, info).clone()
    names = [skel.getJoint(i).getName() for i in range(skel.getNumJoints())]
    joints = []
    for name in joint_map:
        j = skel.getJoint(name) if name in names else None
        if j is None or j.getNumDofs() != 1:
            movable = [n for n in names if skel.getJoint(n).getNumDofs() == 1]
            raise ConfigError(f"dart: joint_map: '{name}' is not a 1-DOF joint of {p.name}; its 1-DOF joints: {', '.join(movable)}")
        j.setLimitEnforcement(True)
        joints.append(j)
    bodies = {skel.getBodyNode(i).getName(): skel.getBodyNode(i) for i in range(skel.getNumBodyNodes())}

    def body(name, what):
        if name is None:
            return skel.getRootBodyNode()
        if name not in bodies:
            raise ConfigError(f"dart: {what}: no link '{name}' in {p.name}; links: {', '.join(bodies)}")
        return bodies[name]

    shapes = []
    for b in bodies.values():
        for k in range(b.getNumShapeNodes()):
            sn = b.getShapeNode(k)
            if sn.hasCollisionAspect():
                if not sn.hasDynamicsAspect():
                    sn.createDynamicsAspect()
                shapes.append(sn)
    dofs = np.array([j.getIndexInSkeleton(0) for j in joints], dtype=np.int64)
    efforts = np.array([np.nan if info.joints[n].effort is None else info.joints[n].effort for n in joint_map]) \
        if all(n in info.joints for n in joint_map) else np.full(len(joint_map), np.nan)
    return RobotModel(skel, body(base_link, "base_link"), body(camera_link, "camera_link"), joints, dofs, shapes, efforts,
                      len(info.collision_meshes) > 0)


def build_ground(size: float, thickness: float = 0.1):
    """A static box whose top face is the plane z = 0."""
    g = dart.dynamics.Skeleton("ground")
    wj, gb = g.createWeldJointAndBodyNodePair()
    wj.setTransformFromParentBodyNode(iso((0.0, 0.0, -thickness / 2)))
    sn = gb.createShapeNode(dart.dynamics.BoxShape(np.array([size, size, thickness])))
    sn.createVisualAspect().setColor(np.array([0.5, 0.5, 0.5]))
    sn.createCollisionAspect()
    sn.createDynamicsAspect()
    g.setMobile(False)
    return g, sn


def lowest_point(shape_nodes) -> float:
    """Lowest world z over the bounding boxes of the given shape nodes."""
    zmin = np.inf
    for sn in shape_nodes:
        bb = sn.getShape().getBoundingBox()
        lo, hi = np.asarray(bb.getMin()), np.asarray(bb.getMax())
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        M = sn.getWorldTransform().matrix()
        if isinstance(sn.getShape(), dart.dynamics.SphereShape):
            z = M[2, 3] - sn.getShape().getRadius()
        else:
            z = float((corners @ M[:3, :3].T + M[:3, 3])[:, 2].min())
        zmin = min(zmin, z)
    return float(zmin)
