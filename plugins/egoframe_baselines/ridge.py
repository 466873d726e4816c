"""``ridge`` — a closed-form linear floor: ridge regression from the sensed low-dimensional
inputs to the next-step motion (and, with ``span > 1``, to the span motion).

Inputs (feature groups of :attr:`RidgeConfig.inputs`, always in this order):

* ``actions`` — [previous action, candidate action] (2 × n_joints), as every model;
* ``imu`` — the 38 IMU features of the context observation (:mod:`egoframe.learn.imu_features`:
  chunk statistics and the attitude/velocity EKF, the same filter and settings as ``imu_ekf``);
* ``joints`` — the context observation's joint positions and their change since the previous
  observation of the episode (zeros at the reset observation).

Never the privileged ``base_pose`` / ``motion`` of an observation (``motion`` only as labels).

Fit: features standardised with the train split's mean/std and clipped to ±``clip_sigma``,
targets standardised per channel (train mean/std; the span targets on the rows whose episode
lasts ``span`` more steps, as the torch models); for each penalty α of ``alphas`` the weights
solve ``min (1/n)·‖Y − XW − b‖² + α‖W‖²`` (intercept not penalised; α is relative to the
mean squared error, so it means the same at any dataset size: with standardised features α = 1
halves the weight of an isolated feature). The sufficient statistics (XᵀX, XᵀY) are gathered
in row chunks, so memory stays bounded. The α with the lowest validation loss — the torch
models' definition: mean squared error over the 6 normalised next-step outputs plus, for
``span > 1``, the same over the 6 span outputs on the rows with a full span — is kept.
Deterministic; no random numbers (``seed`` is accepted and ignored).

Checkpoint: a ``.npz`` of float arrays with the metadata as JSON bytes, read with
``allow_pickle=False`` (no pickled code can run). No torch anywhere.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, ClassVar

import attrs
import numpy as np

from egoframe.config import field, structure, unstructure
from egoframe.errors import ArtifactError
from egoframe.interfaces.selfmodel import FitReport, SelfModel
from egoframe.learn.config import TrainFields
from egoframe.learn.imu_features import N_FEATURES, EkfParams, OnlineImuFeatures, dataset_obs_features
from egoframe.learn.normalization import Normalizer
from egoframe.learn.span import span_targets
from egoframe.records import Observation

from .config import ImuEkfConfig

INPUT_GROUPS: tuple[str, ...] = ("actions", "imu", "joints")
CHUNK = 65536
FORMAT = "egoframe-ridge"
FORMAT_VERSION = 1


def _same_as(cls: type, name: str):
    """A config field with the default, help text and bounds of ``cls.name``: those settings
    keep one owner without inheriting the owner's other (training) fields."""
    f = attrs.fields_dict(cls)[name]
    m = f.metadata
    return field(f.default, m["help"], **{k: m[k] for k in ("ge", "gt", "le", "lt", "choices") if k in m})


@attrs.frozen
class RidgeConfig:
    inputs: tuple[str, ...] = field(
        INPUT_GROUPS,
        "feature groups: actions ([previous, candidate] action), imu (the context step's 38 IMU chunk + EKF features), "
        "joints (the context observation's joint positions and their change since the previous observation)",
        choices=INPUT_GROUPS,
    )
    alphas: tuple[float, ...] = field(
        (1e-3, 1e-2, 0.1, 1.0, 10.0, 100.0, 1000.0),
        "ridge penalties tried (relative to the mean squared error over training rows, features standardised); the one with the lowest validation loss is kept",
        gt=0,
    )
    span: int = _same_as(TrainFields, "span")
    clip_sigma: float = _same_as(TrainFields, "clip_sigma")
    ekf_q_att: float = _same_as(ImuEkfConfig, "ekf_q_att")
    ekf_q_v: float = _same_as(ImuEkfConfig, "ekf_q_v")
    ekf_r_acc: float = _same_as(ImuEkfConfig, "ekf_r_acc")
    ekf_r_zv: float = _same_as(ImuEkfConfig, "ekf_r_zv")
    ekf_block: int = _same_as(ImuEkfConfig, "ekf_block")

    def __attrs_post_init__(self):
        if not self.inputs:
            raise ValueError("'inputs' must name at least one feature group (actions, imu, joints): ()")
        if len(set(self.inputs)) != len(self.inputs):
            raise ValueError(f"'inputs' must name each feature group once: {self.inputs!r}")
        if not self.alphas:
            raise ValueError("'alphas' must list at least one penalty: ()")


class _Stats:
    """Sufficient statistics of a least-squares problem, gathered chunk by chunk."""

    def __init__(self, d: int, k: int):
        self.n = 0
        self.sx, self.sy, self.syy = np.zeros(d), np.zeros(k), np.zeros(k)
        self.sxx, self.sxy = np.zeros((d, d)), np.zeros((d, k))

    def add(self, x: np.ndarray, y: np.ndarray) -> None:
        self.n += len(x)
        self.sx += x.sum(axis=0)
        self.sy += y.sum(axis=0)
        self.syy += (y * y).sum(axis=0)
        self.sxx += x.T @ x
        self.sxy += x.T @ y

    def solve(self, alphas) -> tuple[list[tuple[np.ndarray, np.ndarray, float]], float]:
        """[(W, b, train MSE) per α], and the train MSE of predicting the mean."""
        n = max(self.n, 1)
        xm, ym = self.sx / n, self.sy / n
        cxx = self.sxx / n - np.outer(xm, xm)
        cxy = self.sxy / n - np.outer(xm, ym)
        cyy = self.syy / n - ym * ym
        eye = np.eye(len(xm))
        out = []
        for a in alphas:
            w = np.linalg.solve(cxx + float(a) * eye, cxy)
            mse = float(np.mean(cyy - 2.0 * np.einsum("dk,dk->k", w, cxy) + np.einsum("dk,de,ek->k", w, cxx, w)))
            out.append((w, ym - xm @ w, mse))
        return out, float(np.mean(cyy))


def _chunks(rows: np.ndarray) -> Iterator[np.ndarray]:
    for lo in range(0, len(rows), CHUNK):
        yield rows[lo : lo + CHUNK]


class RidgeModel(SelfModel):
    name = "ridge"
    config_cls: ClassVar[type] = RidgeConfig

    def __init__(self, config: RidgeConfig):
        self.config = config
        self.n_joints = 12
        self.alpha: float | None = None
        self.x_mean: np.ndarray | None = None
        self.x_std: np.ndarray | None = None
        self.y_norm: Normalizer | None = None
        self.s_norm: Normalizer | None = None
        self.w: np.ndarray | None = None  # (n_features, 6 or 12) on normalised features → normalised targets
        self.b: np.ndarray | None = None
        self._online_dt: float | None = None
        self._online_imu: OnlineImuFeatures | None = None
        self._feat_cache: dict[Any, np.ndarray] = {}
        self.start_episode()

    # ------------------------------------------------------------ layout
    @property
    def span(self) -> int:
        return int(self.config.span)

    @property
    def uses_imu(self) -> bool:
        """Whether the model reads the IMU (a visual residual on it checks this)."""
        return "imu" in self.config.inputs

    def _groups(self) -> tuple[str, ...]:
        return tuple(g for g in INPUT_GROUPS if g in self.config.inputs)

    def n_features(self) -> int:
        sizes = {"actions": 2 * self.n_joints, "imu": N_FEATURES, "joints": 2 * self.n_joints}
        return sum(sizes[g] for g in self._groups())

    def ekf_params(self, control_dt: float | None) -> EkfParams:
        """The EKF settings for IMU samples spread over ``control_dt`` seconds (the recorded
        control period of the data: never assumed)."""
        c = self.config
        if control_dt is None or not control_dt > 0:
            raise ArtifactError(
                f"{self.name or type(self).__name__}: no control period to integrate the IMU over (got {control_dt!r}): fit the "
                "model on a dataset first, or — for a checkpoint made before models recorded it — retrain (--force train)"
            )
        return EkfParams(c.ekf_q_att, c.ekf_q_v, c.ekf_r_acc, c.ekf_r_zv, c.ekf_block, float(control_dt))

    def _control_dt(self, dataset) -> float:
        """The dataset's recorded control period (an ArtifactError when it records none)."""
        from egoframe.dataset import control_dt_of

        return control_dt_of(dataset)

    # ------------------------------------------------------------ features
    def _obs_features(self, dataset) -> np.ndarray:
        params = self.ekf_params(self._control_dt(dataset))
        key = (str(Path(dataset.path).resolve()), params)
        if key not in self._feat_cache:
            self._feat_cache = {key: dataset_obs_features(dataset, params)}
        return self._feat_cache[key]

    def _raw_rows(self, dataset, rows: np.ndarray) -> np.ndarray:
        """Unnormalised features (len(rows), n_features) of dataset rows (their recorded actions)."""
        parts = []
        groups = self._groups()
        ctx = np.asarray(dataset.row_obs[rows], np.int64)
        if "actions" in groups:
            parts += [np.asarray(dataset.prev_action[rows], np.float64), np.asarray(dataset.action[rows], np.float64)]
        if "imu" in groups:
            parts.append(self._obs_features(dataset)[ctx])
        if "joints" in groups:
            j = np.asarray(dataset.joints[ctx], np.float64)
            before = np.asarray(dataset.joints[np.maximum(ctx - 1, 0)], np.float64)
            obs_ep = dataset.obs_episode
            same = (ctx > 0) & (np.asarray(obs_ep[np.maximum(ctx - 1, 0)]) == np.asarray(obs_ep[ctx]))  # not a reset observation
            parts += [j, np.where(same[:, None], j - before, 0.0)]
        return np.concatenate(parts, axis=1) if parts else np.zeros((len(rows), 0))

    def _design(self, raw: np.ndarray) -> np.ndarray:
        z = (np.asarray(raw, np.float64) - self.x_mean) / self.x_std
        z = np.nan_to_num(z, nan=0.0, posinf=0.0, neginf=0.0)
        return np.clip(z, -self.config.clip_sigma, self.config.clip_sigma)

    def _norm_targets(self, norm: Normalizer, y: np.ndarray) -> np.ndarray:
        return (np.asarray(y, np.float64) - norm.mean) / norm.std

    # ---------------------------------------------------------------- fit
    def fit(self, dataset, train_rows, val_rows, *, seed: int, progress: Callable | None = None, log_dir: Path | None = None) -> FitReport:
        del seed  # closed form: nothing random
        c = self.config
        t0 = time.perf_counter()
        train_rows = np.sort(np.asarray(train_rows, np.int64))
        val_rows = np.sort(np.asarray(val_rows, np.int64))
        if len(train_rows) == 0:
            raise ValueError("no training rows")
        if len(val_rows) == 0:
            val_rows = train_rows
        self.n_joints = int(dataset.action.shape[1])
        self._online_dt = self._control_dt(dataset)
        self._online_imu = None
        span = self.span

        # normalisation (train split): features, next-step targets, span targets on full spans
        self.y_norm = Normalizer.fit(np.asarray(dataset.motion[train_rows], np.float64))
        tr_span = tr_mask = None
        if span > 1:
            tr_span, tr_mask = span_targets(dataset, train_rows, span)
            if not tr_mask.any():
                raise ValueError(f"span {span}: no training row has {span} consecutive steps in its episode")
            self.s_norm = Normalizer.fit(tr_span[tr_mask].astype(np.float64))
        else:
            self.s_norm = None
        d = self.n_features()
        s1, s2, shift = np.zeros(d), np.zeros(d), None
        for r in _chunks(train_rows):
            raw = self._raw_rows(dataset, r)
            shift = raw[0] if shift is None else shift  # shifted sums: no cancellation for large means
            s1 += (raw - shift).sum(axis=0)
            s2 += ((raw - shift) ** 2).sum(axis=0)
        n = len(train_rows)
        var = np.maximum(s2 / n - (s1 / n) ** 2, 0.0)
        std = np.sqrt(var)
        self.x_mean = shift + s1 / n
        self.x_std = np.where(std >= 1e-6, std, 1.0)  # constant (or non-finite) columns: unit scale

        # sufficient statistics → one solution per α
        step_stats = _Stats(d, 6)
        span_stats = _Stats(d, 6) if span > 1 else None
        pos = 0
        for r in _chunks(train_rows):
            x = self._design(self._raw_rows(dataset, r))
            step_stats.add(x, self._norm_targets(self.y_norm, dataset.motion[r]))
            if span_stats is not None:
                m = tr_mask[pos : pos + len(r)]
                span_stats.add(x[m], self._norm_targets(self.s_norm, tr_span[pos : pos + len(r)][m]))
            pos += len(r)
        step_sol, step_mean_mse = step_stats.solve(c.alphas)
        span_sol, span_mean_mse = span_stats.solve(c.alphas) if span_stats is not None else ([None] * len(c.alphas), 0.0)

        # validation loss of each α (and of the train-mean predictor: the curve's candidate 0)
        k = len(c.alphas)
        step_err, span_err, span_n = np.zeros(k + 1), np.zeros(k + 1), 0
        if span > 1:
            va_span, va_mask = span_targets(dataset, val_rows, span)
        pos = 0
        for r in _chunks(val_rows):
            x = self._design(self._raw_rows(dataset, r))
            y = self._norm_targets(self.y_norm, dataset.motion[r])
            for i, (w, b, _) in enumerate(step_sol):
                step_err[i] += float(((x @ w + b - y) ** 2).mean(axis=1).sum())
            step_err[k] += float((y**2).mean(axis=1).sum())
            if span > 1:
                m = va_mask[pos : pos + len(r)]
                ys = self._norm_targets(self.s_norm, va_span[pos : pos + len(r)][m])
                for i, (w, b, _) in enumerate(span_sol):
                    span_err[i] += float(((x[m] @ w + b - ys) ** 2).mean(axis=1).sum())
                span_err[k] += float((ys**2).mean(axis=1).sum())
                span_n += int(m.sum())
            pos += len(r)
        val = step_err / len(val_rows) + (span_err / max(span_n, 1) if span > 1 else 0.0)
        train_loss = [s[2] + (p[2] if p is not None else 0.0) for s, p in zip(step_sol, span_sol, strict=True)]
        best = int(np.argmin(val[:k]))

        w, b = step_sol[best][0], step_sol[best][1]
        if span > 1:
            w, b = np.concatenate([w, span_sol[best][0]], axis=1), np.concatenate([b, span_sol[best][1]])
        if not (np.all(np.isfinite(w)) and np.all(np.isfinite(b)) and np.isfinite(val[best])):
            raise ValueError(f"ridge: non-finite fitted weights or validation loss (alpha {c.alphas[best]}); are the motion labels finite?")
        self.w, self.b, self.alpha = w, b, float(c.alphas[best])
        elapsed = time.perf_counter() - t0
        curve = [(0.0, 0.0, step_mean_mse + (span_mean_mse if span > 1 else 0.0), float(val[k]))]
        curve += [(float(n), elapsed, float(train_loss[i]), float(val[i])) for i in range(k)]
        self.start_episode()
        report = FitReport(
            best_val_loss=float(val[best]),
            epochs=1.0,
            samples_seen=int(n),
            train_seconds=elapsed,
            samples_per_s=n / max(elapsed, 1e-9),
            curve=tuple(curve),
            info={
                "alpha": self.alpha,
                "alphas": [float(a) for a in c.alphas],
                "val_losses": [float(v) for v in val[:k]],
                "mean_predictor_val_loss": float(val[k]),
                "inputs": list(self._groups()),
                "features": int(d),
                "train_rows": int(n),
                "val_rows": int(len(val_rows)),
                "span_rows": int(span_stats.n) if span_stats is not None else 0,
                "stopped_by": "closed_form",
            },
        )
        if progress is not None:
            progress(
                {
                    "samples": float(n),
                    "seconds": elapsed,
                    "train_loss": float(train_loss[best]),
                    "val_loss": float(val[best]),
                    "best_val_loss": float(val[best]),
                    "fraction": 1.0,
                }
            )
        if log_dir is not None:
            from egoframe.learn.curves import write_curve

            write_curve(Path(log_dir), curve, title=f"{self.name} (alpha {self.alpha:g})")
        return report

    # ------------------------------------------------------------ predict
    def _check_ready(self) -> None:
        if self.w is None:
            raise RuntimeError(f"{type(self).__name__}: the model is not trained or loaded")

    def _rows_outputs(self, dataset, rows) -> np.ndarray:
        """Normalised outputs (len(rows), 6 or 12) of dataset rows."""
        self._check_ready()
        rows = np.asarray(rows, np.int64)
        order = np.argsort(rows, kind="stable")
        out = np.empty((len(rows), self.w.shape[1]), np.float64)
        for idx in _chunks(order):
            out[idx] = self._design(self._raw_rows(dataset, rows[idx])) @ self.w + self.b
        return out

    def predict_rows(self, dataset, rows) -> np.ndarray:
        return self.y_norm.invert(self._rows_outputs(dataset, rows)[:, :6])

    def predict_span_rows(self, dataset, rows) -> np.ndarray:
        if self.span == 1:
            return self.predict_rows(dataset, rows)
        return self.s_norm.invert(self._rows_outputs(dataset, rows)[:, 6:])

    # -------------------------------------------------------------- online
    def start_episode(self) -> None:
        self._prev_action = np.zeros(self.n_joints, np.float64)
        self._prev_joints: np.ndarray | None = None
        self._context = np.zeros(0)
        self._observed = False
        if self.uses_imu and self._online_dt is not None:  # (not yet fitted: observe() says so)
            if self._online_imu is None:
                self._online_imu = OnlineImuFeatures(self.ekf_params(self._online_dt))
            self._online_imu.reset()

    def observe(self, obs: Observation, action: np.ndarray) -> None:
        self._prev_action = np.asarray(action, np.float64).reshape(-1)
        parts = []
        if self.uses_imu:
            if self._online_imu is None:
                self._online_imu = OnlineImuFeatures(self.ekf_params(self._online_dt))
            parts.append(self._online_imu.observe(obs.imu))
        joints = np.asarray(obs.joint_positions, np.float64).reshape(-1)
        if "joints" in self.config.inputs:
            parts += [joints, np.zeros_like(joints) if self._prev_joints is None else joints - self._prev_joints]
        self._prev_joints = joints
        self._context = np.concatenate(parts) if parts else np.zeros(0)
        self._observed = True

    def _outputs(self, candidates: np.ndarray) -> np.ndarray:
        self._check_ready()
        if not self._observed:
            raise RuntimeError("predict() before observe(): call start_episode() and observe(reset_observation, zeros)")
        cands = np.asarray(candidates, np.float64).reshape(-1, self.n_joints)
        N = len(cands)
        parts = []
        if "actions" in self.config.inputs:
            parts += [np.broadcast_to(self._prev_action, (N, self.n_joints)), cands]
        parts.append(np.broadcast_to(self._context, (N, len(self._context))))
        return self._design(np.concatenate(parts, axis=1)) @ self.w + self.b

    def predict(self, candidates: np.ndarray) -> np.ndarray:
        return self.y_norm.invert(self._outputs(candidates)[:, :6])

    def predict_span(self, candidates: np.ndarray) -> np.ndarray:
        if self.span == 1:
            return self.predict(candidates)
        return self.s_norm.invert(self._outputs(candidates)[:, 6:])

    # --------------------------------------------------------- persistence
    def save(self, path: Path) -> None:
        self._check_ready()
        meta = {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "model_class": type(self).__name__,
            "plugin": self.name,
            "config": unstructure(self.config),
            "n_joints": self.n_joints,
            "control_dt": self._online_dt,
            "alpha": self.alpha,
        }
        arrays = {
            "meta": np.frombuffer(json.dumps(meta, sort_keys=True).encode(), np.uint8),
            "x_mean": self.x_mean,
            "x_std": self.x_std,
            "y_mean": self.y_norm.mean,
            "y_std": self.y_norm.std,
            "w": self.w,
            "b": self.b,
        }
        if self.s_norm is not None:
            arrays.update(s_mean=self.s_norm.mean, s_std=self.s_norm.std)
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + f".tmp-{os.getpid()}")
        with open(tmp, "wb") as f:  # a file object: np.savez would append ".npz" to a path
            np.savez(f, **{k: np.asarray(v, np.uint8 if k == "meta" else np.float64) for k, v in arrays.items()})
        os.replace(tmp, path)

    @classmethod
    def load(cls, path: Path) -> RidgeModel:
        path = Path(path)
        if not path.is_file():
            raise ArtifactError(f"{path}: ridge checkpoint not found")
        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {k: np.array(z[k]) for k in z.files}
            meta = json.loads(arrays.pop("meta").tobytes().decode())
        except Exception as exc:  # noqa: BLE001 - any read failure (not a zip, truncated, pickled data) is a bad artifact
            raise ArtifactError(f"{path}: not a readable ridge checkpoint ({type(exc).__name__}: {exc})") from exc
        if not isinstance(meta, dict) or meta.get("format") != FORMAT:
            raise ArtifactError(f"{path}: not an egoframe ridge checkpoint")
        if meta.get("format_version") != FORMAT_VERSION:
            raise ArtifactError(
                f"{path}: ridge checkpoint format version {meta.get('format_version')} is not supported "
                f"(this egoframe reads version {FORMAT_VERSION}); train the model again"
            )
        if meta.get("model_class") != cls.__name__:
            raise ArtifactError(f"{path}: checkpoint of a '{meta.get('model_class')}' model, not '{cls.__name__}'")
        stored = dict(meta.get("config", {}) or {})
        stored.pop("control_dt", None)  # the old fallback setting: the period now comes from the data (meta "control_dt")
        cfg, problems = structure(stored, cls.config_cls)
        if problems:
            raise ArtifactError(f"{path}: checkpoint configuration does not fit {cls.__name__}.config_cls "
                                f"({cls.config_cls.__name__}): {problems}; a checkpoint of an older version: train the model again; "
                                "a subclass with a configuration of its own: set its config_cls to that class")
        model = cls(cfg)
        model.name = meta.get("plugin") or cls.name
        try:
            model.n_joints = int(meta["n_joints"])
            model._online_dt = None if meta.get("control_dt") is None else float(meta["control_dt"])
            model.alpha = float(meta["alpha"])
            model.x_mean, model.x_std = arrays["x_mean"], arrays["x_std"]
            model.y_norm = Normalizer(arrays["y_mean"], arrays["y_std"])
            model.s_norm = Normalizer(arrays["s_mean"], arrays["s_std"]) if model.span > 1 else None
            model.w, model.b = arrays["w"], arrays["b"]
        except (KeyError, TypeError, ValueError) as exc:
            raise ArtifactError(f"{path}: checkpoint is incomplete ({exc})") from exc
        d, k = model.n_features(), 12 if model.span > 1 else 6
        shapes = {"x_mean": (d,), "x_std": (d,), "y_mean": (6,), "y_std": (6,), "w": (d, k), "b": (k,)}
        if model.span > 1:
            shapes.update(s_mean=(6,), s_std=(6,))
        for key, shape in shapes.items():
            if arrays[key].shape != shape or not np.all(np.isfinite(arrays[key])):
                raise ArtifactError(f"{path}: checkpoint array '{key}' has shape {arrays[key].shape} (expected {shape}) or non-finite values")
        model._online_imu = None
        model.start_episode()
        return model
