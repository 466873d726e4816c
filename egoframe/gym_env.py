"""A Gymnasium environment over any egoframe :class:`~egoframe.interfaces.Simulator`.

::

    from egoframe.gym_env import EgoframeEnv
    sim = registry.build("simulator", "dart", {})
    env = EgoframeEnv(sim, texture=registry.build("texture", "grass").generate(0), max_steps=200)
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

Gymnasium is an optional extra (``pip install egoframe[gym]``); it is imported when this
module is imported, never by the core.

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
* **terminated** when the robot falls (|roll| or |pitch| beyond the limit) or the physics turns
  unstable; **truncated** after ``max_steps`` control steps.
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
        max_steps: int = 200,
        render_mode: str | None = None,
        include_training_augmentation: bool = False,
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        if max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {max_steps}")
        self.sim = sim
        self.reward_fn = reward_fn or forward_progress
        self.max_steps = int(max_steps)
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
        if self._schedule is not None:
            self._schedule.begin_episode(episode_seed)
        o = self.sim.reset(episode_seed)
        self._steps = 0
        self._last = o
        return self._obs(o), self._info(o)

    def step(self, action):
        if self._last is None:
            raise RuntimeError("call reset() before step()")
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(self.action_space.shape), -1.0, 1.0)
        o = self.sim.step(a)
        self._steps += 1
        self._last = o
        reward = float(self.reward_fn(o))
        terminated = bool(o.fallen or o.unstable)
        truncated = bool(self._steps >= self.max_steps and not terminated)
        return self._obs(o), reward, terminated, truncated, self._info(o)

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
