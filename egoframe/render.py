"""``egoframe render``: what the robot's camera sees while it walks, per texture.

For each texture of the scenario: one seeded episode of the gait (the gait plugin's initial
parameters, or those of a ``gait.json`` from a run) with the scenario's randomizers, written
as ``<texture>_view.mp4`` (every frame, at the camera's rate) and ``<texture>_strip.png``
(one frame per control step, in a row of up to 16). Files are written atomically.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from .errors import ArtifactError, ConfigError
from .registry import default_registry
from .rollout import run_episode
from .scenario_schema import Scenario
from .seeding import derive_seed
from .world import WorldSpec


def write_video(frames: np.ndarray, path: Path, fps: float) -> Path:
    """Write (T, H, W) uint8 frames to an mp4 (GIF when ffmpeg is unavailable), atomically.
    Returns the path written (its suffix tells which format)."""
    import imageio.v2 as imageio

    frames = np.asarray(frames, np.uint8)
    up = np.repeat(np.repeat(frames, 2, axis=1), 2, axis=2)  # 2x for viewing
    try:
        tmp = path.with_name(path.stem + f".tmp-{os.getpid()}.mp4")
        with imageio.get_writer(tmp, fps=fps, codec="libx264", quality=7, macro_block_size=1) as w:
            for f in up:
                w.append_data(f)
        final = path.with_suffix(".mp4")
    except Exception:  # noqa: BLE001 - no ffmpeg: fall back to GIF
        tmp = path.with_name(path.stem + f".tmp-{os.getpid()}.gif")
        imageio.mimsave(tmp, list(up), duration=1.0 / fps)
        final = path.with_suffix(".gif")
    os.replace(tmp, final)
    return final


def write_strip(frames: np.ndarray, path: Path, per_row: int = 16) -> Path:
    import cv2

    frames = np.asarray(frames, np.uint8)
    n = len(frames)
    rows = (n + per_row - 1) // per_row
    h, w = frames.shape[1:3]
    canvas = np.full((rows * (h + 2), min(n, per_row) * (w + 2)), 255, np.uint8)
    for i, f in enumerate(frames):
        r, c = divmod(i, per_row)
        canvas[r * (h + 2) : r * (h + 2) + h, c * (w + 2) : c * (w + 2) + w] = f
    tmp = path.with_name(path.stem + f".tmp-{os.getpid()}.png")
    cv2.imwrite(str(tmp), canvas)
    os.replace(tmp, path)
    return path


def _gait(scenario: Scenario, registry, gait_file: Path | None):
    gait = registry.build("gait", scenario.gait.plugin, scenario.gait.config)
    if gait_file is not None:
        try:
            data = json.loads(Path(gait_file).read_text())
            gait.with_params(np.asarray(data["params"], np.float64))
        except FileNotFoundError:
            raise ConfigError(f"--gait {gait_file}: file not found") from None
        except (ValueError, KeyError, TypeError) as exc:
            raise ArtifactError(f"--gait {gait_file}: not a gait.json written by a run ({exc})") from None
    return gait


def render_scenario(scenario: Scenario, *, steps: int, out: Path, gait_file: Path | None = None) -> list[Path]:
    registry = default_registry()
    out.mkdir(parents=True, exist_ok=True)
    gait = _gait(scenario, registry, gait_file)
    world = WorldSpec.from_scenario(scenario, registry).build()
    fps = world.sim.frames_per_step / world.sim.control_dt
    written = []
    try:
        for label in world.textures:
            seed = derive_seed(scenario.seed, "render", label)
            world.use_texture(label, 0)
            obs, _, rec = run_episode(world.sim, world.schedule, lambda t, o: gait.action(t), seed=seed, max_steps=steps, texture_name=label)
            frames = np.concatenate([o.frames for o in obs])
            written.append(write_video(frames, out / f"{label}_view", fps))
            written.append(write_strip(np.stack([o.frames[-1] for o in obs]), out / f"{label}_strip.png"))
    finally:
        world.close()
    return written
