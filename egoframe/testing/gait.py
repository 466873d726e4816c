"""Contract suite for :class:`egoframe.interfaces.GaitGenerator` implementations.

    from egoframe.testing.gait import check_gait_generator
    def test_my_gait():
        check_gait_generator(lambda: MyGait(MyConfig()))

Checks: actions in [-1, 1] with shape (n_joints,) and deterministic; ``n_params``
consistent with ``params``, ``random_params`` and ``with_params``; ``optimize`` never ends
worse than its start on a toy objective, improves it, calls ``progress`` every
generation and sets ``params`` to the returned best; ``sample`` is clipped, seeded and
spread about σ around the gait; the generator pickles with its parameters.
"""

from __future__ import annotations

import pickle
from collections.abc import Callable

import numpy as np

from ..interfaces import GaitGenerator, GaitResult


def _toy_objective(gait: GaitGenerator, target: np.ndarray):
    """Reward: minus the squared distance of the gait's first actions from ``target``."""

    def evaluate(batch):
        out = []
        for p in batch:
            acts = np.stack([gait.action(t, np.asarray(p)) for t in range(8)])
            out.append(-float(np.sum((acts - target) ** 2)))
        return out

    return evaluate


def check_gait_generator(factory: Callable[[], GaitGenerator], *, generations: int = 15) -> None:
    g = factory()
    assert isinstance(g, GaitGenerator), f"{type(g).__name__} does not implement GaitGenerator"
    n, j = int(g.n_params), int(g.n_joints)
    assert n >= 1 and j >= 1
    assert np.asarray(g.params).shape == (n,), f"params shape {np.asarray(g.params).shape} != ({n},)"

    # actions: shape, range, determinism, params argument
    rng = np.random.default_rng(0)
    for t in range(-3, 40):
        a = g.action(t)
        assert isinstance(a, np.ndarray) and a.shape == (j,), f"action({t}) shape {getattr(a, 'shape', None)} != ({j},)"
        assert np.all(np.isfinite(a)) and a.min() >= -1.0 and a.max() <= 1.0, f"action({t}) outside [-1, 1]: {a}"
        assert np.array_equal(a, g.action(t)), "action(t) must be deterministic"
        assert np.array_equal(a, g.action(t, g.params)), "action(t) must equal action(t, params)"

    # random params valid, seeded, and usable
    p1, p2 = g.random_params(np.random.default_rng(5)), g.random_params(np.random.default_rng(5))
    assert np.asarray(p1).shape == (n,), f"random_params shape {np.asarray(p1).shape} != ({n},)"
    assert np.array_equal(p1, p2), "random_params must be a function of the generator's state only"
    for _ in range(20):
        p = g.random_params(rng)
        for t in range(10):
            a = g.action(t, p)
            assert a.shape == (j,) and a.min() >= -1.0 and a.max() <= 1.0
    try:
        g.with_params(np.zeros(n + 1))
    except ValueError:
        pass
    else:
        raise AssertionError("with_params must refuse a vector of the wrong length")
    assert g.with_params(p1) is g and np.array_equal(g.params, p1)

    # sample: clipped, seeded, ~sigma around the gait
    g.with_params(factory().params)
    s1 = np.stack([g.sample(t, np.random.default_rng(t), 0.2) for t in range(200)])
    s2 = np.stack([g.sample(t, np.random.default_rng(t), 0.2) for t in range(200)])
    assert np.array_equal(s1, s2), "sample must depend only on its generator"
    assert s1.min() >= -1.0 and s1.max() <= 1.0, "sample must be clipped to [-1, 1]"
    base = np.stack([g.action(t) for t in range(200)])
    inner = (np.abs(base) < 0.4)
    if inner.sum() > 100:
        sd = float(np.std((s1 - base)[inner]))
        assert 0.15 < sd < 0.25, f"sample spread {sd:.3f} is not about sigma = 0.2"
    assert np.array_equal(g.sample(3, np.random.default_rng(1), 0.0), g.action(3)), "sigma 0 must give the gait"

    # optimise a toy objective: never worse than the start, improves, progress, params set
    g = factory()
    target = np.clip(np.random.default_rng(11).normal(0, 0.5, j), -1, 1)
    evaluate = _toy_objective(g, target)
    start = evaluate([g.params])[0]
    calls: list[tuple[int, float]] = []
    res = g.optimize(evaluate, np.random.default_rng(3), generations=generations, progress=lambda k, r: calls.append((k, r)))
    assert isinstance(res, GaitResult)
    assert np.asarray(res.params).shape == (n,)
    assert res.reward >= start - 1e-9, f"elitism: best reward {res.reward} < starting reward {start}"
    assert res.reward > start, "hill climbing made no progress on a smooth toy objective"
    assert abs(evaluate([res.params])[0] - res.reward) < 1e-9, "the returned reward must be the returned params' reward"
    assert np.array_equal(g.params, res.params), "optimize must set params to the best"
    assert [k for k, _ in calls] == list(range(1, generations + 1)), f"progress must be called every generation: {calls}"
    assert all(b >= a - 1e-12 for a, b in zip(res.history, res.history[1:], strict=False)), "best reward must never drop"
    assert len(res.history) == generations and res.evaluations > generations
    # budget in generations: 0 generations leaves the params as they were
    g0 = factory()
    r0 = g0.optimize(evaluate, np.random.default_rng(3), generations=0)
    assert np.array_equal(r0.params, factory().params)
    # seeded: the same rng seed gives the same result
    r1 = factory().optimize(evaluate, np.random.default_rng(3), generations=generations)
    assert np.array_equal(r1.params, res.params), "optimize must be deterministic given its rng"

    # pickles with its parameters
    g2 = pickle.loads(pickle.dumps(g))
    assert np.array_equal(g2.params, g.params)
    assert all(np.array_equal(g2.action(t), g.action(t)) for t in range(10))
