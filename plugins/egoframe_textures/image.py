"""``image``: a user's picture file as the ground, with a given metric scale.

Errors a user can cause (missing file, a folder, unreadable, not an image) raise
:class:`egoframe.errors.ConfigError` naming the path. The seed is ignored: the picture is the
picture. ``tile: mirror`` makes any picture seamless (2×2 mirrored copies).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from egoframe.errors import ConfigError
from egoframe.interfaces import Texture, TextureImage

from .base import _LOCK, _LRU, LRU_ENTRIES


class ImageTexture(Texture):
    def __init__(self, config):
        self.config = config
        self._path = Path(os.path.expanduser(config.path))
        self._check_path()

    def _check_path(self) -> None:
        p = self._path
        if not p.exists():
            raise ConfigError(f"texture 'image': file not found: {p} (config key 'path')")
        if p.is_dir():
            raise ConfigError(f"texture 'image': {p} is a folder, not a picture file (config key 'path')")
        if not os.access(p, os.R_OK):
            raise ConfigError(f"texture 'image': cannot read {p}: permission denied (config key 'path')")

    def generate(self, seed: int) -> TextureImage:  # noqa: ARG002 - the seed does not change a picture
        self._check_path()
        st = self._path.stat()
        key = ("image", str(self._path.resolve()), st.st_mtime_ns, st.st_size, self.config)
        with _LOCK:
            hit = _LRU.get(key)
            if hit is not None:
                _LRU.move_to_end(key)
                return hit
        img = self._load()
        img.pixels.setflags(write=False)
        with _LOCK:
            _LRU[key] = img
            while len(_LRU) > LRU_ENTRIES:
                _LRU.popitem(last=False)
        return img

    def _load(self) -> TextureImage:
        import cv2

        c, p = self.config, self._path
        try:
            data = np.fromfile(p, dtype=np.uint8)
        except OSError as exc:
            raise ConfigError(f"texture 'image': cannot read {p}: {exc.strerror or exc} (config key 'path')") from exc
        flags = cv2.IMREAD_GRAYSCALE if c.grayscale else cv2.IMREAD_COLOR
        pixels = cv2.imdecode(data, flags) if data.size else None
        if pixels is None:
            raise ConfigError(
                f"texture 'image': {p} is not an image OpenCV can decode (PNG, JPEG, BMP, TIFF, WebP, …) (config key 'path')"
            )
        if pixels.dtype != np.uint8:  # 16-bit PNG/TIFF
            pixels = cv2.convertScaleAbs(pixels, alpha=255.0 / max(float(pixels.max()), 1.0))
        if pixels.ndim == 3:
            pixels = cv2.cvtColor(pixels, cv2.COLOR_BGR2RGB)
        texel = float(c.texel_size)
        h, w = pixels.shape[:2]
        if max(h, w) > c.max_size:
            k = c.max_size / max(h, w)
            nw, nh = max(1, round(w * k)), max(1, round(h * k))
            pixels = cv2.resize(pixels, (nw, nh), interpolation=cv2.INTER_AREA)
            texel *= w / nw  # same metric size
        if c.tile == "mirror":
            top = np.concatenate([pixels, pixels[:, ::-1]], axis=1)
            pixels = np.concatenate([top, top[::-1]], axis=0)
        return TextureImage(np.ascontiguousarray(pixels), texel)

    def __repr__(self) -> str:
        return f"ImageTexture({self.config!r})"
