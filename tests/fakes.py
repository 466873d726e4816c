"""Small, fast fake components for tests (a kinematic point robot, a texture, a randomizer).

Register them in an in-memory registry with ``reg.register_module(fakes, "fakes")``. The
factories are ``"tests.fakes:..."`` strings, so spawn/Ray workers import this module by name
(pytest puts ``tests/`` on ``sys.path``; the executors pass ``sys.path`` on).

``FakeSimulator`` is a deterministic kinematic robot: each step's forward motion rewards a
trot-like coordination of the middle and outer joints, a big inner-joint spread tips it
over, and knobs (friction, torque limit, position noise) change its motion. Frames are
crops of the ground texture under the robot (plus the frame hook); the IMU is its motion
with seeded noise.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import attrs
import numpy as np

import egoframe
from egoframe.config import field
from egoframe.interfaces import Randomizer, Simulator, Texture, TextureImage, WorldKnobs
from egoframe.records import Observation, motion_target


@attrs.frozen
class FakeSimConfig:
    frame_size: int = field(16, "frame side in pixels", ge=4)
    frames_per_step: int = field(2, "frames per step", ge=1)
    imu_samples: int = field(4, "IMU samples per step", ge=1)
    stride: float = field(0.03, "metres per step of a perfect stride", gt=0)
    tip_threshold: float = field(0.85, "mean |inner action| above which the robot falls", gt=0)
    crash_marker: str = field("", "if set and the file is absent: create it and os._exit at crash_at_step")
    crash_at_step: int = field(5, "steps (summed over this process's episodes) before the planned crash", ge=0)


class FakeSimulator(Simulator):
    control_dt = 0.25

    def __init__(self, config: FakeSimConfig | None = None):
        self.config = config or FakeSimConfig()
        self.frames_per_step = self.config.frames_per_step
        self.imu_samples_per_step = self.config.imu_samples
        self.frame_shape = (self.config.frame_size, self.config.frame_size)
        self.knobs = WorldKnobs()
        self.frame_hook = None
        self.step_hook = None
        self._texture: TextureImage | None = None
        self._steps_total = 0
        self._rng = np.random.default_rng(0)
        self._prev = np.zeros(12)
        self._pose = np.array([0, 0, 0.2, 1, 0, 0, 0], float)
        self._yaw = 0.0
        self._t = 0

    def set_texture(self, texture):
        self._texture = texture

    def _pose_from(self, x, y, yaw):
        return np.array([x, y, 0.2, math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])

    def _frames(self):
        n = self.config.frame_size
        out = np.empty((self.frames_per_step, n, n), np.uint8)
        for k in range(self.frames_per_step):
            if self._texture is None:
                img = np.full((n, n), 128, np.uint8)
            else:
                g = self._texture.gray()
                ts = self._texture.texel_size
                r0 = int((self._pose[1] + self.knobs.texture_translation[1]) / ts) % g.shape[0]
                c0 = int((self._pose[0] + self.knobs.texture_translation[0]) / ts) % g.shape[1]
                rows = (r0 + np.arange(n) + k) % g.shape[0]
                cols = (c0 + np.arange(n)) % g.shape[1]
                img = g[np.ix_(rows, cols)].copy()
            if self.frame_hook is not None:
                img = self.frame_hook(img, self._t, k)
            out[k] = img
        return out

    def reset(self, seed: int) -> Observation:
        self._rng = np.random.default_rng(int(seed))
        self._yaw = float(self._rng.normal(0, 0.01))
        self._pose = self._pose_from(0.0, 0.0, self._yaw)
        self._prev = np.zeros(12)
        self._t = 0
        return Observation(
            frames=self._frames(),
            imu=self._rng.normal(0, 0.01, (self.imu_samples_per_step, 6)),
            joint_positions=np.zeros(12),
            base_pose=self._pose,
            motion=np.zeros(6),
        )

    def step(self, action) -> Observation:
        a = np.clip(np.asarray(action, np.float64), -1, 1)
        if self.step_hook is not None:
            self.step_hook(self._t)
        cfg = self.config
        if cfg.crash_marker and self._steps_total >= cfg.crash_at_step and not Path(cfg.crash_marker).exists():
            Path(cfg.crash_marker).write_text(str(os.getpid()))
            os._exit(23)
        self._steps_total += 1
        q = a + self._rng.normal(0, self.knobs.position_noise_std or 0.0, 12) * (3 / math.pi)
        mid, out, inner = q[1::3], q[2::3], q[0::3]
        pmid = self._prev[1::3]
        friction = 0.8 if self.knobs.friction is None else float(self.knobs.friction)
        torque = 1.8 if self.knobs.torque_limit is None else float(np.mean(self.knobs.torque_limit))
        # a stride: the middle joint swings back while the outer joint is extended (lifted)
        push = np.mean((pmid - mid) * (out + 1.0)) * friction * min(torque / 1.8, 1.0)
        fwd = cfg.stride * push * 2.0
        lat = 0.01 * float(np.mean(inner[:2] - inner[2:]))
        dyaw = 0.05 * float(np.mean(mid[:2] - mid[2:]) * np.mean(out))
        c, s = math.cos(self._yaw), math.sin(self._yaw)
        x = self._pose[0] + c * lat - s * fwd
        y = self._pose[1] + s * lat + c * fwd
        self._yaw += dyaw
        pose0 = self._pose
        self._pose = self._pose_from(x, y, self._yaw)
        self._prev = q
        self._t += 1
        fallen = bool(np.mean(np.abs(inner)) > cfg.tip_threshold)
        mot = motion_target(pose0, self._pose)
        imu = np.tile(np.r_[0, 0, dyaw / self.control_dt, lat, fwd, 9.81], (self.imu_samples_per_step, 1))
        imu = imu + self._rng.normal(0, 0.01, imu.shape)
        return Observation(
            frames=self._frames(), imu=imu, joint_positions=q * math.pi / 3, base_pose=self._pose, motion=mot, fallen=fallen
        )


@attrs.frozen
class FakeTextureConfig:
    size: int = field(64, "texture side in texels", ge=8)
    texel_size: float = field(0.01, "metres per texel", gt=0)


class FakeTexture(Texture):
    def __init__(self, config: FakeTextureConfig | None = None):
        self.config = config or FakeTextureConfig()

    def generate(self, seed: int) -> TextureImage:
        rng = np.random.default_rng(int(seed))
        n = self.config.size
        return TextureImage(rng.integers(0, 256, (n, n), dtype=np.uint8), self.config.texel_size)


@attrs.frozen
class FakeFrictionConfig:
    probability: float = field(1.0, "chance of a draw", ge=0, le=1)
    low: float = field(0.5, "lowest friction", gt=0)
    high: float = field(0.99, "highest friction", gt=0)


class FakeFriction(Randomizer):
    moment = "episode"

    def __init__(self, config: FakeFrictionConfig | None = None):
        self.config = config or FakeFrictionConfig()
        self.probability = self.config.probability

    def sample(self, rng):
        return {"friction": float(rng.uniform(self.config.low, self.config.high))}

    def apply(self, knobs, values):
        knobs.friction = values["friction"]


@attrs.frozen
class FakeBrightnessConfig:
    probability: float = field(0.5, "chance of a draw per step", ge=0, le=1)


class FakeBrightness(Randomizer):
    moment = "frame"

    def __init__(self, config: FakeBrightnessConfig | None = None):
        self.config = config or FakeBrightnessConfig()
        self.probability = self.config.probability

    def sample(self, rng):
        return {"factor": float(rng.uniform(0.5, 1.5))}

    def apply_frame(self, frame, values):
        return np.clip(frame.astype(np.float32) * values["factor"], 0, 255).astype(np.uint8)


@egoframe.hookimpl
def egoframe_register(registrar):
    registrar.add("simulator", "fake", "tests.fakes:FakeSimulator", config="tests.fakes:FakeSimConfig", description="test point robot")
    registrar.add("texture", "fake_noise", "tests.fakes:FakeTexture", config="tests.fakes:FakeTextureConfig", description="test texture")
    registrar.add("randomizer", "fake_friction", "tests.fakes:FakeFriction", config="tests.fakes:FakeFrictionConfig", description="test")
    registrar.add("randomizer", "fake_brightness", "tests.fakes:FakeBrightness", config="tests.fakes:FakeBrightnessConfig", description="test")
