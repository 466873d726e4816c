"""Colour helpers (vectorised HSV → RGB, palettes)."""

from __future__ import annotations

import numpy as np


def hsv_to_rgb(h: np.ndarray, s: np.ndarray, v: np.ndarray) -> np.ndarray:
    """h, s, v in [0, 1] (any equal shapes) → RGB floats in [0, 1], shape (..., 3)."""
    h = np.mod(h, 1.0) * 6.0
    i = np.floor(h).astype(np.int64) % 6
    f = h - np.floor(h)
    p, q, t = v * (1 - s), v * (1 - s * f), v * (1 - s * (1 - f))
    table = np.stack(
        [
            np.stack([v, t, p], -1),
            np.stack([q, v, p], -1),
            np.stack([p, v, t], -1),
            np.stack([p, q, v], -1),
            np.stack([t, p, v], -1),
            np.stack([v, p, q], -1),
        ],
        0,
    )
    return np.take_along_axis(table, i[None, ..., None].repeat(3, -1), 0)[0]


def to_uint8(x: np.ndarray) -> np.ndarray:
    """Floats in [0, 1] → uint8 (rounded, clipped)."""
    import cv2

    x = np.ascontiguousarray(x, dtype=np.float32)
    # convertScaleAbs rounds and saturates to [0, 255] in one pass (inputs here are >= 0)
    return cv2.convertScaleAbs(np.maximum(x, 0, out=x), alpha=255.0)
