"""The robot's own estimate of the motion it just performed, and the self-model mismatch monitor.

Odometry (what the robot may read: its camera frames and IMU, nothing privileged). For one
control step the estimator sees

* the step's own camera frames (``F`` frames, uint8) and the last frame of the previous
  step, so that consecutive-frame image shifts cover the whole step;
* the step's IMU samples (gyro rad/s, accelerometer m/s², body frame).

Features (:func:`step_features`): for every consecutive frame pair, the sub-pixel image shift
(x, y) and peak response of OpenCV phase correlation (``cv2.phaseCorrelate`` with a Hanning
window, frames downsampled to at most 64 px) over the whole image and over its near (bottom)
and far (top) halves — ground translation and body rotation move those differently; plus IMU
chunk features: the gyro integrated over each quarter of the step (rad), the accelerometer
mean of each quarter, and the per-axis gyro and accelerometer standard deviations.

Model: ridge regression on standardised features, the ridge strength picked on the
validation rows; fitted on the intact dataset (label: the step's privileged motion target,
used for training only). Joint positions are deliberately *not* inputs: they encode the gait
phase, and an estimator that learned "gait phase → motion" would predict the intact robot's
motion on a damaged robot and hide the mismatch it exists to expose.

Persistence: numpy ``.npz`` without pickles (:meth:`Odometry.save` / :meth:`Odometry.load`). The
pipeline fits it once per dataset in the ``odometry`` stage (:mod:`egoframe.stages.adapt.odometry`),
cached like any stage; a saved model of another :data:`FEATURE_VERSION` is refused on loading
(an ArtifactError: rerun with ``--force odometry``), so bump egoframe's version with it.

Mismatch monitor (:class:`Calibration`, :func:`discrepancy_statistic`): the per-step error
``e_t = model prediction for the executed action − odometry estimate of the observed
motion`` is standardised with the mean and std measured on intact calibration episodes,
``z_t = (e_t − μ) / σ``, and its energy is ``q_t = Σ_k z_{t,k}²`` (≈ 6 on average on the intact
robot). Three running statistics:

* ``cusum`` (the default): Page's CUSUM of the energy, ``S_t = max(0, S_{t−1} + q_t − κ)``, with
  ``κ = drift × mean intact q`` (drift 2: the sum grows only while steps are more than twice as
  surprising as the intact robot's average). Defined from the first step; it accumulates
  evidence for as long as the mismatch lasts, so it raises an alarm on a weak but lasting
  mismatch that no fixed window catches, and forgets short intact bursts. Its threshold is
  never below κ (on a short calibration whose intact CUSUM hardly left 0, quantile × margin
  alone would alarm at the first step of excess).
* ``energy``: ``(1/W) · Σ_t q_t`` over the last W steps, the mean energy per step. Like the CUSUM
  it grows with a persistent bias *and* with a larger spread of the errors. A damaged robot that
  rocks more than its model predicts widens the spread of its pitch and roll errors while their
  mean stays near zero; a mean test misses that (docs/adaptation.md measures all three on the
  50 %-shank robot).
* ``mean``: ``W · Σ_k (mean of z_{·,k} over the last W steps)²``, a chi-square-like test
  (6 degrees of freedom under the intact hypothesis if the errors were independent) of a
  *persistent bias* in any output; step-to-step noise averages out.

The windowed statistics are defined once W steps are available.
The threshold is the ``quantile`` of the intact calibration statistic times a safety ``margin``.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import attrs
import numpy as np

from .accuracy import r2_per_output, rmse_per_output  # the one definition (still importable from here)
from .errors import ArtifactError
from .records import MOTION_NAMES

FEATURE_VERSION = 2
ODOMETRY_FORMAT = 1
#: frames are downsampled (area) so their longer side is at most this many pixels
FLOW_SIZE = 64
#: IMU chunks per step
IMU_CHUNKS = 4
#: standardised features are clipped to ± this many std (phase correlation occasionally
#: returns a wild shift — e.g. a blurred or saturated frame — that a linear model would
#: extrapolate)
CLIP_SIGMA = 4.0


# ----------------------------------------------------------------------------- features
def _prep(frame: np.ndarray) -> np.ndarray:
    import cv2

    f = np.asarray(frame, np.float32)
    h, w = f.shape[-2:]
    s = max(h, w)
    if s > FLOW_SIZE:
        f = cv2.resize(f, (max(2, round(w * FLOW_SIZE / s)), max(2, round(h * FLOW_SIZE / s))), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(f)


_WINDOWS: dict[tuple[int, int], np.ndarray] = {}


def _window(shape: tuple[int, int]) -> np.ndarray:
    import cv2

    w = _WINDOWS.get(shape)
    if w is None:
        w = _WINDOWS[shape] = cv2.createHanningWindow((shape[1], shape[0]), cv2.CV_32F)
    return w


def _phase(a: np.ndarray, b: np.ndarray) -> tuple[float, float, float]:
    import cv2

    if a.shape[0] < 2 or a.shape[1] < 2 or float(a.std()) < 1e-3 or float(b.std()) < 1e-3:
        return 0.0, 0.0, 0.0
    (sx, sy), resp = cv2.phaseCorrelate(a, b, _window(a.shape))
    out = (float(sx), float(sy), float(resp))
    return tuple(v if np.isfinite(v) else 0.0 for v in out)  # type: ignore[return-value]


def n_frame_features(n_frames: int) -> int:
    return 9 * n_frames  # n_frames pairs (prev last → f0, f0 → f1, ...) × 3 regions × 3 values


def n_imu_features() -> int:
    return 3 * IMU_CHUNKS + 3 * IMU_CHUNKS + 6


def frame_features(frames: np.ndarray, prev_frame: np.ndarray | None) -> np.ndarray:
    """Phase-correlation shifts of consecutive frames: (F pairs × {whole, near, far} × {sx, sy, response})."""
    frames = np.asarray(frames)
    seq = [prev_frame if prev_frame is not None else frames[0], *frames]
    prepped = [_prep(f) for f in seq]
    out = []
    for a, b in zip(prepped[:-1], prepped[1:], strict=True):
        h = a.shape[0] // 2
        out.extend(_phase(a, b))
        out.extend(_phase(np.ascontiguousarray(a[h:]), np.ascontiguousarray(b[h:])))  # near ground (image bottom)
        out.extend(_phase(np.ascontiguousarray(a[:h]), np.ascontiguousarray(b[:h])))  # far ground (image top)
    return np.asarray(out, np.float64)


def imu_features(imu: np.ndarray, control_dt: float) -> np.ndarray:
    """The odometry's IMU features of one step's own samples (S, 6): the gyro integrated over each
    quarter of the step (rad), the accelerometer mean of each quarter, the per-axis gyro and
    accelerometer std — 30 values, stateless (nothing carried from earlier steps).

    Not the self-models' IMU inputs (:mod:`egoframe.learn.imu_features`: chunk means in rad/s in
    another order, plus an attitude/velocity EKF run through the episode). The two are different
    features for different jobs, so both exist: these estimate the motion *of the step that
    produced* the samples from that step alone, and saved odometry models (:data:`FEATURE_VERSION`)
    are fitted on exactly this layout; those describe the *context* a self-model predicts a
    candidate action's motion from, and trained checkpoints are normalised on their 38 values.
    """
    imu = np.asarray(imu, np.float64)
    if imu.ndim != 2 or imu.shape[1] != 6 or len(imu) == 0:
        return np.zeros(n_imu_features())
    dt = control_dt / len(imu)
    chunks = np.array_split(np.arange(len(imu)), IMU_CHUNKS)
    gyro = [imu[c, :3].sum(axis=0) * dt if len(c) else np.zeros(3) for c in chunks]
    acc = [imu[c, 3:].mean(axis=0) if len(c) else np.zeros(3) for c in chunks]
    return np.concatenate([*gyro, *acc, imu[:, :3].std(axis=0), imu[:, 3:].std(axis=0)])


def step_features(frames: np.ndarray, imu: np.ndarray, prev_frame: np.ndarray | None, control_dt: float) -> np.ndarray:
    """The odometry features of one step (see the module docstring)."""
    return np.concatenate([frame_features(frames, prev_frame), imu_features(imu, control_dt)])


def feature_names(n_frames: int) -> list[str]:
    names = []
    for p in range(n_frames):
        for region in ("all", "near", "far"):
            names += [f"flow{p}_{region}_sx", f"flow{p}_{region}_sy", f"flow{p}_{region}_resp"]
    for q in range(IMU_CHUNKS):
        names += [f"gyro_int{q}_{a}" for a in "xyz"]
    for q in range(IMU_CHUNKS):
        names += [f"acc_mean{q}_{a}" for a in "xyz"]
    names += [f"gyro_std_{a}" for a in "xyz"] + [f"acc_std_{a}" for a in "xyz"]
    return names


def control_dt_of(dataset) -> float:
    """The dataset's recorded control period (:func:`egoframe.dataset.control_dt_of`; an
    ArtifactError when it records none, never an assumed one)."""
    from .dataset import control_dt_of as recorded

    return recorded(dataset)


def dataset_features(dataset, rows: np.ndarray, *, control_dt: float | None = None, progress=None) -> np.ndarray:
    """Features (len(rows), n) of each row's step: frames/IMU of observation ``row_obs[r] + 1``
    (produced by ``action[r]``) and the last frame of the context observation ``row_obs[r]``."""
    rows = np.asarray(rows, np.int64)
    dt = control_dt_of(dataset) if control_dt is None else control_dt
    obs_idx = np.asarray(dataset.row_obs[rows], np.int64) + 1
    uniq, inv = np.unique(obs_idx, return_inverse=True)
    n_frames = int(dataset.frames.shape[1])
    feats = np.zeros((len(uniq), n_frame_features(n_frames) + n_imu_features()), np.float64)
    chunk = 256
    for lo in range(0, len(uniq), chunk):
        idx = uniq[lo : lo + chunk]
        frames = np.asarray(dataset.frames[idx])
        prev = np.asarray(dataset.frames[idx - 1, -1])
        imu = np.asarray(dataset.imu[idx])
        for i in range(len(idx)):
            feats[lo + i] = step_features(frames[i], imu[i], prev[i], dt)
        if progress is not None:
            progress(len(idx))
    return feats[inv]


# ----------------------------------------------------------------------------- the model
def _ridge(X: np.ndarray, Y: np.ndarray, lam: float) -> np.ndarray:
    n, d = X.shape
    A = X.T @ X + lam * n * np.eye(d)
    return np.linalg.solve(A, X.T @ Y)


@attrs.define
class Odometry:
    """Ridge regression from step features to the step's motion (6 values, physical units)."""

    x_mean: np.ndarray
    x_std: np.ndarray
    weights: np.ndarray  # (d, 6)
    bias: np.ndarray  # (6,)
    n_frames: int
    control_dt: float
    ridge: float
    info: dict[str, Any] = attrs.field(factory=dict)

    # ---------------------------------------------------------------- fitting
    @classmethod
    def fit_features(
        cls,
        X_train: np.ndarray,
        Y_train: np.ndarray,
        X_val: np.ndarray,
        Y_val: np.ndarray,
        *,
        n_frames: int,
        control_dt: float,
        ridges: Sequence[float] = (1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0),
    ) -> Odometry:
        X_train, Y_train = np.asarray(X_train, np.float64), np.asarray(Y_train, np.float64)
        mean = X_train.mean(axis=0)
        std = X_train.std(axis=0)
        std = np.where(std > 1e-9, std, 1.0)
        Xt = np.clip((X_train - mean) / std, -CLIP_SIGMA, CLIP_SIGMA)
        y_mean = Y_train.mean(axis=0)
        best = None
        scores = {}
        use_val = X_val is not None and len(X_val) > 0
        for lam in ridges:
            W = _ridge(Xt, Y_train - y_mean, float(lam))
            if use_val:
                pred = np.clip((np.asarray(X_val, np.float64) - mean) / std, -CLIP_SIGMA, CLIP_SIGMA) @ W + y_mean
                ys = np.asarray(Y_val, np.float64)
            else:
                pred, ys = Xt @ W + y_mean, Y_train
            score = float(np.mean(r2_per_output(ys, pred)))
            scores[str(lam)] = score
            if best is None or score > best[0]:
                best = (score, float(lam), W)
        _, lam, W = best
        return cls(mean, std, W, y_mean, int(n_frames), float(control_dt), lam, {"val_mean_r2_by_ridge": scores})

    @classmethod
    def fit(cls, dataset, train_rows: np.ndarray, val_rows: np.ndarray, *, progress=None) -> Odometry:
        """Fit on dataset rows (labels: the rows' motion targets)."""
        dt = control_dt_of(dataset)
        Xtr = dataset_features(dataset, train_rows, control_dt=dt, progress=progress)
        Xva = dataset_features(dataset, val_rows, control_dt=dt, progress=progress) if len(val_rows) else None
        Ytr = np.asarray(dataset.motion[np.asarray(train_rows)], np.float64)
        Yva = np.asarray(dataset.motion[np.asarray(val_rows)], np.float64) if len(val_rows) else None
        odo = cls.fit_features(Xtr, Ytr, Xva, Yva, n_frames=int(dataset.frames.shape[1]), control_dt=dt)
        odo.info["train_rows"] = int(len(train_rows))
        odo.info["val_rows"] = int(len(val_rows))
        return odo

    # ------------------------------------------------------------- estimation
    def estimate_features(self, X: np.ndarray) -> np.ndarray:
        X = np.atleast_2d(np.asarray(X, np.float64))
        d = self.x_mean.shape[0]
        if X.shape[1] != d:
            # the frame features come first (step_features): a frames-only model
            # (:func:`egoframe.stages.adapt.odometry.fit_frames_only`) reads those of a full row
            if self.info.get("inputs") != "frames" or X.shape[1] < d:
                raise ValueError(f"odometry: features of width {X.shape[1]}, the model reads {d}")
            X = X[:, :d]
        return np.clip((X - self.x_mean) / self.x_std, -CLIP_SIGMA, CLIP_SIGMA) @ self.weights + self.bias

    def estimate(self, obs: Any, prev_frame: np.ndarray | None = None) -> np.ndarray:
        """The motion (6,) of the step that produced ``obs`` (reads only ``obs.frames`` and
        ``obs.imu``). ``prev_frame``: the last frame of the previous observation (without it the
        first pair is a zero shift and the estimate is a little worse)."""
        f = step_features(obs.frames, obs.imu, prev_frame, self.control_dt)
        return self.estimate_features(f)[0]

    def estimate_rows(self, dataset, rows: np.ndarray, *, features: np.ndarray | None = None) -> np.ndarray:
        X = dataset_features(dataset, rows, control_dt=self.control_dt) if features is None else features
        return self.estimate_features(X)

    def evaluate(self, dataset, rows: np.ndarray, *, features: np.ndarray | None = None) -> dict[str, float]:
        """R² and RMSE per output on dataset rows (privileged labels, for evaluation only)."""
        pred = self.estimate_rows(dataset, rows, features=features)
        y = np.asarray(dataset.motion[np.asarray(rows)], np.float64)
        r2, rmse = r2_per_output(y, pred), rmse_per_output(y, pred)
        out = {f"r2.{n}": float(v) for n, v in zip(MOTION_NAMES, r2, strict=True)}
        out.update({f"rmse.{n}": float(v) for n, v in zip(MOTION_NAMES, rmse, strict=True)})
        out["r2.mean"] = float(np.mean(r2))
        out["rows"] = int(len(rows))
        return out

    # ------------------------------------------------------------ persistence
    def save(self, path: Path) -> None:
        path = Path(path)
        meta = {
            "format": ODOMETRY_FORMAT,
            "feature_version": FEATURE_VERSION,
            "n_frames": self.n_frames,
            "control_dt": self.control_dt,
            "ridge": self.ridge,
            "info": self.info,
        }
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez(tmp, x_mean=self.x_mean, x_std=self.x_std, weights=self.weights, bias=self.bias, meta=np.array(json.dumps(meta)))
        tmp.replace(path)

    @classmethod
    def load(cls, path: Path) -> Odometry:
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                meta = json.loads(str(z["meta"]))
                arrays = {k: np.asarray(z[k], np.float64) for k in ("x_mean", "x_std", "weights", "bias")}
        except (OSError, ValueError, KeyError) as exc:
            raise ArtifactError(f"{path}: not a readable odometry model ({exc})") from exc
        if meta.get("format") != ODOMETRY_FORMAT or meta.get("feature_version") != FEATURE_VERSION:
            raise ArtifactError(f"{path}: odometry model of another format/feature version ({meta.get('format')}/{meta.get('feature_version')})")
        return cls(arrays["x_mean"], arrays["x_std"], arrays["weights"], arrays["bias"], int(meta["n_frames"]),
                   float(meta["control_dt"]), float(meta["ridge"]), dict(meta.get("info", {})))


class OnlineOdometry:
    """Odometry through an episode: remembers the previous observation's last frame."""

    def __init__(self, odometry: Odometry):
        self.odometry = odometry
        self._prev: np.ndarray | None = None

    def start_episode(self, reset_obs: Any) -> None:
        self._prev = np.array(reset_obs.frames[-1])

    def update(self, obs: Any) -> np.ndarray:
        est = self.odometry.estimate(obs, self._prev)
        self._prev = np.array(obs.frames[-1])
        return est


# ----------------------------------------------------------------------------- the monitor
STATISTICS = ("cusum", "energy", "mean")


def _standardised(errors: np.ndarray, mu: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """``z = (e − μ) / σ`` (T, 6); non-finite entries count as 0."""
    z = (np.asarray(errors, np.float64).reshape(-1, len(mu)) - np.asarray(mu)) / np.asarray(sigma)
    return np.where(np.isfinite(z), z, 0.0)


def step_energy(errors: np.ndarray, mu: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """``q_t = Σ_k z_{t,k}²`` (T,) of per-step errors (T, 6)."""
    return np.sum(_standardised(errors, mu, sigma) ** 2, axis=1)


def discrepancy_statistic(errors: np.ndarray, mu: np.ndarray, sigma: np.ndarray, window: int, kind: str = "cusum",
                          cusum_k: float | None = None) -> np.ndarray:
    """Running statistic (T,) of per-step errors (T, 6) (module docstring): ``kind`` 'cusum' —
    ``S_t = max(0, S_{t−1} + q_t − cusum_k)``, defined from the first step; 'energy' —
    ``(1/W) Σ_t q_t`` and 'mean' — ``W · Σ_k mean_W(z_k)²`` over the last ``window`` steps
    (NaN before ``window`` steps are available)."""
    if kind not in STATISTICS:
        raise ValueError(f"unknown discrepancy statistic {kind!r}: choose one of {', '.join(STATISTICS)}")
    e = np.asarray(errors, np.float64)
    T = len(e)
    out = np.full(T, np.nan)
    if kind == "cusum":
        if cusum_k is None:
            raise ValueError("the cusum statistic needs its reference cusum_k (Calibration computes it)")
        s = 0.0
        for t, q in enumerate(step_energy(e, mu, sigma) if T else ()):
            s = max(0.0, s + float(q) - float(cusum_k))
            out[t] = s
        return out
    W = int(window)
    if T < W:  # an episode that ended (a fall) before one full window: no statistic
        return out
    if kind == "energy":
        c = np.concatenate([[0.0], np.cumsum(step_energy(e, mu, sigma))])
        out[W - 1 :] = (c[W:] - c[: T - W + 1]) / W
        return out
    z = _standardised(e, mu, sigma)
    c = np.vstack([np.zeros((1, z.shape[1])), np.cumsum(z, axis=0)])
    for t in range(W - 1, T):
        m = (c[t + 1] - c[t + 1 - W]) / W
        out[t] = W * float(np.sum(m**2))
    return out


def first_alarm(stat: np.ndarray, threshold: float) -> int | None:
    """Index of the first step whose statistic exceeds the threshold (None: no alarm)."""
    hit = np.flatnonzero(np.nan_to_num(np.asarray(stat, np.float64), nan=-np.inf) > threshold)
    return int(hit[0]) if hit.size else None


@attrs.frozen
class Calibration:
    mu: tuple[float, ...]
    sigma: tuple[float, ...]
    window: int
    quantile: float
    margin: float
    quantile_value: float
    threshold: float
    steps: int
    kind: str = "cusum"
    #: CUSUM reference κ = ``drift`` × the mean intact step energy (NaN for the windowed statistics)
    drift: float = float("nan")
    cusum_k: float = float("nan")

    @classmethod
    def from_episodes(cls, errors: Sequence[np.ndarray], *, window: int, quantile: float, margin: float, kind: str = "cusum",
                      drift: float = 2.0) -> Calibration:
        errs = [np.asarray(e, np.float64).reshape(-1, 6) for e in errors]
        allv = np.concatenate(errs) if errs else np.zeros((0, 6))
        if len(allv) < 2:
            raise ValueError("calibration needs at least two steps of intact control")
        mu = allv.mean(axis=0)
        sigma = allv.std(axis=0)
        sigma = np.where(sigma > 1e-9, sigma, 1e-9)
        k = float(drift) * float(np.mean(step_energy(allv, mu, sigma))) if kind == "cusum" else None
        stats = np.concatenate([discrepancy_statistic(e, mu, sigma, window, kind, k) for e in errs])
        stats = stats[np.isfinite(stats)]
        if stats.size == 0:
            raise ValueError(f"calibration episodes are shorter than the detection window ({window} steps)")
        q = float(np.quantile(stats, quantile))
        threshold = q * margin
        if k is not None:  # never below κ: an alarm takes more than one step at twice the reference, or an accumulation
            threshold = max(threshold, k)
        return cls(tuple(map(float, mu)), tuple(map(float, sigma)), int(window), float(quantile), float(margin), q, threshold, int(len(allv)), kind,
                   float(drift) if k is not None else float("nan"), k if k is not None else float("nan"))

    def statistic(self, errors: np.ndarray) -> np.ndarray:
        return discrepancy_statistic(errors, np.array(self.mu), np.array(self.sigma), self.window, self.kind,
                                     self.cusum_k if self.kind == "cusum" else None)

    def to_json(self) -> dict[str, Any]:
        return attrs.asdict(self)


class OnlineDetector:
    """The calibrated statistic run step by step, as the robot runs it during control: :meth:`update`
    takes one step's error (6,) and says whether the statistic now exceeds the threshold. Up to the
    first alarm the value after step t equals ``calibration.statistic(errors)[t]`` (every statistic is
    causal; a test checks it). ``alarms`` lists the steps executed at each alarm; after an alarm the
    statistic restarts from zero (:meth:`restart`), so a long run counts every alarm it would raise."""

    def __init__(self, calibration: Calibration):
        self.calibration = calibration
        self._mu, self._sigma = np.asarray(calibration.mu, np.float64), np.asarray(calibration.sigma, np.float64)
        self.steps = 0
        self.alarms: list[int] = []
        self.value = float("nan")
        self.restart()

    def restart(self) -> None:
        """Start the statistic afresh (``value`` keeps the last one until the next update)."""
        self._sum = 0.0
        self._recent: list[np.ndarray] = []

    @property
    def first_alarm(self) -> int | None:
        """Steps executed when the first alarm rose (None: none yet)."""
        return self.alarms[0] if self.alarms else None

    def update(self, error) -> bool:
        c = self.calibration
        e = np.asarray(error, np.float64).reshape(1, -1)
        self.steps += 1
        if c.kind == "cusum":
            self._sum = max(0.0, self._sum + float(step_energy(e, self._mu, self._sigma)[0]) - c.cusum_k)
            self.value = self._sum
        else:
            self._recent = (self._recent + [e[0]])[-c.window:]
            self.value = float(discrepancy_statistic(np.array(self._recent), self._mu, self._sigma, c.window, c.kind)[-1])
        alarm = bool(np.isfinite(self.value) and self.value > c.threshold)
        if alarm:
            self.alarms.append(self.steps)
            self.restart()
        return alarm


def online_alarms(calibration: Calibration, errors: np.ndarray) -> list[int]:
    """The alarms (steps executed at each) that :class:`OnlineDetector` raises on one episode's errors."""
    det = OnlineDetector(calibration)
    for e in np.asarray(errors, np.float64).reshape(-1, len(calibration.mu)):
        det.update(e)
    return det.alarms
