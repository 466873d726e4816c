"""``patches``: a ground of patches whose look carries its physics.

The tile (``size`` texels of ``texel_size`` m, seamless like every procedural texture) is cut
into patches — Voronoi regions on the torus, a checker of square cells, or strips across x —
with sides drawn from ``patch_size``. Each patch shows one texture family (its own procedural
tile, the same size and scale) and is made of that family's material (``Material``: its name
and foot friction). The image's ``labels`` give each texel's family, so a simulator can
give every foot the friction of the texel it stands on: the camera and the physics read one
map, and the boundary the camera sees is the boundary the feet feel.

The layout is drawn from the seed (the same seed, the same layout and pixels); it is cheap
(computed at a quarter of the resolution, upsampled by 4: boundaries are 4-texel steps) and
recomputed when a cached tile's pixels are reused.
"""

from __future__ import annotations

import numpy as np

from egoframe.interfaces import Material, TextureImage

from .base import ProceduralTexture, _tag
from .config import FAMILY_FRICTION

#: family → (module:class, config class) of the built-in procedural textures
_FAMILIES = {
    "rug": ("rug", "RugTexture", "RugConfig"),
    "grids": ("grids", "GridsTexture", "GridsConfig"),
    "color_dots": ("color_dots", "ColorDotsTexture", "ColorDotsConfig"),
    "grass": ("grass", "GrassTexture", "GrassConfig"),
}
_COARSE = 4  # the layout is drawn on a grid this many texels coarser


def _family(name: str, size: int, texel_size: float):
    import importlib

    from . import config as cfgmod

    module, cls, cfg = _FAMILIES[name]
    texture_cls = getattr(importlib.import_module(f"egoframe_textures.{module}"), cls)
    return texture_cls(getattr(cfgmod, cfg)(size=size, texel_size=texel_size))


class PatchesTexture(ProceduralTexture):
    VERSION = 1

    @property
    def materials(self) -> tuple[Material, ...]:
        c = self.config
        mus = c.frictions if c.frictions is not None else tuple(FAMILY_FRICTION[f] for f in c.families)
        return tuple(Material(f, float(m)) for f, m in zip(c.families, mus, strict=True))

    def generate(self, seed: int) -> TextureImage:
        img = super().generate(seed)  # pixels (memory / disk cache, else render())
        labels = self.layout(self._rng(seed))
        labels.setflags(write=False)
        return TextureImage(img.pixels, img.texel_size, labels, self.materials)

    def _rng(self, seed: int) -> np.random.Generator:
        # the same stream ProceduralTexture.generate hands render(): the layout is its first draws
        return np.random.default_rng(np.random.SeedSequence([int(seed) & (2**63 - 1), _tag(type(self).__name__)]))

    def layout(self, rng: np.random.Generator) -> np.ndarray:
        """uint8 (size, size) family index of every texel."""
        c = self.config
        n, k = c.size, len(c.families)
        m = max(1, n // _COARSE)
        side = n * c.texel_size  # the tile's side, m
        lo, hi = c.patch_size
        if c.layout == "checker":
            cells = max(1, int(round(side / rng.uniform(lo, hi))))
            ids = rng.integers(0, k, (cells, cells))
            idx = np.arange(m) * cells // m
            coarse = ids[idx[:, None], idx[None, :]]
        elif c.layout == "strips":
            edges = [0.0]
            while edges[-1] < side:
                edges.append(edges[-1] + rng.uniform(lo, hi))
            edges[-1] = side  # the last strip ends at the tile's edge (it tiles)
            ids = [int(rng.integers(0, k))]
            for _ in range(len(edges) - 2):  # neighbouring strips differ
                ids.append(int((ids[-1] + rng.integers(1, k)) % k) if k > 1 else 0)
            x = (np.arange(m) + 0.5) * side / m
            col = np.array(ids)[np.searchsorted(np.array(edges[1:]), x, side="right").clip(0, len(ids) - 1)]
            coarse = np.broadcast_to(col[None, :], (m, m))
        else:  # voronoi on the torus
            mean = rng.uniform(lo, hi)
            sites = max(2, int(round((side / mean) ** 2)))
            xy = rng.uniform(0, side, (sites, 2))
            ids = rng.integers(0, k, sites)
            g = (np.arange(m) + 0.5) * side / m
            best = np.full((m, m), np.inf)
            coarse = np.zeros((m, m), np.int64)
            for s in range(sites):
                dx = np.abs(g - xy[s, 0])
                dy = np.abs(g - xy[s, 1])
                dx = np.minimum(dx, side - dx)
                dy = np.minimum(dy, side - dy)
                d = dy[:, None] ** 2 + dx[None, :] ** 2
                closer = d < best
                best[closer] = d[closer]
                coarse[closer] = ids[s]
        labels = np.repeat(np.repeat(np.asarray(coarse, np.uint8), _COARSE, axis=0), _COARSE, axis=1)
        if labels.shape != (n, n):  # size not a multiple of the coarse step
            labels = np.pad(labels, ((0, n - labels.shape[0]), (0, n - labels.shape[1])), mode="edge")[:n, :n]
        return np.ascontiguousarray(labels)

    def render(self, rng: np.random.Generator) -> np.ndarray:
        c = self.config
        labels = self.layout(rng)
        sub = np.random.SeedSequence(int(rng.integers(0, 2**63 - 1)))
        out = np.empty((c.size, c.size, 3), np.uint8)
        for f, name in enumerate(c.families):
            if not (labels == f).any():
                continue
            px = _family(name, c.size, c.texel_size).generate(int(sub.spawn(1)[0].generate_state(1, np.uint64)[0] >> 1)).pixels
            if px.ndim == 2:
                px = np.repeat(px[..., None], 3, axis=-1)
            mask = labels == f
            out[mask] = px[mask]
        return out
