"""Vectorised building blocks of seamless tiles: periodic FFT noise and wrap-around drawing."""

from __future__ import annotations

import contextlib
import functools

import numpy as np


@functools.lru_cache(maxsize=32)
def _amplitude(n: int, texel: float, lo: float, hi: float, beta: float) -> np.ndarray:
    fy = np.fft.fftfreq(n, d=texel).astype(np.float32)[:, None]
    fx = np.fft.rfftfreq(n, d=texel).astype(np.float32)[None, :]
    f = np.sqrt(fx * fx + fy * fy)
    amp = np.where((f >= lo) & (f <= hi), np.maximum(f, 1e-12) ** (-beta), 0.0).astype(np.float32)
    if not amp.any():  # band narrower than the grid: keep the lowest non-zero frequency
        amp.flat[1] = 1.0
    amp.setflags(write=False)
    return amp


def periodic_noise(
    rng: np.random.Generator,
    n: int,
    texel: float,
    *,
    min_wavelength: float,
    max_wavelength: float,
    beta: float = 1.0,
    count: int = 1,
) -> np.ndarray:
    """``count`` fields of band-limited fractal noise on an n×n torus, float32, zero mean, unit std.

    Built in the frequency domain (random complex coefficients times an amplitude spectrum
    ``f^-beta`` between the two wavelengths, in metres) and inverted with one real FFT: the
    result is exactly periodic, so the tile has no seam. Low-frequency noise is synthesised
    on a coarser periodic grid and upsampled with wrap-around cubic interpolation (it is
    band-limited, so nothing is lost), which keeps large tiles fast.
    """
    import cv2

    lo, hi = 1.0 / max_wavelength, 1.0 / max(min_wavelength, 2 * texel)
    # coarsest power-of-two grid with ≥ 3 samples per shortest wavelength
    kmax = hi * n * texel  # highest frequency index on the full grid
    m = n
    while m % 2 == 0 and m // 2 >= 3 * kmax and m // 2 >= 16:
        m //= 2
    tex_m = texel * n / m
    amp = _amplitude(m, tex_m, lo, hi, float(beta))
    # random coefficients only where the spectrum is non-zero (rows |ky| <= k, columns kx <= k)
    k = min(int(np.ceil(kmax)) + 1, m // 2)
    rows = np.r_[0 : k + 1, m - k : m] if 2 * k + 1 < m else np.arange(m)
    cols = slice(0, k + 1)
    sub = amp[rows, cols]
    shape = (count, *sub.shape)
    block = np.empty(shape, np.complex64)
    block.real = rng.standard_normal(shape, dtype=np.float32)
    block.imag = rng.standard_normal(shape, dtype=np.float32)
    block *= sub
    coef = np.zeros((count, m, m // 2 + 1), np.complex64)
    coef[:, rows, cols] = block
    out = np.fft.irfft2(coef, s=(m, m), axes=(-2, -1)).astype(np.float32, copy=False)
    for i in range(count):  # normalise on the coarse grid (cheaper; same statistics)
        mu, sd = cv2.meanStdDev(out[i])
        out[i] -= np.float32(mu[0, 0])
        out[i] *= np.float32(1.0 / (sd[0, 0] + 1e-12))
    if m != n:
        pad = 3
        up = np.empty((count, n, n), np.float32)
        f = n // m
        for i in range(count):
            padded = np.pad(out[i], pad, mode="wrap")
            big = cv2.resize(padded, None, fx=f, fy=f, interpolation=cv2.INTER_CUBIC)
            # pixel-centre alignment: coarse sample c sits at fine coordinate (c + 0.5) * f - 0.5
            up[i] = big[pad * f : pad * f + n, pad * f : pad * f + n]
        out = up
    return out


def wrap_select(points: np.ndarray, extent: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Shifted copies of primitives that cross the tile border, so drawing them wraps around.

    ``points`` is (N, K, 2) pixel coordinates (x, y) of N primitives, ``extent`` (N,) their
    extra radius in pixels (line thickness, circle radius). Returns the (M, K, 2) points,
    M ≥ N — the originals followed by the copies shifted by ±n in x and/or y that touch the
    tile — and the (M,) index of the original of each.
    """
    idx = np.arange(len(points))
    lo = points.min(axis=1) - extent[:, None]
    hi = points.max(axis=1) + extent[:, None]
    pts, src = [points], [idx]
    for dx in (-n, 0, n):
        for dy in (-n, 0, n):
            if dx == 0 and dy == 0:
                continue
            shift = np.array([dx, dy], dtype=points.dtype)
            slo, shi = lo + shift, hi + shift
            touch = (shi[:, 0] >= 0) & (slo[:, 0] < n) & (shi[:, 1] >= 0) & (slo[:, 1] < n)
            if touch.any():
                pts.append(points[touch] + shift)
                src.append(idx[touch])
    return np.concatenate(pts, axis=0), np.concatenate(src)


def draw_polylines(
    canvas: np.ndarray,
    points: np.ndarray,
    color_index: np.ndarray,
    palette: np.ndarray,
    thickness: np.ndarray,
    antialias: bool = True,
) -> None:
    """Draw N open polylines (N, K, 2 float px, (x, y)) with wrap-around: one OpenCV call per
    (palette colour, thickness) pair, no Python loop over primitives.

    ``color_index`` (N,) picks each stroke's colour in ``palette`` (P, C); ``thickness`` (N,)
    is in whole pixels.
    """
    import cv2

    n = canvas.shape[0]
    pts, src = wrap_select(points, thickness.astype(np.float32) / 2 + 1 + MARGIN, n)
    shift = 4  # sub-pixel precision: coordinates in 1/16 px
    ipts = np.rint((pts + MARGIN) * (1 << shift)).astype(np.int32)
    cidx, thick = color_index[src], thickness[src]
    line = cv2.LINE_AA if antialias else cv2.LINE_8
    with wrapped(canvas) as big:
        for c in np.unique(cidx):
            for t in np.unique(thick[cidx == c]):
                sel = (cidx == c) & (thick == t)
                color = tuple(float(v) for v in np.atleast_1d(palette[c]))
                cv2.polylines(big, list(ipts[sel]), False, color, int(t), line, shift)


#: Texels drawn beyond each tile border: OpenCV clips primitives at the image border and
#: its anti-aliasing fringe there differs, so primitives are drawn on a wrap-padded canvas
#: (coordinates offset by MARGIN) and the centre is cropped back.
MARGIN = 8


@contextlib.contextmanager
def wrapped(canvas: np.ndarray):
    """Yield a copy of ``canvas`` wrap-padded by :data:`MARGIN`; on exit copy its centre back."""
    pad = ((MARGIN, MARGIN), (MARGIN, MARGIN)) + ((0, 0),) * (canvas.ndim - 2)
    big = np.ascontiguousarray(np.pad(canvas, pad, mode="wrap"))
    yield big
    canvas[...] = big[MARGIN:-MARGIN, MARGIN:-MARGIN]
