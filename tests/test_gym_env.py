"""The Gymnasium adapter passes gymnasium's own env_checker, on a tiny fake simulator and on dart."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")
from gymnasium.utils.env_checker import check_env  # noqa: E402

from egoframe.gym_env import EgoframeEnv, forward_progress  # noqa: E402
from egoframe.interfaces import Simulator, WorldKnobs  # noqa: E402
from egoframe.records import Observation  # noqa: E402


class TinySim(Simulator):
    """A deterministic 3-joint 'robot' that walks forward by the mean action and falls when
    the first joint is pushed hard for long."""

    n_joints = 3
    control_dt = 0.25
    frames_per_step = 2
    imu_samples_per_step = 4
    frame_shape = (8, 10)

    def __init__(self):
        self.knobs = WorldKnobs()
        self.texture = None
        self.closed = False

    def set_texture(self, texture):
        self.texture = texture

    def _obs(self, motion, fallen=False):
        f = self.rng.integers(0, 256, (self.frames_per_step, *self.frame_shape), dtype=np.uint8)
        if self.frame_hook is not None:
            f = np.stack([self.frame_hook(x, self.t, i) for i, x in enumerate(f)])
        imu = self.rng.normal(0, 1, (self.imu_samples_per_step, 6))
        pose = np.array([0.0, self.y, 0.1, 1.0, 0.0, 0.0, 0.0])
        return Observation(f, imu, self.q, pose, motion, fallen=fallen)

    def reset(self, seed):
        self.rng = np.random.default_rng(seed)
        self.t, self.y, self.push = 0, 0.0, 0
        self.q = np.zeros(self.n_joints)
        return self._obs(np.zeros(6))

    def step(self, action):
        if self.step_hook is not None:
            self.step_hook(self.t)
        a = np.asarray(action, dtype=np.float64)
        assert a.shape == (3,) and np.all(np.abs(a) <= 1)
        self.q = a * np.pi / 3 + self.rng.normal(0, self.knobs.position_noise_std, 3)
        dy = 0.01 * float(a.mean())
        self.y += dy
        self.push = self.push + 1 if a[0] > 0.95 else 0
        self.t += 1
        return self._obs(np.array([0, dy, 0, 0, 0, 0.0]), fallen=self.push >= 3)

    def close(self):
        self.closed = True


def test_check_env_fake_simulator():
    env = EgoframeEnv(TinySim())
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the checker's warnings are failures too
        check_env(env, skip_render_check=True)


def test_spaces_reward_termination_truncation():
    env = gym.wrappers.TimeLimit(EgoframeEnv(TinySim(), render_mode="rgb_array"), max_episode_steps=5)
    assert env.observation_space["frames"].shape == (2, 8, 10)
    assert env.observation_space["imu"].shape == (4, 6)
    assert env.action_space.shape == (3,) and env.action_space.dtype == np.float32
    obs, info = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    assert "privileged_motion" in info and "motion" not in obs
    obs, r, term, trunc, info = env.step(np.full(3, 0.5, np.float32))
    assert r == pytest.approx(0.005) and not term and not trunc
    assert env.render().shape == (8, 10, 3)
    for _ in range(4):
        *_, term, trunc, _ = env.step(np.zeros(3, np.float32))
    assert trunc and not term  # TimeLimit's 5 steps reached (the adapter never truncates itself)
    env.reset(seed=0)
    outs = [env.step(np.array([1.0, 0, 0], np.float32)) for _ in range(3)]
    assert [o[2] for o in outs] == [False, False, True]  # fell on the third push
    # a custom reward
    env2 = EgoframeEnv(TinySim(), reward_fn=lambda o: -abs(float(o.motion[1])))
    env2.reset(seed=1)
    assert env2.step(np.ones(3, np.float32))[1] == pytest.approx(-0.01)
    o = Observation(np.zeros((1, 2, 2)), np.zeros((1, 6)), np.zeros(3), np.zeros(7), [0.1, 0.25, 0, 0, 0, 0.3])
    assert forward_progress(o) == 0.25  # dy, not dx or yaw
    env.close()
    assert env.unwrapped.sim.closed


def test_reset_is_deterministic_and_seeds_differ():
    env = EgoframeEnv(TinySim())
    a, _ = env.reset(seed=5)
    b, _ = env.reset(seed=5)
    c, _ = env.reset(seed=6)
    assert np.array_equal(a["frames"], b["frames"]) and not np.array_equal(a["frames"], c["frames"])


def test_with_randomizers_draws_are_reported():
    from egoframe.registry import default_registry

    reg = default_registry()
    rs = [reg.build("randomizer", "position_noise"), reg.build("randomizer", "brightness", {"at": "collect", "probability": 1.0})]
    env = EgoframeEnv(TinySim(), randomizers=rs)
    env.reset(seed=2)
    *_, info = env.step(np.zeros(3, np.float32))
    names = {d.randomizer for d in info["randomizer_draws"]}
    assert names == {"position_noise", "brightness"}
    assert env.sim.knobs.position_noise_std == 0.05
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env, skip_render_check=True)


def test_check_env_dart():
    pytest.importorskip("dartpy")
    from egoframe.registry import default_registry

    reg = default_registry()
    if "dart" not in reg.names("simulator"):
        pytest.skip("the dart simulator plugin is not available")
    sim = reg.build("simulator", "dart", {})
    tex = reg.build("texture", "rug", {"size": 256}).generate(0)
    env = EgoframeEnv(sim, texture=tex)
    check_env(env, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    assert obs["frames"].shape == (sim.frames_per_step, *sim.frame_shape)
    assert obs["frames"].std() > 0  # the textured ground is visible
    obs, r, term, trunc, info = env.step(np.zeros(sim.n_joints, np.float32))
    assert np.isfinite(r) and env.observation_space.contains(obs)


def test_registered_ids_follow_gymnasium_conventions():
    """gymnasium.make builds the registered ids with its own wrappers (passive checker, order
    enforcing, TimeLimit at 56 steps); the adapter reports truncation only through TimeLimit."""
    pytest.importorskip("dartpy")
    import egoframe.gym_env as ge

    assert {"egoframe/Dart-v0", "egoframe/A1-v0", "egoframe/Laikago-v0", "egoframe/MiniCheetah-v0"} <= set(gym.registry)
    env = gym.make("egoframe.gym_env:egoframe/Dart-v0", max_episode_steps=3,
                   simulator_config={"camera": {"width": 16, "height": 16}, "settle_substeps": 10})
    assert "TimeLimit" in str(env) and "PassiveEnvChecker" in str(env)
    env.reset(seed=0)
    flags = [env.step(np.zeros(12, np.float32))[2:4] for _ in range(3)]
    assert flags == [(False, False), (False, False), (False, True)]
    assert gym.spec("egoframe/Dart-v0").max_episode_steps == ge.EPISODE_STEPS
    from egoframe.errors import EgoframeError

    with pytest.raises(EgoframeError, match="did you mean 'rug'"):
        gym.make("egoframe/Dart-v0", texture="rugg")
