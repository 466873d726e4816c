"""TorchSelfModel: the fit / predict / online / save / load implementation every torch
self-model shares, so that all of them get the same data, split, normalisation and training.

A subclass chooses its inputs with class attributes and hooks:

* ``uses_frames`` — the 5 context frames go through ``_make_encoder(frame_shape)``;
* ``uses_imu`` — the step's IMU features (:mod:`egoframe.learn.imu_features`, 38 values,
  normalised and clipped to ±``clip_sigma``) join the actions in the action branch;
* ``uses_joints`` — the context observation's joint encoder readings and their change since
  the previous observation (zeros at a reset), normalised and clipped the same way, join the
  branch too (the proprioceptive baseline);
* ``frames`` (config) — the visual controls: ``real`` frames, frames ``shuffled`` across
  episodes (offline only: a control for prediction accuracy) or ``blank`` (all-zero) frames,
  in training, validation and prediction alike;
* ``residual`` (a class attribute, or a property that reads the config) — a frozen base
  self-model (:meth:`set_base`) predicts first, its normalised prediction is fed to the
  branch and the network adds a zero-initialised correction.

Training protocol (identical for every model; :class:`~egoframe.learn.config.TrainFields`):
MSE on per-channel normalised targets (train-split mean/std) plus, for visual models, an
auxiliary MSE on the previous step's motion masked by ``prev_valid``; Adam(W), batch 128,
cosine or constant learning rate over the budget (epochs and/or wall-clock); validation at
the start (candidate 0) and then every ``eval_every_samples``; the best validation
checkpoint is kept; early stopping after ``patience`` validations without improvement.
Deterministic on CPU for a given seed and thread count when the budget is in epochs
(``max_seconds: null``, the default); a wall-clock cap makes the result depend on the
machine's speed and load, and the fit report says ``stopped_by: wall_clock``.

Span (``span = k > 1``, the default 3): the head has six more outputs, the motion over the
next k steps (:mod:`egoframe.learn.span`), normalised on its own, trained with weight
``span_weight`` on the rows whose episode lasts k more steps; validation (checkpoint
selection) is the sum of both losses. :meth:`predict` returns the next-step half,
:meth:`predict_span` the span half.
"""

from __future__ import annotations

import concurrent.futures
import copy
import math
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, ClassVar

import attrs
import numpy as np
import torch

from ..errors import ArtifactError
from ..interfaces.randomizer import apply_frame_at
from ..interfaces.selfmodel import FitReport, SelfModel
from ..records import Observation
from .batches import FrameReader, epoch_batches, evenly_spaced
from .checkpoint import load_checkpoint, save_checkpoint
from .curves import write_curve
from .imu_features import N_FEATURES, EkfParams, OnlineImuFeatures, dataset_obs_features
from .nets import SelfModelNet
from .normalization import Normalizer
from .span import span_targets

PREDICT_CHUNK = 512


def joint_features(joints: np.ndarray, obs_episode: np.ndarray) -> np.ndarray:
    """(n_obs, 2J): joint readings and their change since the episode's previous observation
    (zeros for an episode's first, reset, observation)."""
    q = np.asarray(joints, np.float32)
    dq = np.zeros_like(q)
    if len(q) > 1:
        same = np.asarray(obs_episode)[1:] == np.asarray(obs_episode)[:-1]
        dq[1:] = np.where(same[:, None], q[1:] - q[:-1], 0.0)
    return np.concatenate([q, dq], axis=1)


def shuffled_partners(dataset) -> np.ndarray:
    """For each row, the row whose context frames replace its own in the shuffled-frames control:
    a row of another episode (episodes deranged by a fixed permutation), at the same step index
    where that episode is long enough (else its last row). Fixed for a dataset, so training,
    validation and test all see the same pairing."""
    ep = np.asarray(dataset.episode, np.int64)
    step = np.asarray(dataset.step, np.int64)
    eps = np.unique(ep)
    if len(eps) < 2:
        raise ValueError("the shuffled-frames control needs a dataset of at least two episodes")
    rng = np.random.default_rng(0x5348)
    order = rng.permutation(eps)
    partner_ep = dict(zip(order.tolist(), np.roll(order, 1).tolist()))  # a derangement: no episode keeps its own frames
    first = {int(e): int(np.flatnonzero(ep == e)[0]) for e in eps}
    length = {int(e): int(np.sum(ep == e)) for e in eps}
    out = np.empty(len(ep), np.int64)
    for r in range(len(ep)):
        pe = partner_ep[int(ep[r])]
        out[r] = first[pe] + min(int(step[r]), length[pe] - 1)
    return out


def pick_device(name: str) -> torch.device:
    if name == "cuda" or (name == "auto" and torch.cuda.is_available()):
        return torch.device("cuda")
    return torch.device("cpu")


class TorchSelfModel(SelfModel):
    uses_frames: ClassVar[bool] = False
    uses_imu: ClassVar[bool] = False
    uses_joints: ClassVar[bool] = False
    residual: ClassVar[bool] = False
    config_cls: ClassVar[type] = type(None)

    def __init__(self, config: Any):
        self.config = config
        self.net: SelfModelNet | None = None
        self.y_norm: Normalizer | None = None
        self.v_norm: Normalizer | None = None
        self.s_norm: Normalizer | None = None
        self.frame_shape: tuple[int, ...] | None = None
        self.n_joints = 12
        self.base: SelfModel | None = None
        self.augmentation: list[Any] = []
        self.device = pick_device(getattr(config, "device", "auto"))
        self._feat_cache: dict[str, np.ndarray] = {}
        self._online_imu: OnlineImuFeatures | None = None
        self._online_dt: float | None = None
        self.start_episode()

    @property
    def span(self) -> int:
        return int(getattr(self.config, "span", 1))

    @property
    def out_dim(self) -> int:
        return 12 if self.span > 1 else 6

    # ------------------------------------------------------------- hooks
    def _make_encoder(self, frame_shape: tuple[int, ...]) -> tuple[torch.nn.Module, int]:
        raise NotImplementedError

    def _prepare_frames(self, frames: np.ndarray) -> np.ndarray:
        """Per-sample preprocessing of context frames (n, F, H, W) done in numpy, in the loader
        thread during training (e.g. pooling); the same function serves every path."""
        return frames

    def ekf_params(self, control_dt: float) -> EkfParams:
        """The EKF settings for IMU samples spread over ``control_dt`` seconds (the control
        period the data was recorded with: never assumed)."""
        c = self.config
        if control_dt is None or not control_dt > 0:
            raise ArtifactError(
                f"{self.name or type(self).__name__}: no control period to integrate the IMU over (got {control_dt!r}): fit the "
                "model on a dataset first, or — for a checkpoint made before models recorded it — retrain (--force train)"
            )
        return EkfParams(c.ekf_q_att, c.ekf_q_v, c.ekf_r_acc, c.ekf_r_zv, c.ekf_block, float(control_dt))

    # ---------------------------------------------------- wiring (stages)
    def set_base(self, base: SelfModel) -> None:
        """Give a residual model its trained, frozen base model."""
        self.base = base

    def set_training_augmentation(self, randomizers: list[Any]) -> None:
        """Frame randomizers applied per frame to training batches (never at prediction);
        ignored when the config says ``augment: false`` (the augmentation ablation)."""
        if not getattr(self.config, "augment", True):
            self.augmentation = []
            return
        self.augmentation = [r for r in randomizers if getattr(r, "moment", "frame") == "frame"]

    @property
    def frames_mode(self) -> str:
        return str(getattr(self.config, "frames", "real"))

    @property
    def vec_dim(self) -> int:
        return (N_FEATURES if self.uses_imu else 0) + (2 * self.n_joints if self.uses_joints else 0)

    # ------------------------------------------------------- net building
    def _build_net(self) -> SelfModelNet:
        enc, emb = (None, 0)
        if self.uses_frames:
            enc, emb = self._make_encoder(tuple(self.frame_shape))
        return SelfModelNet(
            encoder=enc,
            emb_dim=emb,
            vec_dim=self.vec_dim,
            extra_dim=self.out_dim if self.residual else 0,
            n_joints=self.n_joints,
            aux=self.uses_frames and self.config.aux_weight > 0,
            zero_init_output=self.residual,
            out_dim=self.out_dim,
        ).to(self.device)

    def _base_extra(self, step: np.ndarray, span: Callable[[], np.ndarray]) -> np.ndarray:
        """The base model's normalised prediction fed to a residual (its span half too)."""
        parts = [self.y_norm.apply(step)]
        if self.span > 1:
            if getattr(self.base, "span", 1) != self.span:
                raise ValueError(
                    f"{type(self).__name__}: span {self.span} needs a base model with the same span, "
                    f"its base {getattr(self.base, 'name', '?')} has span {getattr(self.base, 'span', 1)}"
                )
            parts.append(self.s_norm.apply(span()))
        return np.concatenate(parts, axis=-1).astype(np.float32)

    # ----------------------------------------------------- offline inputs
    def _control_dt(self, dataset) -> float:
        """The dataset's recorded control period (an ArtifactError when it records none)."""
        from ..dataset import control_dt_of

        return control_dt_of(dataset)

    def _read_frames(self, dataset, rows: np.ndarray) -> np.ndarray:
        key = str(Path(dataset.path).resolve())
        reader = getattr(self, "_reader", None)
        if reader is None or reader[0] != key:
            self._reader = (key, FrameReader(dataset), None)
        if self.frames_mode == "blank":
            return np.zeros((len(rows), *self.frame_shape), np.uint8)
        if self.frames_mode == "shuffled":
            if self._reader[2] is None:
                self._reader = (key, self._reader[1], shuffled_partners(dataset))
            return self._reader[1](self._reader[2][np.asarray(rows, np.int64)])
        return self._reader[1](rows)

    def _obs_features(self, dataset) -> np.ndarray:
        """Per-observation sensor features (IMU, then joints) before normalisation."""
        key = str(Path(dataset.path).resolve())
        if key not in self._feat_cache:
            parts = []
            if self.uses_imu:
                parts.append(dataset_obs_features(dataset, self.ekf_params(self._control_dt(dataset))))
            if self.uses_joints:
                parts.append(joint_features(np.asarray(dataset.joints), np.asarray(dataset.obs_episode)))
            self._feat_cache = {key: np.concatenate(parts, axis=1).astype(np.float32)}
        return self._feat_cache[key]

    def _row_inputs(self, dataset, rows: np.ndarray) -> dict[str, np.ndarray | None]:
        rows = np.asarray(rows, np.int64)
        act = np.concatenate([np.asarray(dataset.prev_action[rows]), np.asarray(dataset.action[rows])], axis=1).astype(np.float32)
        vec = None
        if self.vec_dim:
            raw = self._obs_features(dataset)[np.asarray(dataset.row_obs[rows])]
            vec = self.v_norm.apply(raw) if self.v_norm is not None else raw
        extra = None
        if self.residual:
            if self.base is None:
                raise RuntimeError(f"{type(self).__name__}: residual model has no base model (call set_base)")
            extra = self._base_extra(self.base.predict_rows(dataset, rows), lambda: self.base.predict_span_rows(dataset, rows))
        return {"act": act, "vec": vec, "extra": extra}

    def _t(self, a: np.ndarray | None) -> torch.Tensor | None:
        return None if a is None else torch.as_tensor(np.require(a, requirements=("C", "W")), device=self.device)

    def _forward(self, frames, vec, act, extra) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Batched over rows, one candidate each: returns (main (B, out_dim), emb)."""
        emb = self.net.encode(self._t(frames)) if self.uses_frames else None
        out = self.net.heads(emb, self._t(vec), self._t(act)[:, None, :], None if extra is None else self._t(extra)[:, None, :])[:, 0]
        if self.residual:
            out = out + self._t(extra)
        return out, emb

    def _augment(self, frames: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        if not self.augmentation:
            return frames
        frames = frames.copy()
        for i in range(len(frames)):
            for r in self.augmentation:
                if rng.random() < getattr(r, "probability", 1.0):
                    values = r.sample(rng)
                    for k in range(frames.shape[1]):
                        frames[i, k] = apply_frame_at(r, frames[i, k], values, k)
        return frames

    # ---------------------------------------------------------------- fit
    def fit(self, dataset, train_rows, val_rows, *, seed: int, progress: Callable | None = None, log_dir: Path | None = None) -> FitReport:
        c = self.config
        train_rows = np.sort(np.asarray(train_rows, np.int64))
        val_rows = np.sort(np.asarray(val_rows, np.int64))
        if len(train_rows) == 0:
            raise ValueError("no training rows")
        if len(val_rows) == 0:
            val_rows = evenly_spaced(train_rows, min(len(train_rows), c.val_max_rows))
        val_rows = evenly_spaced(val_rows, c.val_max_rows)
        self.n_joints = int(dataset.action.shape[1])
        self._online_dt = self._control_dt(dataset)
        self._online_imu = None
        self.frame_shape = tuple(int(s) for s in dataset.frames.shape[1:])
        motion = np.asarray(dataset.motion[train_rows], np.float64)
        self.y_norm = Normalizer.fit(motion)
        if self.span > 1:
            tr_s, tr_s_m = span_targets(dataset, train_rows, self.span)
            va_s, va_s_m = span_targets(dataset, val_rows, self.span)
            if not tr_s_m.any():
                raise ValueError(f"span {self.span}: no training row has {self.span} consecutive steps in its episode")
            self.s_norm = Normalizer.fit(tr_s[tr_s_m].astype(np.float64))
            tr_s, va_s = self.s_norm.apply(tr_s), self.s_norm.apply(va_s)
            tr_s_m, va_s_m = tr_s_m.astype(np.float32), va_s_m.astype(np.float32)
        else:
            self.s_norm = None
            tr_s = tr_s_m = va_s = va_s_m = None
        if self.vec_dim:
            self.v_norm = Normalizer.fit(self._obs_features(dataset)[np.asarray(dataset.row_obs[train_rows])], clip=c.clip_sigma)
        tr = self._row_inputs(dataset, train_rows)
        va = self._row_inputs(dataset, val_rows)
        tr_y = self.y_norm.apply(dataset.motion[train_rows])
        va_y = self.y_norm.apply(dataset.motion[val_rows])
        tr_aux = self.y_norm.apply(dataset.prev_motion[train_rows])
        tr_aux_m = np.asarray(dataset.prev_valid[train_rows], np.float32)

        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(int(seed) % (2**63))
            self.net = self._build_net()
            n_params = sum(p.numel() for p in self.net.parameters())
            opt = torch.optim.AdamW(self.net.parameters(), lr=c.lr, weight_decay=c.weight_decay)
            rng = np.random.default_rng(np.random.SeedSequence([int(seed) % (2**32), 0x464954]))
            # augmentation draws run in the prefetch thread, batch order in this one: own generators
            aug_rng = np.random.default_rng(np.random.SeedSequence([int(seed) % (2**32), 0x415547]))
            n = len(train_rows)
            total = max(1, int(math.ceil(c.max_epochs * n)))
            eval_every = c.eval_every_samples or min(n, 20000)
            t0 = time.perf_counter()
            train_time = 0.0
            seen = 0
            curve: list[tuple[float, float, float, float]] = []
            va_targets = (va_y, va_s, va_s_m)
            best = self._val_loss(dataset, val_rows, va, va_targets)
            best_state = copy.deepcopy(self.net.state_dict())
            curve.append((0.0, 0.0, float("nan"), best))
            bad = 0
            stopped = "epochs"
            run_loss, run_n = 0.0, 0
            next_eval = eval_every
            pool = concurrent.futures.ThreadPoolExecutor(1) if self.uses_frames else None

            def frames_of(rows):
                return self._prepare_frames(self._augment(self._read_frames(dataset, rows), aug_rng)) if self.uses_frames else None

            def batches():
                while True:
                    for b in epoch_batches(train_rows, c.batch_size, c.chunk_rows, rng):
                        yield b

            gen = batches()
            b = next(gen)
            fut = pool.submit(frames_of, b) if pool else None
            done = False
            while not done:
                frames = fut.result() if pool else None
                rows_b = b
                b = next(gen)
                if pool:
                    fut = pool.submit(frames_of, b)
                pos = np.searchsorted(train_rows, rows_b)
                ts = time.perf_counter()
                frac = seen / total
                if c.max_seconds:
                    frac = max(frac, (ts - t0) / c.max_seconds)
                lr = c.lr * (0.5 * (1 + math.cos(math.pi * min(frac, 1.0))) if c.lr_schedule == "cosine" else 1.0)
                for g in opt.param_groups:
                    g["lr"] = lr
                self.net.train()
                out, emb = self._forward(
                    frames, None if tr["vec"] is None else tr["vec"][pos], tr["act"][pos], None if tr["extra"] is None else tr["extra"][pos]
                )
                loss = torch.mean((out[:, :6] - self._t(tr_y[pos])) ** 2)
                total_loss = loss
                if tr_s is not None:
                    total_loss = total_loss + c.span_weight * self._span_loss(out, tr_s[pos], tr_s_m[pos])
                aux = self.net.aux(emb, self._t(tr["act"][pos, : self.n_joints])) if self.uses_frames else None
                if aux is not None:
                    m = self._t(tr_aux_m[pos])
                    aux_l = (((aux - self._t(tr_aux[pos])) ** 2).mean(dim=1) * m).sum() / m.sum().clamp(min=1.0)
                    total_loss = total_loss + c.aux_weight * aux_l
                opt.zero_grad(set_to_none=True)
                total_loss.backward()
                opt.step()
                train_time += time.perf_counter() - ts
                seen += len(rows_b)
                run_loss += float(loss.detach()) * len(rows_b)
                if not math.isfinite(float(total_loss.detach())):
                    raise ValueError(f"{type(self).__name__}: non-finite training loss at epoch {seen / max(n, 1):.2f} ({seen} samples seen); check the dataset's labels and the learning rate")
                run_n += len(rows_b)
                out_of_time = c.max_seconds is not None and time.perf_counter() - t0 >= c.max_seconds
                if seen >= next_eval or seen >= total or out_of_time:
                    next_eval += eval_every
                    v = self._val_loss(dataset, val_rows, va, va_targets)
                    el = time.perf_counter() - t0
                    curve.append((float(seen), el, run_loss / max(run_n, 1), v))
                    run_loss, run_n = 0.0, 0
                    if v < best:
                        best, bad = v, 0
                        best_state = copy.deepcopy(self.net.state_dict())
                    else:
                        bad += 1
                    if progress is not None:
                        progress({"samples": float(seen), "seconds": el, "train_loss": curve[-1][2], "val_loss": v, "best_val_loss": best, "fraction": min(1.0, max(seen / total, el / c.max_seconds if c.max_seconds else 0))})
                    if bad >= c.patience:
                        stopped, done = "early_stopping", True
                if seen >= total:
                    done = True
                elif out_of_time:
                    stopped, done = "wall_clock", True
            if pool:
                fut.result()
                pool.shutdown()
            self.net.load_state_dict(best_state)
            self.net.eval()
        elapsed = time.perf_counter() - t0
        self.start_episode()
        report = FitReport(
            best_val_loss=float(best),
            epochs=seen / n,
            samples_seen=int(seen),
            train_seconds=elapsed,
            samples_per_s=seen / max(train_time, 1e-9),
            curve=tuple(curve),
            info={"device": str(self.device), "parameters": int(n_params), "train_rows": int(n), "val_rows": int(len(val_rows)), "stopped_by": stopped, "lr": c.lr},
        )
        if log_dir is not None:
            write_curve(Path(log_dir), curve, title=f"{self.name or type(self).__name__}")
        return report

    def fine_tune(self, dataset, train_rows, val_rows, *, mode: str = "full", max_seconds: float | None = None, max_epochs: float = 30.0, seed: int = 0, lr: float | None = None) -> dict[str, Any]:
        """Continue training from the current weights on new rows; keeps the best validation
        checkpoint. ``mode``: "full" or "head" (the visual encoder frozen). See
        :func:`egoframe.learn.fine_tune.fine_tune`."""
        from .fine_tune import fine_tune

        self._check_ready()
        return fine_tune(self, dataset, train_rows, val_rows, mode=mode, seconds=max_seconds, epochs=max_epochs, seed=seed, lr=lr)

    def _span_loss(self, out: torch.Tensor, target: np.ndarray, mask: np.ndarray) -> torch.Tensor:
        """Masked MSE of the span half of ``out`` (mean over the rows with a full span)."""
        m = self._t(mask)
        per_row = ((out[:, 6:] - self._t(target)) ** 2).mean(dim=1)
        return (per_row * m).sum() / m.sum().clamp(min=1.0)

    @torch.no_grad()
    def _val_loss(self, dataset, rows, inputs, targets) -> float:
        """Mean next-step MSE (normalised) over ``rows``, plus ``span_weight`` × the span MSE.
        ``targets``: (y, span_y, span_mask) with the span entries None for span 1."""
        y, ys, ms = targets
        self.net.eval()
        tot = span_tot = 0.0
        for lo in range(0, len(rows), PREDICT_CHUNK):
            sl = slice(lo, lo + PREDICT_CHUNK)
            frames = self._prepare_frames(self._read_frames(dataset, rows[sl])) if self.uses_frames else None
            out, _ = self._forward(frames, None if inputs["vec"] is None else inputs["vec"][sl], inputs["act"][sl], None if inputs["extra"] is None else inputs["extra"][sl])
            tot += float(((out[:, :6] - self._t(y[sl])) ** 2).mean(dim=1).sum())
            if ys is not None:
                span_tot += float((((out[:, 6:] - self._t(ys[sl])) ** 2).mean(dim=1) * self._t(ms[sl])).sum())
        loss = tot / max(len(rows), 1)
        if ys is not None:
            loss += self.config.span_weight * span_tot / max(float(np.sum(ms)), 1.0)
        return loss

    # ------------------------------------------------------------ predict
    def _check_ready(self) -> None:
        if self.net is None:
            raise RuntimeError(f"{type(self).__name__}: the model is not trained or loaded")

    @torch.no_grad()
    def _rows_outputs(self, dataset, rows) -> np.ndarray:
        """Normalised network outputs (len(rows), out_dim) for dataset rows."""
        self._check_ready()
        rows = np.asarray(rows, np.int64)
        order = np.argsort(rows, kind="stable")
        out = np.empty((len(rows), self.out_dim), np.float64)
        self.net.eval()
        for lo in range(0, len(rows), PREDICT_CHUNK):
            idx = order[lo : lo + PREDICT_CHUNK]
            r = rows[idx]
            inp = self._row_inputs(dataset, r)
            frames = self._prepare_frames(self._read_frames(dataset, r)) if self.uses_frames else None
            o, _ = self._forward(frames, inp["vec"], inp["act"], inp["extra"])
            out[idx] = o.cpu().numpy()
        return out

    def predict_rows(self, dataset, rows) -> np.ndarray:
        return self.y_norm.invert(self._rows_outputs(dataset, rows)[:, :6])

    def predict_span_rows(self, dataset, rows) -> np.ndarray:
        if self.span == 1:
            return self.predict_rows(dataset, rows)
        return self.s_norm.invert(self._rows_outputs(dataset, rows)[:, 6:])

    # -------------------------------------------------------------- online
    def start_episode(self) -> None:
        self._frames: np.ndarray | None = None
        self._prev_action = np.zeros(self.n_joints, np.float32)
        self._vec: np.ndarray | None = None
        self._emb = None
        self._observed = False
        self._prev_joints: np.ndarray | None = None
        if self.uses_imu and getattr(self, "_online_dt", None) is not None:  # (not yet fitted: observe() says so)
            if self._online_imu is None:
                self._online_imu = OnlineImuFeatures(self.ekf_params(self._online_dt))
            self._online_imu.reset()
        if self.base is not None:
            self.base.start_episode()

    def observe(self, obs: Observation, action: np.ndarray) -> None:
        if self.frames_mode == "shuffled":
            raise RuntimeError(
                f"{self.name or type(self).__name__}: a model trained on shuffled frames is an offline control for prediction "
                "accuracy; it cannot observe a live episode (leave it out of stages.control.controllers)"
            )
        self._frames = np.asarray(obs.frames, np.uint8)
        if self.frames_mode == "blank":
            self._frames = np.zeros_like(self._frames)
        self._prev_action = np.asarray(action, np.float32).reshape(-1)
        if self.vec_dim:
            parts = []
            if self.uses_imu:
                if self._online_imu is None:
                    self._online_imu = OnlineImuFeatures(self.ekf_params(self._online_dt))
                parts.append(self._online_imu.observe(obs.imu))
            if self.uses_joints:
                q = np.asarray(obs.joint_positions, np.float32).reshape(-1)
                dq = np.zeros_like(q) if self._prev_joints is None else q - self._prev_joints
                self._prev_joints = q
                parts.append(np.concatenate([q, dq]))
            self._vec = self.v_norm.apply(np.concatenate(parts).astype(np.float32)[None])
        self._emb = None
        self._observed = True
        if self.base is not None:
            self.base.observe(obs, action)

    @torch.no_grad()
    def _outputs(self, candidates: np.ndarray) -> torch.Tensor:
        """Normalised network outputs (N, out_dim) of candidate actions in the current context."""
        self._check_ready()
        if not self._observed:
            raise RuntimeError("predict() before observe(): call start_episode() and observe(reset_observation, zeros)")
        cands = np.asarray(candidates, np.float32).reshape(-1, self.n_joints)
        N = len(cands)
        self.net.eval()
        if self.uses_frames and self._emb is None:
            self._emb = self.net.encode(self._t(self._prepare_frames(self._frames[None])))
        act = np.concatenate([np.broadcast_to(self._prev_action, (N, self.n_joints)), cands], axis=1)[None]
        extra = None
        if self.residual:
            extra = self._base_extra(self.base.predict(cands), lambda: self.base.predict_span(cands))[None]
        o = self.net.heads(self._emb, self._t(self._vec), self._t(act), self._t(extra))[0]
        if self.residual:
            o = o + self._t(extra[0])
        return o

    def predict(self, candidates: np.ndarray) -> np.ndarray:
        return self.y_norm.invert(self._outputs(candidates)[:, :6].cpu().numpy())

    def predict_span(self, candidates: np.ndarray) -> np.ndarray:
        if self.span == 1:
            return self.predict(candidates)
        return self.s_norm.invert(self._outputs(candidates)[:, 6:].cpu().numpy())

    # --------------------------------------------------------- persistence
    def save(self, path: Path) -> None:
        self._check_ready()
        meta = {
            "model_class": type(self).__name__,
            "plugin": self.name,
            "config": attrs.asdict(self.config),
            "y_norm": self.y_norm.to_json(),
            "v_norm": None if self.v_norm is None else self.v_norm.to_json(),
            "s_norm": None if self.s_norm is None else self.s_norm.to_json(),
            "frame_shape": list(self.frame_shape),
            "n_joints": self.n_joints,
            "control_dt": self._online_dt,
        }
        tensors = dict(self.net.state_dict())
        if self.residual:
            with tempfile.TemporaryDirectory() as d:
                p = Path(d) / "base.pt"
                self.base.save(p)
                tensors["__base_blob__"] = torch.frombuffer(bytearray(p.read_bytes()), dtype=torch.uint8)
            meta["base_plugin"] = self.base.name
        save_checkpoint(Path(path), meta, tensors)

    @classmethod
    def _checkpoint_config(cls, config: dict) -> dict:
        """Hook: the stored configuration of a checkpoint, upgraded to this version's fields."""
        return config

    @classmethod
    def load(cls, path: Path) -> TorchSelfModel:
        from ..config import structure

        meta, tensors = load_checkpoint(Path(path))
        if meta.get("model_class") != cls.__name__:
            raise ArtifactError(f"{path}: checkpoint of a '{meta.get('model_class')}' model, not '{cls.__name__}'")
        stored = dict(meta.get("config", {}))
        stored.setdefault("span", 1)  # checkpoints from before span targets predict the next step only
        if "control_dt" in stored and "control_dt" not in attrs.fields_dict(cls.config_cls):
            stored.pop("control_dt")  # the old fallback setting: the period now comes from the data (meta "control_dt")
        cfg, problems = structure(cls._checkpoint_config(stored), cls.config_cls)
        if problems:
            raise ArtifactError(f"{path}: checkpoint configuration does not fit this version: {problems}")
        model = cls(cfg)
        model.name = meta.get("plugin") or ""
        try:
            model.y_norm = Normalizer.from_json(meta["y_norm"])
            model.v_norm = None if meta.get("v_norm") is None else Normalizer.from_json(meta["v_norm"])
            model.s_norm = None if meta.get("s_norm") is None else Normalizer.from_json(meta["s_norm"])
            if model.span > 1 and model.s_norm is None:
                raise KeyError("s_norm (the span normalisation)")
            model.frame_shape = tuple(meta["frame_shape"])
            model.n_joints = int(meta["n_joints"])
            model._online_dt = meta.get("control_dt")
            model._online_imu = None
        except (KeyError, TypeError, ValueError) as exc:
            raise ArtifactError(f"{path}: checkpoint metadata incomplete ({exc})") from exc
        if model.residual:
            blob = tensors.pop("__base_blob__", None)
            if blob is None:
                raise ArtifactError(f"{path}: residual checkpoint has no base model")
            from ..registry import default_registry

            try:
                base_cls = default_registry().get("self_model", meta["base_plugin"]).factory_callable()
            except Exception as exc:  # noqa: BLE001
                raise ArtifactError(f"{path}: base model plugin '{meta.get('base_plugin')}' unavailable ({exc})") from exc
            with tempfile.TemporaryDirectory() as d:
                p = Path(d) / "base.pt"
                p.write_bytes(blob.numpy().tobytes())
                model.base = base_cls.load(p)
        model.net = model._build_net()
        try:
            model.net.load_state_dict(tensors, strict=True)
        except (RuntimeError, KeyError) as exc:
            raise ArtifactError(f"{path}: checkpoint weights do not fit the model ({exc})") from exc
        model.net.eval()
        model.start_episode()
        return model
