"""Runs randomizers at their declared moments, with their probabilities, and records draws.

Each randomizer gets its own generator, spawned from the episode seed with
``numpy.random.SeedSequence`` (so adding a randomizer never changes another's draws).
"""

from __future__ import annotations

from collections.abc import Sequence

import attrs
import numpy as np

from .interfaces import Randomizer, Simulator
from .interfaces.randomizer import apply_frame_at
from .records import RandomizerDraw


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
            self.draws.append(RandomizerDraw(r.name, moment, step, applied, values))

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
