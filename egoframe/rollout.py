"""The episode loop: one seeded episode of a simulator under a controller — the one loop every episode runs.

* :func:`run_steps` is the loop: randomizer draws and the seeded reset (:func:`begin_episode`), then
  up to ``max_steps`` steps (:func:`take_step`: the action clipped to [-1, 1]), ending early when an
  observation is ``done`` (a fall or unstable physics). It drives a :class:`StepController`.
* :func:`run_episode` runs a policy ``(t, last observation) → action`` through it (collection, the
  gait stage's rollouts, rendering: an open-loop gait is ``lambda t, obs: gait.action(t)``);
  :func:`egoframe.control.run_control_episode` runs a closed-loop
  :class:`~egoframe.control.Controller` (which sees only sensed data) through it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

from .interfaces import Simulator
from .randomization import RandomizationSchedule
from .records import EpisodeRecord, Observation

#: ``policy(t, last_observation) -> action`` (normalised, shape (n_joints,))
Policy = Callable[[int, Observation], np.ndarray]


class StepController:
    """What :func:`run_steps` drives. It is handed the simulator's full observations (privileged
    fields included): an adapter decides what its controller may read (the control loop hands its
    controllers :class:`~egoframe.control.SensedObservation` views)."""

    def start(self, obs: Observation) -> None:
        """The reset observation."""

    def act(self, t: int, obs: Observation) -> np.ndarray:
        """The action of step ``t`` (``obs``: the latest observation); the loop clips it to [-1, 1]."""
        raise NotImplementedError

    def stepped(self, t: int, obs: Observation, action: np.ndarray) -> None:
        """Step ``t`` executed the (clipped) ``action`` and produced ``obs``; when ``obs.done`` the episode ends after this call."""


class Steps(NamedTuple):
    """What :func:`run_steps` returns: the executed (clipped) actions, the last observation and the end flags."""

    actions: list[np.ndarray]
    last: Observation
    fell: bool
    unstable: bool


def begin_episode(sim: Simulator, schedule: Any, seed) -> Observation:
    """How every episode starts: the randomizers' episode draws (``schedule`` may be None), then ``sim.reset(seed)``."""
    if schedule is not None:
        schedule.begin_episode(seed)
    return sim.reset(seed)


def take_step(sim: Simulator, action) -> tuple[np.ndarray, Observation]:
    """One control step: the action as float64 clipped to [-1, 1], and the observation it produced."""
    a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    return a, sim.step(a)


def run_steps(sim: Simulator, controller: StepController, *, seed, max_steps: int, schedule: Any = None) -> Steps:
    """The episode loop (module docstring). ``seed`` is handed to the randomizers and the reset as given."""
    obs = begin_episode(sim, schedule, seed)
    controller.start(obs)
    actions: list[np.ndarray] = []
    fell = unstable = False
    for t in range(int(max_steps)):
        a, obs = take_step(sim, controller.act(t, obs))
        actions.append(a)
        controller.stepped(t, obs, a)
        if obs.done:
            fell, unstable = bool(obs.fallen), bool(obs.unstable)
            break
    return Steps(actions, obs, fell, unstable)


class PolicyController(StepController):
    """A policy ``(t, last observation) → action`` as a :class:`StepController`; keeps the observations
    (all, or with ``keep_observations=False`` none but the reset one)."""

    def __init__(self, policy: Policy, keep_observations: bool = True):
        self.policy, self.keep = policy, bool(keep_observations)
        self.observations: list[Observation] = []

    def start(self, obs):
        self.observations = [obs]

    def act(self, t, obs):
        return self.policy(t, obs)

    def stepped(self, t, obs, action):
        if self.keep:
            self.observations.append(obs)


def run_episode(
    sim: Simulator,
    schedule: RandomizationSchedule | None,
    policy: Policy,
    *,
    seed: int,
    max_steps: int,
    texture_name: str = "",
    texture_seed: int = 0,
    episode_index: int = 0,
    keep_observations: bool = True,
) -> tuple[list[Observation], list[np.ndarray], EpisodeRecord]:
    """Run one episode of ``policy``: randomizer draws, ``sim.reset(seed)``, then up to ``max_steps`` steps.

    The episode ends early when an observation is ``done`` (a fall or unstable physics).
    The texture must already be set on ``sim`` (``World.use_texture``); ``texture_name`` and
    ``texture_seed`` only go into the record. Returns ``(observations, actions, record)``
    with ``observations[0]`` the reset observation and ``actions[k]`` the (clipped) action
    that produced ``observations[k + 1]``. With ``keep_observations=False`` only the reset
    and the last observation are returned (``actions`` is still complete).
    """
    ctrl = PolicyController(policy, keep_observations)
    done = run_steps(sim, ctrl, seed=int(seed), max_steps=max_steps, schedule=schedule)
    observations = ctrl.observations
    if not keep_observations and done.actions:
        observations.append(done.last)
    record = EpisodeRecord(
        episode=int(episode_index),
        seed=int(seed),
        texture=texture_name,
        texture_seed=int(texture_seed),
        steps=len(done.actions),
        fell=done.fell,
        unstable=done.unstable,
        draws=tuple(schedule.draws) if schedule is not None else (),
    )
    return observations, done.actions, record
