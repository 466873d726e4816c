"""``egoframe render``: what the robot's camera sees while it walks, and the robot seen from outside.

For each texture of the scenario: one seeded episode of the gait (the gait plugin's initial
parameters, or those of a ``gait.json`` from a run) with the scenario's randomizers, written
as ``<texture>_view.mp4`` (every frame, at the camera's rate: the 128² egocentric view, doubled,
beside a third-person view of the robot) and ``<texture>_strip.png`` (one frame per control
step, in a row of up to 16). Files are written atomically.

The third-person view (:func:`third_person_view`, also used by the control stage's episode
video) is a small OpenCV perspective drawing, no display needed: a camera that follows the
torso from behind and above (its offset fixed in the start heading frame, so turns show), a
ground grid, the torso box from the true pose, the legs from the simulator's link points when
it offers them (the dart simulator's ``record_links``: ``Observation.info["links"]``), the
executed torso path on the ground and, dashed, the path the controller believed it walked
(its own estimate, integrated from the self-model's predictions).
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from . import planar
from .errors import ConfigError
from .registry import default_registry
from .rollout import run_episode
from .scenario_schema import Scenario
from .seeding import derive_seed
from .world import WorldSpec


def write_video(video: np.ndarray, path: Path, fps: float) -> Path:
    """The one video writer: (T, H, W, 3) RGB or (T, H, W) grey uint8 frames → ``<path>.mp4`` (H.264,
    yuv420p, via imageio-ffmpeg), or ``<path>.gif`` when ffmpeg is unavailable, written atomically
    (a ``.mp4``/``.gif`` suffix of ``path`` is replaced). Returns the path written (its suffix tells
    which format)."""
    import imageio.v2 as imageio

    video = np.asarray(video, np.uint8)
    if video.ndim == 3:  # grey
        video = np.repeat(video[..., None], 3, axis=-1)
    path = Path(path)
    stem = path.with_suffix("") if path.suffix.lower() in (".mp4", ".gif") else path
    tmp = stem.with_name(stem.name + f".tmp-{os.getpid()}.mp4")
    try:
        with imageio.get_writer(tmp, fps=fps, codec="libx264", quality=7, macro_block_size=16, pixelformat="yuv420p") as w:
            for f in video:
                w.append_data(f)
        final = stem.with_name(stem.name + ".mp4")
    except Exception:  # noqa: BLE001 - no ffmpeg: fall back to GIF
        tmp.unlink(missing_ok=True)
        tmp = stem.with_name(stem.name + f".tmp-{os.getpid()}.gif")
        imageio.mimsave(tmp, list(video), duration=1.0 / fps)
        final = stem.with_name(stem.name + ".gif")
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


# ------------------------------------------------------------------ the robot seen from outside
#: torso box (x width, y length, z height, m) drawn when the simulator does not say (the built-in robot's)
DEFAULT_BODY = (0.22, 0.28, 0.05)
#: side of the third-person view and of the (doubled) egocentric view in videos, px
VIEW = 256
_GROUND, _GRID, _SHADOW, _INK = (236, 236, 232), (205, 205, 200), (190, 190, 186), (40, 40, 40)


def body_size_of(sim) -> tuple[float, float, float]:
    """The torso box of ``sim``'s robot: the built-in robot's ``body_size``, else :data:`DEFAULT_BODY`."""
    cfg = getattr(sim, "config", None)
    size = getattr(getattr(cfg, "robot", None), "body_size", None)
    if size is None or getattr(cfg, "urdf", None):
        return DEFAULT_BODY
    return tuple(float(v) for v in size)


def _box_corners(poses: np.ndarray, size) -> np.ndarray:
    """(T, 8, 3) world corners of the torso box; corner index = 4·[x>0] + 2·[y>0] + [z>0]."""
    from .records import quat_to_matrix

    half = np.asarray(size, np.float64) / 2
    local = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], np.float64) * half
    out = np.empty((len(poses), 8, 3))
    for k, p in enumerate(poses):
        q = p[3:7]
        R = quat_to_matrix(q) if np.isfinite(q).all() and np.linalg.norm(q) > 1e-9 else np.eye(3)
        out[k] = local @ R.T + p[:3]
    return out


#: the box's faces (corner indices, counter-clockwise seen from outside) and their outward normals (body frame)
_FACES = (((0, 1, 3, 2), (-1, 0, 0)), ((4, 6, 7, 5), (1, 0, 0)), ((0, 4, 5, 1), (0, -1, 0)),
          ((2, 3, 7, 6), (0, 1, 0)), ((0, 2, 6, 4), (0, 0, -1)), ((1, 5, 7, 3), (0, 0, 1)))


class _Camera:
    """A pinhole camera behind, beside and above ``target``; offsets in the start heading frame."""

    def __init__(self, heading: float, size: int, *, back=0.85, side=0.4, up=0.6, vfov_deg=50.0):
        self.fwd = np.array([-np.sin(heading), np.cos(heading), 0.0])
        self.right = np.array([np.cos(heading), np.sin(heading), 0.0])
        self.offset = -back * self.fwd + side * self.right + np.array([0.0, 0.0, up])
        self.f = (size / 2) / np.tan(np.radians(vfov_deg) / 2)
        self.c = size / 2

    def aim(self, target: np.ndarray) -> None:
        self.pos = target + self.offset
        z = target - self.pos
        z /= np.linalg.norm(z)
        x = np.cross(z, [0.0, 0.0, 1.0])
        x /= np.linalg.norm(x)
        self.R = np.stack([x, np.cross(z, x), z])  # rows: right, down, forward

    def project(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates (…, 2) and depth (…) of world points (…, 3)."""
        cam = (np.asarray(pts, np.float64) - self.pos) @ self.R.T
        depth = cam[..., 2]
        d = np.where(depth > 1e-3, depth, np.nan)
        uv = np.stack([self.f * cam[..., 0] / d + self.c, self.f * cam[..., 1] / d + self.c], axis=-1)
        return np.clip(uv, -1e4, 1e4), depth


def _px(uv) -> tuple[int, int]:
    return int(round(float(uv[0]))), int(round(float(uv[1])))


def _ok(*uvs) -> bool:
    return all(np.isfinite(u).all() for u in uvs)


def _polyline(img, cam: _Camera, xy: np.ndarray, colour, thickness: int, dashed: bool = False) -> None:
    pts = np.concatenate([xy, np.zeros((len(xy), 1))], axis=1)
    uv, _ = cam.project(pts)
    for i in range(len(uv) - 1):
        if dashed and i % 2:
            continue
        if _ok(uv[i], uv[i + 1]):
            cv2.line(img, _px(uv[i]), _px(uv[i + 1]), colour, thickness, cv2.LINE_AA)


def _grid(img, cam: _Camera, origin: np.ndarray, target: np.ndarray, step: float = 0.25) -> None:
    """Ground lines every ``step`` m, aligned with the start heading, around ``target``."""
    rel = target[:2] - origin[:2]
    u0, v0 = rel @ cam.right[:2], rel @ cam.fwd[:2]
    us = np.arange(np.floor((u0 - 1.6) / step), np.ceil((u0 + 1.6) / step) + 1) * step
    vs = np.arange(np.floor((v0 - 0.6) / step), np.ceil((v0 + 3.0) / step) + 1) * step
    fine = np.linspace(0.0, 1.0, 9)
    lines = [np.stack([np.full_like(fine, u), vs[0] + fine * (vs[-1] - vs[0])], 1) for u in us]
    lines += [np.stack([us[0] + fine * (us[-1] - us[0]), np.full_like(fine, v)], 1) for v in vs]
    for uv_line in lines:
        xy = origin[:2] + uv_line[:, :1] * cam.right[:2] + uv_line[:, 1:] * cam.fwd[:2]
        _polyline(img, cam, xy, _GRID, 1)


def _shade(colour, k: float) -> tuple[int, int, int]:
    return tuple(int(np.clip(c * k, 0, 255)) for c in colour)


def _draw_box(img, cam: _Camera, corners: np.ndarray, colour) -> None:
    uv, _ = cam.project(corners)
    if not _ok(uv):
        return
    centre = corners.mean(axis=0)
    body_x, body_y, body_z = corners[4] - corners[0], corners[2] - corners[0], corners[1] - corners[0]
    axes = [a / max(np.linalg.norm(a), 1e-9) for a in (body_x, body_y, body_z)]
    for idx, normal in _FACES:
        n = sum(c * a for c, a in zip(normal, axes))
        if np.dot(n, cam.pos - corners[list(idx)].mean(axis=0)) <= 0 or np.dot(n, corners[list(idx)].mean(axis=0) - centre) < 0:
            continue
        poly = np.array([_px(uv[i]) for i in idx], np.int32)
        k = 1.0 if normal[2] > 0 else 0.72
        fill = tuple(int(0.55 * c + 0.45 * 255) for c in colour) if normal[1] > 0 else _shade(colour, k)  # the front is pale
        cv2.fillConvexPoly(img, poly, fill, cv2.LINE_AA)
        cv2.polylines(img, [poly], True, _INK, 1, cv2.LINE_AA)


def _label(img, text: str, org: tuple[int, int], scale: float = 0.4) -> None:
    (w, h), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
    x, y = org
    cv2.rectangle(img, (x - 2, y - h - 3), (x + w + 2, y + base), (255, 255, 255), -1)
    cv2.putText(img, text, (x, y), cv2.FONT_HERSHEY_SIMPLEX, scale, _INK, 1, cv2.LINE_AA)


def start_to_world(pose0: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """(x lateral, y forward) in the start heading frame of ``pose0`` → world (x, y) (:func:`egoframe.planar.from_start_frame`)."""
    return planar.from_start_frame(pose0, xy)


def _stack_links(links, n: int) -> tuple[np.ndarray, tuple, tuple] | None:
    """(T, P, 3) link points, edges, feet — or None unless every step has the same layout."""
    if links is None or len(links) < n or any(not isinstance(link, dict) or "points" not in link for link in links[:n]):
        return None
    pts = [np.asarray(link["points"], np.float64) for link in links[:n]]
    if len({p.shape for p in pts}) != 1 or pts[0].ndim != 2 or pts[0].shape[1] != 3:
        return None
    return np.stack(pts), tuple(tuple(e) for e in links[0].get("edges", ())), tuple(links[0].get("feet", ()))


def third_person_view(
    poses: np.ndarray, *, links=None, estimates: np.ndarray | None = None, frames_per_step: int = 1, size: int = VIEW,
    body_size=DEFAULT_BODY, colour: str = "#1f77b4", dt: float | None = None,
) -> np.ndarray:
    """The robot drawn from outside, (T·frames_per_step, size, size, 3) RGB uint8.

    ``poses`` (T, 7): true torso poses (x, y, z, qw, qx, qy, qz), one per control step, the start
    first; ``links``: per step the simulator's ``info["links"]`` (points, edges, feet) or None
    (the torso alone); ``estimates`` (T, 3): the controller's own (x, y, yaw) in the start heading
    frame (NaN: none). Frame f of step k (k ≥ 1) shows the robot between poses k−1 and k
    (linear interpolation), as the egocentric frames of step k are taken during it.
    """
    from .palette import bgr

    poses = np.asarray(poses, np.float64)
    T, F = len(poses), max(int(frames_per_step), 1)
    corners = _box_corners(poses, body_size)
    stacked = _stack_links(links, T)
    est_world = None
    if estimates is not None:
        est = np.asarray(estimates, np.float64)[:T, :2]
        if len(est) and np.isfinite(est).all():
            est_world = start_to_world(poses[0], est)
    cam = _Camera(planar.heading(poses[0]), size)
    body_colour = bgr(colour)
    path_colour = _shade(body_colour, 0.8)
    out = np.empty((T * F, size, size, 3), np.uint8)
    for k in range(T):
        for f in range(F):
            a = (f + 1) / F if k > 0 else 1.0
            k0 = max(k - 1, 0)
            box = (1 - a) * corners[k0] + a * corners[k]
            torso = (1 - a) * poses[k0, :3] + a * poses[k, :3]
            cam.aim(np.array([torso[0], torso[1], 0.1]))
            img = np.empty((size, size, 3), np.uint8)
            img[:] = _GROUND
            _grid(img, cam, poses[0], torso)
            shadow = box[:, :2]
            uv, _ = cam.project(np.concatenate([shadow, np.full((8, 1), 0.001)], axis=1))
            if _ok(uv):
                cv2.fillConvexPoly(img, cv2.convexHull(np.round(uv).astype(np.int32)), _SHADOW, cv2.LINE_AA)
            path = np.concatenate([poses[: k0 + 1, :2], torso[None, :2]]) if k > 0 else poses[:1, :2]
            _polyline(img, cam, path, path_colour, 2)
            if est_world is not None:
                e = np.concatenate([est_world[: k0 + 1], ((1 - a) * est_world[k0] + a * est_world[k])[None]]) if k > 0 else est_world[:1]
                _polyline(img, cam, e, _INK, 1, dashed=True)
            uv0, _ = cam.project(np.array([[poses[0, 0], poses[0, 1], 0.0]]))
            if _ok(uv0[0]):
                cv2.drawMarker(img, _px(uv0[0]), _INK, cv2.MARKER_CROSS, 8, 1, cv2.LINE_AA)
            segments: list[tuple[float, tuple, tuple, bool]] = []
            if stacked is not None:
                pts_all, edges, feet = stacked
                pts = (1 - a) * pts_all[k0] + a * pts_all[k]
                puv, pdepth = cam.project(pts)
                for i, j in edges:
                    if _ok(puv[i], puv[j]):
                        segments.append((float(pdepth[i] + pdepth[j]) / 2, _px(puv[i]), _px(puv[j]), j in feet))
            centre_depth = float(cam.project(box.mean(axis=0)[None])[1][0])
            segments.sort(key=lambda s: -s[0])
            for when in ("behind", "front"):
                for depth, p, q, foot in segments:
                    if (depth > centre_depth) == (when == "behind"):
                        cv2.line(img, p, q, _INK if when == "front" else (90, 90, 90), 3, cv2.LINE_AA)
                        if foot:
                            cv2.circle(img, q, 3, _INK, -1, cv2.LINE_AA)
                if when == "behind":
                    _draw_box(img, cam, box, body_colour)
            if dt:
                t = (k - 1 + a) * dt if k > 0 else 0.0
                _label(img, f"t = {t:4.1f} s", (6, size - 8))
            _label(img, "third person", (6, 14))
            out[k * F + f] = img[:, :, ::-1]
    return out


def episode_video(
    stem: Path, poses: np.ndarray, *, frames: np.ndarray | None = None, links=None, estimates: np.ndarray | None = None,
    fps: float, body_size=DEFAULT_BODY, colour: str = "#1f77b4", dt: float | None = None, legend: str = "",
) -> Path:
    """An episode's video, written atomically as ``<stem>.mp4`` (GIF when ffmpeg is missing):
    the egocentric frames (T, F, H, W), scaled to :data:`VIEW` px high, beside
    :func:`third_person_view`. Returns the path written."""
    poses = np.asarray(poses, np.float64)
    if frames is not None:
        frames = np.asarray(frames, np.uint8)
        if frames.ndim == 3:
            frames = frames[:, None]
        T = min(len(frames), len(poses))
        frames, poses = frames[:T], poses[:T]
        F = frames.shape[1]
    else:
        F = 1
    third = third_person_view(poses, links=links, estimates=estimates, frames_per_step=F, body_size=body_size, colour=colour, dt=dt)
    if frames is not None:
        h, w = frames.shape[2:]
        width = max(16, int(round(w * VIEW / h / 16)) * 16)
        ego = np.stack([cv2.resize(f, (width, VIEW), interpolation=cv2.INTER_NEAREST) for f in frames.reshape((-1, h, w))])
        ego = np.repeat(ego[..., None], 3, axis=-1)
        for img in ego:
            _label(img, "egocentric camera", (6, 14))
        video = np.concatenate([ego, third], axis=2)
    else:
        video = third
    if legend:
        for img in video:
            _label(img, legend, (video.shape[2] - 8 - cv2.getTextSize(legend, cv2.FONT_HERSHEY_SIMPLEX, 0.35, 1)[0][0], VIEW - 8), 0.35)
    return write_video(video, Path(stem), fps)


def _gait(scenario: Scenario, registry, gait_file: Path | None):
    """The scenario's gait, with the parameters of ``gait_file`` (a gait stage's ``gait.json``, or its
    folder) read by the one gait-artifact reader, :func:`egoframe.stage_artifacts.load_gait`."""
    if gait_file is None:
        return scenario.gait.build(registry)
    if not Path(gait_file).exists():
        raise ConfigError(f"--gait {gait_file}: file not found")
    from .stage_artifacts import load_gait

    return load_gait(Path(gait_file), registry, scenario.gait)  # an ArtifactError names the file and what is wrong


def render_scenario(scenario: Scenario, *, steps: int, out: Path, gait_file: Path | None = None) -> list[Path]:
    registry = default_registry()
    out.mkdir(parents=True, exist_ok=True)
    gait = _gait(scenario, registry, gait_file)
    world = WorldSpec.from_scenario(scenario, registry).build()
    fps = world.sim.frames_per_step / world.sim.control_dt
    if hasattr(world.sim, "record_links"):
        world.sim.record_links = True  # the legs of the third-person view
    written = []
    try:
        for label in world.textures:
            seed = derive_seed(scenario.seed, "render", label)
            world.use_texture(label, 0)
            obs, _, rec = run_episode(world.sim, world.schedule, lambda t, o: gait.action(t), seed=seed, max_steps=steps, texture_name=label)
            frames = np.stack([o.frames for o in obs])
            poses = np.stack([np.asarray(o.base_pose, np.float64) for o in obs])
            links = [o.info.get("links") for o in obs]
            written.append(episode_video(out / f"{label}_view", poses, frames=frames, links=links, fps=fps,
                                         body_size=body_size_of(world.sim), dt=world.sim.control_dt, legend=f"gait on {label}"))
            written.append(write_strip(np.stack([o.frames[-1] for o in obs]), out / f"{label}_strip.png"))
    finally:
        world.close()
    return written
