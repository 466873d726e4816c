"""A Gymnasium environment over any egoframe :class:`~egoframe.interfaces.Simulator`.

::

    import gymnasium
    env = gymnasium.make("egoframe.gym_env:egoframe/A1-v0")   # or Dart-v0, Laikago-v0, MiniCheetah-v0
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

or, around a simulator built any other way::

    from egoframe.gym_env import EgoframeEnv
    env = gymnasium.wrappers.TimeLimit(EgoframeEnv(sim, texture=texture), max_episode_steps=56)

Gymnasium is an optional extra (``pip install egoframe[gym]``); it is imported when this
module is imported, never by the core.

* **registered ids** — ``egoframe/Dart-v0`` (the built-in robot) and one per robot preset
  (``egoframe/A1-v0``, ``egoframe/Laikago-v0``, ``egoframe/MiniCheetah-v0``; they need the
  robots extra), registered when this module is imported — ``gymnasium.make`` imports it
  itself for an id written ``"egoframe.gym_env:egoframe/A1-v0"`` (gymnasium ≥ 1.0 loads no
  plugin entry points) — so that ``gymnasium.make`` applies its own wrappers: the passive
  environment checker, order enforcing and ``TimeLimit`` (56 steps = 14 s, the control stage's
  episode; ``gymnasium.make(id, max_episode_steps=N)`` changes it). Keyword arguments of
  ``make`` reach :func:`make_env` (``texture``, ``texture_seed``, ``simulator_config``,
  ``randomizers``, ``render_mode``).

* **observation** — ``Dict(frames=Box(0, 255, (F, H, W), uint8), imu=Box((S, 6), float32),
  joints=Box((n_joints,), float32))``: what the robot senses, nothing privileged. IMU and
  joint boxes are unbounded (± the largest float32, so gymnasium does not warn about ±inf).
* **action** — ``Box(-1, 1, (n_joints,), float32)``; the simulator maps it to joint targets.
* **reward** — a callable ``reward_fn(observation) -> float`` on the
  :class:`~egoframe.records.Observation` of the step. The default is forward progress, the
  step's privileged ``motion[1]`` (dy, metres along the heading at the step's start). A
  *simulator* reward may use ground truth (that is what a simulator is for); the policy only
  ever sees the sensed observation above. ``info`` carries the privileged ``base_pose`` and
  ``motion`` for analysis, under names that say so.
* **terminated** when the robot falls (tilted beyond the limit, or sunk below the fall height)
  or the physics turns unstable. The adapter itself never truncates: the episode length is
  gymnasium's ``TimeLimit`` wrapper's (applied by ``gymnasium.make``), as the conventions ask.
* ``reset(seed=s)`` is deterministic: the episode seed (simulator reset and randomizer draws)
  comes from the environment's seeded generator.
* Randomizers (optional) run through :class:`~egoframe.randomization.RandomizationSchedule`,
  their draws of the episode are in ``info["randomizer_draws"]`` after reset and each step.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .interfaces import Randomizer, Simulator, TextureImage
from .records import Observation
from .rollout import begin_episode, take_step

RewardFn = Callable[[Observation], float]


def forward_progress(obs: Observation) -> float:
    """Default reward: the step's forward displacement dy (PRIVILEGED ground truth), metres."""
    return float(obs.motion[1])


class EgoframeEnv(gym.Env):
    """Gymnasium adapter for an egoframe simulator (see the module docstring)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(
        self,
        sim: Simulator,
        *,
        texture: TextureImage | None = None,
        randomizers: Sequence[Randomizer] = (),
        reward_fn: RewardFn | None = None,
        render_mode: str | None = None,
        include_training_augmentation: bool = False,
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.sim = sim
        self.reward_fn = reward_fn or forward_progress
        self.render_mode = render_mode
        self.metadata = dict(self.metadata, render_fps=max(1, round(1.0 / float(sim.control_dt))))
        if texture is not None:
            sim.set_texture(texture)
        self._schedule = None
        if randomizers:
            from .randomization import RandomizationSchedule

            self._schedule = RandomizationSchedule(
                sim, list(randomizers), include_training_augmentation=include_training_augmentation
            )
        f, (h, w), s, n = sim.frames_per_step, sim.frame_shape, sim.imu_samples_per_step, sim.n_joints
        big = float(np.finfo(np.float32).max)  # unbounded, but finite (gymnasium warns on ±inf)
        self.observation_space = spaces.Dict(
            {
                "frames": spaces.Box(0, 255, (f, h, w), np.uint8),
                "imu": spaces.Box(-big, big, (s, 6), np.float32),
                "joints": spaces.Box(-big, big, (n,), np.float32),
            }
        )
        self.action_space = spaces.Box(-1.0, 1.0, (n,), np.float32)
        self._steps = 0
        self._last: Observation | None = None

    # ------------------------------------------------------------------ helpers
    def _obs(self, o: Observation) -> dict[str, np.ndarray]:
        return {
            "frames": np.array(o.frames, dtype=np.uint8),
            "imu": np.array(o.imu, dtype=np.float32),
            "joints": np.array(o.joint_positions, dtype=np.float32),
        }

    def _info(self, o: Observation) -> dict[str, Any]:
        info: dict[str, Any] = {
            "privileged_base_pose": np.array(o.base_pose),
            "privileged_motion": np.array(o.motion),
            "fallen": bool(o.fallen),
            "unstable": bool(o.unstable),
            "step": self._steps,
        }
        if self._schedule is not None:
            info["randomizer_draws"] = list(self._schedule.draws)
        return info

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        episode_seed = int(self.np_random.integers(0, 2**63 - 1))
        if options and "texture" in options:
            self.sim.set_texture(options["texture"])
        o = begin_episode(self.sim, self._schedule, episode_seed)  # the episode start of every egoframe loop
        self._steps = 0
        self._last = o
        return self._obs(o), self._info(o)

    def step(self, action):
        if self._last is None:
            raise RuntimeError("call reset() before step()")
        _a, o = take_step(self.sim, np.asarray(action, dtype=np.float64).reshape(self.action_space.shape))
        self._steps += 1
        self._last = o
        reward = float(self.reward_fn(o))
        terminated = bool(o.fallen or o.unstable)
        return self._obs(o), reward, terminated, False, self._info(o)

    def render(self):
        """``rgb_array``: the last camera frame of the last step as (H, W, 3) uint8."""
        if self.render_mode != "rgb_array":
            return None
        if self._last is None:
            h, w = self.sim.frame_shape
            return np.zeros((h, w, 3), np.uint8)
        return np.repeat(np.asarray(self._last.frames[-1], np.uint8)[..., None], 3, axis=-1)

    def close(self):
        self.sim.close()


#: registered id → the simulator plugin it builds
ROBOT_IDS = {"egoframe/Dart-v0": "dart", "egoframe/A1-v0": "a1", "egoframe/Laikago-v0": "laikago",
             "egoframe/MiniCheetah-v0": "mini_cheetah"}
#: the registered ids' episode length: the control stage's 56 steps (14 s at 0.25 s per step)
EPISODE_STEPS = 56


def make_env(robot: str = "dart", *, texture: str | None = "grass", texture_seed: int = 0,
             simulator_config: dict | None = None, randomizers: Sequence[str] = (),
             render_mode: str | None = None, reward_fn: RewardFn | None = None) -> EgoframeEnv:
    """An :class:`EgoframeEnv` built from registered plugins: the ``robot`` simulator (with
    ``simulator_config`` overrides), the ``texture`` plugin's tile ``texture_seed`` (None: a
    plain ground) and the named randomizers with their default settings. The entry point of
    the registered ids; errors name the plugin and its valid choices (``ConfigError``)."""
    from .errors import PluginError
    from .registry import default_registry
    from .testing.texture import texture_image_problem

    reg = default_registry()
    sim = reg.build("simulator", robot, dict(simulator_config or {}))
    tex = reg.build("texture", texture, {}).generate(int(texture_seed)) if texture is not None else None
    if tex is not None and (problem := texture_image_problem(tex)) is not None:
        raise PluginError(f"texture {texture!r}: generate({int(texture_seed)}) returned an unusable image: {problem}")
    rs = [reg.build("randomizer", name, {}) for name in randomizers]
    return EgoframeEnv(sim, texture=tex, randomizers=rs, reward_fn=reward_fn, render_mode=render_mode)


def register_envs() -> None:
    """Register :data:`ROBOT_IDS` with gymnasium (done when this module is imported; again is a no-op)."""
    for env_id, robot in ROBOT_IDS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point="egoframe.gym_env:make_env", kwargs={"robot": robot},
                         max_episode_steps=EPISODE_STEPS)


register_envs()
