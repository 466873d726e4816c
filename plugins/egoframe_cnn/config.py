"""Configuration of the visual self-models."""

from __future__ import annotations

import attrs

from egoframe.config import field
from egoframe.learn.config import TrainFields

#: preset → (input_size, channels, pair_dim, emb_dim)
PRESETS = {
    "small": (64, (8, 16, 32, 64), 128, 256),
    "large": (128, (16, 32, 64, 128), 256, 256),
}


@attrs.frozen
class CnnConfig(TrainFields):
    preset: str = field("small", "encoder size: small (64² input, 2-core CPU) or large (128² input, wider; for a GPU)", choices=tuple(PRESETS))
    input_size: int | None = field(None, "frames are average-pooled to this side before the encoder (None: the preset's)", ge=8)
    channels: tuple[int, ...] | None = field(None, "conv channels of the per-pair encoder (None: the preset's)", ge=1)
    pair_dim: int | None = field(None, "embedding size of one frame pair (None: the preset's)", ge=1)
    emb_dim: int | None = field(None, "visual embedding size after temporal fusion (None: the preset's)", ge=1)
    dropout: float = field(0.1, "dropout on the visual embedding", ge=0, lt=1)
    weight_decay: float = field(0.01, "AdamW decoupled weight decay", ge=0)
    max_seconds: float | None = field(360.0, "wall-clock training budget in seconds (None: epochs only)", gt=0)
    max_epochs: float = field(30.0, "epoch budget", gt=0)
    base: str | None = field(
        "action_only",
        "key (in the scenario's `models:`) of the trained, frozen base model this visual model is a zero-initialised residual on "
        "(default action_only: cnn = action_only + visual correction, no IMU); null: the standalone visual model",
    )

    def resolved(self) -> tuple[int, tuple[int, ...], int, int]:
        size, ch, pd, ed = PRESETS[self.preset]
        return (
            self.input_size or size,
            tuple(self.channels) if self.channels else ch,
            self.pair_dim or pd,
            self.emb_dim or ed,
        )


@attrs.frozen
class CnnImuConfig(CnnConfig):
    base: str = field("imu_ekf", "key (in the scenario's `models:`) of the trained, frozen base model this residual corrects")
