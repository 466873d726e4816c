"""Runs randomizers at their declared moments, with their probabilities, and records draws.

Each randomizer gets its own generator, spawned from the episode seed with
``numpy.random.SeedSequence`` (so adding a randomizer never changes another's draws).

Every :class:`~egoframe.interfaces.WorldKnobs` value a randomizer sets is checked right after
its ``apply`` (:func:`knob_problems`: finite, in the knob's range, one value or one per joint),
so a randomizer that sets friction NaN or a negative torque scale stops the run with a
ConfigError naming the randomizer and the knob — not a limp robot or a NaN world later.
Simulators check the knobs they read with the same rules (:func:`check_knobs`), for knobs set
by hand.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import attrs
import numpy as np

from .errors import ConfigError
from .interfaces import Randomizer, Simulator, WorldKnobs
from .interfaces.randomizer import apply_frame_at
from .records import RandomizerDraw

#: knob → (None allowed, shape: "one" | "joints" | 2, lowest, lowest excluded, highest, what it is)
KNOB_RULES: dict[str, tuple[bool, Any, float | None, bool, float | None, str]] = {
    "friction": (True, "one", 0.0, True, None, "the ground friction coefficient"),
    "torque_limit": (True, "joints", 0.0, False, None, "motor torque limit, N·m"),
    "torque_scale": (True, "joints", 0.0, False, None, "multiplier of the robot's own torque limits"),
    "position_noise_std": (True, "one", 0.0, False, None, "std of the noise on joint targets, rad"),
    "texture_crop": (False, "one", 0.0, True, 1.0, "the fraction of the texture used"),
    "texture_rotation": (False, "one", None, False, None, "the texture's rotation, rad"),
    "texture_translation": (False, 2, None, False, None, "the texture's (x, y) offset, m"),
}


def _shown(a: np.ndarray, bad: np.ndarray | None = None) -> str:
    if a.ndim == 0:
        return repr(float(a))
    if a.size <= 4:
        return repr([float(x) for x in a.reshape(-1)])
    if bad is not None and bad.any():
        i = int(np.flatnonzero(bad.reshape(-1))[0])
        return f"{a.size} values, {float(a.reshape(-1)[i])!r} at [{i}]"
    return f"{a.size} values"


def _in_range(v: float, lo: float | None, lo_open: bool, hi: float | None) -> bool:
    return math.isfinite(v) and (lo is None or (v > lo if lo_open else v >= lo)) and (hi is None or v <= hi)


def knob_problems(knobs: WorldKnobs, n_joints: int | None = None) -> list[tuple[str, str]]:
    """(knob, "knobs.<knob> = <value>: must be …") for every knob outside its rule
    (:data:`KNOB_RULES`): every number finite; friction > 0; torque_limit, torque_scale and
    position_noise_std >= 0 (0: a motor without torque, no noise); texture_crop in (0, 1];
    torque_limit and torque_scale one value or one per joint (``n_joints``, when known);
    texture_translation two values. None (the simulator's default) is allowed where the
    default is None."""
    out = []
    for name, (none_ok, shape, lo, lo_open, hi, what) in KNOB_RULES.items():
        if not hasattr(knobs, name):
            continue
        value = getattr(knobs, name)
        if value is None:
            if not none_ok:
                out.append((name, f"knobs.{name} = None: must be a number ({what})"))
            continue
        if shape != 2 and type(value) in (float, int) and _in_range(value, lo, lo_open, hi):
            continue  # the common case, without numpy (the schedule checks after every step draw)
        if shape == 2 and type(value) is tuple and len(value) == 2 and all(
                type(v) in (float, int) and _in_range(v, lo, lo_open, hi) for v in value):
            continue
        try:
            a = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            out.append((name, f"knobs.{name} = {value!r}: must be a number ({what})"))
            continue
        if shape == "one" and a.ndim != 0:
            out.append((name, f"knobs.{name} = {_shown(a)}: must be one number ({what})"))
            continue
        if shape == "joints" and not (a.ndim == 0 or (a.ndim == 1 and (n_joints is None or len(a) == n_joints))):
            joints = f"{n_joints} (the simulator's joints)" if n_joints is not None else "the simulator's joints"
            out.append((name, f"knobs.{name} has shape {a.shape}: must be one number or one per joint, {joints} ({what})"))
            continue
        if shape == 2 and a.shape != (2,):
            out.append((name, f"knobs.{name} = {value!r}: must be two numbers ({what})"))
            continue
        bad = ~np.isfinite(a)
        if lo is not None:
            bad |= (a <= lo) if lo_open else (a < lo)
        if hi is not None:
            bad |= a > hi
        if bad.any():
            if lo is None:
                rule = "finite"
            elif hi is not None:
                rule = f"finite and in {'(' if lo_open else '['}{lo:g}, {hi:g}]"
            else:
                rule = f"finite and {'>' if lo_open else '>='} {lo:g}"
            out.append((name, f"knobs.{name} = {_shown(a, bad)}: must be {rule} ({what})"))
    return out


def check_knobs(knobs: WorldKnobs, n_joints: int | None = None, who: str = "") -> None:
    """Raise a ConfigError naming ``who`` and the first knob outside its rule (:func:`knob_problems`)."""
    problems = knob_problems(knobs, n_joints)
    if problems:
        more = f" (and {len(problems) - 1} more knobs)" if len(problems) > 1 else ""
        raise ConfigError(f"{who + ': ' if who else ''}{problems[0][1]}{more}", [m for _k, m in problems])


class RandomizationSchedule:
    """Applies a list of randomizers to one simulator through its knobs and frame hook.

    Usage per episode: ``schedule.begin_episode(seed)`` before ``sim.reset``; the schedule
    installs ``sim.step_hook`` and ``sim.frame_hook`` once, at construction.
    Randomizers marked ``training_augmentation`` are skipped here (they are applied by the
    model's training instead) unless ``include_training_augmentation`` is set.
    """

    def __init__(self, sim: Simulator, randomizers: Sequence[Randomizer], *, include_training_augmentation: bool = False):
        self.sim = sim
        self.randomizers = [r for r in randomizers if include_training_augmentation or not r.training_augmentation]
        self.draws: list[RandomizerDraw] = []
        self._rngs: list[np.random.Generator] = []
        self._frame_values: dict[int, dict | None] = {}
        self._episode_knobs: dict = {}
        sim.step_hook = self._on_step
        sim.frame_hook = self._on_frame

    def begin_episode(self, seed: int) -> None:
        self.draws = []
        children = np.random.SeedSequence([int(seed), 0x52414E44]).spawn(max(len(self.randomizers), 1))
        self._rngs = [np.random.default_rng(c) for c in children]
        # frames of the reset (settling) period get no frame randomization: never reuse the
        # previous episode's last step values (that made data depend on worker history)
        self._frame_values = {}
        self.sim.knobs.reset()
        self._draw("episode", -1)
        # what a step randomizer that is not applied on some step falls back to
        self._episode_knobs = attrs.asdict(self.sim.knobs, recurse=False)

    def _draw(self, moment: str, step: int) -> None:
        for i, r in enumerate(self.randomizers):
            if r.moment != moment:
                continue
            rng = self._rngs[i]
            applied = bool(rng.random() < r.probability)
            values = r.sample(rng) if applied else {}
            if applied:
                r.apply(self.sim.knobs, values)
                self._check(r)
            self.draws.append(RandomizerDraw(r.name, moment, step, applied, values))

    def _check(self, r: Randomizer) -> None:
        problems = knob_problems(self.sim.knobs, getattr(self.sim, "n_joints", None))
        if problems:
            who = getattr(r, "name", "") or type(r).__name__
            raise ConfigError(f"randomizer '{who}' set {problems[0][1]}; check the randomizer's configuration (a plugin's "
                              "apply() must keep every knob in its range)", [m for _k, m in problems])

    def _on_step(self, step: int) -> None:
        for name, value in self._episode_knobs.items():
            setattr(self.sim.knobs, name, value)
        self._draw("step", step)
        # frame randomizers draw once per step; the same values apply to every frame of the
        # step but each frame is transformed on its own (never across frames)
        self._frame_values = {}
        for i, r in enumerate(self.randomizers):
            if r.moment != "frame":
                continue
            rng = self._rngs[i]
            applied = bool(rng.random() < r.probability)
            values = r.sample(rng) if applied else None
            self._frame_values[i] = values
            self.draws.append(RandomizerDraw(r.name, "frame", step, applied, values or {}))

    def _on_frame(self, frame: np.ndarray, step: int, index: int) -> np.ndarray:
        for i, values in self._frame_values.items():
            if values is not None:
                frame = apply_frame_at(self.randomizers[i], frame, values, int(index))
        return frame
