"""Contract suite for :class:`egoframe.interfaces.Task` plugins.

    from egoframe.testing.task import check_task
    def test_forward():
        check_task(lambda: registry.build("task", "forward"), expect="forward")

``expect`` (optional: "forward", "backward", "turn_left", "turn_right") adds monotonic sanity
checks of the reward and score in that direction.
"""

from __future__ import annotations

import pickle
from collections.abc import Callable

import numpy as np

from ..interfaces import Task, TaskState

_DIRECTION = {  # (motion column, sign, score arg)
    "forward": (1, 1.0, "y"),
    "backward": (1, -1.0, "y"),
    "turn_left": (5, 1.0, "yaw"),
    "turn_right": (5, -1.0, "yaw"),
}


def check_task(factory: Callable[[], Task], *, expect: str | None = None, seed: int = 0) -> None:
    task = factory()
    assert isinstance(task, Task), f"factory returned {type(task).__name__}, not a Task"
    pickle.loads(pickle.dumps(task))
    gen = np.random.default_rng(seed)
    motion = gen.normal(0.0, 0.02, size=(17, 6))
    states = [TaskState(), TaskState(0.1, -0.3, 0.7), TaskState(-1.0, 2.0, -3.0)]
    for st in states:
        r = np.asarray(task.reward(motion, st))
        assert r.shape == (17,), f"reward returned shape {r.shape}, expected (17,)"
        assert np.all(np.isfinite(r)), "reward is not finite"
        r2 = np.asarray(factory().reward(motion.copy(), st))
        assert np.array_equal(r, r2), "reward is not deterministic"
        # row independence: the reward of a row does not depend on the other rows
        r1 = np.asarray(task.reward(motion[3:4], st))
        assert np.allclose(r1, r[3:4]), "reward of one row depends on the other rows of the batch"
    r0 = np.asarray(task.reward(np.zeros((0, 6)), TaskState()))
    assert r0.shape == (0,), "reward of an empty batch must have shape (0,)"

    for args in [(0.0, 0.0, 0.0), (0.1, 1.0, 0.2), (-0.3, -2.0, -4.0)]:
        s = task.score(*args)
        assert isinstance(s, float) and np.isfinite(s), f"score{args} = {s!r} is not a finite float"
        assert s == factory().score(*args), "score is not deterministic"

    if expect is not None:
        col, sign, arg = _DIRECTION[expect]
        lo, hi = np.zeros((1, 6)), np.zeros((1, 6))
        hi[0, col] = sign * 0.05
        assert task.reward(hi, TaskState())[0] > task.reward(lo, TaskState())[0], (
            f"{expect} reward does not increase when the step moves in the task's direction"
        )
        kw0 = {"x": 0.0, "y": 0.0, "yaw": 0.0}
        kw1 = dict(kw0, **{arg: sign * 0.5})
        assert task.score(**kw1) > task.score(**kw0), f"{expect} score does not increase with progress in its direction"
        if expect in ("forward", "backward"):
            side = np.zeros((1, 6))
            side[0, 0] = 0.05
            assert task.reward(side, TaskState())[0] < task.reward(lo, TaskState())[0], (
                f"{expect} reward does not penalise sideways drift"
            )
            assert task.score(0.0, 0.0, 0.5) < task.score(0.0, 0.0, 0.0), f"{expect} score does not penalise heading change"
