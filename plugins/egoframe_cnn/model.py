"""The visual self-models (torch).

``cnn`` — the earlier feasibility trial's ``d3_pair_aux``: each of the F−1 adjacent frame pairs of the context
step (frames average-pooled to ``input_size``², each stack normalised by its own mean/std)
enters a shared encoder as two channels (frame_k, 3·(frame_{k+1} − frame_k)): 4 stride-2
convs with BatchNorm+ReLU (5×5 then 3×3), FC → ``pair_dim``; a Conv1d (kernel 2) fuses the
pair embeddings over time, FC → ``emb_dim``, dropout. The embedding joins the shared action
branch and head (:mod:`egoframe.learn.nets`) and an auxiliary head that predicts the
previous step's motion (loss weight ``aux_weight``, masked by ``prev_valid``).

By default (``base: action_only``) ``cnn`` is a *residual* on the trained, frozen
``action_only`` model: the same visual network, fed the base's normalised prediction as an
extra input, whose zero-initialised output is *added* to that prediction. It stays pure
vision + actions (a base that reads the IMU is refused). ``base: null`` gives the standalone
visual model.

``cnn_imu`` — the same residual on a base that may read the IMU (default ``imu_ekf``).
Checkpoint candidate 0 of a residual model is the base itself, so on validation it is never
worse than its base.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from egoframe.errors import ConfigError
from egoframe.learn.torch_model import TorchSelfModel

from .config import CnnConfig, CnnImuConfig


def _standardise(x: torch.Tensor, dims: tuple[int, ...]) -> torch.Tensor:
    """``(x − mean) / (std + 0.01)`` over ``dims`` (std with Bessel's correction), the two-pass
    sums written out: torch's ``std`` over several dims is ~7x slower on CPU than these means."""
    c = x - x.mean(dim=dims, keepdim=True)
    n = 1
    for d in dims:
        n *= x.shape[d]
    var = (c * c).mean(dim=dims, keepdim=True) * (n / max(n - 1, 1))
    return c / (var.sqrt() + 1e-2)


class PairEncoder(nn.Module):
    """``n_frames`` step frames as adjacent pairs, then ``n_memory`` memory frames (each the newest
    frame of an earlier step, encoded alone by the same convolutions as a pair (frame, 0))."""

    def __init__(self, n_frames: int, input_size: int, channels: tuple[int, ...], pair_dim: int, emb_dim: int, dropout: float,
                 n_memory: int = 0):
        super().__init__()
        self.input_size = int(input_size)
        self.n_memory = int(n_memory)
        self.n_pairs = max(int(n_frames) - 1, 1)
        layers: list[nn.Module] = []
        c_in = 2
        for i, c in enumerate(channels):
            k = 5 if i == 0 else 3
            layers += [nn.Conv2d(c_in, c, k, stride=2, padding=k // 2, bias=False), nn.BatchNorm2d(c), nn.ReLU(inplace=True)]
            c_in = c
        self.convs = nn.Sequential(*layers)
        side = self.input_size
        for _ in channels:
            side = (side + 1) // 2  # stride 2, "same" padding
        flat = c_in * side * side
        self.pair_fc = nn.Sequential(nn.Linear(flat, pair_dim), nn.ReLU(inplace=True))
        self.k = min(2, self.n_pairs)
        self.temporal = nn.Sequential(nn.Conv1d(pair_dim, pair_dim, self.k), nn.ReLU(inplace=True))
        self.out = nn.Sequential(nn.Linear(pair_dim * (self.n_pairs - self.k + 1 + self.n_memory), emb_dim), nn.ReLU(inplace=True),
                                 nn.Dropout(dropout))

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        if self.n_memory:
            frames, memory = frames[:, :-self.n_memory], frames[:, -self.n_memory:]
        x = frames.float() * (1.0 / 255.0)
        B, Fn, H, W = x.shape
        if H != self.input_size or W != self.input_size:
            x = F.adaptive_avg_pool2d(x, self.input_size)
        x = _standardise(x, (1, 2, 3))
        if Fn < 2:
            x = torch.cat([x, x], dim=1)
        a, d = x[:, :-1], 3.0 * (x[:, 1:] - x[:, :-1])
        P = a.shape[1]
        pairs = torch.stack([a, d], dim=2).reshape(B * P, 2, self.input_size, self.input_size)
        e = self.pair_fc(self.convs(pairs).flatten(1)).reshape(B, P, -1)
        t = self.temporal(e.transpose(1, 2)).flatten(1)
        if self.n_memory:
            m = memory.float() * (1.0 / 255.0)
            if m.shape[-1] != self.input_size or m.shape[-2] != self.input_size:
                m = F.adaptive_avg_pool2d(m, self.input_size)
            m = _standardise(m, (2, 3))
            singles = torch.stack([m, torch.zeros_like(m)], dim=2).reshape(B * self.n_memory, 2, self.input_size, self.input_size)
            t = torch.cat([t, self.pair_fc(self.convs(singles).flatten(1)).reshape(B, -1)], dim=1)
        return self.out(t)


def pool_frames(frames: np.ndarray, size: int) -> np.ndarray:
    """Average-pool uint8 frames (n, F, H, W) to ``size``² float32 when H and W are multiples of
    it; frames of another side come back unchanged (the encoder's adaptive pooling takes them).

    The block sums are exact integers (uint16 up to 257 pixels a block, else int32), divided once:
    the same float32 values as ``mean(dtype=float32)`` over the blocks, about 4x faster."""
    frames = np.asarray(frames)
    n, f, h, w = frames.shape
    if (h == size and w == size) or h % size or w % size:
        return frames
    kh, kw = h // size, w // size
    if frames.dtype != np.uint8:
        return frames.reshape(n, f, size, kh, size, kw).mean(axis=(3, 5), dtype=np.float32)
    acc = np.zeros((n, f, size, size), np.uint16 if kh * kw <= 257 else np.int32)
    for i in range(kh):
        for j in range(kw):
            acc += frames[:, :, i::kh, j::kw]
    return acc.astype(np.float32) / np.float32(kh * kw)


def _reads_imu(model) -> bool:
    """Whether a self-model, or any base under it, reads the IMU."""
    while model is not None:
        if model.uses_imu:  # declared on the SelfModel interface
            return True
        model = model.base
    return False


class CnnModel(TorchSelfModel):
    """Egocentric visual self-model (see the module docstring)."""

    name = "cnn"
    uses_frames: ClassVar[bool] = True
    config_cls: ClassVar[type] = CnnConfig
    #: whether the base may read the IMU (not for ``cnn``: it stays pure vision + actions)
    imu_base_allowed: ClassVar[bool] = False

    @property
    def residual(self) -> bool:
        """A residual on a frozen base model unless the config says ``base: null``."""
        return getattr(self.config, "base", None) is not None

    @classmethod
    def _checkpoint_config(cls, config: dict) -> dict:
        # a cnn checkpoint written before the `base` option existed is the standalone model
        if cls.config_cls is CnnConfig and "base" not in config:
            config = {**config, "base": None}
        # one written before `precision` existed was trained, and is run, in float32
        if "precision" not in config:
            config = {**config, "precision": "fp32"}
        return config

    def set_base(self, base) -> None:
        if not self.residual:
            raise ConfigError(f"{self.name or type(self).__name__}: base: null configures the standalone visual model; it takes no base model")
        if not self.imu_base_allowed and _reads_imu(base):
            raise ConfigError(
                f"{self.name or type(self).__name__}: base model '{base.name or '?'}' reads the IMU; "
                "cnn is the pure visual model (use cnn_imu for vision + IMU)"
            )
        super().set_base(base)

    def _prepare_frames(self, frames):
        """Average-pool to input_size² in numpy when the side is a multiple of it (the loader
        thread does this during training); otherwise the encoder's adaptive pooling does it."""
        size = self.config.resolved()[0]
        return pool_frames(frames, size)

    def _make_encoder(self, frame_shape):
        size, ch, pd, ed = self.config.resolved()
        return PairEncoder(frame_shape[0], size, ch, pd, ed, self.config.dropout, n_memory=len(self.memory)), ed


class CnnImuModel(CnnModel):
    """Visual residual on a trained, frozen base model (``set_base``; embedded in the checkpoint)."""

    name = "cnn_imu"
    config_cls: ClassVar[type] = CnnImuConfig
    imu_base_allowed: ClassVar[bool] = True
