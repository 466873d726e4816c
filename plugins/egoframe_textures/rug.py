"""``rug``: a carpet — high-frequency fibre pattern with random small multi-colour features.

Layers (all periodic, so the tile is seamless):
1. a base colour field: ``palette`` random carpet colours blended by low-frequency fractal noise
   (blotches of up to ``blotch_wavelength``);
2. fibre texture: band-limited noise at the finest wavelengths (a few mm), multiplied in;
3. ``fleck_density`` short flecks per m² in random palette and accent colours, drawn as
   anti-aliased strokes with wrap-around.
"""

from __future__ import annotations

import numpy as np

from .base import ProceduralTexture
from .colors import hsv_to_rgb, to_uint8
from .noise import draw_polylines, periodic_noise


class RugTexture(ProceduralTexture):
    VERSION = 1

    def render(self, rng: np.random.Generator) -> np.ndarray:
        c = self.config
        n, tx = c.size, c.texel_size
        # base colours: muted carpet hues, a spread of brightness
        k = c.palette
        hue0 = rng.random()
        hues = hue0 + rng.normal(0, 0.12, k)
        base = hsv_to_rgb(hues, rng.uniform(0.25, 0.7, k), rng.uniform(0.3, 0.85, k)).astype(np.float32)  # (k, 3)
        fields = periodic_noise(rng, n, tx, min_wavelength=0.03, max_wavelength=c.blotch_wavelength, beta=1.2, count=max(k - 1, 1) + 1)
        fibre = fields[-1]
        # blend palette colours with soft weights from the low-frequency fields
        if k == 1:
            img = np.broadcast_to(base[0], (n, n, 3)).astype(np.float32)
        else:
            logits = np.concatenate([np.zeros((1, n, n), np.float32), 2.0 * fields[: k - 1]], 0)
            logits -= logits.max(0, keepdims=True)
            w = np.exp(logits)
            w /= w.sum(0, keepdims=True)
            img = np.einsum("knm,kc->nmc", w, base, optimize=True).astype(np.float32)
        hf = periodic_noise(rng, n, tx, min_wavelength=c.fibre_wavelength, max_wavelength=c.fibre_wavelength * 4, beta=0.0)[0]
        mod = 1.0 + c.fibre_contrast * (0.6 * np.tanh(hf) + 0.15 * np.tanh(fibre))
        img *= mod[..., None]
        canvas = to_uint8(img)
        # flecks: short strokes, mostly palette colours plus bright/dark accents
        area = (n * tx) ** 2
        m = int(rng.poisson(c.fleck_density * area))
        if m:
            lo, hi = sorted(c.fleck_length)
            length = rng.uniform(lo, hi, m) / tx
            ang = rng.uniform(0, np.pi, m)
            bend = rng.normal(0, 0.35, m)
            p0 = rng.uniform(0, n, (m, 2))
            t = np.linspace(-0.5, 0.5, 4)[None, :]
            a = ang[:, None] + bend[:, None] * t
            step = (length / 3)[:, None]
            d = np.stack([np.cos(a) * step, np.sin(a) * step], -1)
            pts = p0[:, None, :] + np.cumsum(d, axis=1) - d.sum(1, keepdims=True) / 2
            accents = hsv_to_rgb(rng.random(8), rng.uniform(0.5, 1, 8), rng.uniform(0.2, 1, 8))
            pal = np.concatenate([np.clip(base * rng.uniform(0.5, 1.4, (k, 1)), 0, 1), accents, [[0.95, 0.95, 0.92], [0.08, 0.08, 0.08]]])
            cidx = rng.integers(0, len(pal), m)
            thick = np.maximum(1, np.rint(rng.choice([0.0025, 0.005], m, p=[0.6, 0.4]) / tx)).astype(np.int32)
            draw_polylines(canvas, pts.astype(np.float32), cidx, pal * 255.0, thick)
        return canvas
