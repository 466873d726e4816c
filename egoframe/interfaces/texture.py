"""Texture: produces a ground image with its metric scale."""

from __future__ import annotations

import abc

import attrs
import numpy as np


@attrs.frozen
class Material:
    """What a patch of ground is made of, as the physics sees it."""

    name: str
    #: Coulomb friction coefficient of a foot on this material
    friction: float


@attrs.frozen(eq=False)
class TextureImage:
    """A ground image and its metric scale, and optionally what the ground is made of.

    ``pixels`` is uint8, (H, W) grayscale or (H, W, 3) RGB; the image tiles seamlessly
    (the world repeats it). Texel (row i, column j) covers the world square whose centre is
    ``((j + 0.5) * texel_size, (i + 0.5) * texel_size)`` in the texture's own frame.

    ``labels`` (uint8 (H, W), or None) gives each texel's material, an index into
    ``materials``: a ground whose appearance carries its physics (a simulator honours it per
    foot, exactly at the texels the camera renders). None: one material everywhere, the
    simulator's own friction.
    """

    pixels: np.ndarray
    texel_size: float  # metres per texel
    labels: np.ndarray | None = None
    materials: tuple[Material, ...] = ()

    def __attrs_post_init__(self):
        if self.labels is not None:
            lab = np.asarray(self.labels)
            if lab.shape != self.pixels.shape[:2] or lab.dtype != np.uint8:
                raise ValueError(f"TextureImage: labels must be uint8 of the image's shape {self.pixels.shape[:2]}, "
                                 f"got {lab.dtype} {lab.shape}")
            if not self.materials or int(lab.max()) >= len(self.materials):
                raise ValueError(f"TextureImage: labels index {int(lab.max()) + 1} materials, {len(self.materials)} given")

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
