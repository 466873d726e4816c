"""The one video writer (egoframe.render.write_video): the bytes the episode video and the control
stage's frames-only video got from their own writers (kept here as references), atomic, GIF without ffmpeg."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

imageio = pytest.importorskip("imageio.v2")
pytest.importorskip("imageio_ffmpeg")

from egoframe.render import write_video  # noqa: E402


def ref_write_rgb(video, stem: Path, fps):  # egoframe.render._write_rgb (the episode video's writer)
    tmp = stem.with_name(stem.name + f".tmp-{os.getpid()}.mp4")
    with imageio.get_writer(tmp, fps=fps, codec="libx264", quality=7, macro_block_size=16, pixelformat="yuv420p") as w:
        for f in video:
            w.append_data(f)
    final = stem.with_name(stem.name + ".mp4")
    os.replace(tmp, final)
    return final


def ref_stage_video(out: Path, stem: str, seq, fps):  # egoframe.stages.control.write_video without an episode
    with imageio.get_writer(out / f"{stem}.mp4", fps=fps, codec="libx264", macro_block_size=16, quality=7) as w:
        for f in seq:
            w.append_data(np.stack([f] * 3, axis=-1))
    return out / f"{stem}.mp4"


def frames(shape, seed=0):
    return np.random.default_rng(seed).integers(0, 255, size=shape, dtype=np.uint8)


def test_rgb_and_grey_videos_have_the_bytes_of_the_writers_they_replace(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    rgb = frames((6, 32, 48, 3))
    got = write_video(rgb, tmp_path / "a" / "v", 4)
    assert got == tmp_path / "a" / "v.mp4" and got.read_bytes() == ref_write_rgb(rgb, tmp_path / "b" / "v", 4).read_bytes()
    grey = frames((5, 16, 32), 1)
    got = write_video(grey, tmp_path / "a" / "g", 8)
    assert got.read_bytes() == ref_stage_video(tmp_path / "b", "g", grey, 8).read_bytes()
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == ["g.mp4", "v.mp4"]  # no temporary left behind
    assert write_video(grey, tmp_path / "a" / "s.mp4", 8) == tmp_path / "a" / "s.mp4"  # a given suffix is not doubled


def test_without_ffmpeg_a_gif_is_written(tmp_path, monkeypatch):
    def no_ffmpeg(*a, **k):
        raise RuntimeError("no ffmpeg")

    monkeypatch.setattr(imageio, "get_writer", no_ffmpeg)
    got = write_video(frames((3, 8, 8)), tmp_path / "v", 4)
    assert got == tmp_path / "v.gif" and got.stat().st_size > 0
    assert [p.name for p in tmp_path.iterdir()] == ["v.gif"]
