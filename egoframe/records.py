"""Shared records that flow between components: observations, motion targets, episodes.

Conventions : SI units and radians; images are uint8; actions are
normalised to [-1, 1]^n_joints everywhere (only a Simulator maps them to joint targets).
"""

from __future__ import annotations

from typing import Any

import attrs
import numpy as np

#: Names of the 6 values of a motion target, in order.
MOTION_NAMES: tuple[str, ...] = ("dx", "dy", "dz", "droll", "dpitch", "dyaw")
#: Physical units of the motion target values (per control step).
MOTION_UNITS: tuple[str, ...] = ("m", "m", "m", "rad", "rad", "rad")
#: Names of the 6 columns of an IMU sample: gyro (body rates, rad/s) then accelerometer
#: (specific force in the body frame, m/s^2).
IMU_NAMES: tuple[str, ...] = ("gx", "gy", "gz", "ax", "ay", "az")


def _frozen_array(dtype):
    def convert(value):
        arr = np.array(value, dtype=dtype)  # copy: a record never aliases a caller's buffer
        arr.setflags(write=False)
        return arr

    return convert


@attrs.frozen(eq=False)
class Observation:
    """What one control step produced.

    ``frames``, ``imu`` and ``joint_positions`` are what the robot senses; ``base_pose`` and
    ``motion`` are privileged labels (ground truth) that no controller may read: they exist
    to train and score models.
    """

    #: Camera frames captured during the step, uint8, shape (F, H, W).
    frames: np.ndarray = attrs.field(converter=_frozen_array(np.uint8))
    #: IMU samples taken during the step, float32, shape (S, 6): see :data:`IMU_NAMES`.
    imu: np.ndarray = attrs.field(converter=_frozen_array(np.float32))
    #: Measured joint positions at the end of the step (rad), shape (n_joints,).
    joint_positions: np.ndarray = attrs.field(converter=_frozen_array(np.float32))
    #: PRIVILEGED. Torso pose at the end of the step: x, y, z, qw, qx, qy, qz (world frame).
    base_pose: np.ndarray = attrs.field(converter=_frozen_array(np.float64))
    #: PRIVILEGED. Motion target of the step, shape (6,): see :func:`motion_target`.
    motion: np.ndarray = attrs.field(converter=_frozen_array(np.float64))
    #: True when the torso tilted beyond the fall limit during or at the end of the step.
    fallen: bool = False
    #: True when the physics became unstable (NaN/inf, exploding velocities); the episode
    #: must end. Arrays of an unstable observation are finite (sanitised) but meaningless.
    unstable: bool = False
    #: Free-form diagnostics (never needed for correctness).
    info: dict[str, Any] = attrs.field(factory=dict)

    @property
    def done(self) -> bool:
        return self.fallen or self.unstable


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a unit quaternion (w, x, y, z)."""
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_rpy(R: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (intrinsic Z-Y-X, i.e. R = Rz(yaw) Ry(pitch) Rx(roll))."""
    R = np.asarray(R, dtype=np.float64)
    pitch = np.arcsin(np.clip(-R[2, 0], -1.0, 1.0))
    roll = np.arctan2(R[2, 1], R[2, 2])
    yaw = np.arctan2(R[1, 0], R[0, 0])
    return np.array([roll, pitch, yaw])


def heading_of(R: np.ndarray, forward_axis: int = 1) -> float:
    """Heading (rad, about world z) of the body's forward axis projected on the ground.

    Heading 0 means the body's forward axis points along world +y. The robot's forward is
    its body +y axis and its right is body +x (x lateral, y forward); a positive heading is a turn
    to the left (counter-clockwise seen from above). Composing and inverting planar motions in this
    convention: :mod:`egoframe.planar`.
    """
    f = R[:, forward_axis]
    return float(np.arctan2(-f[0], f[1]))


def motion_target(pose0: np.ndarray, pose1: np.ndarray) -> np.ndarray:
    """Motion target of one step from the torso poses at its start and end.

    Returns (dx, dy, dz, droll, dpitch, dyaw): the displacement in the *heading frame at the
    step's start* (x lateral to the right, y forward, z up), and roll/pitch/yaw of the
    relative rotation R0ᵀ·R1 expressed in that heading frame's axes. Using the relative
    rotation (not differences of Euler angles) has no wrap-around defects: a yaw change from
    +179° to -179° is +2°, not -358°.
    """
    p0, p1 = np.asarray(pose0, np.float64), np.asarray(pose1, np.float64)
    R0, R1 = quat_to_matrix(p0[3:7]), quat_to_matrix(p1[3:7])
    psi = heading_of(R0)
    c, s = np.cos(psi), np.sin(psi)
    # heading frame H: columns are its x (right), y (forward), z (up) axes in world coords
    H = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    d = H.T @ (p1[:3] - p0[:3])
    # relative rotation in the body frame, re-expressed about heading-frame-aligned axes:
    # robot axes are (x right, y forward, z up); roll is about forward (y), pitch about right (x)
    Rrel = R0.T @ R1
    rpy = matrix_to_rpy(Rrel)  # about body x, y, z
    # body x = right -> rotation about x is pitch-like; body y = forward -> roll-like
    droll, dpitch, dyaw = rpy[1], rpy[0], rpy[2]
    return np.array([d[0], d[1], d[2], droll, dpitch, dyaw])


def step_motions(poses: np.ndarray, steps: int | None = None) -> np.ndarray:
    """Motion targets (n, 6) of consecutive torso poses (n + 1, 7); ``steps`` caps n. (The inverse,
    step motions → a path: :func:`egoframe.planar.integrate`.)"""
    poses = np.asarray(poses, np.float64)
    n = len(poses) - 1 if steps is None else min(int(steps), len(poses) - 1)
    return np.array([motion_target(poses[t], poses[t + 1]) for t in range(max(n, 0))], np.float64).reshape(-1, 6)

@attrs.frozen
class RandomizerDraw:
    """One value drawn by a randomizer, kept in the episode record."""

    randomizer: str
    moment: str  # "episode", "step" or "frame"
    step: int  # control step index (-1 for the episode moment)
    applied: bool  # False when the randomizer's probability said "not this time"
    values: dict[str, Any] = attrs.field(factory=dict)


@attrs.frozen
class EpisodeRecord:
    """Summary of one episode: its seed, texture, length, end reason and every randomizer draw."""

    episode: int
    seed: int
    texture: str
    texture_seed: int
    steps: int
    fell: bool
    unstable: bool
    draws: tuple[RandomizerDraw, ...] = ()
