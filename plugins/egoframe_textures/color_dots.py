"""``color_dots``: a scattered arrangement of circular colour dots on a white background.

Dot centres are uniform on the tile (Poisson count, ``density`` per m²), radii uniform in the
configured metric range, colours saturated (random hue, HSV saturation/value ranges). Dots are
drawn anti-aliased with OpenCV at 1/16-pixel precision; those that cross the border are drawn
again shifted by one tile, so the tile is seamless.
"""

from __future__ import annotations

import numpy as np

from .base import ProceduralTexture
from .colors import hsv_to_rgb
from .noise import MARGIN, wrap_select, wrapped


class ColorDotsTexture(ProceduralTexture):
    VERSION = 1

    def render(self, rng: np.random.Generator) -> np.ndarray:
        import cv2

        c = self.config
        n, tx = c.size, c.texel_size
        canvas = np.full((n, n, 3), 255, np.uint8)
        m = int(rng.poisson(c.density * (n * tx) ** 2))
        if m == 0:
            return canvas
        centres = rng.uniform(0, n, (m, 1, 2)).astype(np.float32)
        lo, hi = sorted(c.radius)
        radius = (rng.uniform(lo, hi, m) / tx).astype(np.float32)
        s_lo, s_hi = sorted(c.saturation)
        v_lo, v_hi = sorted(c.value)
        rgb = hsv_to_rgb(rng.random(m), rng.uniform(s_lo, s_hi, m), rng.uniform(v_lo, v_hi, m)) * 255.0
        pts, src = wrap_select(centres, radius + 1 + MARGIN, n)
        shift = 4
        ipts = np.rint((pts[:, 0, :] + MARGIN) * (1 << shift)).astype(np.int64)
        irad = np.rint(radius[src] * (1 << shift)).astype(np.int64)
        with wrapped(canvas) as big:
            for (x, y), r, k in zip(ipts.tolist(), irad.tolist(), src.tolist()):
                cv2.circle(big, (x, y), r, tuple(rgb[k].tolist()), -1, cv2.LINE_AA, shift)
        return canvas
