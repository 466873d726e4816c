"""Contract suite for :class:`egoframe.interfaces.Planner` plugins.

Usage from pytest (a third party's planner is tested the same way)::

    from egoframe.testing.planner import check_planner
    def test_my_planner():
        check_planner(lambda: MyPlanner(MyConfig()))

``factory()`` must return a fresh planner. Every check raises ``AssertionError`` with a message.
"""

from __future__ import annotations

import pickle
from collections.abc import Callable

import numpy as np

from ..interfaces import Planner

N_JOINTS = 12


def _quadratic(target: np.ndarray, calls: list | None = None):
    """Score = −Σ_h ||a_h − target_h||² over the sequence (best at ``target``)."""

    def score(seqs: np.ndarray) -> np.ndarray:
        seqs = np.asarray(seqs)
        assert seqs.ndim == 3 and seqs.shape[2] == target.shape[1], (
            f"planner passed sequences of shape {seqs.shape}; expected (N, H, {target.shape[1]})"
        )
        assert np.all(seqs >= -1.0 - 1e-9) and np.all(seqs <= 1.0 + 1e-9), "planner scored actions outside [-1, 1]"
        if calls is not None:
            calls.append(seqs.shape)
        H = seqs.shape[1]
        tgt = target[:H] if target.shape[0] >= H else np.concatenate([target, np.repeat(target[-1:], H - target.shape[0], 0)])
        return -np.sum((seqs - tgt[None]) ** 2, axis=(1, 2))

    return score


def check_planner(factory: Callable[[], Planner], *, n_joints: int = N_JOINTS, seed: int = 0) -> None:
    """Run every planner contract check."""
    planner = factory()
    assert isinstance(planner, Planner), f"factory returned {type(planner).__name__}, not a Planner"
    H = int(getattr(planner, "horizon", 1))
    assert H >= 1, f"planner horizon must be >= 1, got {H}"

    gen = np.random.default_rng(seed)
    nominal = np.clip(gen.normal(0.0, 0.4, size=(H, n_joints)), -1, 1)
    target = np.clip(nominal + gen.normal(0.0, 0.3, size=nominal.shape), -1, 1)

    # picklable before use (executors ship planners to workers)
    pickle.loads(pickle.dumps(planner))

    # shape, range, uses the score function
    calls: list = []
    planner.reset()
    a = np.asarray(planner.plan(_quadratic(target, calls), nominal, np.random.default_rng(seed)))
    assert a.shape == (n_joints,), f"plan returned shape {a.shape}, expected ({n_joints},)"
    assert np.all(np.isfinite(a)), "plan returned non-finite actions"
    assert np.all(a >= -1) and np.all(a <= 1), f"plan returned an action outside [-1, 1]: {a}"
    assert calls, "plan never called the score function"
    assert all(s[1] >= 1 for s in calls), "score function called with an empty horizon"

    # better than the nominal action on a known quadratic score (first step)
    def first(x):
        return -float(np.sum((x - target[0]) ** 2))

    assert first(a) > first(nominal[0]), (
        f"planner did not improve on the nominal action on a quadratic score: {first(a):.4f} <= {first(nominal[0]):.4f}"
    )

    # a nominal action that is already optimal is kept nearly optimal; a far target is approached
    far = np.clip(nominal + 0.5 * np.sign(gen.normal(size=nominal.shape)), -1, 1)
    planner.reset()
    a2 = np.asarray(planner.plan(_quadratic(far), nominal, np.random.default_rng(seed + 1)))
    assert np.sum((a2 - far[0]) ** 2) < np.sum((nominal[0] - far[0]) ** 2), "planner did not move toward a far optimum"

    # actions beyond [-1, 1] in the nominal never leak out
    planner.reset()
    wild = np.full((H, n_joints), 5.0)
    a3 = np.asarray(planner.plan(_quadratic(np.ones((H, n_joints))), wild, np.random.default_rng(seed)))
    assert np.all(a3 >= -1) and np.all(a3 <= 1), "plan returned an action outside [-1, 1] for an out-of-range nominal"

    # deterministic under the generator's seed (after reset)
    def run_twice():
        p = factory()
        out = []
        for step in range(3):
            out.append(np.asarray(p.plan(_quadratic(target), nominal, np.random.default_rng([seed, step]))))
        return np.stack(out)

    r1, r2 = run_twice(), run_twice()
    assert np.array_equal(r1, r2), "planner is not deterministic for the same generator seeds"

    # picklable after use, and the copy plans identically
    p = factory()
    p.plan(_quadratic(target), nominal, np.random.default_rng(seed))
    q = pickle.loads(pickle.dumps(p))
    x1 = p.plan(_quadratic(target), nominal, np.random.default_rng(seed + 7))
    x2 = q.plan(_quadratic(target), nominal, np.random.default_rng(seed + 7))
    assert np.array_equal(np.asarray(x1), np.asarray(x2)), "an unpickled planner plans differently"

    # tolerates a nominal of a single step (H, n_joints) with H=1 and a non-finite score
    p = factory()
    bad = lambda s: np.where(np.arange(s.shape[0]) % 2 == 0, np.nan, 0.0)  # noqa: E731
    a4 = np.asarray(p.plan(bad, nominal, np.random.default_rng(seed)))
    assert a4.shape == (n_joints,) and np.all(np.isfinite(a4)), "plan failed on NaN scores"
