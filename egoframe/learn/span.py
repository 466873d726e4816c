"""Span targets: the motion over ``k`` control steps that starts with a row's action.

With a servo slower than the control period, part of what an action does shows in the steps
after it (experiments/oracle_mpc.py: a planner scoring candidates on the *true* next-step motion
falls in every episode; scored on three steps it beats the gait). A self-model with
``span = k > 1`` therefore also learns, per row, the motion of steps t … t+k−1 — the row's
action followed by whatever the data did next (the gait plus sampling noise).

The span motion composes the rows' step motions in the plane (:func:`egoframe.planar.compose`:
(dx, dy) rotated by the heading accumulated so far, dz, droll, dpitch and dyaw summed) so it is a
pure function of the step labels: the same code serves true labels and odometry-estimated ones
(adaptation).
"""

from __future__ import annotations

import numpy as np

from ..planar import compose as compose_planar  # (..., k, 6) step motions → (..., 6), in the first step's frame

__all__ = ["compose_planar", "span_targets"]


def span_targets(dataset, rows: np.ndarray, span: int) -> tuple[np.ndarray, np.ndarray]:
    """(targets (n, 6) float32, valid (n,) bool) of ``rows``: the planar composition of the
    motions of each row and the ``span − 1`` rows that follow it in the same episode. A row
    whose episode ends (a fall, the step limit) before ``span`` steps is not valid (its
    target is the partial composition and must be masked out of losses)."""
    rows = np.asarray(rows, np.int64)
    n_rows = int(dataset.motion.shape[0])
    episode, step = np.asarray(dataset.episode), np.asarray(dataset.step)
    idx = rows[:, None] + np.arange(span)[None, :]
    inside = idx < n_rows
    idx_c = np.minimum(idx, n_rows - 1)
    follows = inside & (episode[idx_c] == episode[rows][:, None]) & (step[idx_c] == step[rows][:, None] + np.arange(span)[None, :])
    valid = follows.all(axis=1)
    # keep only the prefix of consecutive rows (a break stops the composition)
    prefix = np.cumprod(follows, axis=1).astype(bool)
    motions = np.asarray(dataset.motion[idx_c.reshape(-1)], np.float64).reshape(len(rows), span, 6)
    motions = np.where(prefix[..., None], motions, 0.0)
    return compose_planar(motions).astype(np.float32), valid
