"""Configuration of the ``dart`` simulator (light module: no dartpy import).

Conventions: body +y forward, +x right, +z up; SI units, radians (angles
given in degrees say so in their name). Joints are in leg-major order: leg 0 left-hind,
leg 1 left-front, leg 2 right-front, leg 3 right-hind; within a leg: inner (abduction),
middle (hip pitch), outer (knee). Joint index = 3 * leg + k.
"""

from __future__ import annotations

import math

import attrs

from egoframe.config import check_cross_fields, field

#: choices of DartConfig.forward_axis
FORWARD_AXES = ("+y", "+x", "-y", "-x")


@attrs.frozen
class RobotSpec:
    """The built-in parametric quadruped (modelled on the reference robot V000_cam).

    Joint angles are measured from the *neutral pose*: the joint frames are built so that
    q = 0 on every joint is the standing crouch given by ``neutral_abduction``,
    ``neutral_hip`` and ``neutral_knee``. Signs, the same on every leg: inner > 0 moves the
    foot outward (away from the body's midline), middle > 0 swings the foot forward (+y),
    outer > 0 bends the knee further (the shank swings backward and the foot rises).
    """

    body_size: tuple[float, float, float] = field((0.22, 0.28, 0.05), "torso box (x width, y length, z height), m", gt=0)
    body_mass: float = field(1.04, "torso mass incl. camera, kg", gt=0)
    body_com_z: float = field(0.0, "height of the torso's centre of mass above the box centre, m (< 0: a battery slung under the body)", ge=-0.1, le=0.1)
    hip_position: tuple[float, float] = field((0.11, 0.11), "|x|, |y| of the abduction joints on the torso, m", ge=0)
    link_lengths: tuple[float, float, float] = field((0.08, 0.08, 0.18), "hip (lateral), thigh, shank (to foot centre) lengths, m", gt=0)
    link_masses: tuple[float, float, float] = field((0.085, 0.085, 0.07), "hip, thigh, shank masses, kg", gt=0)
    link_width: float = field(0.025, "side of the square cross-section of the box links, m", gt=0)
    foot_radius: float = field(0.015, "radius of the sphere foot, m", gt=0)
    neutral_abduction: float = field(0.17, "abduction at q=0: outward splay, rad (the feasibility trial: 0.17 helps roll)")
    neutral_hip: float = field(1.0, "hip pitch at q=0 (thigh tilted forward), rad")
    neutral_knee: float = field(1.383, "knee bend at q=0, rad (with neutral_hip 1.0 the foot is right under the hip joint)")
    joint_limit: float = field(1.25, "symmetric joint limit around q=0, rad (actions reach ±π/3)", gt=0, le=3.1)


@attrs.frozen
class CameraConfig:
    """The egocentric ground camera (egoframe.sensors.ground_camera), mounted on the torso
    (or on ``DartConfig.camera_link`` of a URDF robot)."""

    width: int = field(128, "frame width, px", ge=8, le=1024)
    height: int = field(128, "frame height, px", ge=8, le=1024)
    vfov_deg: float = field(42.0, "vertical field of view, degrees (reference: 42)", gt=1, lt=170)
    position: tuple[float, float, float] = field((0.0, 0.14, 0.03), "camera centre in the mount link's frame, m")
    pitch_down_deg: float = field(41.0, "optical axis below the link's +y axis, degrees (reference: 40.8)", ge=-90, le=90)
    yaw_deg: float = field(0.0, "optical axis yaw to the left of +y, degrees")
    roll_deg: float = field(0.0, "camera roll about its optical axis, degrees")
    sky_value: int = field(230, "gray value of rays that miss the ground", ge=0, le=255)
    max_distance: float = field(50.0, "ground farther than this along the ray renders as sky, m", gt=0)
    antialias: bool = field(True, "pyramid-level (mip-map) anti-aliasing per image band")
    bands: int = field(8, "horizontal bands, each rendered at its own pyramid level", ge=1, le=64)
    pyramid_cache: int = field(
        24, "texture pyramids kept per simulator (least recently used dropped; ~5.6 MB per 2048² texture); "
        "≥ the textures × texture seeds an episode cycle visits, else every episode rebuilds one", ge=1, le=1024)
    enabled: bool = field(True, "render frames (False: frames are all zeros, physics-only runs)")


@attrs.frozen
class ImuConfig:
    """IMU on the torso: a preset of egoframe.sensors.imu plus optional overrides (None:
    the preset's value). Units are SI (rad/s, m/s^2, per √Hz and per √s)."""

    preset: str = field("mpu6050", "error-model preset", choices=("mpu6050", "mpu6050_practice", "hobby", "bmi088", "ideal"))
    rate_hz: float | None = field(None, "output data rate, Hz (None: the preset's; ≥ sim rate means every sub-step)", gt=0)
    gyro_noise_density: float | None = field(None, "gyro white noise, rad/s/√Hz", ge=0)
    accel_noise_density: float | None = field(None, "accelerometer white noise, m/s²/√Hz", ge=0)
    gyro_bias_std: float | None = field(None, "per-episode gyro bias std, rad/s", ge=0)
    accel_bias_std: float | None = field(None, "per-episode accelerometer bias std, m/s²", ge=0)
    gyro_bias_walk: float | None = field(None, "gyro bias random walk, rad/s/√s", ge=0)
    accel_bias_walk: float | None = field(None, "accelerometer bias random walk, m/s²/√s", ge=0)
    gyro_lsb: float | None = field(None, "gyro quantisation step, rad/s (0: none)", ge=0)
    accel_lsb: float | None = field(None, "accelerometer quantisation step, m/s² (0: none)", ge=0)
    gyro_range: float | None = field(None, "gyro full scale, rad/s (0: unlimited)", ge=0)
    accel_range: float | None = field(None, "accelerometer full scale, m/s² (0: unlimited)", ge=0)


@attrs.frozen
class ShankScale:
    leg: int = field(3, "leg whose shank is shortened (0 LH, 1 LF, 2 RF, 3 RH)", ge=0, le=3)
    factor: float = field(0.5, "new shank length / intact length (mass scales with it)", gt=0.05, le=1.0)


@attrs.frozen
class WeakMotor:
    joint: int = field(0, "joint index 0..11", ge=0, le=11)
    factor: float = field(0.5, "torque limit multiplier", ge=0.0, le=1.0)


@attrs.frozen
class DamageConfig:
    """Damage variants (reference §8.1: right-hind shank at ~50 % / ~35 %; a frozen joint)."""

    shank_scale: ShankScale | None = field(None, "shorten one shank (built-in robot only)")
    frozen_joint: int | None = field(None, "joint index locked at q=0 (its motor no longer moves)", ge=0, le=11)
    weak_motor: WeakMotor | None = field(None, "one motor with a reduced torque limit")


@attrs.frozen
class DartConfig:
    """The ``dart`` simulator: dartpy physics, the built-in quadruped (or a URDF), a ground
    camera and a torso IMU. Action a in [-1, 1]^12 → joint target = a · action_scale."""

    dt: float = field(1.0 / 240.0, "physics time step, s", gt=0, le=0.05)
    substeps: int = field(60, "physics sub-steps per control step", ge=1, le=10000)
    frame_substeps: tuple[int, ...] = field(
        (20, 30, 40, 50, 60), "sub-steps (1-based, within a control step) after which a frame is captured", ge=1, le=10000
    )
    settle_substeps: int = field(120, "sub-steps at the neutral pose after spawning, before the first observation", ge=0, le=1_000_000)
    spawn_clearance: float = field(0.001, "gap between the lowest collision point and the ground at spawn, m", ge=0)
    collision_detector: str = field("dart", "collision detector", choices=("dart", "fcl", "bullet", "ode"))
    friction: float = field(0.9, "friction of ground and feet when the knob is unset (pair uses the min)", gt=0)
    torque_limit: float = field(1.8, "motor torque limit when the knob is unset, N·m", gt=0)
    torque_limits: tuple[float, ...] | None = field(None, "per-joint torque limits (12 values) instead of torque_limit", gt=0)
    kv: float = field(2.2, "servo gain: velocity command = kv·(target − q), 1/s (2.2: tuned with σ = 0.2 action noise, experiments/tune_gait.py)", gt=0)
    max_joint_speed: float = field(3.0, "clip of the servo velocity command, rad/s", gt=0)
    joint_damping: float = field(0.0, "implicit joint damping, N·m·s/rad", ge=0)
    action_scale: float = field(math.pi / 3, "joint target = action · action_scale, rad", gt=0)
    fall_angle_deg: float = field(30.0, "episode ends when |roll| or |pitch| exceeds this, degrees", gt=0, le=180)
    unstable_speed: float = field(100.0, "joint or base speed (rad/s or m/s) above which the physics is called unstable", gt=0)
    ground_gray: int = field(128, "gray value of the ground when no texture is set", ge=0, le=255)
    ground_size: float = field(400.0, "side of the ground box, m", gt=1)
    material_update_substeps: int = field(
        1, "on a ground of materials (a texture with labels, e.g. 'patches'), every this many sub-steps each foot gets "
        "the friction of the texel under it", ge=1, le=10000)
    measure_torques: bool = field(False, "record the peak |joint torque| / limit per step in Observation.info (slower)")
    robot: RobotSpec = field(factory=RobotSpec, help="built-in robot geometry")
    camera: CameraConfig = field(factory=CameraConfig, help="egocentric camera")
    imu: ImuConfig = field(factory=ImuConfig, help="torso IMU error model")
    damage: DamageConfig = field(factory=DamageConfig, help="damage variants")
    urdf: str | None = field(None, "load this URDF instead of the built-in robot")
    joint_map: tuple[str, ...] | None = field(None, "URDF joint names in action order (required with urdf)")
    camera_link: str | None = field(None, "URDF link carrying the camera (default: the root link)")
    base_link: str | None = field(None, "URDF link whose pose/IMU is reported (default: the root link)")
    joint_neutral: tuple[float, ...] | None = field(
        None, "URDF joint angles, rad, that action 0 commands: the robot's neutral stance, in joint_map order "
        "(None: the URDF's joint zero)")
    joint_scale: tuple[float, ...] | None = field(
        None, "rad per action unit for each joint (joint_map order), signed so that the action conventions hold on this "
        "robot: inner > 0 splays the foot outward, middle > 0 swings it forward, outer > 0 bends the knee (None: "
        "action_scale on every joint)")
    forward_axis: str = field(
        "+y", "axis of the base link that points forward; the reported pose, the IMU, the tilt and the camera mount are "
        "turned so that forward is +y (URDF robots usually face +x)", choices=FORWARD_AXES)
    effort_limits: bool = field(
        True, "with urdf: a joint's torque limit is its URDF effort limit (torque_limits overrides; a joint without "
        "one takes torque_limit)")
    fall_height_fraction: float | None = field(
        None, "the episode also ends (fallen) when the base sinks below this fraction of its height at spawn (None: 0.5 "
        "for a URDF robot; the built-in robot's tilt test alone)", gt=0, lt=1)
    urdf_files_digest: str | None = field(
        None, "filled in by egoframe, not by hand (a value written here is replaced): sha256 of the URDF and of every mesh "
        "file it names, so that an edited mesh reruns the stages that read the simulator (None without urdf)")

    @property
    def fall_height(self) -> float | None:
        """The fraction of the spawn height below which the robot has fallen (None: no height test)."""
        if self.fall_height_fraction is not None:
            return self.fall_height_fraction
        return 0.5 if self.urdf is not None else None

    @property
    def n_joints(self) -> int:
        """Actuated joints: the URDF's ``joint_map`` or the built-in robot's 12."""
        return len(self.joint_map) if self.urdf is not None and self.joint_map else 12

    def __attrs_post_init__(self):
        check_cross_fields(self.cross_field_problems())
        # stage keys hash the resolved configuration (and the content of the file `urdf` names), not
        # the files a URDF refers to: this field carries their content into the keys (and into the
        # run's scenario.yaml). Memoised per file, so it costs a few stat calls after the first time.
        digest = None
        if self.urdf is not None:
            from .urdf_info import urdf_files_digest

            digest = urdf_files_digest(self.urdf)
        object.__setattr__(self, "urdf_files_digest", digest)

    def cross_field_problems(self) -> list[tuple[str, str]]:
        """The rules between fields (each reported at the key to change), checked whenever a
        DartConfig is made — at ``egoframe validate`` — not first inside a worker:

        * every ``frame_substeps`` entry is a sub-step of the control step (≤ ``substeps``),
          strictly increasing, and there is at least one (a frame is captured after each);
        * ``urdf`` and ``joint_map`` come together; ``camera_link`` and ``base_link`` need ``urdf``;
        * ``torque_limits``, ``joint_neutral`` and ``joint_scale`` have one value per joint, and
          ``joint_scale`` no zero; ``joint_neutral``, ``joint_scale`` and ``forward_axis`` need ``urdf``;
        * ``damage.frozen_joint`` / ``damage.weak_motor.joint`` name an existing joint;
          ``damage.shank_scale`` needs the built-in robot.
        """
        out: list[tuple[str, str]] = []
        frames = list(self.frame_substeps)
        if not frames:
            out.append(("frame_substeps", "must list at least one sub-step (a frame is captured after each), got ()"))
        late = [f for f in frames if f > self.substeps]
        if late:
            out.append(("frame_substeps", f"must each be <= substeps ({self.substeps}): {late} are later than the control step's "
                                          f"last sub-step (lower them or raise substeps)"))
        if frames != sorted(set(frames)):
            out.append(("frame_substeps", f"must be strictly increasing, got {tuple(frames)}"))
        if self.urdf is None:
            for name in ("joint_map", "camera_link", "base_link", "joint_neutral", "joint_scale"):
                if getattr(self, name) is not None:
                    out.append((name, f"needs urdf (the built-in robot has fixed joints and links), got {getattr(self, name)!r}"))
            if self.forward_axis != "+y":
                out.append(("forward_axis", f"needs urdf (the built-in robot faces +y), got {self.forward_axis!r}"))
        elif not self.joint_map:
            out.append(("joint_map", "required with urdf: list the robot's joint names in action order"))
        n = self.n_joints
        for name in ("torque_limits", "joint_neutral", "joint_scale"):
            values = getattr(self, name)
            if values is not None and len(values) != n:
                out.append((name, f"must have one value per joint ({n}), got {len(values)}"))
        if self.joint_scale is not None and any(v == 0 for v in self.joint_scale):
            out.append(("joint_scale", "must not contain 0 (that joint would never move; freeze it with damage.frozen_joint)"))
        d = self.damage
        if d.frozen_joint is not None and d.frozen_joint >= n:
            out.append(("damage.frozen_joint", f"must be < {n} (the robot's joints), got {d.frozen_joint}"))
        if d.weak_motor is not None and d.weak_motor.joint >= n:
            out.append(("damage.weak_motor.joint", f"must be < {n} (the robot's joints), got {d.weak_motor.joint}"))
        if d.shank_scale is not None and self.urdf is not None:
            out.append(("damage.shank_scale", "works on the built-in robot only (edit the URDF instead)"))
        return out

    def scenario_checks(self) -> list[tuple[tuple, str]]:
        """Checks of the URDF file itself, run by ``egoframe validate`` (they read files, so they
        are not cross-field rules): the file exists and parses; every mesh it names exists (a
        ``package://`` or relative path is resolved against the URDF's folder); every
        ``joint_map`` name is a movable joint; ``camera_link`` and ``base_link`` are links;
        ``joint_neutral`` lies within each joint's limits; every link's mass and inertia are
        finite and not negative, and no mass is zero on a body that moves on its own
        (:meth:`~egoframe_dart.urdf_info.UrdfInfo.inertia_problems`)."""
        if self.urdf is None:
            return []
        from .urdf_info import read_urdf, resolve_urdf

        try:
            info = read_urdf(resolve_urdf(self.urdf))
        except Exception as exc:  # noqa: BLE001 - ConfigError, or an OS error naming the path
            return [(("urdf",), str(exc).removeprefix("urdf: "))]
        out: list[tuple[tuple, str]] = []
        missing = list({m.filename: m for m in info.missing_meshes()}.values())
        if missing:
            shown = ", ".join(f"{m.filename!r} (link {m.link}, {m.role}: looked for {m.path})" for m in missing[:5])
            more = f" and {len(missing) - 5} more" if len(missing) > 5 else ""
            out.append((("urdf",), f"{info.path.name} names mesh files that do not exist: {shown}{more}"))
        out += [(("urdf",), problem) for problem in info.inertia_problems()]
        movable = info.movable_joints
        for i, name in enumerate(self.joint_map or ()):
            if name not in movable:
                out.append((("joint_map", i), f"'{name}' is not a movable joint of {info.path.name}; its movable joints: "
                                               f"{', '.join(movable) or 'none'}"))
        for key in ("camera_link", "base_link"):
            link = getattr(self, key)
            if link is not None and link not in info.links:
                out.append(((key,), f"no link '{link}' in {info.path.name}; links: {', '.join(info.links)}"))
        if self.joint_neutral is not None and self.joint_map:
            for i, (name, q) in enumerate(zip(self.joint_map, self.joint_neutral, strict=False)):
                j = info.joints.get(name)
                if j is not None and not j.lower - 1e-9 <= q <= j.upper + 1e-9:
                    out.append((("joint_neutral", i), f"{q} is outside joint '{name}''s limits [{j.lower}, {j.upper}]"))
        return out

