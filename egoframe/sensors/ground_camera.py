"""A pinhole camera looking at a flat, textured, infinite ground plane — rendered exactly as a
homography of the texture (no GPU, no display). Not tied to any physics engine.

Conventions
-----------
* **World**: the ground is the plane z = 0, +z up.
* **Camera axes** (OpenCV): x to the right of the image, y down the image, z along the
  optical axis. A camera pose is the 4×4 matrix ``T_wc`` whose rotation columns are the
  camera's x, y, z axes in world coordinates and whose translation is the camera centre.
* **Intrinsics**: square pixels, ``fy = (H / 2) / tan(vfov / 2)``, principal point at the
  image centre ``((W - 1) / 2, (H - 1) / 2)`` in pixel-centre coordinates (pixel (u, v) has
  its centre at integer (u, v)).
* **Texture placement**: a :class:`~egoframe.interfaces.texture.TextureImage` defines its own
  metric frame (texel row i, column j covers the square centred at ((j + .5)s, (i + .5)s)).
  :class:`Placement` puts that frame into the world: a point p in texture coordinates is at
  world ``t + R(rotation) · p / crop``. ``crop`` in (0, 1] is the side fraction of the texture
  stretched over the texture's full footprint — it magnifies the texture by 1/crop, i.e. the
  crop-and-resize of the reference, while the world keeps wrapping the *whole* image, so the
  ground stays seamless. The ground repeats the image in both directions (tiling).
* **Sky**: pixels whose ray does not hit the ground within ``max_distance`` (or points up,
  or the camera is below the ground) get ``sky_value``.
* **Anti-aliasing**: the texture is pre-filtered into a pyramid of 2×2 box averages (which
  keeps it tileable). The image is split into horizontal bands and each band is warped from
  the pyramid level whose texel footprint matches ~1 texel per pixel there (the log2 of
  the band's median footprint, rounded down so nothing gets blurrier than needed).
  ``antialias=False`` renders level 0 everywhere (the exact, aliasing homography).
"""

from __future__ import annotations

import contextlib
import math

import attrs
import cv2
import numpy as np


@contextlib.contextmanager
def cv_single_thread():
    """Run OpenCV single-threaded inside the block (restored after). A 128×128 frame is far
    too small for OpenCV's thread pool: waking it cost more CPU than the warp itself
    (2.3× the warp's CPU time on 2 cores) and was not faster in wall time either. The
    output does not depend on the thread count."""
    n = cv2.getNumThreads()
    if n == 1:
        yield
        return
    cv2.setNumThreads(1)
    try:
        yield
    finally:
        cv2.setNumThreads(n)


def intrinsics(width: int, height: int, vfov_deg: float) -> np.ndarray:
    """The 3×3 pinhole matrix K of the convention above."""
    f = (height / 2.0) / math.tan(math.radians(vfov_deg) / 2.0)
    return np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]])


def camera_rotation(pitch_down: float, yaw: float = 0.0, roll: float = 0.0, forward=(0.0, 1.0, 0.0), up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Rotation (columns = camera x, y, z axes) in a mount frame whose ``forward`` and ``up``
    axes are given (robot convention: +y forward, +z up). The camera looks along
    ``forward`` turned left by ``yaw`` and down by ``pitch_down``, then rolled clockwise
    (as seen from behind) by ``roll``; all in radians."""
    fwd = np.asarray(forward, float)
    upv = np.asarray(up, float)
    right = np.cross(fwd, upv)
    # yaw about up (positive = to the left), pitch about the resulting right axis
    c, s = math.cos(yaw), math.sin(yaw)
    fwd_y = c * fwd - s * right
    right_y = np.cross(fwd_y, upv)
    cp, sp = math.cos(pitch_down), math.sin(pitch_down)
    z = cp * fwd_y - sp * upv
    down = -(sp * fwd_y + cp * upv)
    x = right_y
    cr, sr = math.cos(roll), math.sin(roll)
    x_r = cr * x + sr * down
    y_r = -sr * x + cr * down
    return np.stack([x_r, y_r, z], axis=1)


@attrs.frozen
class Placement:
    """Where the texture lies in the world (see the module docstring)."""

    crop: float = 1.0
    rotation: float = 0.0
    translation: tuple[float, float] = (0.0, 0.0)


def world_to_texel(texel_size: float, placement: Placement) -> np.ndarray:
    """The 3×3 map of world ground points (X, Y, 1) to texel-centre coordinates (col, row, 1)
    under ``placement``: texel (row i, col j) is the one whose centre is nearest, i.e.
    ``j = floor(col + 0.5)`` and ``i = floor(row + 0.5)``, both modulo the tile (it repeats)."""
    s = texel_size / placement.crop  # metres per texel on the ground (magnified by 1/crop)
    c, sn = math.cos(placement.rotation), math.sin(placement.rotation)
    tx, ty = placement.translation
    # world (X, Y, 1) -> texture frame metric (R^T (p - t)) -> texel (col, row) centres
    R_inv = np.array([[c, sn, 0.0], [-sn, c, 0.0], [0.0, 0.0, 1.0]])
    T_inv = np.array([[1.0, 0.0, -tx], [0.0, 1.0, -ty], [0.0, 0.0, 1.0]])
    A = np.array([[1.0 / s, 0.0, -0.5], [0.0, 1.0 / s, -0.5], [0.0, 0.0, 1.0]])
    return A @ R_inv @ T_inv


def texel_at(M: np.ndarray, xy, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) of the texels under world points ``xy`` ((N, 2)) for the map ``M`` of
    :func:`world_to_texel` on a tile of ``shape`` (H, W)."""
    xy = np.atleast_2d(np.asarray(xy, np.float64))
    col = M[0, 0] * xy[:, 0] + M[0, 1] * xy[:, 1] + M[0, 2]
    row = M[1, 0] * xy[:, 0] + M[1, 1] * xy[:, 1] + M[1, 2]
    return np.floor(row + 0.5).astype(np.int64) % shape[0], np.floor(col + 0.5).astype(np.int64) % shape[1]


def checker(size: int = 256, cells: int = 8, texel_size: float = 0.005):
    """A small gray checkerboard TextureImage (for tests and the no-texture fallback)."""
    from ..interfaces.texture import TextureImage

    idx = (np.arange(size) * cells // size) % 2
    img = np.where(idx[:, None] ^ idx[None, :], 200, 60).astype(np.uint8)
    return TextureImage(img, texel_size)


def _pyramid(gray: np.ndarray, max_levels: int = 12) -> list[np.ndarray]:
    levels = [np.ascontiguousarray(gray)]
    while len(levels) < max_levels:
        a = levels[-1]
        h, w = a.shape
        if h % 2 or w % 2 or h < 4 or w < 4:
            break
        # an exact 2x halving with INTER_AREA is the 2x2 box mean (keeps the image tileable)
        levels.append(cv2.resize(a, (w // 2, h // 2), interpolation=cv2.INTER_AREA))
    return levels


class GroundCamera:
    """Renders frames of a textured ground plane for a pinhole camera.

    ``texture`` is a grayscale uint8 array (H, W) or a TextureImage (its ``gray()`` is used);
    ``texel_size`` is metres per texel (taken from the TextureImage when given one).
    """

    def __init__(self, texture, texel_size: float | None = None, *, width: int = 128, height: int = 128,
                 vfov_deg: float = 42.0, sky_value: int = 230, max_distance: float = 50.0,
                 antialias: bool = True, bands: int = 8, placement: Placement | None = None):
        if hasattr(texture, "gray"):
            texel_size = texture.texel_size if texel_size is None else texel_size
            texture = texture.gray()
        tex = np.asarray(texture)
        if tex.dtype != np.uint8 or tex.ndim != 2:
            raise ValueError("GroundCamera: texture must be a uint8 (H, W) grayscale array or a TextureImage")
        if texel_size is None or texel_size <= 0:
            raise ValueError("GroundCamera: texel_size (m per texel) must be > 0")
        self.width, self.height = int(width), int(height)
        self.K = intrinsics(self.width, self.height, vfov_deg)
        self.K_inv = np.linalg.inv(self.K)
        self.sky_value = int(sky_value)
        self.max_distance = float(max_distance)
        self.antialias = bool(antialias)
        self.bands = max(1, min(int(bands), self.height))
        self.texel_size = float(texel_size)
        self.levels = _pyramid(tex) if antialias else [np.ascontiguousarray(tex)]
        u, v = np.meshgrid(np.arange(self.width, dtype=np.float64), np.arange(self.height, dtype=np.float64))
        self._pix = np.stack([u, v, np.ones_like(u)], axis=-1)  # H, W, 3
        self._ray_norm = np.linalg.norm(self._pix @ self.K_inv.T, axis=-1)  # |K^-1 [u v 1]|
        self._samples = None
        self._u = np.arange(self.width, dtype=np.float64)[None, :]
        self._v = np.arange(self.height, dtype=np.float64)[:, None]
        self._corners = np.array([[0.0, 0.0, 1.0], [self.width - 1.0, 0.0, 1.0], [0.0, self.height - 1.0, 1.0],
                                  [self.width - 1.0, self.height - 1.0, 1.0]])
        self._ray_norm_max = float(self._ray_norm.max())
        self._edges = [int(e) for e in np.linspace(0, self.height, self.bands + 1).round().astype(int)]
        # band pixel rows -> image rows: v = v_band + r0
        self._row_shift = {r0: np.array([[1.0, 0, 0], [0, 1.0, r0], [0, 0, 1.0]]) for r0 in self._edges}
        # level-0 texel -> level-L texel (texel centres: x_L = (x_0 - (k - 1) / 2) / k, k = 2^L)
        self._level_scale = []
        for L in range(len(self.levels)):
            k = 2.0**L
            self._level_scale.append(np.array([[1 / k, 0, -(k - 1) / (2 * k)], [0, 1 / k, -(k - 1) / (2 * k)], [0, 0, 1]]))
        self.set_placement(placement or Placement())

    # ------------------------------------------------------------------ placement
    def set_placement(self, placement: Placement) -> None:
        if not 0 < placement.crop <= 1:
            raise ValueError(f"texture crop must be in (0, 1]: {placement.crop}")
        self.placement = placement
        self._world_to_texel = world_to_texel(self.texel_size, placement)

    # ------------------------------------------------------------------ geometry
    def project(self, T_wc: np.ndarray, points_world: np.ndarray) -> np.ndarray:
        """Pixel coordinates (N, 2) of world points (N, 3) (pinhole model)."""
        R, c = T_wc[:3, :3], T_wc[:3, 3]
        pc = (np.asarray(points_world, float) - c) @ R  # = R^T (p - c)
        uvw = pc @ self.K.T
        return uvw[:, :2] / uvw[:, 2:3]

    def image_to_texel(self, T_wc: np.ndarray) -> np.ndarray:
        """3×3 homography from image pixels to level-0 texel coordinates (col, row)."""
        R, c = T_wc[:3, :3], T_wc[:3, 3]
        R_cw = R.T
        P = np.empty((3, 3))  # [r1 r2 t] of the world-to-camera transform
        P[:, :2] = R_cw[:, :2]
        P[:, 2] = -R_cw @ c
        return self._world_to_texel @ np.linalg.inv(self.K @ P)

    def sky_mask(self, T_wc: np.ndarray) -> np.ndarray:
        """Boolean (H, W): pixels whose ray misses the ground within max_distance."""
        R, c = T_wc[:3, :3], T_wc[:3, 3]
        if c[2] <= 0:
            return np.ones((self.height, self.width), bool)
        a = R[2, :] @ self.K_inv  # world z of the (unnormalised) ray is a·[u, v, 1], linear in u, v
        dz = self._u * a[0] + self._v * a[1] + a[2]
        return dz * self.max_distance >= -c[2] * self._ray_norm

    def _surely_no_sky(self, T_wc: np.ndarray) -> bool:
        """True when no pixel can be sky: the ray's world z (linear in u, v, so largest at a
        corner) times max_distance stays below −c_z·max|ray| with a margin far above
        rounding. Then :meth:`sky_mask` would be all False; a False here proves nothing."""
        R, c = T_wc[:3, :3], T_wc[:3, 3]
        cz = float(c[2])
        if not cz > 0:
            return False
        a = R[2, :] @ self.K_inv
        dz_max = float((self._corners @ a).max())
        return dz_max * self.max_distance + cz * self._ray_norm_max < -1e-6 * (1.0 + cz * self._ray_norm_max)

    # ------------------------------------------------------------------ render
    def render(self, T_wc: np.ndarray) -> np.ndarray:
        """One uint8 (H, W) frame for the camera pose ``T_wc``."""
        T_wc = np.asarray(T_wc, dtype=np.float64)
        if self._surely_no_sky(T_wc):  # the usual case: the camera looks down at the ground
            sky = None
        else:
            sky = self.sky_mask(T_wc)
            if sky.all():
                return np.full((self.height, self.width), self.sky_value, np.uint8)
            if not sky.any():
                sky = None
        M0 = self.image_to_texel(T_wc)
        out = np.empty((self.height, self.width), np.uint8)
        edges = self._edges
        levels = self._band_levels(M0, edges, sky) if len(self.levels) > 1 else [0] * self.bands
        runs = []  # (r0, r1, level) with consecutive equal-level bands merged
        for b in range(self.bands):
            r0, r1, L = edges[b], edges[b + 1], levels[b]
            if r1 <= r0:
                continue
            if sky is not None and sky[r0:r1].all():
                L = -1
            if runs and runs[-1][2] == L:
                runs[-1][1] = r1
            else:
                runs.append([r0, r1, L])
        for r0, r1, L in runs:
            if L < 0:
                out[r0:r1] = self.sky_value
                continue
            tex = self.levels[L]
            M = self._level_scale[L] @ M0 @ self._row_shift[r0]
            M = self._reanchor(M, r1 - r0, tex.shape)
            cv2.warpPerspective(tex, M, (self.width, r1 - r0), dst=out[r0:r1],
                                flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_WRAP)
        if sky is not None:
            out[sky] = self.sky_value
        return out

    def _band_levels(self, M0: np.ndarray, edges, sky: np.ndarray | None) -> list[int]:
        """Pyramid level per band: floor of the mean log2 texel footprint of one pixel step
        over 15 sample pixels of the band (vectorised; sky pixels ignored; ``sky`` None:
        no sky pixel)."""
        nb = len(edges) - 1
        if self._samples is None or self._samples[0] != nb:
            e = np.asarray(edges)
            cols = np.linspace(0, self.width - 1, 5)
            fr = np.array([0.0, 0.5, 1.0])
            rows = e[:-1, None] + fr[None, :] * np.maximum(e[1:, None] - 1 - e[:-1, None], 0)
            uu = np.broadcast_to(cols[None, None, :], (nb, 3, 5)).ravel()
            vv = np.broadcast_to(rows[:, :, None], (nb, 3, 5)).ravel()
            p = np.stack([uu, vv, np.ones_like(uu)])
            self._samples = (nb, p, vv.astype(int), uu.astype(int), np.full(nb, 15))
        _, p, vi, ui, n_all = self._samples
        q0 = M0 @ p
        qu = q0 + M0[:, 0:1]
        qv = q0 + M0[:, 1:2]
        with np.errstate(all="ignore"):
            t0, tu, tv = q0[:2] / q0[2], qu[:2] / qu[2], qv[:2] / qv[2]
            foot = np.maximum(np.hypot(*(tu - t0)), np.hypot(*(tv - t0)))
            ok = np.isfinite(foot)
            if sky is None:
                n = n_all
            else:
                keep = ~sky[vi, ui]
                ok &= keep
                n = keep.reshape(nb, -1).sum(axis=1)
            lf = np.where(ok, np.log2(np.maximum(foot, 1.0)), 0.0).reshape(nb, -1)
        L = np.floor(lf.sum(axis=1) / np.maximum(n, 1)).astype(int)
        return np.clip(L, 0, len(self.levels) - 1).tolist()

    def _reanchor(self, M: np.ndarray, rows: int, shape) -> np.ndarray:
        """Shift texel coordinates by whole tiles so they stay small (OpenCV's warp uses
        16-bit fixed-point source coordinates); exact because the texture tiles."""
        h, w = shape
        p = M @ np.array([(self.width - 1) / 2.0, (rows - 1) / 2.0, 1.0])
        if abs(p[2]) < 1e-12:
            return M
        cu, cv_ = p[0] / p[2], p[1] / p[2]
        du, dv = math.floor(cu / w) * w, math.floor(cv_ / h) * h
        return np.array([[1.0, 0, -du], [0, 1.0, -dv], [0, 0, 1.0]]) @ M
