"""Per-channel normalisation (mean/std from the training rows), JSON-serialisable."""

from __future__ import annotations

from typing import Any

import attrs
import numpy as np


@attrs.frozen
class Normalizer:
    mean: np.ndarray
    std: np.ndarray
    clip: float | None = None

    @classmethod
    def fit(cls, x: np.ndarray, *, clip: float | None = None, min_std: float = 1e-6) -> Normalizer:
        x = np.asarray(x, np.float64)
        mean = x.mean(axis=0) if len(x) else np.zeros(x.shape[1:])
        std = x.std(axis=0) if len(x) else np.ones(x.shape[1:])
        std = np.where(std < min_std, 1.0, std)
        return cls(mean.astype(np.float64), std.astype(np.float64), clip)

    def apply(self, x: np.ndarray) -> np.ndarray:
        z = (np.asarray(x, np.float64) - self.mean) / self.std
        z = np.nan_to_num(z, nan=0.0, posinf=0.0, neginf=0.0)
        if self.clip is not None:
            z = np.clip(z, -self.clip, self.clip)
        return z.astype(np.float32)

    def invert(self, z: np.ndarray) -> np.ndarray:
        return np.asarray(z, np.float64) * self.std + self.mean

    def to_json(self) -> dict[str, Any]:
        return {"mean": self.mean.tolist(), "std": self.std.tolist(), "clip": self.clip}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> Normalizer:
        return cls(np.asarray(d["mean"], np.float64), np.asarray(d["std"], np.float64), d.get("clip"))
