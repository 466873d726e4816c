"""Tiny fakes for control-loop tests: a kinematic simulator, a linear self-model, a gait.

FakeSim moves the torso by a known linear map of the action (plus seeded noise), so a model
that knows the map is "perfect" and MPC with it must beat the open-loop gait.
"""

from __future__ import annotations

from pathlib import Path

import attrs
import numpy as np

import egoframe
from egoframe.config import field
from egoframe.interfaces import FitReport, GaitGenerator, Randomizer, SelfModel, Simulator, WorldKnobs
from egoframe.records import Observation, motion_target

N = 12


def true_motion(action: np.ndarray) -> np.ndarray:
    """(N, 12) actions → (N, 6) body motion of the fake world (before noise)."""
    a = np.atleast_2d(np.asarray(action, dtype=np.float64))
    m = np.zeros((a.shape[0], 6))
    m[:, 0] = 0.02 * (a[:, 0] - a[:, 1])  # lateral
    m[:, 1] = 0.05 * a[:, 0:6].mean(axis=1)  # forward
    m[:, 5] = 0.1 * a[:, 6:12].mean(axis=1)  # yaw
    return m


def yaw_quat(yaw: float) -> np.ndarray:
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


@attrs.frozen
class FakeSimConfig:
    noise: float = field(0.002, "std of the motion noise, m or rad")
    fall_at: int = field(-1, "step at which the robot falls (-1: never)")


class FakeSim(Simulator):
    #: class-level log of (seed, friction, start pose) at every reset, for tests
    log: list = []
    frame_shape = (8, 8)
    imu_samples_per_step = 6

    def __init__(self, config: FakeSimConfig | None = None):
        self.config = config or FakeSimConfig()
        self.knobs = WorldKnobs()
        self.texture = None
        self._rng = None

    def set_texture(self, texture):
        self.texture = texture

    def _obs(self, motion, fallen=False):
        F = self.frames_per_step
        frames = []
        for i in range(F):
            f = self._rng.integers(0, 255, size=self.frame_shape, dtype=np.uint8)
            if self.frame_hook is not None:
                f = self.frame_hook(f, self._t, i)
            frames.append(f)
        pose = np.concatenate([[self._x, self._y, 0.1], yaw_quat(self._yaw)])
        return Observation(
            frames=np.stack(frames),
            imu=self._rng.normal(size=(self.imu_samples_per_step, 6)),
            joint_positions=np.zeros(N),
            base_pose=pose,
            motion=motion,
            fallen=fallen,
        )

    def reset(self, seed):
        self._rng = np.random.default_rng([int(seed), 7])
        self._t = 0
        self._x, self._y = self._rng.uniform(-1, 1, size=2)
        self._yaw = float(self._rng.uniform(-np.pi, np.pi))
        self._gain = 1.0 if self.knobs.friction is None else float(self.knobs.friction)
        FakeSim.log.append((int(seed), self.knobs.friction, (self._x, self._y, self._yaw)))
        return self._obs(np.zeros(6))

    def step(self, action):
        if self.step_hook is not None:
            self.step_hook(self._t)
        a = np.asarray(action, dtype=np.float64)
        assert a.shape == (N,) and np.all(np.abs(a) <= 1.0)
        m = true_motion(a)[0] * self._gain + self._rng.normal(0, self.config.noise, 6) * [1, 1, 0, 0, 0, 1]
        pose0 = np.concatenate([[self._x, self._y, 0.1], yaw_quat(self._yaw)])
        c, s = np.cos(self._yaw), np.sin(self._yaw)
        self._x += c * m[0] - s * m[1]
        self._y += s * m[0] + c * m[1]
        self._yaw += m[5]
        self._t += 1
        pose1 = np.concatenate([[self._x, self._y, 0.1], yaw_quat(self._yaw)])
        return self._obs(motion_target(pose0, pose1), fallen=self._t == self.config.fall_at)


@attrs.frozen
class FakeModelConfig:
    yaw_bias: float = field(0.0, "added to every predicted dyaw, rad")
    scale: float = field(1.0, "multiplies the predicted motion (0: a model that knows nothing)")


class FakeModel(SelfModel):
    """Knows the fake world's linear map (times ``scale``); reads only the frames."""

    def __init__(self, config: FakeModelConfig | None = None):
        self.config = config or FakeModelConfig()
        self.seen: list = []
        self.predict_calls = 0

    def fit(self, dataset, train_rows, val_rows, *, seed, progress=None, log_dir=None):
        return FitReport(0.0, 0.0, 0, 0.0, 0.0)

    def predict_rows(self, dataset, rows):
        return np.zeros((len(rows), 6))

    def start_episode(self):
        self.seen = []

    def observe(self, obs, action):
        _ = obs.frames.mean(), obs.imu.shape, obs.joint_positions
        self.seen.append((type(obs).__name__, np.array(action)))

    def predict(self, candidates):
        self.predict_calls += 1
        m = true_motion(candidates) * self.config.scale
        m[:, 5] += self.config.yaw_bias
        return m

    def save(self, path: Path):
        Path(path).write_text("fake")

    @classmethod
    def load(cls, path):
        return cls()


class CheatingModel(FakeModel):
    """Reads the true pose: the control loop must stop it."""

    def observe(self, obs, action):
        self.pose = obs.base_pose


@attrs.frozen
class FakeGaitConfig:
    amplitude: float = field(0.4, "amplitude of every joint")


class FakeGait(GaitGenerator):
    def __init__(self, config: FakeGaitConfig | None = None):
        self.config = config or FakeGaitConfig()
        self.params = np.array([0.1, 0.0])  # offset, yaw offset

    @property
    def n_params(self):
        return 2

    def action(self, t, params=None):
        p = self.params if params is None else params
        ph = 2 * np.pi * t / 8 + np.arange(N)
        a = p[0] + self.config.amplitude * np.sin(ph)
        a[6:] += p[1]
        return np.clip(a, -1, 1)

    def random_params(self, rng):
        return rng.uniform(-0.2, 0.2, 2)

    def optimize(self, evaluate, rng, *, generations, wall_time_s=None, progress=None):
        raise NotImplementedError


@attrs.frozen
class FakeFrictionConfig:
    low: float = field(0.5, "lower bound")


class FakeFriction(Randomizer):
    moment = "episode"

    def __init__(self, config: FakeFrictionConfig | None = None):
        self.config = config or FakeFrictionConfig()

    def sample(self, rng):
        return {"friction": float(rng.uniform(self.config.low, 0.99))}

    def apply(self, knobs, values):
        knobs.friction = values["friction"]


@attrs.frozen
class FakeTextureConfig:
    size: int = field(16, "texels")


class FakeTexture:
    name = ""

    def __init__(self, config=None):
        self.config = config or FakeTextureConfig()

    def generate(self, seed):
        from egoframe.interfaces import TextureImage

        rng = np.random.default_rng(seed)
        return TextureImage(rng.integers(0, 255, (self.config.size,) * 2, dtype=np.uint8), 0.01)


class FakePlugin:
    """Registers the fakes (pass to ``Registry.register_module``)."""

    @staticmethod
    @egoframe.hookimpl
    def egoframe_register(registrar):
        m = "tests.control_fakes"
        registrar.add("simulator", "fakesim", f"{m}:FakeSim", config=f"{m}:FakeSimConfig")
        registrar.add("self_model", "fakemodel", f"{m}:FakeModel", config=f"{m}:FakeModelConfig")
        registrar.add("gait", "fakegait", f"{m}:FakeGait", config=f"{m}:FakeGaitConfig")
        registrar.add("randomizer", "fakefriction", f"{m}:FakeFriction", config=f"{m}:FakeFrictionConfig")
        registrar.add("texture", "faketexture", f"{m}:FakeTexture", config=f"{m}:FakeTextureConfig")
