"""Texture: produces a ground image with its metric scale."""

from __future__ import annotations

import abc

import attrs
import numpy as np


@attrs.frozen(eq=False)
class TextureImage:
    """A ground image and its metric scale.

    ``pixels`` is uint8, (H, W) grayscale or (H, W, 3) RGB; the image tiles seamlessly
    (the world repeats it). Texel (row i, column j) covers the world square whose centre is
    ``((j + 0.5) * texel_size, (i + 0.5) * texel_size)`` in the texture's own frame.
    """

    pixels: np.ndarray
    texel_size: float  # metres per texel

    @property
    def size_m(self) -> tuple[float, float]:
        h, w = self.pixels.shape[:2]
        return (w * self.texel_size, h * self.texel_size)

    def gray(self) -> np.ndarray:
        """Grayscale uint8 (H, W) with ITU-R BT.601 luma weights applied to RGB."""
        p = self.pixels
        if p.ndim == 2:
            return p
        luma = p[..., 0] * 0.299 + p[..., 1] * 0.587 + p[..., 2] * 0.114
        return np.clip(np.rint(luma), 0, 255).astype(np.uint8)


class Texture(abc.ABC):
    """A family of ground images. ``generate(seed)`` is deterministic in ``seed``.

    Construct with the plugin's config instance: ``Texture(config)``.
    """

    #: Registry name, set by the registry when the plugin is built.
    name: str = ""

    @abc.abstractmethod
    def generate(self, seed: int) -> TextureImage:
        """Return the texture for ``seed`` (the same seed gives the same pixels)."""
