"""Contract suite for :class:`egoframe.interfaces.Task` plugins.

    from egoframe.testing.task import check_task
    def test_my_task():
        check_task(lambda: registry.build("task", "my_task"))

What :func:`check_task` tests, and why:

* **Shape, determinism, row independence** — ``reward`` gives a numpy array of floats of shape
  (N,) for (N, 6) motions, as :meth:`egoframe.interfaces.Task.reward` declares (not a list, a
  scalar or an (N, 1) column: egoframe's own callers convert with ``np.asarray``, but a
  plugin's planner or a user's code may index, sum or broadcast it as that array), the
  same for the same input on a second call and on a fresh instance, each row's reward
  independent of the batch (the planner scores candidates in batches of any size), (0,) for an
  empty batch, and leaves its motion argument as it was (the planner reuses that array); the
  instance pickles (executors ship it).
* **Finite everywhere the planner goes** — a reward that is NaN for a few motions poisons the
  planner's choice only on those steps, which a random batch rarely hits. Every row of a grid
  of *probe motions* — zeros, ±0.2 m steps along each axis, ±0.5 rad tilts, turns of ±π/2, ±π
  and ±2π, a large diagonal step — is scored from ordinary and from *extreme states* (a
  kilometre from the start, a heading wound up to ±100 rad): each reward must be finite, and
  the failure names the motion and the state. Scores must be finite for zero, small and
  extreme displacements and heading changes.
* **Direction** — the task *declares* which way it wants the robot to move
  (``reward_signs`` / ``score_signs`` on the class, see :class:`~egoframe.interfaces.Task`),
  and the suite checks it generically: for a sign ``+1`` the reward grows along that motion
  (``r(−δ) < r(0) < r(+δ)``), for ``-1`` it shrinks, for ``0`` a step either way is worse
  than none; the same for the score in ``x``, ``y``, ``yaw``. ``expect=`` gives the
  declaration instead (a dict like ``{"reward": {"dy": 1}, "score": {"y": 1}}``, or one of the
  built-in tasks' names ``forward``, ``backward``, ``turn_left``, ``turn_right``); a task with
  neither is warned about (its direction goes unchecked). Any direction, not only along one axis:
  ``reward_directions`` / ``score_directions`` (lists of ``(vector, sign)``, e.g. toward a goal at
  30° to the left ``({"dx": -0.5, "dy": 0.866}, 1)``) are checked the same way along the
  normalised vector — ``expect=`` takes them as ``"reward_directions"`` / ``"score_directions"``.
  Every check starts from the episode's start (``TaskState()``; the score at zero displacement).
* **Vectorised state** — a task that declares ``vectorised_state`` must give, for a state whose
  ``x``, ``y``, ``yaw`` are arrays (one pose per motion row), the rewards of the one-row calls:
  multi-step planning relies on it to score every candidate from its own predicted pose.
* **Episode metrics** — :meth:`~egoframe.interfaces.Task.episode_metrics`, when given, returns
  a dict of finite numbers, deterministic, with the same names for every episode.
* **Arrival** — :meth:`~egoframe.interfaces.Task.arrived`, when given, answers a bool, the same
  on a fresh instance, for ordinary and extreme states, and is False at the episode's start and
  within 2 cm of it (a task accomplished before the first step would make the controller stand for
  the whole episode).
* **Settling** — :meth:`~egoframe.interfaces.Task.settled`, when given, answers a bool, the same on
  a fresh instance (for ordinary and extreme states, and around the goal of a task that has a
  ``goal``), and is False at the episode's start whether the planned step goes nowhere or a few
  centimetres any way (a task settled at the start would stand throughout).
"""

from __future__ import annotations

import math
import pickle
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np

from ..interfaces import Task, TaskState
from ..records import MOTION_NAMES

#: the built-in tasks' declarations (kept for ``expect="forward"`` …; tasks declare their own now)
_DIRECTION = {
    "forward": ({"dy": 1.0, "dx": 0.0}, {"y": 1.0, "yaw": 0.0}),
    "backward": ({"dy": -1.0, "dx": 0.0}, {"y": -1.0, "yaw": 0.0}),
    "turn_left": ({"dyaw": 1.0}, {"yaw": 1.0}),
    "turn_right": ({"dyaw": -1.0}, {"yaw": -1.0}),
}
SCORE_ARGS = ("x", "y", "yaw")
#: the size of the step along one motion (m or rad) in the direction checks
DELTA = 0.05


def probe_motions() -> tuple[np.ndarray, list[str]]:
    """The probe motions (M, 6) and a label for each (module docstring)."""
    rows, labels = [np.zeros(6)], ["zeros"]
    for i, name in enumerate(MOTION_NAMES):
        amounts = (0.2, -0.2) if i < 3 else (0.5, -0.5)
        if name == "dyaw":
            amounts = (math.pi / 2, -math.pi / 2, math.pi, -math.pi, 2 * math.pi, -2 * math.pi)
        for a in amounts:
            m = np.zeros(6)
            m[i] = a
            rows.append(m)
            labels.append(f"{name} = {a:+.3g}")
    big = np.array([0.2, 0.2, 0.05, 0.5, 0.5, math.pi])
    rows += [big, -big]
    labels += ["a large diagonal step and turn", "its opposite"]
    return np.array(rows), labels


#: ordinary and extreme states the probe motions are scored from
PROBE_STATES = (
    TaskState(),
    TaskState(0.1, -0.3, 0.7),
    TaskState(-1.0, 2.0, -3.0),
    TaskState(1000.0, -1000.0, 100.0),
    TaskState(-1000.0, 1000.0, -100.0),
)


#: poses within a step's wobble (2 cm, 0.1 rad) of the start: no task may count itself arrived there
NEAR_START = tuple(TaskState(dx, dy, dyaw) for dx, dy, dyaw in
                   ((0.02, 0.0, 0.0), (-0.02, 0.0, 0.1), (0.0, 0.02, -0.1), (0.0, -0.02, 0.0), (0.014, 0.014, 0.05)))


def declared_signs(task: Task, expect: Any = None) -> tuple[dict[str, float] | None, dict[str, float] | None]:
    """(reward signs, score signs) from ``expect`` or the task's own declaration."""
    if isinstance(expect, str):
        if expect not in _DIRECTION:
            raise ValueError(f"expect={expect!r}: give a dict {{'reward': {{...}}, 'score': {{...}}}} or one of {', '.join(_DIRECTION)}")
        return _DIRECTION[expect]
    if isinstance(expect, dict):
        return expect.get("reward"), expect.get("score")
    return getattr(task, "reward_signs", None), getattr(task, "score_signs", None)


def declared_directions(task: Task, expect: Any = None) -> tuple[list | None, list | None]:
    """(reward directions, score directions): lists of (vector, sign) from ``expect`` or the task."""
    if isinstance(expect, str):
        return None, None
    if isinstance(expect, dict):
        return expect.get("reward_directions"), expect.get("score_directions")
    return getattr(task, "reward_directions", None), getattr(task, "score_directions", None)


def _unit(vec: Any, names: tuple[str, ...], what: str) -> tuple[np.ndarray, str]:
    """The normalised vector over ``names`` of a declared direction, and a label for it."""
    assert isinstance(vec, dict) and vec, f"{what}: a direction is a non-empty dict of name → component, got {vec!r}"
    u = np.zeros(len(names))
    for k, v in vec.items():
        assert k in names, f"{what}: unknown name {k!r} (known: {', '.join(names)})"
        assert isinstance(v, int | float) and math.isfinite(v), f"{what}[{k!r}] must be a finite number, got {v!r}"
        u[names.index(k)] = float(v)
    n = float(np.linalg.norm(u))
    assert n > 0, f"{what}: the direction {vec!r} has length 0"
    return u / n, "(" + ", ".join(f"{k} {u[names.index(k)] / n:+.3g}" for k in vec) + ")"


def _check_signs(signs: dict[str, float], names: tuple[str, ...], what: str) -> None:
    assert isinstance(signs, dict), f"{what} must be a dict of name → sign, got {type(signs).__name__}"
    for k, v in signs.items():
        assert k in names, f"{what}: unknown name {k!r} (known: {', '.join(names)})"
        assert v in (-1, 0, 1), f"{what}[{k!r}] must be +1, -1 or 0, got {v!r}"


def _order(lo: float, mid: float, hi: float, sign: float) -> bool:
    if sign > 0:
        return lo < mid < hi
    if sign < 0:
        return lo > mid > hi
    return lo < mid and hi < mid


_WORDS = {1: "grow with", -1: "shrink with", 0: "be highest at zero"}


def _check_vectorised_state(task: Task, probes: np.ndarray, labels: list[str]) -> None:
    """A task that declares ``vectorised_state`` gives, for a state of arrays (one pose per
    motion row), the rewards of the one-row calls from each pose."""
    if not getattr(task, "vectorised_state", False):
        return
    poses = np.array([(s.x, s.y, s.yaw) for s in PROBE_STATES])
    idx = np.arange(len(probes)) % len(poses)
    xs, ys, yaws = poses[idx, 0], poses[idx, 1], poses[idx, 2]
    r = np.asarray(task.reward(probes, TaskState(xs, ys, yaws)), dtype=np.float64)
    assert r.shape == (len(probes),), (
        f"vectorised_state: reward returned shape {r.shape} for {len(probes)} motions from a state of {len(probes)} poses")
    for i in range(len(probes)):
        one = float(np.asarray(task.reward(probes[i : i + 1], TaskState(*poses[idx[i]])), dtype=np.float64)[0])
        if not np.isclose(r[i], one, rtol=1e-9, atol=1e-9):
            raise AssertionError(
                f"vectorised_state: the reward of the motion {labels[i]} from the pose {tuple(poses[idx[i]])} is {r[i]!r} in a "
                f"batch with one pose per row but {one!r} on its own: a task that declares vectorised_state must read row i's "
                "pose for row i (or leave vectorised_state False)")


def check_reward_value(r: Any, n: int, what: str) -> np.ndarray:
    """``r``, one call's rewards for ``n`` motions (``what``: which), must be what
    :meth:`~egoframe.interfaces.Task.reward` declares: a numpy array of floats of shape (n,)."""
    assert isinstance(r, np.ndarray), (
        f"reward returned a {type(r).__name__} for {what}, not a numpy array: Task.reward returns an np.ndarray of floats of "
        f"shape (N,), one reward per motion row (e.g. np.asarray(rewards, dtype=np.float64))")
    assert r.shape == (n,), f"reward returned shape {r.shape} for {what}, expected ({n},): one reward per motion row"
    assert np.issubdtype(r.dtype, np.floating), (
        f"reward returned an array of {r.dtype} for {what}: Task.reward returns floats (e.g. .astype(np.float64))")
    return r


def check_task(factory: Callable[[], Task], *, expect: Any = None, seed: int = 0) -> None:
    """Run the Task contract (module docstring) on a task built by ``factory``."""
    task = factory()
    assert isinstance(task, Task), f"factory returned {type(task).__name__}, not a Task"
    try:
        pickle.loads(pickle.dumps(task))
    except Exception as exc:  # noqa: BLE001 - whatever pickling raises, the task fails the contract
        raise AssertionError(f"the task does not pickle ({type(exc).__name__}: {exc}): executors ship it to worker "
                             "processes; keep its state in plain attributes (no lambdas, open files or local classes)") from exc
    gen = np.random.default_rng(seed)
    motion = gen.normal(0.0, 0.02, size=(17, 6))
    for st in PROBE_STATES[:3]:
        before = motion.copy()
        r = task.reward(motion, st)
        assert np.array_equal(motion, before), (
            "reward changed its motion argument in place: the planner reuses that array after scoring (the tilt cost, the "
            "turn toward a goal, the pose integration), so a reward must work on a copy")
        check_reward_value(r, 17, f"17 motions from {st}")
        assert np.all(np.isfinite(r)), f"reward is not finite for small random motions from {st}"
        again = np.asarray(task.reward(motion, st))
        assert np.array_equal(r, again), (
            "reward gives another value for the same motions on a second call: a reward must not depend on how often it was "
            "called (a planner calls it many times per step)")
        r2 = np.asarray(factory().reward(motion.copy(), st))
        assert np.array_equal(r, r2), "reward is not deterministic: a fresh instance gives another value for the same motions"
        # row independence: the reward of a row does not depend on the other rows
        r1 = np.asarray(task.reward(motion[3:4], st))
        assert np.allclose(r1, r[3:4]), "reward of one row depends on the other rows of the batch"
    check_reward_value(task.reward(np.zeros((0, 6)), TaskState()), 0, "an empty batch of motions")

    # finite for every probe motion, from every probe state, batched and one by one
    probes, labels = probe_motions()
    for st in PROBE_STATES:
        r = check_reward_value(task.reward(probes, st), len(probes), f"the {len(probes)} probe motions from {st}").astype(np.float64)
        for i in np.flatnonzero(~np.isfinite(r)):
            raise AssertionError(
                f"reward is {r[i]} for the motion {labels[i]} ({probes[i].tolist()}) from {st}: a reward must be finite for "
                "every motion a planner may propose (NaN there poisons the choice of action on exactly those steps)"
            )
        for i in range(len(probes)):
            one = check_reward_value(task.reward(probes[i : i + 1], st), 1, f"the single motion {labels[i]} from {st}")
            assert np.isfinite(one[0]), f"reward of the single motion {labels[i]} from {st} is {one}"
    for args in [(0.0, 0.0, 0.0), (0.1, 1.0, 0.2), (-0.3, -2.0, -4.0), (1000.0, -1000.0, 100.0), (-1000.0, 1000.0, -100.0)]:
        s = task.score(*args)
        assert isinstance(s, float) and np.isfinite(s), f"score{args} = {s!r} is not a finite float"
        assert s == factory().score(*args), "score is not deterministic"

    _check_vectorised_state(task, probes, labels)
    _check_episode_metrics(task, factory)
    _check_arrived(task, factory)
    _check_settled(task, factory)
    reward_signs, score_signs = declared_signs(task, expect)
    reward_dirs, score_dirs = declared_directions(task, expect)
    label = expect if isinstance(expect, str) else (getattr(task, "name", "") or type(task).__name__)
    _check_directions(task, label, reward_dirs, score_dirs)
    if reward_signs is None and score_signs is None and reward_dirs is None and score_dirs is None:
        warnings.warn(
            f"task {label}: declares no reward_signs / score_signs, so the contract cannot check which way its reward "
            "and score point (see egoframe.interfaces.Task)", stacklevel=2)
        return
    if reward_signs is not None:
        _check_signs(reward_signs, MOTION_NAMES, "reward_signs")
        for name, sign in reward_signs.items():
            col = MOTION_NAMES.index(name)
            rows = np.zeros((3, 6))
            rows[0, col], rows[2, col] = -DELTA, DELTA
            lo, mid, hi = (float(task.reward(rows[k : k + 1], TaskState())[0]) for k in range(3))
            if not _order(lo, mid, hi, sign):
                raise AssertionError(
                    f"{label}: the reward should {_WORDS[int(sign)]} {name} (declared sign {sign:+g}): reward at {name} = "
                    f"-{DELTA}, 0, +{DELTA}: {lo:.4g}, {mid:.4g}, {hi:.4g} — it does not increase in the task's direction"
                    if sign else
                    f"{label}: a step along {name} (declared sign 0) should lower the reward either way: reward at {name} = "
                    f"-{DELTA}, 0, +{DELTA}: {lo:.4g}, {mid:.4g}, {hi:.4g} — it does not penalise that motion"
                )
    if score_signs is not None:
        _check_signs(score_signs, SCORE_ARGS, "score_signs")
        for name, sign in score_signs.items():
            kw = {"x": 0.0, "y": 0.0, "yaw": 0.0}
            lo, mid, hi = (task.score(**dict(kw, **{name: v})) for v in (-0.5, 0.0, 0.5))
            if not _order(lo, mid, hi, sign):
                raise AssertionError(
                    f"{label}: the score should {_WORDS[int(sign)]} {name} (declared sign {sign:+g}): score at {name} = "
                    f"-0.5, 0, +0.5: {lo:.4g}, {mid:.4g}, {hi:.4g}"
                    + (" — it does not increase with progress in its direction" if sign else " — it does not penalise that change")
                )


def _check_directions(task: Task, label: str, reward_dirs: list | None, score_dirs: list | None) -> None:
    """Declared directions (any combination of motions, not only one axis), from the start."""
    for i, item in enumerate(reward_dirs or ()):
        vec, sign = item
        assert sign in (-1, 0, 1), f"reward_directions[{i}]: sign must be +1, -1 or 0, got {sign!r}"
        u, name = _unit(vec, MOTION_NAMES, f"reward_directions[{i}]")
        rows = np.stack([-DELTA * u, np.zeros(6), DELTA * u])
        lo, mid, hi = (float(task.reward(rows[k : k + 1], TaskState())[0]) for k in range(3))
        if not _order(lo, mid, hi, sign):
            raise AssertionError(
                f"{label}: the reward should {_WORDS[int(sign)]} a step along {name} (declared sign {sign:+g}): reward at "
                f"-{DELTA}, 0, +{DELTA} along it: {lo:.4g}, {mid:.4g}, {hi:.4g}")
    for i, item in enumerate(score_dirs or ()):
        vec, sign = item
        assert sign in (-1, 0, 1), f"score_directions[{i}]: sign must be +1, -1 or 0, got {sign!r}"
        u, name = _unit(vec, SCORE_ARGS, f"score_directions[{i}]")
        lo, mid, hi = (task.score(*(v * u)) for v in (-0.5, 0.0, 0.5))
        if not _order(lo, mid, hi, sign):
            raise AssertionError(
                f"{label}: the score should {_WORDS[int(sign)]} a displacement along {name} (declared sign {sign:+g}): "
                f"score at -0.5, 0, +0.5 along it: {lo:.4g}, {mid:.4g}, {hi:.4g}")


def _check_arrived(task: Task, factory: Callable[[], Task]) -> None:
    fn = getattr(task, "arrived", None)
    if fn is None:
        return
    for st in PROBE_STATES:
        a = fn(st)
        assert isinstance(a, bool | np.bool_), f"arrived({st}) returned {type(a).__name__}, not a bool"
        assert a == factory().arrived(st), "arrived is not deterministic"
    assert not fn(TaskState()), ("arrived(TaskState()) is True: the task is accomplished at the episode's start, so a "
                                 "controller would stand for the whole episode")
    for st in NEAR_START:
        assert not fn(st), (f"arrived({st}) is True, a step's wobble from the start: the task is as good as accomplished "
                            "before the robot walks, so a controller would stand after its first step")


def _check_settled(task: Task, factory: Callable[[], Task]) -> None:
    fn = getattr(task, "settled", None)
    if fn is None:
        return
    moves = [TaskState(0.05, 0.05, 0.0), TaskState(-0.05, 0.05, 0.1), TaskState(0.0, -0.05, -0.1)]
    near = []
    goal = getattr(task, "goal", None)  # a task with a place to reach: probe around it too (where settling may answer True)
    if goal is not None and len(goal) == 2:
        gx, gy = (float(v) for v in goal)
        near = [TaskState(gx + dx, gy + dy, 0.0) for dx, dy in ((0.0, 0.0), (0.05, -0.05), (-0.1, 0.1))]
    for st in (*PROBE_STATES, *near):
        for planned in (*moves, *near):
            a = fn(st, planned)
            assert isinstance(a, bool | np.bool_), f"settled({st}, {planned}) returned {type(a).__name__}, not a bool"
            assert a == factory().settled(st, planned), "settled is not deterministic"
    for planned in [TaskState(), *moves]:
        assert not fn(TaskState(), planned), (f"settled(TaskState(), {planned}) is True: the task is settled at the episode's "
                                              "start, so a controller would stand for the whole episode")


def _check_episode_metrics(task: Task, factory: Callable[[], Task]) -> None:
    fn = getattr(task, "episode_metrics", None)
    if fn is None:
        return
    path = np.array([[0.0, 0.0, 0.0], [0.05, 0.3, 0.1], [0.1, 0.6, 0.2]])
    names = None
    for args in [(0.0, 0.0, 0.0), (0.1, 0.6, 0.2), (-1000.0, 1000.0, -100.0)]:
        m = fn(*args, path=path)
        assert isinstance(m, dict), f"episode_metrics{args} returned {type(m).__name__}, not a dict"
        for k, v in m.items():
            assert isinstance(k, str) and k, f"episode_metrics: names must be non-empty strings, got {k!r}"
            assert isinstance(v, int | float | bool | np.number) and np.isfinite(float(v)), f"episode_metrics{args}[{k!r}] = {v!r} is not a finite number"
        assert m == factory().episode_metrics(*args, path=path), "episode_metrics is not deterministic"
        assert names is None or set(m) == names, "episode_metrics returns different names for different episodes"
        names = set(m)
    if names:
        assert set(fn(0.0, 0.0, 0.0, path=None)) == names, "episode_metrics must give the same names without a path"
