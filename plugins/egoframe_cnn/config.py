"""Configuration of the visual self-models."""

from __future__ import annotations

import attrs

from egoframe.config import field
from egoframe.learn.config import TrainFields

#: the visual-input controls of :attr:`CnnConfig.frames`
FRAME_MODES = ("real", "shuffled", "blank")

#: the choices of :attr:`CnnConfig.precision`
PRECISIONS = ("auto", "bf16", "fp32")

#: preset → (input_size, channels, pair_dim, emb_dim)
PRESETS = {
    "small": (64, (8, 16, 32, 64), 128, 256),
    "large": (128, (16, 32, 64, 128), 256, 256),
}


@attrs.frozen
class CnnConfig(TrainFields):
    preset: str = field("small", "encoder size: small (64² input, 2-core CPU) or large (128² input, wider; for a GPU)", choices=tuple(PRESETS))
    input_size: int | None = field(None, "frames are average-pooled to this side before the encoder (None: the preset's)", ge=8, le=1024)
    channels: tuple[int, ...] | None = field(None, "conv channels of the per-pair encoder (None: the preset's)", ge=1, le=4096)
    pair_dim: int | None = field(None, "embedding size of one frame pair (None: the preset's)", ge=1, le=65_536)
    emb_dim: int | None = field(None, "visual embedding size after temporal fusion (None: the preset's)", ge=1, le=65_536)
    dropout: float = field(0.1, "dropout on the visual embedding", ge=0, lt=1)
    memory: tuple[int, ...] = field(
        (), "past steps whose newest frame joins the context, e.g. [4, 8, 12, 16]: the camera sees the ground 6-27 steps "
        "before the front feet reach it at 0.1 m/s (docs/world.md, 'What the camera sees'), so what the feet stand on "
        "now was seen that many steps ago (the episode's first frame stands in for steps before it)", ge=1, le=256)
    weight_decay: float = field(0.01, "AdamW decoupled weight decay", ge=0)
    max_epochs: float = field(6.0, "epoch budget (about what 360 s bought on the idle 2-core machine, now counted)", gt=0, le=10_000)
    frames: str = field(
        "real",
        "what the encoder is shown, in training, validation and prediction alike: the recorded frames ('real'), frames of "
        "another episode ('shuffled': an offline control, not usable online) or all-zero frames ('blank': the paper's "
        "'only action' control); see docs/self_models.md",
        choices=FRAME_MODES,
    )
    precision: str = field(
        "auto",
        "arithmetic of the frame encoder (convolutions and their layers; heads stay float32), in training and prediction "
        "alike: bf16 (torch autocast; docs/performance.md, 'Training' for its measured speed and accuracy), fp32, or "
        "auto (bf16 where the device computes it in hardware: an x86 CPU with AVX-512 BF16 or AMX, a CUDA GPU of compute "
        "capability >= 8; otherwise fp32), decided when the model is trained and kept in its checkpoint",
        choices=PRECISIONS,
    )
    augment: bool = field(True, "apply the scenario's training-time frame augmentation (randomizers with `at: train`); false: the ablation")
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
