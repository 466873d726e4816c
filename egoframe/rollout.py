"""The episode runner: one seeded episode of a simulator under a policy."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .interfaces import Simulator
from .randomization import RandomizationSchedule
from .records import EpisodeRecord, Observation

#: ``policy(t, last_observation) -> action`` (normalised, shape (n_joints,))
Policy = Callable[[int, Observation], np.ndarray]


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
    """Run one episode: randomizer draws, ``sim.reset(seed)``, then up to ``max_steps`` steps.

    The episode ends early when an observation is ``done`` (a fall or unstable physics).
    The texture must already be set on ``sim`` (``World.use_texture``); ``texture_name`` and
    ``texture_seed`` only go into the record. Returns ``(observations, actions, record)``
    with ``observations[0]`` the reset observation and ``actions[k]`` the (clipped) action
    that produced ``observations[k + 1]``. With ``keep_observations=False`` only the reset
    and the last observation are returned (``actions`` is still complete).
    """
    if schedule is not None:
        schedule.begin_episode(int(seed))
    obs = sim.reset(int(seed))
    observations = [obs]
    actions: list[np.ndarray] = []
    fell = unstable = False
    for t in range(int(max_steps)):
        a = np.clip(np.asarray(policy(t, obs), dtype=np.float64), -1.0, 1.0)
        obs = sim.step(a)
        actions.append(a)
        if keep_observations:
            observations.append(obs)
        if obs.done:
            fell, unstable = bool(obs.fallen), bool(obs.unstable)
            break
    if not keep_observations and actions:
        observations.append(obs)
    record = EpisodeRecord(
        episode=int(episode_index),
        seed=int(seed),
        texture=texture_name,
        texture_seed=int(texture_seed),
        steps=len(actions),
        fell=fell,
        unstable=unstable,
        draws=tuple(schedule.draws) if schedule is not None else (),
    )
    return observations, actions, record
