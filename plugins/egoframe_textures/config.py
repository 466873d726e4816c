"""Configuration classes of the built-in textures. Lengths are metres; sizes are texels.

The tile side in metres is ``size * texel_size`` (default 2048 × 2.5 mm = 5.12 m); the world
repeats the tile seamlessly. Feature sizes are metric, so changing ``texel_size`` changes the
resolution, not the look at a given distance.
"""

from __future__ import annotations

from pathlib import PurePath

import attrs

from egoframe.config import check_cross_fields, field
from egoframe.testing.texture import TEXEL_RANGE

#: metres per texel a texture may have (the texture contract's rule, checked again at generation)
MIN_TEXEL_M, MAX_TEXEL_M = TEXEL_RANGE


@attrs.frozen
class ProceduralConfig:
    """Fields shared by every procedural texture."""

    size: int = field(2048, "tile side in texels (the tile is square and repeats seamlessly)", ge=64, le=8192)
    texel_size: float = field(0.0025, "metres per texel (default tile: 2048 × 2.5 mm = 5.12 m; 10 µm to 10 cm, the "
                              "texture contract's range)", ge=MIN_TEXEL_M, le=MAX_TEXEL_M)
    cache_dir: str | None = field(
        None, "folder for an on-disk cache of generated tiles, relative to the working directory and inside it (no '..', "
        "not absolute; default: $EGOFRAME_TEXTURE_CACHE, which may be anywhere, else none)"
    )

    def scenario_checks(self) -> list[tuple[tuple, str]]:
        """A scenario may not make egoframe write tiles anywhere: ``cache_dir`` stays
        inside the working directory (a folder elsewhere is set by the machine's owner
        with $EGOFRAME_TEXTURE_CACHE). Programs may still pass any folder."""
        folder = self.cache_dir
        if folder is None:
            return []
        parts = PurePath(folder).parts
        if not folder.strip() or PurePath(folder).is_absolute() or folder.startswith(("/", "\\", "~")) or ".." in parts or "\0" in folder:
            return [(("cache_dir",), f"must be a relative folder inside the working directory, without '..' (e.g. runs/.cache/tiles), "
                                     f"got {folder[:100]!r}; set $EGOFRAME_TEXTURE_CACHE for a folder elsewhere")]
        return []


@attrs.frozen
class RugConfig(ProceduralConfig):
    palette: int = field(3, "number of base colours of the carpet", ge=1, le=8)
    fibre_contrast: float = field(0.45, "relative contrast of the high-frequency fibre noise", ge=0, le=1)
    fibre_wavelength: float = field(0.006, "shortest wavelength of the fibre noise, m (≥ 2 texels)", gt=0)
    blotch_wavelength: float = field(0.4, "longest wavelength of the colour blotches, m", gt=0)
    fleck_density: float = field(400.0, "small coloured flecks per square metre", ge=0)
    fleck_length: tuple[float, float] = field((0.004, 0.016), "fleck length range, m", gt=0)


@attrs.frozen
class GridsConfig(ProceduralConfig):
    cell_size: float = field(
        0.128, "checker cell side, m (rounded so that a whole number of cells fits the tile)", gt=0
    )
    line_width: float = field(0.008, "width of the dark lines on cell borders, m", ge=0)
    half_lines: bool = field(True, "also draw thin lines through the cell middles")
    half_line_width: float = field(0.003, "width of the half-cell lines, m", ge=0)
    checker_contrast: float = field(0.35, "brightness difference of the two checker tones (0..1)", ge=0, le=1)
    wear: float = field(0.05, "amplitude of low-contrast wear/dirt noise (0 = perfectly clean)", ge=0, le=1)


@attrs.frozen
class ColorDotsConfig(ProceduralConfig):
    density: float = field(40.0, "dots per square metre", ge=0)
    radius: tuple[float, float] = field((0.015, 0.06), "dot radius range, m", gt=0)
    saturation: tuple[float, float] = field((0.65, 1.0), "HSV saturation range of the dot colours", ge=0, le=1)
    value: tuple[float, float] = field((0.45, 1.0), "HSV value (brightness) range of the dot colours", ge=0, le=1)


@attrs.frozen
class GrassConfig(ProceduralConfig):
    blade_density: float = field(2500.0, "grass blade strokes per square metre", ge=0)
    blade_length: tuple[float, float] = field((0.01, 0.04), "blade length range, m", gt=0)
    dry_fraction: float = field(0.3, "share of the ground that is dry (yellow-brown) rather than green", ge=0, le=1)
    patch_wavelength: float = field(0.8, "longest wavelength of the green/dry patches, m", gt=0)


@attrs.frozen
class ImageConfig:
    path: str = field(help="picture file: PNG, JPEG, BMP, TIFF or WebP, 16 to 8192 px a side, at most 256 MiB")
    texel_size: float = field(0.0025, "metres per pixel of the picture (10 µm to 10 cm, the texture contract's range, "
                              "also after a downscale to max_size)", ge=MIN_TEXEL_M, le=MAX_TEXEL_M)
    grayscale: bool = field(False, "load as grayscale instead of RGB")
    tile: str = field(
        "repeat",
        "how the picture repeats: 'repeat' as is (seams show if the picture is not tileable) "
        "or 'mirror' (2×2 mirrored copies: seamless)",
        choices=("repeat", "mirror"),
    )
    max_size: int = field(
        4096, "pictures with a longer side are downscaled to it (texel_size grows to keep the metric size)", ge=16, le=8192
    )

    def scenario_checks(self) -> list[tuple[tuple, str]]:
        """The picture exists, is a regular file and a well-formed picture of a sane size
        (its header is parsed and a PNG's pixel data inflated a few MiB at a time to check
        its length; no image is decoded)."""
        from .image import BadPicture, check_picture, picture_path

        try:
            _fmt, w, h = check_picture(picture_path(self.path))
        except BadPicture as exc:
            return [(("path",), str(exc))]
        if max(w, h) > self.max_size:  # downscaled: each pixel then covers more ground
            texel = self.texel_size * w / max(1, round(w * self.max_size / max(w, h)))
            if texel > MAX_TEXEL_M:
                return [(("max_size",), f"downscaling the {w}×{h} px picture to {self.max_size} px makes a pixel {texel:.3g} m, "
                                        f"more than {MAX_TEXEL_M:g} m: raise max_size or lower texel_size")]
        return []


#: the built-in families a patch terrain mixes
PATCH_FAMILIES = ("rug", "grids", "color_dots", "grass")
#: default Coulomb friction of a robot's foot on each family (docs/textures.md, "Patch terrains":
#: chosen to span slippery to grippy; a modelling choice, not a measurement of these textures)
FAMILY_FRICTION = {"rug": 0.9, "grass": 0.45, "grids": 0.25, "color_dots": 0.12}


@attrs.frozen
class PatchesConfig(ProceduralConfig):
    """A ground of patches, each rendering one texture family and made of that family's material."""

    families: tuple[str, ...] = field(PATCH_FAMILIES, "texture families of the patches (each a built-in procedural texture)")
    frictions: tuple[float, ...] | None = field(
        None, "foot friction on each family, in families order (None: the defaults rug 0.9, grass 0.45, grids 0.25, "
        "color_dots 0.12)", gt=0, le=5)
    layout: str = field("voronoi", "patch shapes: voronoi regions, a checker of square cells, or strips across x",
                        choices=("voronoi", "checker", "strips"))
    patch_size: tuple[float, float] = field((0.3, 1.5), "range of a patch's side (voronoi: of the mean region's), m", gt=0)

    def __attrs_post_init__(self):
        problems = []
        unknown = [f for f in self.families if f not in PATCH_FAMILIES]
        if unknown or not self.families:
            problems.append(("families", f"must name built-in procedural textures ({', '.join(PATCH_FAMILIES)}), got "
                                         f"{list(self.families)}"))
        if len(self.families) > 255:
            problems.append(("families", f"at most 255 families, got {len(self.families)}"))
        if self.frictions is not None and len(self.frictions) != len(self.families):
            problems.append(("frictions", f"must have one value per family ({len(self.families)}), got {len(self.frictions)}"))
        lo, hi = self.patch_size
        if lo > hi:
            problems.append(("patch_size", f"must be (low, high) with low <= high, got {self.patch_size}"))
        if hi > self.size * self.texel_size:
            problems.append(("patch_size", f"must fit the tile ({self.size * self.texel_size:g} m), got {self.patch_size}"))
        check_cross_fields(problems)
