"""TorchSelfModel: the fit / predict / online / save / load implementation every torch
self-model shares, so that all of them get the same data, split, normalisation and training.

A subclass chooses its inputs with class attributes and hooks:

* ``uses_frames`` — the 5 context frames go through ``_make_encoder(frame_shape)``;
* ``uses_imu`` — the step's IMU features (:mod:`egoframe.learn.imu_features`, 38 values,
  normalised and clipped to ±``clip_sigma``) join the actions in the action branch;
* ``uses_joints`` — the context observation's joint encoder readings and their change since
  the previous observation (zeros at a reset), normalised and clipped the same way, join the
  branch too (the proprioceptive baseline);
* ``uses_ground`` — PRIVILEGED: the friction under each foot at the context observation
  (``foot_friction`` of a dataset collected on a ground of materials), normalised the same way:
  the friction oracle, an upper bound of what knowing the ground is worth. Offline only — a
  controller never sees it, so such a model refuses :meth:`observe`;
* ``memory`` (config, visual models) — past steps ``k`` whose newest frame joins the context
  frames (offline the observation ``k`` before the context one, clamped to the episode's first;
  online a buffer of the episode's newest frames: the same frames either way), for models that
  must know what the feet stand on now from what the camera saw earlier;
* ``frames`` (config) — the visual controls: ``real`` frames, frames ``shuffled`` across
  episodes (offline only: a control for prediction accuracy) or ``blank`` (all-zero) frames,
  in training, validation and prediction alike;
* ``residual`` (a class attribute, or a property that reads the config) — a frozen base
  self-model (:meth:`set_base`) predicts first, its normalised prediction is fed to the
  branch and the network adds a zero-initialised correction.

Training protocol (identical for every model; :class:`~egoframe.learn.config.TrainFields`;
run by the one trainer, :mod:`egoframe.learn.trainer`, which :meth:`TorchSelfModel.fine_tune`
uses too):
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

import math
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, ClassVar

import attrs
import numpy as np
import torch

from ..errors import ArtifactError, ConfigError
from ..interfaces.randomizer import apply_frame_at
from ..interfaces.selfmodel import PLAN_PRECISIONS, FitReport, SelfModel
from ..records import Observation
from .batches import FrameReader, evenly_spaced
from .checkpoint import load_checkpoint, save_checkpoint
from .curves import write_curve
from .imu_features import N_FEATURES, EkfParams, OnlineImuFeatures, dataset_obs_features
from .nets import SelfModelNet
from .normalization import Normalizer
from .span import span_targets
from .trainer import Recipe, Trainer, TrainingJob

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


def native_bf16(device: torch.device) -> bool:
    """Whether ``device`` computes bfloat16 in hardware, where bf16 autocast is faster rather
    than emulated: a CUDA GPU of compute capability 8 or newer (Ampere on), an x86 CPU with
    AVX-512 BF16 or AMX, or another CPU (ARM) whose oneDNN reports bf16 support."""
    if device.type == "cuda":
        return torch.cuda.get_device_capability(device)[0] >= 8
    if device.type != "cpu":
        return False
    import platform

    if platform.machine().lower() in ("x86_64", "amd64", "i386", "i686"):
        probes = [getattr(torch.cpu, n, None) for n in ("_is_avx512_bf16_supported", "_is_amx_tile_supported")]
        return any(bool(p()) for p in probes if p is not None)
    try:
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):  # a torch build without oneDNN
        return False


def autocast_dtype(precision: str, device: torch.device) -> torch.dtype:
    """The autocast dtype of a frame encoder for a config's ``precision`` (auto, bf16, fp32)."""
    if precision == "bf16" or (precision == "auto" and native_bf16(device)):
        return torch.bfloat16
    return torch.float32


class TorchSelfModel(SelfModel):
    uses_frames: ClassVar[bool] = False
    uses_imu: ClassVar[bool] = False
    uses_joints: ClassVar[bool] = False
    uses_ground: ClassVar[bool] = False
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
        self.n_feet = 0  # feet whose ground a uses_ground model reads (set by fit)
        self.base: SelfModel | None = None
        self.augmentation: list[Any] = []
        self.device = pick_device(getattr(config, "device", "auto"))
        self._feat_cache: dict[str, np.ndarray] = {}
        self._online_imu: OnlineImuFeatures | None = None
        self._online_dt: float | None = None
        self._plan_dtype = torch.float32  # the plan_precision ability (set_plan_precision); never saved
        self._low_heads: tuple | None = None  # (net, key, its bf16 copy): _low_precision_heads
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

    # ------------------------------------------- optional abilities (SelfModel)
    def supports(self, ability: str) -> bool:
        """:meth:`SelfModel.supports`: every torch model can ``fine_tune``; ``set_base`` only a
        :attr:`residual` one; ``training_augmentation`` only a visual one whose config does not
        say ``augment: false``; ``plan_precision`` every model that can run online; ``span``,
        ``memory`` and ``offline_only`` from the config and the inputs."""
        if ability == "set_base":
            return bool(self.residual)
        if ability == "training_augmentation":
            return bool(self.uses_frames) and bool(getattr(self.config, "augment", True))
        if ability == "plan_precision":
            return not self.offline_only  # a model that cannot run online never plans
        return super().supports(ability)

    @property
    def offline_only(self) -> bool:
        """The friction oracle (``uses_ground``) and the shuffled-frames control cannot run in a
        live episode (:meth:`observe` refuses)."""
        return bool(self.uses_ground) or self.frames_mode == "shuffled"

    def set_base(self, base: SelfModel) -> None:
        """Give a residual model its trained, frozen base model (the ``set_base`` ability)."""
        if not self.residual:
            raise ConfigError(f"{self.name or type(self).__name__} is not a residual model; it takes no base model")
        self.base = base
        if self._plan_dtype != torch.float32 and base.supports("plan_precision"):
            base.set_plan_precision("bf16")

    def set_plan_precision(self, precision: str) -> None:
        """The ``plan_precision`` ability: batched candidate predictions (N > 1) through a bf16
        copy of the branch and heads (:meth:`_low_precision_heads`; the encoder and one-row
        predictions stay as they are) or float32. Passed on to a base with the ability.
        docs/performance.md, "Planning", has the time it saves and the error it costs."""
        if precision not in PLAN_PRECISIONS:
            raise ValueError(f"plan precision must be one of {', '.join(PLAN_PRECISIONS)}, got {precision!r}")
        self._plan_dtype = torch.bfloat16 if precision == "bf16" else torch.float32
        if self.base is not None and self.base.supports("plan_precision"):
            self.base.set_plan_precision(precision)

    def set_training_augmentation(self, randomizers: list[Any]) -> None:
        """Frame randomizers applied per frame to training batches (never at prediction);
        ignored when the config says ``augment: false`` (the augmentation ablation) and by a
        model that reads no frames (neither has the ``training_augmentation`` ability)."""
        if not getattr(self.config, "augment", True):
            self.augmentation = []
            return
        self.augmentation = [r for r in randomizers if getattr(r, "moment", "frame") == "frame"]

    @property
    def memory(self) -> tuple[int, ...]:
        """The config's ``memory`` (past steps whose newest frame joins the context; empty: none)."""
        return tuple(int(k) for k in getattr(self.config, "memory", ()) or ())

    def _memory_frames(self, dataset, rows: np.ndarray) -> np.ndarray:
        """(n, M, H, W): for each row, the newest frame of the observation ``k`` steps before its
        context observation, for every ``k`` in ``memory`` (the episode's first observation when
        the episode is shorter)."""
        obs = np.asarray(dataset.row_obs[np.asarray(rows, np.int64)], np.int64)
        key = str(Path(dataset.path).resolve())
        if getattr(self, "_first_obs", (None,))[0] != key:
            ep = np.asarray(dataset.obs_episode)
            starts = np.r_[0, np.flatnonzero(np.diff(ep) != 0) + 1]
            first = np.repeat(starts, np.diff(np.r_[starts, len(ep)]))
            self._first_obs = (key, first)
        first = self._first_obs[1][obs]
        idx = np.maximum(obs[:, None] - np.asarray(self.memory, np.int64)[None, :], first[:, None])
        flat = idx.ravel()
        order = np.argsort(flat, kind="stable")
        out = np.empty((len(flat), *dataset.frames.shape[2:]), np.uint8)
        out[order] = dataset.frames[flat[order], -1]
        return out.reshape(len(obs), len(self.memory), *dataset.frames.shape[2:])

    @property
    def frames_mode(self) -> str:
        return str(getattr(self.config, "frames", "real"))

    @property
    def vec_dim(self) -> int:
        return (N_FEATURES if self.uses_imu else 0) + (2 * self.n_joints if self.uses_joints else 0) + \
            (self.n_feet if self.uses_ground else 0)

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
            if self.base.span != self.span:
                raise ValueError(
                    f"{type(self).__name__}: span {self.span} needs a base model with the same span, "
                    f"its base {self.base.name or '?'} has span {self.base.span}"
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
            return np.zeros((len(rows), self.frame_shape[0] + len(self.memory), *self.frame_shape[1:]), np.uint8)
        if self.frames_mode == "shuffled":
            if self._reader[2] is None:
                self._reader = (key, self._reader[1], shuffled_partners(dataset))
            rows = self._reader[2][np.asarray(rows, np.int64)]
        frames = self._reader[1](rows)
        if self.memory:
            frames = np.concatenate([frames, self._memory_frames(dataset, rows)], axis=1)
        return frames

    def _obs_features(self, dataset) -> np.ndarray:
        """Per-observation sensor features (IMU, then joints) before normalisation."""
        key = str(Path(dataset.path).resolve())
        if key not in self._feat_cache:
            parts = []
            if self.uses_imu:
                parts.append(dataset_obs_features(dataset, self.ekf_params(self._control_dt(dataset))))
            if self.uses_joints:
                parts.append(joint_features(np.asarray(dataset.joints), np.asarray(dataset.obs_episode)))
            if self.uses_ground:
                mu = np.asarray(dataset.foot_friction, np.float64)  # ArtifactError on data without materials
                if mu.shape[1] != self.n_feet:
                    raise ArtifactError(f"{self.name or type(self).__name__}: the data records {mu.shape[1]} feet, the model "
                                        f"was trained on {self.n_feet}")
                known = np.isfinite(mu)
                parts.append(np.where(known, mu, np.nanmean(mu) if known.any() else 0.0))  # unknown ground: the mean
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

    @property
    def encoder_dtype(self) -> torch.dtype:
        """What the frame encoder computes in (its config's ``precision``; float32 without one)."""
        return autocast_dtype(getattr(self.config, "precision", "fp32"), self.device)

    def _encode(self, frames: torch.Tensor) -> torch.Tensor:
        """The frame encoder's embedding, float32, the encoder itself under autocast to
        :attr:`encoder_dtype` (the heads stay float32)."""
        dtype = self.encoder_dtype
        if dtype == torch.float32:
            return self.net.encode(frames)
        with torch.autocast(self.device.type, dtype=dtype):
            emb = self.net.encode(frames)
        return emb.float()

    def _forward(self, frames, vec, act, extra) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Batched over rows, one candidate each: returns (main (B, out_dim), emb)."""
        emb = self._encode(self._t(frames)) if self.uses_frames else None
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
    def _fit_normalizers(self, dataset, train_rows: np.ndarray) -> None:
        """The train split's normalisation of the targets (next step, span) and sensor features."""
        c = self.config
        self.y_norm = Normalizer.fit(np.asarray(dataset.motion[train_rows], np.float64))
        if self.span > 1:
            tr_s, tr_s_m = span_targets(dataset, train_rows, self.span)
            if not tr_s_m.any():
                raise ValueError(f"span {self.span}: no training row has {self.span} consecutive steps in its episode")
            self.s_norm = Normalizer.fit(tr_s[tr_s_m].astype(np.float64))
        else:
            self.s_norm = None
        if self.vec_dim:
            self.v_norm = Normalizer.fit(self._obs_features(dataset)[np.asarray(dataset.row_obs[train_rows])], clip=c.clip_sigma)

    def _training_data(self, dataset, train_rows: np.ndarray, val_rows: np.ndarray) -> dict[str, Any]:
        """Inputs and normalised targets of the training and validation rows (the model's
        normalisation as it stands): what :meth:`_training_job` trains on."""
        d: dict[str, Any] = {"rows": train_rows, "val_rows": val_rows}
        d["tr"] = self._row_inputs(dataset, train_rows)
        d["va"] = self._row_inputs(dataset, val_rows)
        d["y"] = self.y_norm.apply(dataset.motion[train_rows])
        va_y = self.y_norm.apply(dataset.motion[val_rows])
        if self.span > 1:
            tr_s, tr_s_m = span_targets(dataset, train_rows, self.span)
            va_s, va_s_m = span_targets(dataset, val_rows, self.span)
            d["s"], d["s_m"] = self.s_norm.apply(tr_s), tr_s_m.astype(np.float32)
            d["va_targets"] = (va_y, self.s_norm.apply(va_s), va_s_m.astype(np.float32))
        else:
            d["s"] = d["s_m"] = None
            d["va_targets"] = (va_y, None, None)
        d["aux"] = self.y_norm.apply(dataset.prev_motion[train_rows])
        d["aux_m"] = np.asarray(dataset.prev_valid[train_rows], np.float32)
        return d

    def _training_job(self, dataset, data: dict[str, Any], *, parameters: list, augment: bool, aux_loss: bool, seed: int,
                      train_mode: Callable[[], None] | None = None) -> TrainingJob:
        """The model's side of a :class:`~egoframe.learn.trainer.TrainingJob`: the batch source
        (frames read, augmented when ``augment`` and the model has training augmentation, then
        prepared — in the trainer's loader thread), the loss (normalised next-step MSE, plus
        ``span_weight`` × the span MSE, plus — when ``aux_loss`` and the net has an auxiliary
        head — ``aux_weight`` × the previous-motion MSE masked by ``prev_valid``) and the
        validation loss (:meth:`_val_loss`)."""
        c = self.config
        tr, tr_y, tr_s, tr_s_m = data["tr"], data["y"], data["s"], data["s_m"]
        tr_aux, tr_aux_m = data["aux"], data["aux_m"]
        val_rows, va, va_targets = data["val_rows"], data["va"], data["va_targets"]
        # augmentation draws run in the loader thread, batch order in the trainer's: own generators
        aug_rng = np.random.default_rng(np.random.SeedSequence([int(seed) % (2**32), 0x415547]))

        def frames_of(rows):
            frames = self._read_frames(dataset, rows)
            if augment:
                frames = self._augment(frames, aug_rng)
            return self._prepare_frames(frames)

        def loss(rows_b, pos, frames):
            out, emb = self._forward(
                frames, None if tr["vec"] is None else tr["vec"][pos], tr["act"][pos], None if tr["extra"] is None else tr["extra"][pos]
            )
            step_loss = torch.mean((out[:, :6] - self._t(tr_y[pos])) ** 2)
            total_loss = step_loss
            if tr_s is not None:
                total_loss = total_loss + c.span_weight * self._span_loss(out, tr_s[pos], tr_s_m[pos])
            aux = self.net.aux(emb, self._t(tr["act"][pos, : self.n_joints])) if (self.uses_frames and aux_loss) else None
            if aux is not None:
                m = self._t(tr_aux_m[pos])
                aux_l = (((aux - self._t(tr_aux[pos])) ** 2).mean(dim=1) * m).sum() / m.sum().clamp(min=1.0)
                total_loss = total_loss + c.aux_weight * aux_l
            return step_loss, total_loss

        return TrainingJob(
            module=self.net,
            parameters=parameters,
            rows=data["rows"],
            loss=loss,
            validate=lambda: self._val_loss(dataset, val_rows, va, va_targets),
            prepare=frames_of if self.uses_frames else None,
            train_mode=train_mode,
            name=type(self).__name__,
        )

    def fit(self, dataset, train_rows, val_rows, *, seed: int, progress: Callable | None = None, log_dir: Path | None = None) -> FitReport:
        """Train a fresh network (the training protocol of the module docstring) with
        :class:`~egoframe.learn.trainer.Trainer` under :meth:`Recipe.for_fit
        <egoframe.learn.trainer.Recipe.for_fit>`, with the training augmentation and the
        auxiliary loss."""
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
        if self.uses_ground:
            self.n_feet = int(dataset.foot_friction.shape[1])
        if getattr(c, "precision", None) == "auto":
            # decided once, here, and kept in the checkpoint: the model runs as it was trained on any machine
            c = self.config = attrs.evolve(c, precision="bf16" if self.encoder_dtype == torch.bfloat16 else "fp32")
        self._fit_normalizers(dataset, train_rows)
        data = self._training_data(dataset, train_rows, val_rows)

        def make_job() -> TrainingJob:
            self.net = self._build_net()  # inside the trainer's seeded RNG: the initial weights follow the seed
            return self._training_job(dataset, data, parameters=list(self.net.parameters()), augment=True, aux_loss=True, seed=seed)

        t0 = time.perf_counter()
        result = Trainer(Recipe.for_fit(c, len(train_rows))).run(make_job, seed=seed, progress=progress)
        elapsed = time.perf_counter() - t0
        n_params = sum(p.numel() for p in self.net.parameters())
        self.start_episode()
        curve = list(result.curve)
        report = FitReport(
            best_val_loss=float(result.best_val_loss),
            epochs=result.epochs,
            samples_seen=int(result.samples_seen),
            train_seconds=elapsed,
            samples_per_s=result.samples_seen / max(result.train_seconds, 1e-9),
            curve=tuple(curve),
            info={"device": str(self.device), "parameters": int(n_params), "train_rows": int(len(train_rows)), "val_rows": int(len(val_rows)),
                  "stopped_by": result.stopped_by, "lr": c.lr,
                  **({"encoder_dtype": str(self.encoder_dtype).removeprefix("torch.")} if self.uses_frames else {})},
        )
        if log_dir is not None:
            write_curve(Path(log_dir), curve, title=f"{self.name or type(self).__name__}")
        self._low_heads = None
        return report

    def fine_tune(self, dataset, train_rows, val_rows, *, mode: str = "full", max_seconds: float | None = None, max_epochs: float = 30.0,
                  seed: int = 0, lr: float | None = None) -> dict[str, Any]:
        """Continue training the fitted network from its current weights on ``train_rows``
        (the :meth:`SelfModel.fine_tune <egoframe.interfaces.SelfModel.fine_tune>` ability):
        the same :class:`~egoframe.learn.trainer.Trainer`, batch source and loss as :meth:`fit`,
        under :meth:`Recipe.for_fine_tune <egoframe.learn.trainer.Recipe.for_fine_tune>` (Adam,
        constant ``lr`` — default the config's —, ``max_epochs`` rounded up to whole epochs,
        ``max_seconds`` cap, validation after every epoch on ``val_rows`` — all of them; the
        training rows when empty —, the best checkpoint kept, so it is never worse than the
        model before on those rows), without training augmentation or the auxiliary loss. The
        model's normalisation is kept; span targets are composed from the new rows' own labels.

        ``mode``: ``"full"`` (every parameter) or ``"head"`` (the visual encoder frozen and kept in
        eval mode; a model without an encoder trains its head only). Returns a JSON-able summary:
        ``method``, ``trainable_parameters``, ``lr``, ``epochs``, ``samples_seen``,
        ``stopped_by``, ``val_loss_before``, ``val_loss_best``, ``curve`` ((samples, seconds,
        val_loss) per validation)."""
        self._check_ready()
        if mode not in ("full", "head"):
            raise ValueError(f"{self.name or type(self).__name__}: fine-tuning mode must be 'full' or 'head', got {mode!r}")
        net = self.net
        train_rows = np.sort(np.asarray(train_rows, np.int64))
        val_rows = np.sort(np.asarray(val_rows, np.int64))
        if len(val_rows) == 0:
            val_rows = train_rows
        has_enc = net.encoder is not None
        if mode == "head":
            trainable = [(n, p) for n, p in net.named_parameters() if not n.startswith("encoder.") and (has_enc or n.startswith("head."))]
        else:
            trainable = list(net.named_parameters())
        names = {n for n, _ in trainable}
        params = [p for _, p in trainable]
        recipe = Recipe.for_fine_tune(self.config, epochs=max_epochs, max_seconds=max_seconds, lr=lr)

        def train_mode() -> None:
            net.train()
            if has_enc and mode == "head":
                net.encoder.eval()

        data = self._training_data(dataset, train_rows, val_rows)
        for n, p in net.named_parameters():
            p.requires_grad_(n in names)
        try:
            result = Trainer(recipe).run(
                lambda: self._training_job(dataset, data, parameters=params, augment=False, aux_loss=False, seed=seed, train_mode=train_mode),
                seed=seed,
            )
        finally:
            for p in net.parameters():
                p.requires_grad_(True)
            net.eval()
            self.start_episode()
        self._low_heads = None
        return {
            "method": f"torch ({mode})",
            "trainable_parameters": int(sum(p.numel() for p in params)),
            "lr": recipe.lr,
            "epochs": int(math.ceil(result.epochs)),
            "samples_seen": int(result.samples_seen),
            "stopped_by": result.stopped_by,
            "val_loss_before": float(result.initial_val_loss),
            "val_loss_best": float(result.best_val_loss),
            "curve": [(int(row[0]), row[1], row[3]) for row in result.curve],
        }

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
        self._past: list[np.ndarray] = []  # the episode's newest frames (memory), the first of them
        self._first_frame: np.ndarray | None = None
        self._seen = 0
        if self.uses_imu and getattr(self, "_online_dt", None) is not None:  # (not yet fitted: observe() says so)
            if self._online_imu is None:
                self._online_imu = OnlineImuFeatures(self.ekf_params(self._online_dt))
            self._online_imu.reset()
        if self.base is not None:
            self.base.start_episode()

    def observe(self, obs: Observation, action: np.ndarray) -> None:
        if self.uses_ground:
            raise RuntimeError(
                f"{self.name or type(self).__name__}: a friction oracle reads the privileged ground under the feet; it is an "
                "offline bound on prediction accuracy and cannot observe a live episode (leave it out of stages.control.controllers)"
            )
        if self.frames_mode == "shuffled":
            raise RuntimeError(
                f"{self.name or type(self).__name__}: a model trained on shuffled frames is an offline control for prediction "
                "accuracy; it cannot observe a live episode (leave it out of stages.control.controllers)"
            )
        self._frames = np.asarray(obs.frames, np.uint8)
        if self.memory:
            # the same frames as offline: the newest frame k observations back, the episode's first
            # (the reset's) when fewer have been seen
            if self._first_frame is None:
                self._first_frame = self._frames[-1]
            self._past.append(self._frames[-1])
            del self._past[: max(0, len(self._past) - max(self.memory) - 1)]
            self._seen += 1
            mem = [self._past[-1 - k] if self._seen > k else self._first_frame for k in self.memory]
            self._frames = np.concatenate([self._frames, np.stack(mem)], axis=0)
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
        if self.net.training:  # (train(False) walks every submodule: 0.3 ms a call, several calls a plan)
            self.net.eval()
        if self.uses_frames and self._emb is None:
            self._emb = self._encode(self._t(self._prepare_frames(self._frames[None])))
        act = np.concatenate([np.broadcast_to(self._prev_action, (N, self.n_joints)), cands], axis=1)[None]
        extra = None
        if self.residual:
            step, span = self._base_predictions(cands)
            extra = self._base_extra(step, span)[None]
        if N > 1 and self._plan_dtype != torch.float32:
            low, dt = self._low_precision_heads(), self._plan_dtype
            o = low.heads(None if self._emb is None else self._emb.to(dt), self._t_as(self._vec, dt), self._t_as(act, dt),
                          self._t_as(extra, dt))[0].float()
        else:
            o = self.net.heads(self._emb, self._t(self._vec), self._t(act), self._t(extra))[0]
        if self.residual:
            o = o + self._t(extra[0])
        return o

    def _t_as(self, a: np.ndarray | None, dtype: torch.dtype) -> torch.Tensor | None:
        t = self._t(a)
        return None if t is None else t.to(dtype)

    def _low_precision_heads(self) -> SelfModelNet:
        """The branch and heads of :attr:`net` (no encoder) cast once to the plan dtype, for
        candidate batches. Pure bf16 weights run the CPU's bf16 matrix units directly: 4.6x the
        float32 rate on a 1536x128 @ 128x256 product, where autocast, recasting the weights on every
        call, gained 1.4x on the whole plan. Rebuilt whenever a parameter of ``net`` has changed
        (torch counts in-place updates in ``_version``) or the net was replaced; :meth:`fit` and
        :meth:`fine_tune` drop it too (a fused optimiser's update leaves ``_version`` alone)."""
        key = (self._plan_dtype, tuple(p._version for p in self.net.parameters()))
        cached = self._low_heads
        if cached is None or cached[0] is not self.net or cached[1] != key:
            import copy

            encoder, self.net.encoder = self.net.encoder, None
            try:
                low = copy.deepcopy(self.net).to(self._plan_dtype).eval()
            finally:
                self.net.encoder = encoder
            low.emb_dim = self.net.emb_dim
            low.aux_head = None  # (planning never reads the auxiliary head)
            cached = self._low_heads = (self.net, key, low)
        return cached[2]

    def _base_predictions(self, cands: np.ndarray) -> tuple[np.ndarray, Callable[[], np.ndarray]]:
        """The base model's step prediction of ``cands`` and a function giving its span
        prediction: a torch base answers both from one pass of its network."""
        base = self.base
        if isinstance(base, TorchSelfModel):
            o = base._outputs(cands).cpu().numpy()
            step = base.y_norm.invert(o[:, :6])
            return step, (lambda: base.s_norm.invert(o[:, 6:])) if base.span > 1 else (lambda: step)
        return base.predict(cands), lambda: base.predict_span(cands)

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
            **({"n_feet": self.n_feet} if self.uses_ground else {}),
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
            raise ArtifactError(f"{path}: checkpoint configuration does not fit {cls.__name__}.config_cls "
                                f"({cls.config_cls.__name__}): {problems}; a checkpoint of an older version: train the model again; "
                                "a subclass with a configuration of its own: set its config_cls to that class")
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
            model.n_feet = int(meta["n_feet"]) if model.uses_ground else 0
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
