"""Shared machinery: seeded generation, in-process LRU and on-disk caching of tiles."""

from __future__ import annotations

import collections
import hashlib
import json
import os
import tempfile
import threading
from pathlib import Path

import numpy as np

from egoframe.config import unstructure
from egoframe.interfaces import Texture, TextureImage

#: Tiles kept in memory per process (a 2048² RGB tile is 12.6 MB).
LRU_ENTRIES = 16
_LRU: collections.OrderedDict = collections.OrderedDict()
_LOCK = threading.Lock()


def _readonly(img: TextureImage) -> TextureImage:
    img.pixels.setflags(write=False)
    return img


class ProceduralTexture(Texture):
    """Base of the procedural textures: subclasses implement :meth:`render`.

    ``generate(seed)`` looks the tile up in the in-process LRU, then in the on-disk cache,
    and renders it only when both miss. Returned pixels are read-only (they are shared).
    """

    #: Bump when the generator's output changes, so stale disk-cache entries are not reused.
    VERSION = 1

    def __init__(self, config):
        self.config = config

    # ---------------------------------------------------------------- interface
    def generate(self, seed: int) -> TextureImage:
        key = self.cache_key(seed)
        with _LOCK:
            hit = _LRU.get(key)
            if hit is not None:
                _LRU.move_to_end(key)
                return hit
        img = self._load_disk(key)
        if img is None:
            rng = np.random.default_rng(np.random.SeedSequence([int(seed) & (2**63 - 1), _tag(type(self).__name__)]))
            pixels = np.ascontiguousarray(self.render(rng), dtype=np.uint8)
            img = TextureImage(pixels, float(self.config.texel_size))
            self._save_disk(key, img)
        img = _readonly(img)
        with _LOCK:
            _LRU[key] = img
            while len(_LRU) > LRU_ENTRIES:
                _LRU.popitem(last=False)
        return img

    def render(self, rng: np.random.Generator) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    # ---------------------------------------------------------------- caching
    def cache_key(self, seed: int) -> str:
        cfg = unstructure(self.config)
        cfg.pop("cache_dir", None)
        text = json.dumps([type(self).__module__, type(self).__qualname__, self.VERSION, cfg, int(seed)], sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:32]

    def _cache_dir(self) -> Path | None:
        folder = getattr(self.config, "cache_dir", None) or os.environ.get("EGOFRAME_TEXTURE_CACHE")
        return Path(folder) if folder else None

    def _load_disk(self, key: str) -> TextureImage | None:
        folder = self._cache_dir()
        if folder is None:
            return None
        path = folder / f"{type(self).__name__.lower()}-{key}.npy"
        if not path.exists():
            return None
        try:
            pixels = np.load(path, allow_pickle=False)
        except (OSError, ValueError):
            return None  # a corrupt entry is simply regenerated (and overwritten)
        if pixels.dtype != np.uint8 or pixels.shape[:2] != (self.config.size, self.config.size):
            return None
        return TextureImage(pixels, float(self.config.texel_size))

    def _save_disk(self, key: str, img: TextureImage) -> None:
        folder = self._cache_dir()
        if folder is None:
            return
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f"{type(self).__name__.lower()}-{key}.npy"
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=".tmp-", suffix=".npy")
        try:
            with os.fdopen(fd, "wb") as fh:
                np.save(fh, img.pixels, allow_pickle=False)
            os.replace(tmp, path)  # atomic: readers never see a half-written tile
        except BaseException:
            try:
                os.unlink(tmp)
            except OSError:
                pass
            raise

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.config!r})"


def _tag(name: str) -> int:
    return int.from_bytes(hashlib.blake2b(name.encode(), digest_size=4).digest(), "little")


def clear_memory_cache() -> None:
    """Forget every tile held in memory (tests and benchmarks use this)."""
    with _LOCK:
        _LRU.clear()
