"""Contract suite for :class:`egoframe.interfaces.Texture` plugins.

Use it from pytest on your own texture::

    from egoframe.testing.texture import check_texture

    def test_my_texture():
        check_texture(lambda: MyTexture(MyConfig(size=256)))

``factory`` is a zero-argument callable returning a new texture instance (keep it small, e.g.
256 texels, so the suite is fast). Every failure is an ``AssertionError`` saying what broke.
"""

from __future__ import annotations

import pickle
from collections.abc import Callable, Sequence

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


def _check_image(img: TextureImage, where: str) -> None:
    assert isinstance(img, TextureImage), f"{where}: generate() must return a TextureImage, got {type(img).__name__}"
    p = img.pixels
    assert isinstance(p, np.ndarray), f"{where}: pixels must be a numpy array, got {type(p).__name__}"
    assert p.dtype == np.uint8, f"{where}: pixels must be uint8, got {p.dtype}"
    assert p.ndim == 2 or (p.ndim == 3 and p.shape[2] == 3), f"{where}: pixels must be (H, W) or (H, W, 3), got {p.shape}"
    assert p.shape[0] >= 2 and p.shape[1] >= 2, f"{where}: pixels too small: {p.shape}"
    ts = img.texel_size
    assert isinstance(ts, float | int) and np.isfinite(ts) and ts > 0, f"{where}: texel_size must be a positive number of metres, got {ts!r}"
    g = img.gray()
    assert g.dtype == np.uint8 and g.shape == p.shape[:2], f"{where}: gray() must give uint8 {p.shape[:2]}"


def check_texture(
    factory: Callable[[], Texture],
    *,
    seeds: Sequence[int] = (0, 1),
    tileable: bool = True,
    seeds_differ: bool = True,
    clear_cache: Callable[[], None] | None = None,
) -> None:
    """Run the Texture contract on a texture built by ``factory``.

    Checks: uint8 (H, W) or (H, W, 3) pixels, a positive ``texel_size``; the same seed gives
    the same pixels (on a fresh instance, after ``clear_cache()`` when given, so a cache
    cannot hide non-determinism); different seeds give different pixels (``seeds_differ``);
    the tile is seamless (``tileable``: the seam is as continuous as the interior, see
    :func:`seam_statistic`); the texture is not constant; the instance pickles and the
    unpickled copy gives the same pixels; an attrs ``config`` attribute survives
    ``unstructure``/``structure``.
    """
    from ..config import structure, unstructure

    tex = factory()
    assert isinstance(tex, Texture), f"factory must return a Texture, got {type(tex).__name__}"
    images = {}
    for s in seeds:
        img = tex.generate(s)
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
