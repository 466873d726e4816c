"""``grass``: a natural grassy surface seen from above.

1. Ground colour: green and dry (yellow-brown) grass mixed by low-frequency periodic noise
   (``dry_fraction`` of the area dry), with mid-frequency tone variation;
2. fine high-frequency noise (soil and stems between blades);
3. ``blade_density`` curved blade strokes per m² (3-segment polylines, random direction and
   bend, colours from a dark-to-light green/dry palette following the local mix), drawn
   anti-aliased with wrap-around, one OpenCV call per palette colour.
"""

from __future__ import annotations

import numpy as np

from .base import ProceduralTexture
from .colors import to_uint8
from .noise import draw_polylines, periodic_noise

_GREEN = np.array([[0.16, 0.32, 0.08], [0.24, 0.45, 0.12], [0.33, 0.55, 0.18], [0.12, 0.24, 0.07]], np.float32)
_DRY = np.array([[0.55, 0.48, 0.25], [0.66, 0.58, 0.33], [0.45, 0.38, 0.2], [0.72, 0.66, 0.42]], np.float32)


class GrassTexture(ProceduralTexture):
    VERSION = 1

    def render(self, rng: np.random.Generator) -> np.ndarray:
        c = self.config
        n, tx = c.size, c.texel_size
        low = periodic_noise(rng, n, tx, min_wavelength=0.05, max_wavelength=c.patch_wavelength, beta=1.3, count=2)
        # dry where the patch noise exceeds its (1 - dry_fraction) quantile, softly
        patch = low[0]
        thr = float(np.quantile(patch[::8, ::8], 1.0 - c.dry_fraction)) if 0 < c.dry_fraction < 1 else (
            np.inf if c.dry_fraction == 0 else -np.inf)
        dry = np.clip((patch - thr) / 0.7 + 0.5, 0.0, 1.0) if np.isfinite(thr) else np.full_like(patch, float(c.dry_fraction >= 1))
        tint = rng.uniform(0.85, 1.15, 3).astype(np.float32)
        green = _GREEN[1] * tint
        dryc = _DRY[1] * tint[::-1]
        hf = periodic_noise(rng, n, tx, min_wavelength=2 * tx, max_wavelength=0.02, beta=0.5)[0]
        shade = 1.0 + 0.12 * low[1] + 0.25 * np.tanh(hf)
        img = np.empty((n, n, 3), np.float32)
        for ch in range(3):  # (green + (dry - green)·mix)·shade, one channel at a time
            np.multiply(dry, dryc[ch] - green[ch], out=img[..., ch])
            img[..., ch] += green[ch]
            img[..., ch] *= shade
        canvas = to_uint8(img)
        m = int(rng.poisson(c.blade_density * (n * tx) ** 2))
        if m:
            p0 = rng.uniform(0, n, (m, 2)).astype(np.float32)
            lo, hi = sorted(c.blade_length)
            length = rng.uniform(lo, hi, m) / tx
            ang = rng.uniform(0, 2 * np.pi, m)
            bend = rng.normal(0, 0.5, m)
            seg = np.arange(3, dtype=np.float32)[None, :] / 2 - 0.5
            a = ang[:, None] + bend[:, None] * seg
            step = (length / 3)[:, None]
            d = np.stack([np.cos(a) * step, np.sin(a) * step], -1)
            pts = np.concatenate([p0[:, None, :], p0[:, None, :] + np.cumsum(d, axis=1)], axis=1)
            # colour follows the local green/dry mix at the blade root, with random shade
            ix = np.clip(p0.astype(np.int64), 0, n - 1)
            is_dry = rng.random(m) < dry[ix[:, 1], ix[:, 0]]
            shade_k = rng.integers(0, 4, m)
            palette = np.concatenate([_GREEN * tint, _DRY * tint[::-1]], 0)
            brighten = rng.uniform(0.8, 1.35, 8).astype(np.float32)[:, None]
            palette = np.clip(palette * brighten, 0, 1) * 255.0
            cidx = shade_k + 4 * is_dry
            thick = np.maximum(1, np.rint(rng.choice([0.0025, 0.004], m, p=[0.7, 0.3]) / tx)).astype(np.int32)
            draw_polylines(canvas, pts, cidx, palette, thick)
        return canvas
