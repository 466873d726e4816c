"""Planar motion: the one place that composes step motions into a path, and turns a path back into steps.

Convention (the one :func:`egoframe.records.heading_of` and :func:`egoframe.records.motion_target`
define, everywhere in egoframe):

* body axes: **+y forward, +x to the right**, +z up;
* a heading frame is the body's ground-projected frame: its y axis the body's forward direction on
  the ground, its x axis the body's right;
* a heading or yaw ψ is an angle about +z, **positive counter-clockwise seen from above, i.e. a
  turn to the left**; heading 0 faces world +y;
* a vector (x right, y forward) given in a frame at heading ψ is ``(c·x − s·y, s·x + c·y)`` in the
  outer frame (c = cos ψ, s = sin ψ): :func:`to_outer`; the inverse is :func:`to_frame`;
* a step motion is ``(dx, dy, dz, droll, dpitch, dyaw)`` with (dx, dy) in the heading frame at the
  step's start (:data:`egoframe.records.MOTION_NAMES`); a pose in the plane is ``(x, y, yaw)`` in the
  episode's start heading frame.

Functions:

* :func:`advance` — one step from a pose: ``(x, y, yaw) ⊕ (dx, dy, dyaw)`` (controllers' own pose
  estimates, the planner's multi-step scores, goto's reward);
* :func:`start_frame_steps` — consecutive step motions re-expressed in the first step's frame;
  :func:`compose` (k steps → one motion: span targets) and :func:`integrate` (the path: the gait
  objective from step motions) build on it; :func:`relative` inverts :func:`integrate`;
* :func:`start_frame_path` — true torso poses (world) → the path in the first pose's heading frame;
  :func:`from_start_frame` maps such a path back to world (x, y); :func:`heading_changes` — the
  wrapped per-step heading changes of world poses.

Floating point: results are byte-for-byte those of the code these functions replaced (checked in
tests/test_planar.py against that code, kept there); each function keeps its one order of operations (e.g. :func:`advance` is ``x + c·dx − s·dy``, not
``x + (c·dx − s·dy)``). :func:`frame_matrix` exists for the gait objective, which applies the
rotation as a matrix product (BLAS rounds that differently from :func:`to_frame`).
"""

from __future__ import annotations

import numpy as np

from .records import heading_of, quat_to_matrix


# ------------------------------------------------------------------ headings of world poses
def heading(pose: np.ndarray) -> float:
    """Heading (rad) of a torso pose (x, y, z, qw, qx, qy, qz): :func:`egoframe.records.heading_of`."""
    return heading_of(quat_to_matrix(np.asarray(pose)[3:7]))


def heading_changes(poses: np.ndarray) -> np.ndarray:
    """(T − 1,) heading change of every step between consecutive poses (T, 7), each wrapped to (−π, π]
    (so a turn through more than half a circle is counted in full when they are summed)."""
    heads = np.array([heading(p) for p in np.asarray(poses, dtype=np.float64)])
    return wrap(np.diff(heads))


def wrap(angle):
    """Angles (rad) wrapped to (−π, π]."""
    return np.angle(np.exp(1j * np.asarray(angle, dtype=np.float64)))


# ------------------------------------------------------------------ rotations
def to_outer(x, y, yaw):
    """A vector (x right, y forward) of the frame at heading ``yaw`` → the outer frame: ``(c·x − s·y, s·x + c·y)``."""
    c, s = np.cos(yaw), np.sin(yaw)
    return c * x - s * y, s * x + c * y


def to_frame(x, y, yaw):
    """A vector of the outer frame → the frame at heading ``yaw``: ``(c·x + s·y, −s·x + c·y)``."""
    c, s = np.cos(yaw), np.sin(yaw)
    return c * x + s * y, -s * x + c * y


def frame_matrix(yaw: float) -> np.ndarray:
    """:func:`to_frame` as a 2×2 matrix (outer → frame at heading ``yaw``), for code that applies it
    with ``@`` (the gait objective; the product rounds differently from :func:`to_frame`)."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, s], [-s, c]])


# ------------------------------------------------------------------ step motions → path
def advance(x, y, yaw, dx, dy, dyaw):
    """The pose after one step: ``(x, y, yaw)`` (start heading frame) ⊕ a step ``(dx, dy, dyaw)`` given in
    the frame at ``yaw``. Scalars or arrays (broadcast)."""
    c, s = np.cos(yaw), np.sin(yaw)
    return x + c * dx - s * dy, y + s * dx + c * dy, yaw + dyaw


def start_frame_steps(motions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Consecutive step motions (..., k, 6) → ``(dx, dy, yaw_before)``, each (..., k): every step's
    displacement rotated into the first step's heading frame, and the heading (sum of the earlier
    steps' dyaw) it was taken at."""
    m = np.asarray(motions, np.float64)
    yaw_before = np.cumsum(m[..., 5], axis=-1) - m[..., 5]
    dx, dy = to_outer(m[..., 0], m[..., 1], yaw_before)
    return dx, dy, yaw_before


def compose(motions: np.ndarray) -> np.ndarray:
    """(..., k, 6) consecutive step motions → (..., 6) the motion over the k steps, in the first step's
    frame: (dx, dy) composed in the plane, dz, droll, dpitch and dyaw summed."""
    m = np.asarray(motions, np.float64)
    dx, dy, _ = start_frame_steps(m)
    out = m.sum(axis=-2)
    out[..., 0] = np.sum(dx, axis=-1)
    out[..., 1] = np.sum(dy, axis=-1)
    return out


def integrate(motions: np.ndarray) -> np.ndarray:
    """The path of consecutive step motions (T, 6): (T + 1, 3) poses (x, y, yaw) in the first step's
    heading frame, the start (0, 0, 0) first. Row k < T is the pose before step k, row T the pose
    after the last step (the running sums; row k is computed as the running sum through step k minus
    step k — the gait objective's arithmetic)."""
    m = np.asarray(motions, np.float64).reshape(-1, 6)
    dx, dy, yaw_before = start_frame_steps(m)
    path = np.zeros((len(m) + 1, 3))
    if len(m):
        cx, cy = np.cumsum(dx), np.cumsum(dy)
        path[:-1, 0], path[:-1, 1], path[:-1, 2] = cx - dx, cy - dy, yaw_before
        path[-1] = cx[-1], cy[-1], np.cumsum(m[:, 5])[-1]
    return path


def relative(path: np.ndarray) -> np.ndarray:
    """The inverse of :func:`integrate`: a path (T + 1, 3) of poses (x, y, yaw) → (T, 3) steps
    (dx, dy, dyaw), each (dx, dy) in the frame of the pose it starts from."""
    p = np.asarray(path, np.float64)
    d = np.diff(p, axis=0)
    dx, dy = to_frame(d[:, 0], d[:, 1], p[:-1, 2])
    return np.stack([dx, dy, d[:, 2]], axis=1)


# ------------------------------------------------------------------ world poses ↔ start frame
def start_frame_path(poses: np.ndarray) -> np.ndarray:
    """(T, 3): the (x lateral, y forward, yaw) of every torso pose (T, 7) in the first pose's heading
    frame, yaw the running sum of :func:`heading_changes` (0 at the start)."""
    poses = np.asarray(poses, dtype=np.float64)
    yaw = np.concatenate([[0.0], np.cumsum(heading_changes(poses))])
    d = poses[:, :2] - poses[0, :2]
    x, y = to_frame(d[:, 0], d[:, 1], heading(poses[0]))
    return np.stack([x, y, yaw], axis=1)


def from_start_frame(pose0: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """(T, 2) points (x lateral, y forward) of the heading frame of the torso pose ``pose0`` → world (x, y)."""
    xy = np.asarray(xy, np.float64)
    return pose0[:2] + np.stack(to_outer(xy[:, 0], xy[:, 1], heading(pose0)), axis=1)


__all__ = ["advance", "compose", "frame_matrix", "from_start_frame", "heading", "heading_changes", "integrate", "relative",
           "start_frame_path", "start_frame_steps", "to_frame", "to_outer"]
