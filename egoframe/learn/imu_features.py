"""IMU features of one control step: chunk statistics plus an attitude/velocity EKF estimate.

**Chunk features (30).** The step's S IMU samples (gyro xyz rad/s, accelerometer xyz m/s²,
body frame) are cut into 4 consecutive chunks; the chunk means (4 × 6 = 24) and the std of
each channel over the whole step (6).

**EKF (8 features)** — the design of the project's earlier feasibility trial:

* state ``x = [φ, θ, vx, vy, vz]``: roll φ about body x and pitch θ about body y of the
  Z-Y-X attitude (``R = Rz(ψ)·Ry(θ)·Rx(φ)``), and the body-frame velocity (m/s);
* propagation once per block of ``block`` IMU samples (10 at 240 Hz = 24 Hz), with the block
  means ``ω`` (gyro) and ``f`` (accelerometer):
  Euler-rate kinematics ``φ̇ = p + tanθ (q sinφ + r cosφ)``, ``θ̇ = q cosφ − r sinφ`` and
  ``v̇ = f + g_b(φ, θ) − ω × v`` with ``g_b = g·[sinθ, −sinφ cosθ, −cosφ cosθ]`` (gravity in the
  body frame), explicit Euler over the block's duration; Jacobian by central differences;
  process noise ``Q = diag(q_att², q_att², q_v², q_v², q_v²)`` per propagation;
* measurement 1, accelerometer as gravity: ``h(x) = −g_b(φ, θ)``, ``z = f``, ``R = r_acc²·I``
  (a large r_acc because the body accelerates while walking);
* measurement 2, weak zero-velocity pseudo-measurement ``h(x) = v``, ``z = 0``,
  ``R = r_zv²·I``, which bounds the velocity drift of a legged robot that does not go far in
  one step;
* initial state 0 with ``P0 = diag(0.2², 0.2², 0.5², 0.5², 0.5²)``; it runs causally through each
  episode from the reset observation on; an observation whose IMU samples are all zero (no
  data) leaves the filter unchanged;
* features of a step: the posterior at the step's end (5) and the mean posterior velocity
  over the step's blocks (3).

Default noise settings are that trial's (q_att 0.02 rad, q_v 0.05 m/s, r_acc 1.5 m/s²,
r_zv 0.15 m/s), which reproduced its R² within 0.005 in the earlier IMU-quality sweep.

The online path (:class:`OnlineImuFeatures`) uses filterpy's ``ExtendedKalmanFilter`` step
by step; datasets use :func:`dataset_obs_features`, the same filter vectorised over episodes
(the same equations, Joseph-form update and Jacobians; they agree to ~1e-9).

**Not the odometry's IMU features** (:func:`egoframe.odometry.imu_features`: the gyro *integrated*
per quarter step, accelerometer means, stds; no filter). These are the inputs of the self-models
(``imu_ekf``, ``cnn_imu``, the ridge baselines), which predict a candidate action's motion from the
context observation, so they carry the filter's attitude and velocity through the episode; the
odometry estimates the motion of the step the samples came from, stateless, and its saved models
are fitted on its own layout. Both sets exist on purpose; neither is computed from the other.
"""

from __future__ import annotations

import attrs
import numpy as np

N_CHUNK_FEATURES = 30
N_EKF_FEATURES = 8
N_FEATURES = N_CHUNK_FEATURES + N_EKF_FEATURES
FEATURE_NAMES = tuple(
    [f"chunk{c}_{n}" for c in range(4) for n in ("gx", "gy", "gz", "ax", "ay", "az")]
    + [f"std_{n}" for n in ("gx", "gy", "gz", "ax", "ay", "az")]
    + ["ekf_roll", "ekf_pitch", "ekf_vx", "ekf_vy", "ekf_vz", "ekf_mean_vx", "ekf_mean_vy", "ekf_mean_vz"]
)
_P0 = np.diag([0.2**2, 0.2**2, 0.5**2, 0.5**2, 0.5**2])
_EPS = 1e-6
_THETA_MAX = np.pi / 2 - 0.05


@attrs.frozen
class EkfParams:
    q_att: float = 0.02
    q_v: float = 0.05
    r_acc: float = 1.5
    r_zv: float = 0.15
    block: int = 10
    control_dt: float = 0.25
    gravity: float = 9.81


def chunk_features(imu: np.ndarray, n_chunks: int = 4) -> np.ndarray:
    """(n, S, 6) → (n, 30): chunk means then whole-step std."""
    imu = np.nan_to_num(np.asarray(imu, np.float64))
    parts = np.array_split(np.arange(imu.shape[1]), n_chunks)
    means = np.stack([imu[:, p].mean(axis=1) if len(p) else np.zeros((len(imu), 6)) for p in parts], axis=1)
    return np.concatenate([means.reshape(len(imu), -1), imu.std(axis=1)], axis=1)


def _blocks(n_samples: int, block: int) -> list[np.ndarray]:
    n_blocks = max(1, n_samples // max(block, 1))
    return [b for b in np.array_split(np.arange(n_samples), n_blocks) if len(b)]


def _gb(phi, theta, g):
    return g * np.stack([np.sin(theta), -np.sin(phi) * np.cos(theta), -np.cos(phi) * np.cos(theta)], axis=-1)


def _f(x: np.ndarray, u: np.ndarray, dt: float, g: float) -> np.ndarray:
    """Propagation, batched over leading axes: x (..., 5), u (..., 6)."""
    phi, theta, v = x[..., 0], np.clip(x[..., 1], -_THETA_MAX, _THETA_MAX), x[..., 2:5]
    w, f = u[..., 0:3], u[..., 3:6]
    p, q, r = w[..., 0], w[..., 1], w[..., 2]
    phid = p + np.tan(theta) * (q * np.sin(phi) + r * np.cos(phi))
    thetad = q * np.cos(phi) - r * np.sin(phi)
    vd = f + _gb(phi, theta, g) - np.cross(w, v)
    out = x.copy()
    out[..., 0] = x[..., 0] + dt * phid
    out[..., 1] = x[..., 1] + dt * thetad
    out[..., 2:5] = v + dt * vd
    return out


def _jac_f(x: np.ndarray, u: np.ndarray, dt: float, g: float) -> np.ndarray:
    """Central-difference Jacobian (..., 5, 5)."""
    cols = []
    for j in range(5):
        e = np.zeros(5)
        e[j] = _EPS
        cols.append((_f(x + e, u, dt, g) - _f(x - e, u, dt, g)) / (2 * _EPS))
    return np.stack(cols, axis=-1)


def _h_acc(x: np.ndarray, g: float) -> np.ndarray:
    return -_gb(x[..., 0], x[..., 1], g)


def _H_acc(x: np.ndarray, g: float) -> np.ndarray:
    phi, theta = x[..., 0], x[..., 1]
    H = np.zeros(x.shape[:-1] + (3, 5))
    H[..., 0, 1] = -g * np.cos(theta)
    H[..., 1, 0] = g * np.cos(theta) * np.cos(phi)
    H[..., 1, 1] = -g * np.sin(theta) * np.sin(phi)
    H[..., 2, 0] = -g * np.cos(theta) * np.sin(phi)
    H[..., 2, 1] = -g * np.sin(theta) * np.cos(phi)
    return H


_H_ZV = np.hstack([np.zeros((3, 2)), np.eye(3)])


def _q(params: EkfParams) -> np.ndarray:
    return np.diag([params.q_att**2] * 2 + [params.q_v**2] * 3)


# ------------------------------------------------------------------ batched (datasets)
def _batched_update(x, P, z, h, H, R):
    PHT = P @ np.swapaxes(H, -1, -2)
    S = H @ PHT + R
    K = PHT @ np.linalg.inv(S)
    x = x + (K @ (z - h)[..., None])[..., 0]
    I_KH = np.eye(5) - K @ H
    P = I_KH @ P @ np.swapaxes(I_KH, -1, -2) + K @ R @ np.swapaxes(K, -1, -2)
    return x, P


def _batched_ekf_step(x, P, imu, active, params: EkfParams):
    """One observation's IMU (n, S, 6) for n filters; ``active`` (n,) bool. Returns x, P, feats (n, 8)."""
    imu = np.nan_to_num(np.asarray(imu, np.float64))
    has = active & (np.abs(imu).reshape(len(imu), -1).max(axis=1) > 0)
    S = imu.shape[1]
    dts = params.control_dt / max(S, 1)
    Q = _q(params)
    Racc = np.eye(3) * params.r_acc**2
    Rzv = np.eye(3) * params.r_zv**2
    vsum = np.zeros((len(x), 3))
    blocks = _blocks(S, params.block)
    for b in blocks:
        u = imu[:, b].mean(axis=1)
        dt = dts * len(b)
        F = _jac_f(x, u, dt, params.gravity)
        xn = _f(x, u, dt, params.gravity)
        Pn = F @ P @ np.swapaxes(F, -1, -2) + Q
        xn, Pn = _batched_update(xn, Pn, u[:, 3:6], _h_acc(xn, params.gravity), _H_acc(xn, params.gravity), Racc)
        xn, Pn = _batched_update(xn, Pn, np.zeros((len(x), 3)), xn[:, 2:5], np.broadcast_to(_H_ZV, (len(x), 3, 5)), Rzv)
        x = np.where(has[:, None], xn, x)
        P = np.where(has[:, None, None], Pn, P)
        vsum += x[:, 2:5]
    feats = np.concatenate([x, vsum / max(len(blocks), 1)], axis=1)
    return x, P, feats


def dataset_obs_features(dataset, params: EkfParams, *, episodes_per_batch: int = 512) -> np.ndarray:
    """(n_obs, 38) features of every observation, the EKF run causally per episode,
    vectorised over episodes."""
    obs_ep = np.asarray(dataset.obs_episode)
    n_obs = len(obs_ep)
    out = np.zeros((n_obs, N_FEATURES), np.float64)
    if n_obs == 0:
        return out
    # episodes are contiguous runs of obs_episode
    starts = np.flatnonzero(np.r_[True, obs_ep[1:] != obs_ep[:-1]])
    ends = np.r_[starts[1:], n_obs]
    imu = dataset.imu
    for lo in range(0, len(starts), episodes_per_batch):
        st, en = starts[lo : lo + episodes_per_batch], ends[lo : lo + episodes_per_batch]
        lens = en - st
        n = len(st)
        x = np.zeros((n, 5))
        P = np.broadcast_to(_P0, (n, 5, 5)).copy()
        for k in range(int(lens.max())):
            active = lens > k
            idx = np.where(active, st + k, st)
            block = np.asarray(imu[idx])
            x, P, feats = _batched_ekf_step(x, P, block, active, params)
            out[idx[active], N_CHUNK_FEATURES:] = feats[active]
            out[idx[active], :N_CHUNK_FEATURES] = chunk_features(block[active])
    return out


# ------------------------------------------------------------------ online (filterpy)
class OnlineImuFeatures:
    """The same filter, stepped with filterpy's ExtendedKalmanFilter, one observation at a time."""

    def __init__(self, params: EkfParams):
        self.params = params
        self.reset()

    def reset(self) -> None:
        from filterpy.kalman import ExtendedKalmanFilter

        params = self.params

        class _Ekf(ExtendedKalmanFilter):
            dt = 0.0

            def predict_x(self, u=0):
                self.x = _f(self.x[:, 0], u, self.dt, params.gravity)[:, None]

        self.ekf = _Ekf(dim_x=5, dim_z=3)
        self.ekf.x = np.zeros((5, 1))
        self.ekf.P = _P0.copy()
        self.ekf.Q = _q(params)

    def observe(self, imu: np.ndarray) -> np.ndarray:
        p = self.params
        imu = np.nan_to_num(np.asarray(imu, np.float64))
        ekf = self.ekf
        blocks = _blocks(imu.shape[0], p.block)
        has = imu.size > 0 and np.abs(imu).max() > 0
        vsum = np.zeros(3)
        dts = p.control_dt / max(imu.shape[0], 1)
        Racc = np.eye(3) * p.r_acc**2
        Rzv = np.eye(3) * p.r_zv**2
        for b in blocks:
            if has:
                u = imu[b].mean(axis=0)
                ekf.dt = dts * len(b)
                ekf.F = _jac_f(ekf.x[:, 0], u, ekf.dt, p.gravity)
                ekf.predict(u=u)
                ekf.update(u[3:6, None], lambda x: _H_acc(x[:, 0], p.gravity), lambda x: _h_acc(x[:, 0], p.gravity)[:, None], R=Racc)
                ekf.update(np.zeros((3, 1)), lambda x: _H_ZV, lambda x: x[2:5], R=Rzv)
            vsum += ekf.x[2:5, 0]
        x = ekf.x[:, 0]
        feats = np.concatenate([x, vsum / max(len(blocks), 1)])
        return np.concatenate([chunk_features(imu[None])[0], feats])
