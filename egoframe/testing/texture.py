"""Contract suite for :class:`egoframe.interfaces.Texture` plugins.

Use it from pytest on your own texture::

    from egoframe.testing.texture import check_texture

    def test_my_texture():
        check_texture(lambda: MyTexture(MyConfig(size=256)))

``factory`` is a zero-argument callable returning a new texture instance (keep it small, e.g.
256 texels, so the suite is fast). Every failure is an ``AssertionError`` saying what broke.
What :func:`check_texture` tests is listed in its docstring.
"""

from __future__ import annotations

import numbers
import pickle
import random
import warnings
from collections.abc import Callable, Sequence
from typing import Any

import attrs
import numpy as np

from ..interfaces import Texture, TextureImage


def seam_statistic(pixels: np.ndarray) -> dict[str, float]:
    """How continuous a tile is across its own border, compared with its interior.

    For each axis: the mean absolute difference between the last and first row (column), and
    the distribution of the same statistic for every pair of adjacent interior rows (columns).
    Returns ``{"seam_x", "seam_y", "interior_x_max", "interior_y_max", "interior_x_median", ...}``.
    A seamless tile has seam values inside the interior range.
    """
    p = np.asarray(pixels, dtype=np.float32)
    if p.ndim == 2:
        p = p[..., None]
    out = {}
    for axis, name in ((1, "x"), (0, "y")):
        q = np.moveaxis(p, axis, 0)  # (N, M, C): slices along the axis
        interior = np.abs(np.diff(q, axis=0)).mean(axis=(1, 2))
        seam = float(np.abs(q[-1] - q[0]).mean())
        out[f"seam_{name}"] = seam
        out[f"interior_{name}_max"] = float(interior.max())
        out[f"interior_{name}_p99"] = float(np.quantile(interior, 0.99))
        out[f"interior_{name}_median"] = float(np.median(interior))
    return out


def assert_tileable(pixels: np.ndarray, *, slack: float = 1.25, floor: float = 1.0) -> None:
    """Fail when the seam of a tile is less continuous than its worst interior neighbour pair
    (times ``slack``, plus ``floor`` grey levels for flat images)."""
    s = seam_statistic(pixels)
    for name in ("x", "y"):
        limit = slack * s[f"interior_{name}_max"] + floor
        assert s[f"seam_{name}"] <= limit, (
            f"texture is not seamless along {name}: mean |difference| across the tile border is "
            f"{s[f'seam_{name}']:.2f} grey levels, interior neighbours at most {s[f'interior_{name}_max']:.2f} "
            f"(median {s[f'interior_{name}_median']:.2f}); draw primitives with wrap-around or use periodic noise"
        )


#: plausible metres per texel of a ground texture (10 µm … 10 cm): a texel size 1000× off
#: (millimetres given as metres, or the other way) falls outside
TEXEL_RANGE = (1e-5, 0.1)
#: a default tile smaller than this (m) repeats visibly in the camera's view
MIN_TILE_M = 0.5


def _np_state_equal(a, b) -> bool:
    return a[0] == b[0] and np.array_equal(a[1], b[1]) and tuple(a[2:]) == tuple(b[2:])


def generate_checked(tex: Texture, seed: int) -> TextureImage:
    """``tex.generate(seed)``, failing when it touched the global generators (``numpy.random``'s
    legacy global state or the ``random`` module): seeding or drawing from them changes every
    other user's random numbers and makes results depend on call order."""
    np_before, py_before = np.random.get_state(), random.getstate()
    img = tex.generate(seed)
    np_after, py_after = np.random.get_state(), random.getstate()
    used = [name for name, same in (("numpy.random (the global RandomState)", _np_state_equal(np_before, np_after)),
                                    ("random (the standard library's)", py_before == py_after)) if not same]
    if used:
        np.random.set_state(np_before)
        random.setstate(py_before)
        raise AssertionError(
            f"generate({seed}) seeded or drew from the global random generator {' and '.join(used)}: draw every random "
            f"number from a generator made from the seed argument (np.random.default_rng(seed))"
        )
    return img


#: the smallest tile side (texels) a texture may give: a 1-texel tile is one flat colour
MIN_SIDE = 2


def texture_image_problem(img: Any, *, gray: bool = True) -> str | None:
    """What is wrong with ``img`` as the result of ``Texture.generate`` (None: nothing).

    The rules every consumer relies on, shared by :func:`check_texture` and by the world that
    generates textures for an episode (:meth:`egoframe.world.World.texture_image`, which raises a
    :class:`~egoframe.errors.PluginError` naming the texture): a :class:`TextureImage` whose
    ``pixels`` are a uint8 numpy array (H, W) or (H, W, 3) with H, W >= :data:`MIN_SIDE`, whose
    ``texel_size`` is a finite number of metres per texel inside :data:`TEXEL_RANGE`, and whose
    ``gray()`` is uint8 (H, W) (``gray=False`` skips this last rule, a pass over every texel: the
    world checks each image it generates and leaves it to the contract)."""
    if not isinstance(img, TextureImage):
        return f"generate() must return a TextureImage, got {type(img).__name__}"
    p = img.pixels
    if not isinstance(p, np.ndarray):
        return f"pixels must be a numpy array, got {type(p).__name__}"
    if p.dtype != np.uint8:
        return f"pixels must be uint8 (0 … 255 grey levels), got {p.dtype}"
    if not (p.ndim == 2 or (p.ndim == 3 and p.shape[2] == 3)):
        return f"pixels must be (H, W) grayscale or (H, W, 3) RGB, got {p.shape}"
    if p.shape[0] < MIN_SIDE or p.shape[1] < MIN_SIDE:
        return f"pixels too small: {p.shape} (at least {MIN_SIDE}×{MIN_SIDE} texels)"
    ts = img.texel_size
    if isinstance(ts, bool) or not isinstance(ts, numbers.Real) or not np.isfinite(ts) or ts <= 0:
        return f"texel_size must be a positive number of metres, got {ts!r}"
    lo, hi = TEXEL_RANGE
    if not lo <= ts <= hi:
        return (f"texel_size {ts!r} m per texel is outside the plausible range [{lo:g}, {hi:g}] m for a ground texture "
                f"(the tile would be {p.shape[1] * ts:.3g} m across): texel_size is in metres — was it given in millimetres, "
                "or micrometres?")
    if not gray:
        return None
    g = img.gray()
    if not isinstance(g, np.ndarray) or g.dtype != np.uint8 or g.shape != p.shape[:2]:
        return f"gray() must give uint8 {p.shape[:2]}, got {getattr(g, 'dtype', type(g).__name__)} {np.shape(g)}"
    return None


def _check_image(img: TextureImage, where: str) -> None:
    problem = texture_image_problem(img)
    assert problem is None, f"{where}: {problem}"


def check_texture(
    factory: Callable[[], Texture],
    *,
    seeds: Sequence[int] = (0, 1),
    tileable: bool = True,
    seeds_differ: bool = True,
    clear_cache: Callable[[], None] | None = None,
    other_size: int | None = None,
) -> None:
    """Run the Texture contract on a texture built by ``factory``.

    Checks, and why:

    * **pixels and scale** (:func:`texture_image_problem`, which the world also applies to every
      texture it generates): uint8 (H, W) or (H, W, 3) pixels of at least :data:`MIN_SIDE` texels
      a side, not constant; ``texel_size`` a positive number of metres inside
      :data:`TEXEL_RANGE` (a scale 1000× off — millimetres given as metres — makes the robot's
      camera see a blur or a single texel);
    * **determinism**: the same seed gives the same pixels on a fresh instance (after
      ``clear_cache()`` when given, so a cache cannot hide non-determinism); different seeds
      give different pixels (``seeds_differ``);
    * **no global random state**: ``generate`` neither seeds nor draws from ``numpy.random``'s
      global generator or the ``random`` module (:func:`generate_checked`: their states are
      compared before and after every call) — a texture that seeds them is deterministic
      itself but changes every other component's random numbers;
    * **seamless tiling** (``tileable``): the seam is as continuous as the interior (see
      :func:`seam_statistic`) — and *at a second size* too: a texture whose config has a
      ``size`` field is rebuilt with ``size = other_size`` (default ``3·size/2 + 1``, an odd
      size no period of a fixed number of texels divides) and must tile there as well, so a
      pattern that only happens to wrap at the test size is caught;
    * **tile size**: a warning when the config's *default* tile (``size × texel_size`` of its
      field defaults) is under :data:`MIN_TILE_M` across: the ground would repeat visibly in
      every camera frame;
    * **pickling**: the instance pickles and the copy gives the same pixels; an attrs
      ``config`` attribute survives ``unstructure``/``structure``.
    """
    from ..config import structure, unstructure

    tex = factory()
    assert isinstance(tex, Texture), f"factory must return a Texture, got {type(tex).__name__}"
    images = {}
    for s in seeds:
        img = generate_checked(tex, s)
        _check_image(img, f"generate({s})")
        images[s] = np.array(img.pixels, copy=True)
        assert int(img.pixels.max()) > int(img.pixels.min()), f"generate({s}) gave a constant image"
        if tileable:
            assert_tileable(img.pixels)
    s0 = seeds[0]
    if clear_cache is not None:
        clear_cache()
    again = factory().generate(s0)
    assert again.pixels.shape == images[s0].shape and np.array_equal(again.pixels, images[s0]), (
        f"generate({s0}) is not deterministic: a second instance gave different pixels"
    )
    assert float(again.texel_size) == float(tex.generate(s0).texel_size), "texel_size differs between calls"
    if seeds_differ and len(seeds) > 1:
        for s in seeds[1:]:
            a, b = images[s0], images[s]
            assert a.shape != b.shape or not np.array_equal(a, b), f"seeds {s0} and {s} gave identical pixels"
    # pickling (executors ship textures to worker processes)
    try:
        copy = pickle.loads(pickle.dumps(tex))
    except Exception as exc:  # noqa: BLE001
        raise AssertionError(f"texture does not pickle: {type(exc).__name__}: {exc}") from exc
    if clear_cache is not None:
        clear_cache()
    assert np.array_equal(copy.generate(s0).pixels, images[s0]), "an unpickled copy gives different pixels"
    cfg = getattr(tex, "config", None)
    if cfg is not None and attrs.has(type(cfg)):
        data = unstructure(cfg)
        back, problems = structure(data, type(cfg))
        assert not problems, f"config does not round-trip through unstructure/structure: {problems}"
        assert back == cfg, f"config round-trip changed it: {cfg!r} -> {back!r}"
        _check_default_tile(type(cfg))
        if tileable:
            _check_other_size(tex, cfg, images[s0].shape, other_size)


def _check_default_tile(cls: type) -> None:
    fields = attrs.fields_dict(cls)
    size, texel = fields.get("size"), fields.get("texel_size")
    if size is None or texel is None or not isinstance(size.default, int) or not isinstance(texel.default, float | int):
        return
    side = size.default * float(texel.default)
    if side < MIN_TILE_M:
        warnings.warn(
            f"{cls.__name__}: the default tile is only {side:.3g} m across ({size.default} texels × {texel.default} m): the "
            f"ground repeats every {side:.3g} m, visible in every camera frame (a model can learn the repetition); "
            f"use a larger default size or texel_size",
            stacklevel=3,
        )


def _check_other_size(tex: Texture, cfg: Any, shape: tuple, other_size: int | None) -> None:
    """Tiling at a second ``size`` (see :func:`check_texture`)."""
    if "size" not in attrs.fields_dict(type(cfg)) or not isinstance(cfg.size, int):
        return
    candidates = [other_size] if other_size is not None else [cfg.size * 3 // 2 + 1, cfg.size * 2, max(cfg.size // 2 + 1, 2)]
    for size in candidates:
        try:
            other = type(tex)(attrs.evolve(cfg, size=size))
        except Exception:  # noqa: BLE001 - outside the config's range (or no such constructor): try the next
            continue
        img = generate_checked(other, 0)
        _check_image(img, f"generate(0) at size {size}")
        try:
            assert_tileable(img.pixels)
        except AssertionError as exc:
            raise AssertionError(
                f"the texture tiles at its test size ({shape[1]}×{shape[0]}) but not at size {size}: {exc} — does its pattern "
                "wrap only when the size is a multiple of its period?"
            ) from None
        return
