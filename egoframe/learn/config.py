"""Training fields shared by every torch self-model's config class (subclass :class:`TrainFields`)."""

from __future__ import annotations

import attrs

from ..config import field


@attrs.frozen
class TrainFields:
    """Optimiser, budget, checkpointing and device settings (same protocol for every model)."""

    lr: float = field(1e-3, "peak learning rate of Adam(W) (Table 2 says 1e-4; see docs/self_models.md for the measured choice)", gt=0)
    lr_schedule: str = field("cosine", "learning-rate schedule over the budget", choices=("cosine", "constant"))
    weight_decay: float = field(0.0, "AdamW decoupled weight decay (0 = plain Adam)", ge=0)
    batch_size: int = field(128, "training batch size (Table 2: 128)", ge=1, le=65536)
    max_seconds: float | None = field(
        None,
        "wall-clock cap on training in seconds; off (null) by default, because a run that hits it depends on the machine's "
        "speed and load: its report says 'budget-limited: not reproducible'",
        gt=0,
    )
    max_epochs: float = field(50.0, "epoch budget (passes over the training rows)", gt=0)
    patience: int = field(8, "stop after this many validations without improvement", ge=1, le=100000)
    eval_every_samples: int | None = field(None, "validate every this many training samples (None: once per epoch, at most every 20k)", ge=1, le=10**9)
    val_max_rows: int = field(4000, "validation rows used for checkpoint selection (evenly spaced subset)", ge=1, le=10**7)
    chunk_rows: int = field(4096, "rows per contiguous read chunk of the memory-mapped dataset", ge=1, le=10**7)
    device: str = field("auto", "torch device: auto (CUDA when present), cpu or cuda", choices=("auto", "cpu", "cuda"))
    clip_sigma: float = field(5.0, "clip normalised input features to ±this many std (imu_sweep: prevents divergence blow-ups)", gt=0)
    aux_weight: float = field(0.5, "weight of the auxiliary previous-motion loss (visual models only)", ge=0)
    span: int = field(
        3,
        "also learn the motion over this many control steps starting with the candidate action (1: the next step "
        "only, the reference's model); MPC scores candidates on it (stages.control.score_on), see egoframe/learn/span.py",
        ge=1,
        le=100,
    )
    span_weight: float = field(1.0, "weight of the span-motion loss (and of its share of the validation loss)", ge=0)
