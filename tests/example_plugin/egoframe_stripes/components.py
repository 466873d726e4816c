"""The components of the example plugin."""

import attrs
import numpy as np

from egoframe.config import field
from egoframe.interfaces import Task, TaskState, Texture, TextureImage


@attrs.frozen
class StripesConfig:
    size: int = field(512, "texture side in texels", ge=16, le=8192)
    texel_size: float = field(0.005, "metres per texel", gt=0)
    stripes: int = field(32, "number of stripes across the tile", ge=1)


class StripesTexture(Texture):
    def __init__(self, config: StripesConfig):
        self.config = config

    def generate(self, seed: int) -> TextureImage:
        rng = np.random.default_rng(seed)
        c = self.config
        edges = np.sort(rng.integers(0, c.size, size=c.stripes))
        levels = rng.integers(20, 235, size=c.stripes + 1)
        column = levels[np.searchsorted(edges, np.arange(c.size), side="right") % len(levels)]
        # the last stripe wraps onto the first, so the tile repeats seamlessly
        column[column.size - (c.size - edges[-1]) :] = levels[0]
        column[: edges[0]] = levels[0]
        pixels = np.broadcast_to(column.astype(np.uint8), (c.size, c.size)).copy()
        return TextureImage(pixels=pixels, texel_size=c.texel_size)


@attrs.frozen
class StandStillConfig:
    yaw_weight: float = field(0.1, "weight of |dyaw| in the step reward", ge=0)
    a: float = field(10.0, "weight of the net displacement in the episode score", ge=0)


class StandStillTask(Task):
    # any step, any way, is worse than none (the contract suite checks it)
    reward_signs = {"dx": 0.0, "dy": 0.0, "dyaw": 0.0}
    score_signs = {"x": 0.0, "y": 0.0, "yaw": 0.0}

    def __init__(self, config: StandStillConfig):
        self.config = config

    def reward(self, motion: np.ndarray, state: TaskState) -> np.ndarray:
        m = np.asarray(motion, dtype=np.float64)
        return -(np.abs(m[:, 0]) + np.abs(m[:, 1])) - self.config.yaw_weight * np.abs(m[:, 5])

    def score(self, x: float, y: float, yaw: float) -> float:
        return float(-self.config.a * np.hypot(x, y) - abs(yaw))
