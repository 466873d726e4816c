"""Robot presets: real quadrupeds from the URDFs that the ``pybullet`` wheel ships in
``pybullet_data`` (an optional extra: ``pip install -e ".[robots]"``; nothing is downloaded).

Each preset is a simulator plugin (``a1``, ``laikago``, ``mini_cheetah``) whose config is
:class:`~egoframe_dart.config.DartConfig` with the robot's description as its defaults, so a
scenario writes ``simulator: {plugin: a1}`` and may still override any key. A description
says, per robot:

* ``joint_map``: the URDF joints in egoframe's action order (legs LH, LF, RF, RH; per leg
  inner/abduction, middle/hip pitch, outer/knee);
* ``joint_neutral``: the standing stance that action 0 commands (URDF joint angles);
* ``joint_scale``: rad per action unit, signed so that inner > 0 splays a foot outward,
  middle > 0 swings it forward and outer > 0 bends the knee — the signs were read off the
  URDF by moving each joint and watching its foot (docs/world.md, "Bring your own quadruped");
* ``forward_axis``: all three URDFs face +x;
* the camera mount (on the trunk, ahead of its centre, in the forward-turned frame), the
  collision detector (``fcl``: the ``dart`` detector is 19–74× slower on meshes), torque
  limits (the URDF's effort limits; Mini Cheetah's URDF gives none, so its published motor
  limits are used) and the fall test (below half the spawn height, or tilted past 30°).
"""

from __future__ import annotations

import attrs

from egoframe.config import field

from .config import CameraConfig, DartConfig

LEGS = ("LH", "LF", "RF", "RH")


def _signed(scales: tuple[float, float, float], signs: dict[str, tuple[int, int, int]]) -> tuple[float, ...]:
    return tuple(float(s * k) for leg in LEGS for s, k in zip(scales, signs[leg], strict=True))


def _camera(position: tuple[float, float, float]) -> CameraConfig:
    return CameraConfig(position=position)


# ---------------------------------------------------------------- Unitree A1
A1_JOINTS = tuple(f"{leg}_{part}_joint" for leg in ("RL", "FL", "FR", "RR") for part in ("hip", "upper", "lower"))
# hip (about +x): + moves a foot to the left; thigh and calf (about +y): + swings a foot back
A1_SIGNS = {"LH": (1, -1, -1), "LF": (1, -1, -1), "RF": (-1, -1, -1), "RH": (-1, -1, -1)}


@attrs.frozen
class A1Config(DartConfig):
    """Unitree A1 (12.5 kg, 0.2 m thigh and calf) from ``pybullet_data/a1/a1.urdf``."""

    urdf: str | None = field("python://pybullet_data/a1/a1.urdf", "the robot's URDF (python://<package>/<path>: a file inside an installed package)")
    joint_map: tuple[str, ...] | None = field(A1_JOINTS, "URDF joint names in action order")
    joint_neutral: tuple[float, ...] | None = field((0.0, 0.8, -1.6) * 4, "standing stance (URDF joint angles, rad) that action 0 commands")
    joint_scale: tuple[float, ...] | None = field(_signed((0.3, 0.6, 0.6), A1_SIGNS), "signed rad per action unit, per joint")
    forward_axis: str = field("+x", "axis of the base link that points forward", choices=("+y", "+x", "-y", "-x"))
    collision_detector: str = field("fcl", "collision detector", choices=("dart", "fcl", "bullet", "ode"))
    max_joint_speed: float = field(10.0, "clip of the servo velocity command, rad/s (URDF: 28.6)", gt=0)
    camera: CameraConfig = field(factory=lambda: _camera((0.0, 0.16, 0.0)), help="egocentric camera (on the trunk's front face)")


# ---------------------------------------------------------------- Unitree Laikago
LAIKAGO_JOINTS = tuple(f"{leg}_{part}" for leg in ("RL", "FL", "FR", "RR")
                       for part in ("hip_motor_2_chassis_joint", "upper_leg_2_hip_motor_joint", "lower_leg_2_upper_leg_joint"))
# hip: + splays every foot outward; upper and lower: + swing a foot back
LAIKAGO_SIGNS = {leg: (1, -1, -1) for leg in LEGS}


@attrs.frozen
class LaikagoConfig(DartConfig):
    """Unitree Laikago (25.6 kg, mesh collision shapes) from ``pybullet_data/laikago/laikago_toes_zup.urdf``."""

    urdf: str | None = field("python://pybullet_data/laikago/laikago_toes_zup.urdf", "the robot's URDF")
    joint_map: tuple[str, ...] | None = field(LAIKAGO_JOINTS, "URDF joint names in action order")
    joint_neutral: tuple[float, ...] | None = field((0.0, 0.67, -1.25) * 4, "standing stance (URDF joint angles, rad) that action 0 commands")
    joint_scale: tuple[float, ...] | None = field(_signed((0.3, 0.6, 0.6), LAIKAGO_SIGNS), "signed rad per action unit, per joint")
    forward_axis: str = field("+x", "axis of the base link that points forward", choices=("+y", "+x", "-y", "-x"))
    collision_detector: str = field("fcl", "collision detector", choices=("dart", "fcl", "bullet", "ode"))
    max_joint_speed: float = field(10.0, "clip of the servo velocity command, rad/s", gt=0)
    camera: CameraConfig = field(factory=lambda: _camera((0.0, 0.05, 0.0)), help="egocentric camera (the base link's origin is near the trunk's front)")


# ---------------------------------------------------------------- MIT Mini Cheetah
MINI_CHEETAH_JOINTS = tuple(j for leg in ("hl", "fl", "fr", "hr")
                            for j in (f"torso_to_abduct_{leg}_j", f"abduct_{leg}_to_thigh_{leg}_j", f"thigh_{leg}_to_knee_{leg}_j"))
# abduction: + moves a foot to the left; hip and knee (about −y): + swing a foot forward
MINI_CHEETAH_SIGNS = {"LH": (1, 1, 1), "LF": (1, 1, 1), "RF": (-1, 1, 1), "RH": (-1, 1, 1)}


@attrs.frozen
class MiniCheetahConfig(DartConfig):
    """MIT Mini Cheetah (8.9 kg, mesh collision shapes) from ``pybullet_data/mini_cheetah/mini_cheetah.urdf``.
    Its URDF has no effort limits: 17 N·m at the abduction and hip, 26 N·m at the knee (Katz,
    Di Carlo and Kim, "Mini Cheetah: A Platform for Pushing the Limits of Dynamic Quadruped
    Control", ICRA 2019)."""

    urdf: str | None = field("python://pybullet_data/mini_cheetah/mini_cheetah.urdf", "the robot's URDF")
    joint_map: tuple[str, ...] | None = field(MINI_CHEETAH_JOINTS, "URDF joint names in action order")
    joint_neutral: tuple[float, ...] | None = field((0.0, -0.8, 1.6) * 4, "standing stance (URDF joint angles, rad) that action 0 commands")
    joint_scale: tuple[float, ...] | None = field(_signed((0.3, 0.6, 0.6), MINI_CHEETAH_SIGNS), "signed rad per action unit, per joint")
    forward_axis: str = field("+x", "axis of the base link that points forward", choices=("+y", "+x", "-y", "-x"))
    collision_detector: str = field("fcl", "collision detector", choices=("dart", "fcl", "bullet", "ode"))
    torque_limits: tuple[float, ...] | None = field((17.0, 17.0, 26.0) * 4, "per-joint torque limits, N·m (the URDF gives none)", gt=0)
    max_joint_speed: float = field(10.0, "clip of the servo velocity command, rad/s", gt=0)
    camera: CameraConfig = field(factory=lambda: _camera((0.0, 0.16, 0.0)), help="egocentric camera (on the trunk's front)")


#: plugin name → (config class, description)
PRESETS = {
    "a1": (A1Config, "Unitree A1 from pybullet_data (needs the robots extra)"),
    "laikago": (LaikagoConfig, "Unitree Laikago from pybullet_data (needs the robots extra)"),
    "mini_cheetah": (MiniCheetahConfig, "MIT Mini Cheetah from pybullet_data (needs the robots extra)"),
}
