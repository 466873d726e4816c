"""The ``mpc`` planner through the Planner contract suite, in every mode."""

from __future__ import annotations

import numpy as np
import pytest

from egoframe.errors import ConfigError
from egoframe.interfaces import Planner
from egoframe.registry import Registry
from egoframe.testing.planner import check_planner

MODES = [
    {},
    {"include_nominal": True},
    {"mode": "cem", "horizon": 3},
    {"mode": "cem", "horizon": 1, "warm_start": False},
    {"mode": "mppi", "horizon": 4, "iterations": 2},
]


@pytest.fixture(scope="module")
def registry():
    import egoframe_mpc.plugin

    reg = Registry()
    reg.register_module(egoframe_mpc.plugin, "mpc", "egoframe")
    return reg


@pytest.mark.parametrize("cfg", MODES, ids=lambda c: c.get("mode", "greedy") + str(c.get("horizon", 1)))
def test_contract(registry, cfg):
    check_planner(lambda: registry.build("planner", "mpc", cfg))


def test_greedy_is_the_reference_sampler(registry):
    """50 candidates = nominal + N(0, 0.2), clipped; one score call of shape (50, 1, 12); the argmax is executed."""
    p = registry.build("planner", "mpc")
    nominal = np.full((1, 12), 0.95)
    seen = []

    def score(seqs):
        seen.append(seqs.copy())
        return seqs[:, 0, 0]  # prefer a large first joint

    a = p.plan(score, nominal, np.random.default_rng(3))
    assert len(seen) == 1 and seen[0].shape == (50, 1, 12)
    ref = np.clip(0.95 + np.random.default_rng(3).normal(0.0, 1.0, size=(50, 1, 12)) * 0.2, -1, 1)
    np.testing.assert_allclose(seen[0], ref)
    np.testing.assert_array_equal(a, ref[np.argmax(ref[:, 0, 0]), 0])
    assert p.last_plan_seconds >= 0


def test_multistep_beats_greedy_on_a_delayed_reward(registry):
    """A reward only on the second step: a horizon-2 planner optimises it, greedy cannot see it."""
    target = np.zeros((2, 12))
    target[1] = 0.8

    def score(seqs):
        if seqs.shape[1] < 2:
            return np.zeros(seqs.shape[0])
        return -np.sum((seqs[:, 1] - target[1]) ** 2, axis=1)

    nominal = np.zeros((2, 12))
    cem = registry.build("planner", "mpc", {"mode": "cem", "horizon": 2, "iterations": 5, "candidates": 64})
    cem.plan(score, nominal, np.random.default_rng(0))
    planned = cem._prev[1]  # the planned second step
    assert np.sum((planned - 0.8) ** 2) < np.sum((nominal[1] - 0.8) ** 2) / 2


def test_warm_start_shifts_the_previous_plan(registry):
    p = registry.build("planner", "mpc", {"mode": "mppi", "horizon": 3, "sigma": 1e-9, "iterations": 1})
    p._prev = np.stack([np.full(12, 0.1), np.full(12, 0.2), np.full(12, 0.3)])
    nominal = np.full((3, 12), -0.5)
    a = p.plan(lambda s: np.zeros(len(s)), nominal, np.random.default_rng(0))
    np.testing.assert_allclose(a, 0.2, atol=1e-6)
    np.testing.assert_allclose(p._prev[-1], -0.5, atol=1e-6)
    p.reset()
    a = p.plan(lambda s: np.zeros(len(s)), nominal, np.random.default_rng(0))
    np.testing.assert_allclose(a, -0.5, atol=1e-6)


def test_config_errors(registry):
    with pytest.raises(ConfigError, match="horizon"):
        registry.build("planner", "mpc", {"mode": "greedy", "horizon": 3})
    with pytest.raises(ConfigError, match="mode"):
        registry.build("planner", "mpc", {"mode": "cme"})


class Lazy(Planner):  # ignores the score and returns out-of-range actions
    def plan(self, score, nominal, rng):
        return np.full(12, 2.0)


def test_contract_catches_a_bad_planner():
    with pytest.raises(AssertionError):
        check_planner(Lazy)


def test_action_cost_keeps_greedy_choices_near_the_nominal():
    import numpy as np

    from egoframe_mpc.config import MPCConfig
    from egoframe_mpc.planner import SamplingMPC

    nominal = np.zeros((1, 12))

    def score(seqs):  # prefers large first-joint actions, whatever the cost
        return seqs[:, 0, 0]

    free = SamplingMPC(MPCConfig(candidates=64, sigma=0.3)).plan(score, nominal, np.random.default_rng(0))
    costly = SamplingMPC(MPCConfig(candidates=64, sigma=0.3, action_cost=50.0)).plan(score, nominal, np.random.default_rng(0))
    assert free[0] > 0.3
    assert np.mean(costly**2) < np.mean(free**2)
