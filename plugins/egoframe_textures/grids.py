"""``grids``: a regular pattern of straight lines forming a checkerboard-like structure.

A whole number of square cells per tile (so it tiles exactly), two checker tones of a random
colour pair, dark anti-aliased lines on every cell border and (optionally) thin lines through
the cell middles, plus faint periodic wear noise. Everything is computed analytically per
texel (distance to the nearest line, smoothstep anti-aliasing): no drawing loop.
"""

from __future__ import annotations

import numpy as np

from .base import ProceduralTexture
from .colors import hsv_to_rgb, to_uint8
from .noise import periodic_noise


def _line_coverage(u: np.ndarray, period_px: float, width_px: float, offset: float = 0.0) -> np.ndarray:
    """Coverage in [0, 1] of lines of ``width_px`` repeating every ``period_px`` texels (texel
    centres at u + 0.5), anti-aliased over one texel."""
    d = np.abs(np.mod(u + 0.5 - offset * period_px + period_px / 2, period_px) - period_px / 2)
    return np.clip(width_px / 2 + 0.5 - d, 0.0, 1.0).astype(np.float32)


class GridsTexture(ProceduralTexture):
    VERSION = 1

    def cells(self) -> int:
        c = self.config
        return max(1, int(round(c.size * c.texel_size / c.cell_size)))

    def render(self, rng: np.random.Generator) -> np.ndarray:
        c = self.config
        n, tx = c.size, c.texel_size
        cells = self.cells()
        period = n / cells  # texels per cell (may be fractional; lines stay exact and periodic)
        u = np.arange(n, dtype=np.float64)
        cell_idx = np.floor((u + 0.5) / period).astype(np.int64)
        checker = ((cell_idx[:, None] + cell_idx[None, :]) & 1).astype(np.float32)  # (rows, cols)
        # colours: two tones of one random hue (or near-gray), a dark line colour
        hue = rng.random()
        sat = rng.uniform(0.0, 0.6)
        v_light = rng.uniform(0.75, 0.95)
        v_dark = max(0.05, v_light - c.checker_contrast)
        light = hsv_to_rgb(np.array(hue), np.array(sat * 0.5), np.array(v_light))
        dark = hsv_to_rgb(np.array(hue + rng.normal(0, 0.05)), np.array(sat), np.array(v_dark))
        line_rgb = hsv_to_rgb(np.array(rng.random()), np.array(rng.uniform(0, 0.5)), np.array(rng.uniform(0.02, 0.18)))
        light, dark, line_rgb = (np.asarray(x, np.float32) for x in (light, dark, line_rgb))
        # lines: cell borders, then thin half-cell lines (1-D coverage per row/column, combined)
        lw, hw = c.line_width / tx, c.half_line_width / tx
        cov1 = _line_coverage(u, period, lw)
        cov = np.maximum(cov1[:, None], cov1[None, :])
        if c.half_lines and hw > 0:
            h = 0.8 * _line_coverage(u, period, hw, offset=0.5)
            cov = np.maximum(cov, np.maximum(h[:, None], h[None, :]))
        tone = checker  # 0 light, 1 dark
        if c.wear > 0:
            wear = periodic_noise(rng, n, tx, min_wavelength=0.01, max_wavelength=1.0, beta=1.0)[0]
            gain = 1.0 + c.wear * np.tanh(wear)
        else:
            gain = np.ones((n, n), np.float32)
        img = np.empty((n, n, 3), np.float32)
        keep = (1.0 - cov) * gain
        lg = cov * gain
        for ch in range(3):
            img[..., ch] = (light[ch] + (dark[ch] - light[ch]) * tone) * keep + line_rgb[ch] * lg
        return to_uint8(img)
