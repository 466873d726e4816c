"""Registers the built-in textures (kind ``texture``). Imports nothing heavy."""

from __future__ import annotations

import egoframe

_PKG = "egoframe_textures"

_TEXTURES = {
    "rug": ("rug:RugTexture", "RugConfig", "carpet-like: high-frequency fibre noise with random small multi-colour flecks"),
    "grids": ("grids:GridsTexture", "GridsConfig", "regular straight lines forming a checkerboard-like structure"),
    "color_dots": ("color_dots:ColorDotsTexture", "ColorDotsConfig", "scattered saturated circular colour dots on white"),
    "grass": ("grass:GrassTexture", "GrassConfig", "natural grassy surface: green/dry fractal noise plus curved blade strokes"),
    "patches": ("patches:PatchesTexture", "PatchesConfig", "patches (voronoi, checker or strips) of the four families, each made of its material: the look carries the foot friction"),
    "image": ("image:ImageTexture", "ImageConfig", "a user's picture file with a given metric scale"),
}


@egoframe.hookimpl
def egoframe_register(registrar):
    for name, (factory, config, description) in _TEXTURES.items():
        registrar.add("texture", name, f"{_PKG}.{factory}", config=f"{_PKG}.config:{config}", description=description)
