"""Built-in textures through the Texture contract suite, plus their specific promises."""

from __future__ import annotations

import os

import cv2
import numpy as np
import pytest

from egoframe.errors import ConfigError
from egoframe.registry import default_registry
from egoframe.testing.texture import assert_tileable, check_texture, seam_statistic

PROCEDURAL = ("rug", "grids", "color_dots", "grass")
SMALL = {"size": 256}


@pytest.fixture(scope="module")
def registry():
    return default_registry()


def _clear():
    from egoframe_textures.base import clear_memory_cache

    clear_memory_cache()


def test_all_textures_registered(registry):
    assert set(PROCEDURAL) | {"image"} <= set(registry.names("texture"))


@pytest.mark.parametrize("name", PROCEDURAL)
def test_contract(registry, name):
    check_texture(lambda: registry.build("texture", name, SMALL), seeds=(0, 1, 2), clear_cache=_clear)


@pytest.mark.parametrize("name", PROCEDURAL)
def test_default_scale_and_shape(registry, name):
    tex = registry.build("texture", name, {"size": 128, "texel_size": 0.01})
    img = tex.generate(3)
    assert img.pixels.shape[:2] == (128, 128)
    assert img.texel_size == 0.01 and img.size_m == pytest.approx((1.28, 1.28))
    assert not img.pixels.flags.writeable  # cached tiles are shared, so read-only


def test_looks_like_its_description(registry):
    """Each texture has the property the supplement's §1 describes (cheap image statistics)."""
    cfg = {"size": 512}
    dots = registry.build("texture", "color_dots", cfg).generate(0).pixels
    white = np.all(dots == 255, axis=-1).mean()
    assert 0.5 < white < 0.98  # coloured dots scattered on a mostly white background
    sat = dots.max(-1).astype(int) - dots.min(-1)
    assert (sat[~np.all(dots == 255, axis=-1)] > 60).mean() > 0.8  # the dots are saturated colours

    grass = registry.build("texture", "grass", cfg).generate(0).pixels.astype(float)
    assert grass[..., 1].mean() > grass[..., 0].mean() > grass[..., 2].mean()  # green above red above blue

    grids = registry.build("texture", "grids", cfg)
    g = grids.generate(0).gray().astype(float)
    period = 512 / grids.cells()  # a regular pattern: shifting by two cells lands on itself
    shift = int(round(2 * period))
    same = np.abs(g - np.roll(g, shift, axis=1)).mean()
    half = np.abs(g - np.roll(g, int(round(period)), axis=1)).mean()  # one cell: checker tones swap
    assert same < 0.35 * half

    rug = registry.build("texture", "rug", cfg).generate(0).gray().astype(float)
    hf = np.abs(np.diff(rug, axis=1)).mean()
    assert hf > np.abs(np.diff(grids.generate(0).gray().astype(float), axis=1)).mean()  # fine carpet detail


def test_disk_cache(registry, tmp_path, monkeypatch):
    cfg = {"size": 128, "cache_dir": str(tmp_path)}
    tex = registry.build("texture", "rug", cfg)
    first = np.array(tex.generate(5).pixels)
    files = list(tmp_path.glob("*.npy"))
    assert len(files) == 1 and not list(tmp_path.glob(".tmp-*"))
    _clear()
    monkeypatch.setattr(type(tex), "render", lambda self, rng: (_ for _ in ()).throw(RuntimeError("regenerated")))
    assert np.array_equal(registry.build("texture", "rug", cfg).generate(5).pixels, first)  # read from disk
    # another cache folder gives the same key: cache_dir is not part of it
    assert tex.cache_key(5) == registry.build("texture", "rug", {"size": 128}).cache_key(5)
    assert tex.cache_key(5) != tex.cache_key(6)
    monkeypatch.undo()
    files[0].write_bytes(b"garbage")  # a corrupt entry is regenerated
    _clear()
    assert np.array_equal(registry.build("texture", "rug", cfg).generate(5).pixels, first)


def test_bad_config_is_a_config_error(registry):
    with pytest.raises(ConfigError, match="size"):
        registry.build("texture", "grass", {"size": 8})
    with pytest.raises(ConfigError, match="did you mean 'density'"):
        registry.build("texture", "color_dots", {"densty": 3})


class _NotTileable:
    """A smooth, non-periodic image: the seam check must catch it."""

    @staticmethod
    def pixels(seed):
        rng = np.random.default_rng(seed)
        noise = cv2.GaussianBlur(rng.normal(0, 1, (256, 256)).astype(np.float32), (0, 0), 6)
        return np.clip(128 + noise / noise.std() * 50, 0, 255).astype(np.uint8)


def test_seam_check_can_fail():
    bad = _NotTileable.pixels(0)
    with pytest.raises(AssertionError, match="not seamless"):
        assert_tileable(bad)
    s = seam_statistic(bad)
    assert s["seam_x"] > s["interior_x_max"]
    from egoframe.interfaces import Texture, TextureImage

    class Bad(Texture):
        def generate(self, seed):
            return TextureImage(_NotTileable.pixels(seed), 0.01)

    with pytest.raises(AssertionError, match="not seamless"):
        check_texture(Bad)

    class Constant(Texture):
        def generate(self, seed):
            return TextureImage(np.zeros((8, 8), np.uint8), 0.01)

    with pytest.raises(AssertionError, match="constant"):
        check_texture(Constant)


# ---------------------------------------------------------------- image
def _write_png(path, rgb=True):
    rng = np.random.default_rng(0)
    img = cv2.GaussianBlur(rng.integers(0, 256, (40, 60, 3), dtype=np.uint8), (0, 0), 3)
    cv2.imwrite(str(path), img if rgb else img[..., 0])
    return img


def test_image_contract(registry, tmp_path):
    path = tmp_path / "floor.png"
    bgr = _write_png(path)
    cfg = {"path": str(path), "texel_size": 0.004, "tile": "mirror"}
    check_texture(lambda: registry.build("texture", "image", cfg), seeds_differ=False, clear_cache=_clear)
    img = registry.build("texture", "image", cfg).generate(0)
    assert img.pixels.shape == (80, 120, 3) and img.texel_size == 0.004
    assert np.array_equal(img.pixels[:40, :60], bgr[..., ::-1])  # loaded as RGB
    plain = registry.build("texture", "image", {"path": str(path)}).generate(0)
    assert plain.pixels.shape == (40, 60, 3)
    gray = registry.build("texture", "image", {"path": str(path), "grayscale": True}).generate(0)
    assert gray.pixels.shape == (40, 60)
    small = registry.build("texture", "image", {"path": str(path), "max_size": 30, "texel_size": 0.01}).generate(0)
    assert small.pixels.shape[1] == 30 and small.size_m[0] == pytest.approx(0.6)  # metric size kept


def test_image_errors_name_the_path(registry, tmp_path):
    missing = tmp_path / "nope.png"
    with pytest.raises(ConfigError, match="file not found.*nope.png"):
        registry.build("texture", "image", {"path": str(missing)})
    with pytest.raises(ConfigError, match="is a folder"):
        registry.build("texture", "image", {"path": str(tmp_path)})
    text = tmp_path / "notes.png"
    text.write_text("this is not a picture")
    with pytest.raises(ConfigError, match="not an image.*notes.png|notes.png.*not an image"):
        registry.build("texture", "image", {"path": str(text)}).generate(0)
    empty = tmp_path / "empty.jpg"
    empty.write_bytes(b"")
    with pytest.raises(ConfigError, match="empty.jpg"):
        registry.build("texture", "image", {"path": str(empty)}).generate(0)
    with pytest.raises(ConfigError, match="path"):
        registry.build("texture", "image", {})  # path is required


@pytest.mark.skipif(os.geteuid() == 0, reason="root can read any file")
def test_image_unreadable(registry, tmp_path):
    path = tmp_path / "locked.png"
    _write_png(path)
    path.chmod(0)
    try:
        with pytest.raises(ConfigError, match="cannot read.*locked.png"):
            registry.build("texture", "image", {"path": str(path)})
    finally:
        path.chmod(0o644)


def test_image_repeat_of_a_non_tileable_picture_is_caught(registry, tmp_path):
    path = tmp_path / "photo.png"
    cv2.imwrite(str(path), _NotTileable.pixels(1))
    img = registry.build("texture", "image", {"path": str(path)}).generate(0)
    with pytest.raises(AssertionError, match="not seamless"):
        assert_tileable(img.pixels)
    mirrored = registry.build("texture", "image", {"path": str(path), "tile": "mirror"}).generate(0)
    assert_tileable(mirrored.pixels)


def test_an_image_downscaled_past_the_texel_range_is_refused_at_validation(tmp_path):
    import cv2

    from egoframe_textures.config import MAX_TEXEL_M, ImageConfig

    path = tmp_path / "big.png"
    cv2.imwrite(str(path), np.full((400, 400, 3), 128, np.uint8))
    assert ImageConfig(path=str(path), texel_size=0.001, max_size=16).scenario_checks() == []  # 0.025 m a pixel
    (key, msg), = ImageConfig(path=str(path), texel_size=0.01, max_size=16).scenario_checks()
    assert key == ("max_size",) and "0.25 m" in msg and f"more than {MAX_TEXEL_M:g} m" in msg
