"""Ground camera: exact pinhole projection, image flow, sky, anti-aliasing, placement."""

import math

import cv2
import numpy as np
import pytest

from egoframe.interfaces.texture import TextureImage
from egoframe.sensors.ground_camera import (
    GroundCamera,
    Placement,
    camera_rotation,
    checker,
)


def _pose(rng):
    """A random camera pose looking at the ground, with roll and pitch."""
    R = camera_rotation(math.radians(rng.uniform(25, 75)), yaw=rng.uniform(-math.pi, math.pi), roll=rng.uniform(-0.4, 0.4))
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = [rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(0.12, 0.35)]
    return T


def _pinhole(T, X, W=128, H=128, vfov=42.0):
    """Independent pinhole projection (test's own implementation)."""
    f = (H / 2) / math.tan(math.radians(vfov) / 2)
    pc = T[:3, :3].T @ (X - T[:3, 3])
    return np.array([f * pc[0] / pc[2] + (W - 1) / 2, f * pc[1] / pc[2] + (H - 1) / 2])


def _ground_point(T, u, v, W=128, H=128, vfov=42.0):
    f = (H / 2) / math.tan(math.radians(vfov) / 2)
    d = T[:3, :3] @ np.array([(u - (W - 1) / 2) / f, (v - (H - 1) / 2) / f, 1.0])
    t = -T[2, 3] / d[2]
    return T[:3, 3] + t * d


def test_known_ground_points_project_to_the_pinhole_pixel():
    rng = np.random.default_rng(0)
    s, N = 0.002, 1024
    errs = []
    for _ in range(12):
        T = _pose(rng)
        pl = Placement(1.0, rng.uniform(-math.pi, math.pi), (rng.uniform(-3, 3), rng.uniform(-3, 3)))
        u0, v0 = rng.uniform(30, 98), rng.uniform(40, 110)
        X = _ground_point(T, u0, v0)
        # the texel of X in the texture's own frame: p = R^T (X - t), col = p_x / s - 0.5
        c, sn = math.cos(pl.rotation), math.sin(pl.rotation)
        p = np.array([[c, sn], [-sn, c]]) @ (X[:2] - np.array(pl.translation))
        col, row = (p[0] / s - 0.5) % N, (p[1] / s - 0.5) % N
        jj, ii = np.meshgrid(np.arange(N), np.arange(N))
        dj = (jj - col + N / 2) % N - N / 2
        di = (ii - row + N / 2) % N - N / 2
        img = (20 + 220 * np.exp(-(dj**2 + di**2) / (2 * 1.5**2))).astype(np.uint8)
        cam = GroundCamera(TextureImage(img, s), antialias=False, placement=pl)
        frame = cam.render(T).astype(float) - 20
        frame[frame < 5] = 0
        vv, uu = np.mgrid[0:128, 0:128]
        # the ground tiles: other copies of the blob may be visible far away; look near it
        frame[np.hypot(uu - u0, vv - v0) > 8] = 0
        m = frame.sum()
        assert m > 0
        centroid = np.array([(uu * frame).sum() / m, (vv * frame).sum() / m])
        expect = _pinhole(T, X)
        assert np.allclose(expect, [u0, v0], atol=1e-6)
        assert np.allclose(cam.project(T, X[None])[0], expect, atol=1e-6)
        errs.append(np.linalg.norm(centroid - expect))
    print("max projection error px", max(errs))
    assert max(errs) < 0.5, errs


def test_forward_motion_flows_toward_the_camera():
    rng = np.random.default_rng(1)
    noise = cv2.GaussianBlur(rng.integers(0, 256, (512, 512)).astype(np.uint8), (0, 0), 2)
    noise = cv2.normalize(noise, None, 0, 255, cv2.NORM_MINMAX)
    cam = GroundCamera(TextureImage(noise, 0.003))
    T = np.eye(4)
    T[:3, :3] = camera_rotation(math.radians(41))  # mount frame = world: forward +y
    T[:3, 3] = [0.0, 0.0, 0.2]
    a = cam.render(T).astype(np.float32)
    T2 = T.copy()
    T2[1, 3] += 0.005  # 5 mm forward
    b = cam.render(T2).astype(np.float32)
    (dx, dy), _ = cv2.phaseCorrelate(a[64:], b[64:])
    assert dy > 0.5 and abs(dx) < 0.3, (dx, dy)  # ground ahead comes toward the robot: image moves down


def test_sky_above_horizon_and_below_ground():
    cam = GroundCamera(checker(256, 8, 0.01), sky_value=250)
    T = np.eye(4)
    T[:3, :3] = camera_rotation(0.0)  # looking at the horizon
    T[:3, 3] = [0, 0, 0.3]
    f = cam.render(T)
    assert (f[:60] == 250).all()
    assert (f[70:] != 250).any()
    T[2, 3] = -0.1
    assert (cam.render(T) == 250).all()


def test_antialiasing_removes_far_field_aliasing():
    tex = checker(2048, 512, 0.002)  # 4-texel cells: aliases badly far away
    T = np.eye(4)
    T[:3, :3] = camera_rotation(math.radians(12))
    T[:3, 3] = [0.013, 0.017, 0.3]
    sharp = GroundCamera(tex, antialias=False).render(T).astype(float)
    smooth = GroundCamera(tex, antialias=True).render(T).astype(float)
    far = slice(40, 64)  # rows just below the horizon
    assert smooth[far].std() < 0.5 * sharp[far].std()
    assert abs(smooth[far].mean() - 130) < 15  # the checker's mean gray
    # where a pixel covers less than a texel, anti-aliasing changes nothing
    coarse = checker(256, 8, 0.02)
    T[:3, :3] = camera_rotation(math.radians(70))
    assert np.array_equal(GroundCamera(coarse, antialias=False).render(T), GroundCamera(coarse).render(T))


def test_tiling_and_crop_convention():
    tex = checker(256, 8, 0.01)
    T = np.eye(4)
    T[:3, :3] = camera_rotation(math.radians(40), yaw=0.3)
    T[:3, 3] = [0.3, 0.1, 0.25]
    cam = GroundCamera(tex)
    a = cam.render(T)
    cam.set_placement(Placement(1.0, 0.0, (2.56 * 3, -2.56)))  # whole tiles: same image
    assert np.abs(a.astype(int) - cam.render(T)).max() <= 1
    half = GroundCamera(tex, placement=Placement(0.5))
    double = GroundCamera(TextureImage(tex.pixels, 0.02))
    assert np.array_equal(half.render(T), double.render(T))
    with pytest.raises(ValueError):
        cam.set_placement(Placement(0.0))


def test_render_speed_path_is_uint8():
    f = GroundCamera(checker()).render(np.eye(4))
    assert f.dtype == np.uint8 and f.shape == (128, 128)


def test_no_sky_shortcut_is_sound():
    """The render skips the sky mask only when no pixel can be sky; near the horizon the
    shortcut must say "unknown" and the full mask decides (same frame either way)."""
    cam = GroundCamera(checker(256, 8, 0.01), max_distance=5.0)
    rng = np.random.default_rng(3)
    taken = 0
    for _ in range(300):
        T = np.eye(4)
        T[:3, :3] = camera_rotation(rng.uniform(-0.2, 1.4), yaw=rng.uniform(-math.pi, math.pi), roll=rng.uniform(-0.6, 0.6))
        T[:3, 3] = [rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-0.05, 0.6)]
        if cam._surely_no_sky(T):
            taken += 1
            assert not cam.sky_mask(T).any()
    assert 50 < taken < 300
