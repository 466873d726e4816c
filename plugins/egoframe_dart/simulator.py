"""DartSimulator: dartpy physics + the built-in quadruped (or a URDF) + ground camera + IMU.

One control step = ``substeps`` physics sub-steps of ``dt``. At every sub-step the SERVO
velocity command ``clip(kv·(target − q), ±max_joint_speed)`` is re-sent (``World.step``
clears commands), the world steps, and the torso IMU is sampled. Frames are captured after
the sub-steps listed in ``frame_substeps`` (default 20, 30, 40, 50, 60: five frames 10
sub-steps apart ending at the step's end). Observation t therefore carries the frames and
IMU of step t; a model predicting step t+1 uses observation t (= "the frames of step t−1"
relative to the step being predicted, as in the reference).
"""

from __future__ import annotations

import logging
import math

import dartpy as dart
import numpy as np

from egoframe.errors import ConfigError
from egoframe.interfaces import Simulator
from egoframe.interfaces.randomizer import WorldKnobs
from egoframe.randomization import check_knobs
from egoframe.records import Observation, motion_target
from egoframe.sensors.ground_camera import (
    GroundCamera,
    Placement,
    camera_rotation,
    cv_single_thread,
    world_to_texel,
)
from egoframe.sensors.imu import ImuModel, spec_from

from .config import DartConfig
from .robot import build_ground, build_quadruped, load_urdf, lowest_point

_GRAVITY = np.array([0.0, 0.0, -9.81])
log = logging.getLogger("egoframe")


def forward_rotation(axis: str) -> np.ndarray | None:
    """The rotation (link ← robot frame) whose columns are the robot's right (+x), forward
    (+y) and up (+z) axes in the base link's coordinates, for a link whose ``axis`` points
    forward; None for "+y" (no turn)."""
    if axis == "+y":
        return None
    sign = -1.0 if axis[0] == "-" else 1.0
    fwd = sign * (np.array([1.0, 0, 0]) if axis[1] == "x" else np.array([0.0, 1, 0]))
    up = np.array([0.0, 0, 1])
    return np.column_stack([np.cross(fwd, up), fwd, up])
_DETECTORS = {
    "dart": lambda: dart.collision.DARTCollisionDetector(),
    "fcl": lambda: dart.collision.FCLCollisionDetector(),
    "bullet": lambda: dart.collision.BulletCollisionDetector(),
    "ode": lambda: dart.collision.OdeCollisionDetector(),
}


def _quat_wxyz(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's method)."""
    t = np.trace(R)
    if t > 0:
        s = math.sqrt(t + 1.0) * 2
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2]) * 2
        q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif R[1, 1] > R[2, 2]:
        s = math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2]) * 2
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1]) * 2
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    q = np.array(q)
    return q / np.linalg.norm(q) * (1 if q[0] >= 0 else -1)


def tilt_angles(R: np.ndarray) -> tuple[float, float]:
    """(roll, pitch) of a torso rotation in the robot convention: roll about the forward
    (+y) axis, pitch about the right (+x) axis; R = Rz(yaw)·Ry(roll)·Rx(pitch)."""
    roll = math.asin(max(-1.0, min(1.0, -R[2, 0])))
    pitch = math.atan2(R[2, 1], R[2, 2])
    return roll, pitch


class DartSimulator(Simulator):
    """The ``dart`` simulator plugin (see :class:`~egoframe_dart.config.DartConfig`)."""

    name = "dart"

    def __init__(self, config: DartConfig | None = None):
        cfg = config or DartConfig()
        if not isinstance(cfg, DartConfig):
            raise ConfigError(f"dart: expected a DartConfig, got {type(cfg).__name__}")
        self.config = cfg
        # the rules between settings (frame sub-steps within substeps, joint_map with urdf, one torque
        # limit per joint, damaged joints that exist) are DartConfig's own: checked when it is made
        self.n_joints = cfg.n_joints
        self.imu_spec = spec_from(cfg.imu.preset, **{k: getattr(cfg.imu, k) for k in (
            "rate_hz", "gyro_noise_density", "accel_noise_density", "gyro_bias_std", "accel_bias_std",
            "gyro_bias_walk", "accel_bias_walk", "gyro_lsb", "accel_lsb", "gyro_range", "accel_range")})
        self.control_dt = cfg.dt * cfg.substeps
        self.frames_per_step = len(cfg.frame_substeps)
        self.imu_samples_per_step = cfg.substeps
        self.frame_shape = (cfg.camera.height, cfg.camera.width)
        self._joint_neutral = None if cfg.joint_neutral is None else np.asarray(cfg.joint_neutral, np.float64)
        self._joint_scale = None if cfg.joint_scale is None else np.asarray(cfg.joint_scale, np.float64)
        self._R_fwd = forward_rotation(cfg.forward_axis)
        self._mesh_warned = False
        self.knobs = WorldKnobs()
        self.frame_hook = None
        self.step_hook = None
        #: when True, every observation's ``info["links"]`` holds the robot's link points in the
        #: world frame (for drawing it from outside; see :meth:`_link_points`). Off by default:
        #: nothing is computed then.
        self.record_links = False
        self._link_layout = None
        self._texture = None
        self._camera = None  # built lazily (it holds a texture pyramid)
        self._camera_key = None
        self._world = None
        self._ground_map = None

    # ------------------------------------------------------------------ pickling
    def __getstate__(self):
        state = self.__dict__.copy()
        for k in ("_world", "_robot", "_ground_shape", "_camera", "_camera_key", "_camera_cache", "_imu", "_torso_T", "_link_layout",
                  "_feet", "_foot_shapes", "_ground_map"):
            state.pop(k, None)
        state["_world"] = None
        state["_camera"] = None
        state["_camera_key"] = None
        state["_link_layout"] = None
        state["_ground_map"] = None
        return state

    # ------------------------------------------------------------------ interface
    def set_texture(self, texture) -> None:
        self._texture = texture

    def reset(self, seed: int) -> Observation:
        cfg = self.config
        # every knob in its range (finite; friction > 0, torque limit/scale and noise >= 0, crop in
        # (0, 1], one torque value or one per joint): a knob set by hand is named here (a
        # randomizer's, by the schedule, right after it set it)
        check_knobs(self.knobs, self.n_joints, "dart")
        ss = np.random.SeedSequence([int(seed) & 0xFFFFFFFFFFFFFFFF, 0x44415254])
        noise_ss, imu_ss = ss.spawn(2)
        self._rng = np.random.default_rng(noise_ss)
        self._build_world()
        self._setup_camera()
        self._imu = ImuModel(self.imu_spec, 1.0 / cfg.dt)
        self._imu.begin_episode(np.random.default_rng(imu_ss))
        self._step_index = -1  # frames of the settling period are reported to frame_hook as step -1
        self._done_obs = None
        self._applied_limits = None
        self._apply_torque_limits(None, None)
        n = max(cfg.settle_substeps, 1) if cfg.settle_substeps else 0
        with cv_single_thread():
            if n:
                frames, imu, fallen, unstable, info = self._run(self._neutral_target(), n)
            else:
                frames, imu, fallen, unstable, info = self._still_observation()
        # the pose the robot has settled into: the first step's motion starts from it
        pose = self._base_pose()
        if self._ground_map is not None:  # what the material indices of this episode's observations name
            info = dict(info, materials=[m.name for m in self._texture.materials])
        obs = self._observation(frames, imu, pose, pose, fallen, unstable, info, zero_motion=True)
        self._step_index = 0
        if obs.unstable:
            self._done_obs = obs
        return obs

    def step(self, action) -> Observation:
        if self._world is None:
            raise RuntimeError("dart: call reset(seed) before step()")
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (self.n_joints,):
            raise ValueError(f"dart: action must have {self.n_joints} values, got shape {np.shape(action)}")
        if self.step_hook is not None:
            self.step_hook(self._step_index)
        check_knobs(self.knobs, self.n_joints, "dart")  # the step knobs may have changed
        if self._done_obs is not None and self._done_obs.unstable:
            self._step_index += 1
            return self._done_obs  # physics is gone: keep reporting the flagged observation
        a = np.where(np.isfinite(a), a, 0.0)
        if self._joint_neutral is None and self._joint_scale is None:
            target = np.clip(a, -1.0, 1.0) * self.config.action_scale
        else:
            target = self._neutral_target() + np.clip(a, -1.0, 1.0) * self._scale_vector()
        std = float(self.knobs.position_noise_std or 0.0)
        if std > 0:
            target = target + self._rng.normal(0.0, std, self.n_joints)
        self._apply_torque_limits(self.knobs.torque_limit, self.knobs.torque_scale)
        pose0 = self._base_pose()
        with cv_single_thread():
            frames, imu, fallen, unstable, info = self._run(target, self.config.substeps)
        obs = self._observation(frames, imu, pose0, self._base_pose(), fallen, unstable, info)
        self._step_index += 1
        if obs.unstable:
            self._done_obs = obs
        return obs

    def sensor_timing(self) -> dict:
        """Frames after the ``frame_substeps`` sub-steps, one IMU sample after every sub-step."""
        cfg = self.config
        return {
            **super().sensor_timing(),
            "substeps": int(cfg.substeps),
            "physics_dt": float(cfg.dt),
            "frame_times": [float(f * cfg.dt) for f in cfg.frame_substeps],
            "imu_times": [float((k + 1) * cfg.dt) for k in range(cfg.substeps)],
        }

    def close(self) -> None:
        self._world = None

    # ------------------------------------------------------------------ building
    def _build_world(self) -> None:
        cfg = self.config
        if cfg.urdf is not None:
            robot = load_urdf(cfg.urdf, cfg.joint_map, cfg.camera_link, cfg.base_link)
        else:
            robot = build_quadruped(cfg.robot, cfg.damage)
        self._robot = robot
        if robot.mesh_collisions and cfg.collision_detector == "dart" and not self._mesh_warned:
            self._mesh_warned = True
            log.warning("dart: %s has mesh collision shapes and collision_detector is 'dart', which is 19-74x slower than "
                        "'fcl' or 'ode' on meshes and can let them sink into the ground: set simulator collision_detector: fcl",
                        cfg.urdf)
        sk = robot.skeleton
        for k, j in enumerate(robot.joints):
            j.setActuatorType(dart.dynamics.ActuatorType.SERVO)
            if cfg.joint_damping > 0:
                j.setDampingCoefficient(0, cfg.joint_damping)
        if cfg.damage.frozen_joint is not None:
            robot.joints[cfg.damage.frozen_joint].setActuatorType(dart.dynamics.ActuatorType.LOCKED)
        ground, gshape = build_ground(cfg.ground_size)
        self._ground_shape = gshape
        mu = float(self.knobs.friction) if self.knobs.friction is not None else cfg.friction  # > 0: check_knobs
        for sn in [gshape, *robot.collision_shape_nodes]:
            sn.getDynamicsAspect().setFrictionCoeff(mu)
        self._friction = mu
        self._ground_map = None
        tex = self._texture
        if tex is not None and getattr(tex, "labels", None) is not None:
            # a ground of materials: the ground shape is the grippiest, so that each contact's
            # friction (DART takes the pair's minimum) is the material's under each foot
            mus = np.array([m.friction for m in tex.materials], np.float64)
            if self.knobs.friction is not None:  # the knob scales every material (a wetter or drier day)
                mus = mus * (mu / cfg.friction)
            gshape.getDynamicsAspect().setFrictionCoeff(float(mus.max()))
            self._ground_map = [tex.labels, mus, None]  # the texel map is set with the placement
            self._foot_mu = None
        # spawn: neutral joints, upright, lowest collision point just above the ground
        q = np.zeros(sk.getNumDofs())
        if self._joint_neutral is not None:
            q[robot.dof_indices] = self._joint_neutral
        sk.setPositions(q)
        sk.setVelocities(np.zeros(sk.getNumDofs()))
        z = lowest_point(robot.collision_shape_nodes)
        q[5] = cfg.spawn_clearance - z
        sk.setPositions(q)
        self._find_feet()
        fraction = cfg.fall_height
        self._fall_z = None if fraction is None else fraction * float(robot.base.getWorldTransform().translation()[2])
        w = dart.simulation.World()
        w.setTimeStep(cfg.dt)
        w.setGravity(_GRAVITY)
        w.getConstraintSolver().setCollisionDetector(_DETECTORS[cfg.collision_detector]())
        w.addSkeleton(sk)
        w.addSkeleton(ground)
        self._world = w
        self._ndofs = sk.getNumDofs()
        self._cmd = np.zeros(self._ndofs)
        dofs = robot.dof_indices
        if cfg.damage.frozen_joint is not None:
            dofs = np.delete(dofs, cfg.damage.frozen_joint)
        self._cmd_dofs = dofs
        # a contiguous run of DOFs is addressed by a slice (views, no fancy-index copies)
        contiguous = len(dofs) > 0 and np.array_equal(dofs, np.arange(dofs[0], dofs[0] + len(dofs)))
        self._cmd_sel = slice(int(dofs[0]), int(dofs[0]) + len(dofs)) if contiguous else dofs
        self._vbuf = np.empty(len(dofs))
        self._limit_dofs = [int(d) for d in robot.dof_indices]
        T_bc = np.eye(4)
        c = cfg.camera
        T_bc[:3, :3] = camera_rotation(math.radians(c.pitch_down_deg), math.radians(c.yaw_deg), math.radians(c.roll_deg))
        T_bc[:3, 3] = c.position
        if self._R_fwd is not None:  # the mount is given in the forward-turned frame of its link
            T_f = np.eye(4)
            T_f[:3, :3] = self._R_fwd
            T_bc = T_f @ T_bc
        self._T_bc = T_bc
        self._camera_on_base = robot.camera_body is robot.base or robot.camera_body.getName() == robot.base.getName()

    def _setup_camera(self) -> None:
        c = self.config.camera
        k = self.knobs
        if self._ground_map is not None:
            crop = float(k.texture_crop)  # in (0, 1]: check_knobs
            placement = Placement(crop, float(k.texture_rotation), tuple(map(float, k.texture_translation)))
            self._ground_map[2] = world_to_texel(self._texture.texel_size, placement)
            self._update_foot_friction()
        if not c.enabled:
            self._camera = None
            return
        tex = self._texture
        cache = self.__dict__.setdefault("_camera_cache", [])  # [(texture, camera)], least recently used first
        pos = next((i for i, (t, _cam) in enumerate(cache) if t is tex), None)
        if pos is not None:
            cache.append(cache.pop(pos))
            hit = cache[-1][1]
        else:
            if tex is None:
                img = np.full((64, 64), self.config.ground_gray, np.uint8)
                hit = GroundCamera(img, 0.05, width=c.width, height=c.height, vfov_deg=c.vfov_deg, sky_value=c.sky_value,
                                   max_distance=c.max_distance, antialias=c.antialias, bands=c.bands)
            else:
                hit = GroundCamera(tex, width=c.width, height=c.height, vfov_deg=c.vfov_deg, sky_value=c.sky_value,
                                   max_distance=c.max_distance, antialias=c.antialias, bands=c.bands)
            cache.append((tex, hit))  # holding the texture keeps `is` comparisons sound
            del cache[:-c.pyramid_cache]  # keep the pyramids of the most recently used textures
        self._camera = hit
        k = self.knobs
        crop = float(k.texture_crop)
        self._camera.set_placement(Placement(crop, float(k.texture_rotation), tuple(map(float, k.texture_translation))))

    def _find_feet(self) -> None:
        """The feet: the leaf bodies that touch the ground at the neutral stance (their lowest
        collision point within 2 cm of the robot's lowest). Per foot, its collision shape farthest
        from the body's origin (the built-in robot's sphere foot) locates it, and every collision
        shape of that body takes the material under it."""
        leaves: dict[str, list] = {}
        for sn in self._robot.collision_shape_nodes:
            body = sn.getBodyNodePtr()
            if body.getNumChildBodyNodes() == 0:
                leaves.setdefault(body.getName(), []).append(sn)
        low = {name: lowest_point(sns) for name, sns in leaves.items()}
        floor = min(low.values(), default=0.0)
        feet = [sns for name, sns in leaves.items() if low[name] <= floor + 0.02]
        self._foot_shapes = feet
        self._feet = [max(sns, key=lambda sn: float(np.linalg.norm(sn.getRelativeTransform().translation()))) for sns in feet]

    def _update_foot_friction(self) -> np.ndarray:
        """Give each foot the friction of the material under it (a ground of materials only);
        returns the material index under each foot. Plain Python arithmetic on the four feet:
        it runs every sub-step, where numpy's per-call overhead would dominate."""
        labels, mus, M = self._ground_map
        h, w = labels.shape
        (a, b, c), (d, e, f) = M[0].tolist(), M[1].tolist()
        if self._foot_mu is None:
            self._foot_mu = [math.nan] * len(self._feet)
        current = self._foot_mu
        ids = []
        for k, sn in enumerate(self._feet):
            x, y = sn.getWorldTransform().translation()[:2].tolist()
            i = math.floor(d * x + e * y + f + 0.5) % h
            j = math.floor(a * x + b * y + c + 0.5) % w
            m = int(labels[i, j])
            ids.append(m)
            mu = float(mus[m])
            if mu != current[k]:
                current[k] = mu
                for shape in self._foot_shapes[k]:
                    shape.getDynamicsAspect().setFrictionCoeff(mu)
        return np.array(ids, np.int64)

    def nominal_torque_limits(self) -> np.ndarray:
        """Each joint's torque limit before knobs and damage, N·m: ``torque_limits``, else the
        URDF's effort limits (``effort_limits``; ``torque_limit`` where a joint has none), else
        ``torque_limit``."""
        cfg = self.config
        if cfg.torque_limits is not None:
            return np.array(cfg.torque_limits, float)
        robot = getattr(self, "_robot", None)
        efforts = None if robot is None else robot.efforts
        if cfg.effort_limits and efforts is not None:
            return np.where(np.isfinite(efforts), efforts, cfg.torque_limit)
        return np.full(self.n_joints, cfg.torque_limit)

    def _neutral_target(self) -> np.ndarray:
        return np.zeros(self.n_joints) if self._joint_neutral is None else self._joint_neutral.copy()

    def _scale_vector(self) -> np.ndarray:
        return np.full(self.n_joints, self.config.action_scale) if self._joint_scale is None else self._joint_scale

    def _apply_torque_limits(self, knob, scale) -> None:
        cfg = self.config
        if knob is None:
            lim = self.nominal_torque_limits()
        else:
            lim = np.broadcast_to(np.asarray(knob, dtype=float), (self.n_joints,)).copy()
        if scale is not None:
            lim = lim * np.broadcast_to(np.asarray(scale, dtype=float), (self.n_joints,))
        if cfg.damage.weak_motor is not None:
            lim[cfg.damage.weak_motor.joint] *= cfg.damage.weak_motor.factor
        lim = np.maximum(lim, 0.0)
        if self._applied_limits is not None and np.array_equal(lim, self._applied_limits):
            return
        sk = self._robot.skeleton  # one call per bound for all joints (each joint has one DOF)
        sk.setForceUpperLimits(self._limit_dofs, lim)
        sk.setForceLowerLimits(self._limit_dofs, -lim)
        self._applied_limits = lim

    # ------------------------------------------------------------------ stepping
    def _run(self, target: np.ndarray, n: int):
        """Simulate n sub-steps towards ``target``; frames at the frame sub-steps of the last
        ``substeps`` sub-steps; IMU of the last ``substeps`` sub-steps.

        The loop does only what each sub-step needs: the servo command (into preallocated
        buffers), the world step, and — inside the recorded window — one torso transform
        and its rates; the IMU's body-frame specific force is computed for the whole window
        after the loop (the same arithmetic, batched). The stability and fall checks run
        every 10 sub-steps as before and reuse that transform."""
        cfg = self.config
        w, sk, base = self._world, self._robot.skeleton, self._robot.base
        sel = self._cmd_sel  # a slice of the skeleton's DOFs when they are contiguous
        if cfg.damage.frozen_joint is not None:  # a LOCKED joint takes no command
            target = np.delete(target, cfg.damage.frozen_joint)
        target = np.ascontiguousarray(target, dtype=np.float64)
        S = cfg.substeps
        first = n - S  # sub-step index (0-based) where the recorded window starts
        frame_at = {first + f - 1 for f in cfg.frame_substeps}
        gyro = np.zeros((S, 3))
        lin = np.zeros((S, 3))
        Rs = np.zeros((S, 3, 3))
        frames = []
        kv, vmax, lim_v = cfg.kv, cfg.max_joint_speed, cfg.unstable_speed
        neg_vmax = -vmax
        cmd = self._cmd
        cmd_view = cmd[sel] if isinstance(sel, slice) else None
        buf = self._vbuf if self._vbuf.shape == target.shape else np.empty_like(target)
        unstable = False
        peak_ratio = 0.0
        tilt_max = 0.0
        fall_lim = math.radians(cfg.fall_angle_deg)
        fallen = False
        measure = cfg.measure_torques
        lim = self._applied_limits
        last = n - 1
        # bound methods, looked up once (pybind attribute lookups cost ~0.2 µs each)
        get_q, get_v, set_cmd, world_step = sk.getPositions, sk.getVelocities, sk.setCommands, w.step
        get_T, get_twist, get_acc = base.getWorldTransform, base.getSpatialVelocity, base.getLinearAcceleration
        get_cam_T = None if self._camera_on_base else self._robot.camera_body.getWorldTransform
        R_fwd = self._R_fwd  # None: the base link already faces +y
        fall_z = self._fall_z
        subtract, multiply, minimum, maximum = np.subtract, np.multiply, np.minimum, np.maximum
        ground_map = self._ground_map is not None
        every = cfg.material_update_substeps
        for i in range(n):
            if ground_map and i % every == 0:
                self._update_foot_friction()
            subtract(target, get_q()[sel], out=buf)
            multiply(buf, kv, out=buf)
            minimum(buf, vmax, out=buf)
            if cmd_view is not None:
                maximum(buf, neg_vmax, out=cmd_view)
            else:
                cmd[sel] = maximum(buf, neg_vmax)
            set_cmd(cmd)
            world_step()
            if measure:
                tau = np.abs(sk.getJointConstraintImpulses()[sel]) / cfg.dt
                peak_ratio = max(peak_ratio, float(np.max(tau / np.maximum(lim, 1e-9))))
            k = i - first
            R = None
            if k >= 0:
                T = get_T()
                R = T.rotation()
                # the body twist (ω, v) relative to the world in body coordinates: its ω is
                # getAngularVelocity(World, base), bit for bit, at half the cost
                if R_fwd is None:
                    gyro[k] = get_twist()[:3]
                else:
                    R = R @ R_fwd
                    gyro[k] = get_twist()[:3] @ R_fwd
                lin[k] = get_acc()
                Rs[k] = R
                if i in frame_at:
                    M = T.matrix() if get_cam_T is None else get_cam_T().matrix()
                    if not np.isfinite(M).all():
                        unstable = True
                        break
                    frames.append(self._render(M, len(frames)))
            if i % 10 == 9 or i == last:
                v = get_v()
                qq = get_q()
                # not (v <= lim) is also true for NaN; a finite sum means every q is finite
                if not np.abs(v).max() <= lim_v or not (math.isfinite(qq.sum()) or np.isfinite(qq).all()):
                    unstable = True
                    break
                if R is None:
                    R = get_T().rotation() if R_fwd is None else get_T().rotation() @ R_fwd
                roll, pitch = tilt_angles(R)
                tilt_max = max(tilt_max, abs(roll), abs(pitch))
                if tilt_max > fall_lim or (fall_z is not None and get_T().translation()[2] < fall_z):
                    fallen = True
        true = np.empty((S, 6))
        true[:, :3] = gyro
        # specific force in the body frame, R^T (a - g), for every sample of the window
        true[:, 3:] = np.matmul(Rs.transpose(0, 2, 1), (lin - _GRAVITY)[:, :, None])[:, :, 0]
        if first < 0 and not unstable:  # settle shorter than one control step: pad with the first sample
            true[:-first] = true[-first]
            Rs[:-first] = Rs[-first]
        if unstable:
            true = np.where(np.isfinite(true), true, 0.0)
            true = np.clip(true, -1e3, 1e3)
        while len(frames) < self.frames_per_step:  # settle shorter than the frame window / unstable
            frames.append(frames[-1] if frames else self._render_current())
        imu = self._imu.measure(true) if not unstable else true
        info = {"tilt_max": tilt_max}
        if ground_map and not unstable:
            # PRIVILEGED: what each foot stands on at the step's end (analysis and oracles only)
            info["foot_material"] = self._update_foot_friction().astype(np.int64).tolist()
            info["foot_friction"] = list(self._foot_mu)
        if measure:
            info["peak_torque_ratio"] = peak_ratio
        return np.stack(frames), imu, fallen, unstable, info

    def _render(self, T_wl: np.ndarray, index: int) -> np.ndarray:
        """The frame of a camera whose mount link is at ``T_wl`` (world ← link)."""
        if self._camera is None:
            f = np.zeros(self.frame_shape, np.uint8)
        else:
            f = self._camera.render(T_wl @ self._T_bc)
        if self.frame_hook is not None:
            f = np.asarray(self.frame_hook(f, self._step_index, index), dtype=np.uint8)
        return f

    def _render_current(self) -> np.ndarray:
        M = self._robot.camera_body.getWorldTransform().matrix()
        if not np.isfinite(M).all():
            return np.zeros(self.frame_shape, np.uint8)
        return self._render(M, 0)

    def _still_observation(self):
        f = self._render_current()
        S = self.config.substeps
        R = self._robot.base.getWorldTransform().rotation()
        if self._R_fwd is not None:
            R = R @ self._R_fwd
        true = np.tile(np.concatenate([np.zeros(3), R.T @ -_GRAVITY]), (S, 1))
        return np.stack([f] * self.frames_per_step), self._imu.measure(true), False, False, {"tilt_max": 0.0}

    def _link_points(self) -> dict:
        """The robot as a stick figure, world frame: ``points`` (P, 3) — every body node's origin
        (its joint), then one foot point per leaf body (its shape node farthest from its origin:
        the sphere foot of the built-in robot) —, ``edges`` (index pairs: parent joint → child
        joint, leaf → foot; none from the base, whose box is drawn instead) and ``feet`` (indices
        of the foot points). Non-finite positions (unstable physics) are NaN. About 20 transform
        reads per step."""
        robot = self._robot
        if self._link_layout is None or self._link_layout[0] is not robot:
            sk = robot.skeleton
            bodies = [sk.getBodyNode(i) for i in range(sk.getNumBodyNodes())]
            index = {b.getName(): i for i, b in enumerate(bodies)}
            edges, feet_nodes = [], []
            base = robot.base.getName()
            for i, b in enumerate(bodies):
                parent = b.getParentBodyNode()
                if parent is not None and parent.getName() in index and parent.getName() != base:
                    edges.append((index[parent.getName()], i))
                if b.getNumChildBodyNodes() == 0 and b.getNumShapeNodes() > 0:
                    nodes = [b.getShapeNode(k) for k in range(b.getNumShapeNodes())]
                    far = max(nodes, key=lambda sn: float(np.linalg.norm(sn.getRelativeTransform().translation())))
                    feet_nodes.append((i, far))
            feet = []
            for j, (i, _sn) in enumerate(feet_nodes):
                edges.append((i, len(bodies) + j))
                feet.append(len(bodies) + j)
            self._link_layout = (robot, bodies, [sn for _i, sn in feet_nodes], tuple(edges), tuple(feet))
        _robot, bodies, foot_nodes, edges, feet = self._link_layout
        pts = np.array([f.getWorldTransform().matrix()[:3, 3] for f in (*bodies, *foot_nodes)], dtype=np.float64)
        pts[~np.isfinite(pts).all(axis=1)] = np.nan
        return {"points": pts, "edges": edges, "feet": feet}

    def _base_pose(self) -> np.ndarray:
        M = self._robot.base.getWorldTransform().matrix()
        if not np.isfinite(M).all():
            return np.array([0.0, 0, 0, 1, 0, 0, 0])
        R = M[:3, :3] if self._R_fwd is None else M[:3, :3] @ self._R_fwd
        return np.concatenate([M[:3, 3], _quat_wxyz(R)])

    def _observation(self, frames, imu, pose0, pose1, fallen, unstable, info, zero_motion=False) -> Observation:
        q = self._robot.skeleton.getPositions()[self._robot.dof_indices]
        roll, pitch = tilt_angles(_quat_to_R(pose1))
        if abs(roll) > math.radians(self.config.fall_angle_deg) or abs(pitch) > math.radians(self.config.fall_angle_deg):
            fallen = True
        if self._fall_z is not None and pose1[2] < self._fall_z:
            fallen = True
        if unstable or not np.isfinite(q).all():
            unstable = True
            q = np.zeros(self.n_joints)
            motion = np.zeros(6)
            pose1 = np.where(np.isfinite(pose1), pose1, 0.0)
        else:
            motion = np.zeros(6) if zero_motion else motion_target(pose0, pose1)
        info = dict(info, friction=self._friction, step=self._step_index)
        if self.record_links:
            info["links"] = self._link_points()
        return Observation(frames=frames, imu=np.asarray(imu, np.float32), joint_positions=q, base_pose=pose1,
                           motion=motion, fallen=bool(fallen), unstable=bool(unstable), info=info)


def _quat_to_R(pose: np.ndarray) -> np.ndarray:
    from egoframe.records import quat_to_matrix

    q = pose[3:7]
    if not np.isfinite(q).all() or np.linalg.norm(q) < 1e-9:
        return np.eye(3)
    return quat_to_matrix(q)
