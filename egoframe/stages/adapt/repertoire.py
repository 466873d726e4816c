"""A behaviour repertoire built before any damage, and the search of it on the damaged robot.

After Cully, Clune, Tarapore and Mouret, *Robots that can adapt like animals* (Nature 521, 2015):

1. **Repertoire** (:func:`build_repertoire`, MAP-Elites). On the intact robot in simulation — gait
   design, offline, so the true motion may score it — gaits are varied and evaluated, and each
   lands in a cell of a grid over a *behaviour descriptor* (here what the robot's body does:
   forward speed and yaw rate); a cell keeps its fittest gait. The result is a few dozen to a few
   hundred gaits that all walk, each in its own way, with its intact fitness.
2. **Search** (:func:`search_repertoire`, the intelligent trial and error of the paper). On the
   damaged robot each *trial* walks one elite and scores it with the robot's own odometry. A
   Gaussian process over the descriptor space, whose prior mean is the intact fitness, learns
   how the damage changes every elite's fitness from the few trials made; the next trial is the
   elite of highest upper confidence bound, and the search stops when a trial reaches ``alpha`` of
   the best the model still expects anywhere, or after ``budget`` trials.
3. **Gaming guard** (:func:`guarded_fitness`). The odometry can read motion that is not there (a
   gait that stamps in place, a tilted camera); a trial whose *frames-only* progress — a second,
   independent estimate from the camera alone — stays below what the robot reads when it truly
   stands still scores as not walking.

Everything here is a pure algorithm over callbacks (``evaluate``, ``trial``): the caller runs the
rollouts (``experiments/repertoire_recovery.py``). Costs are counted in trials and, by the caller,
in robot time (simulated seconds walked on the damaged robot).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import attrs
import numpy as np


@attrs.frozen
class Axis:
    """One behaviour descriptor: its name, range and number of bins (values outside fall in the edge bins)."""

    name: str
    low: float
    high: float
    bins: int

    def __attrs_post_init__(self):
        if not (self.high > self.low and self.bins >= 1):
            raise ValueError(f"axis {self.name!r}: need high > low and bins >= 1, got {self.low}, {self.high}, {self.bins}")

    def bin(self, v: float) -> int:
        k = int(np.floor((float(v) - self.low) / (self.high - self.low) * self.bins))
        return min(max(k, 0), self.bins - 1)

    def unit(self, v) -> np.ndarray:
        """The value scaled to [0, 1] over the axis's range (the search's distance)."""
        return (np.asarray(v, np.float64) - self.low) / (self.high - self.low)


@attrs.frozen(eq=False)
class Elite:
    params: np.ndarray
    descriptor: tuple[float, ...]
    fitness: float  # what the archive selects on (intact, in simulation)
    cell: tuple[int, ...]
    #: the search's prior for this gait: its fitness measured the way a trial on the robot is (its
    #: own odometry), so that prior and trials compare like with like; None: ``fitness``
    prior: float | None = None

    @property
    def expected(self) -> float:
        return self.fitness if self.prior is None else float(self.prior)


#: evaluate: parameter vectors → (fitness, descriptor) or (fitness, descriptor, prior) for each
#: (one intact rollout each)
EvaluateFn = Callable[[Sequence[np.ndarray]], Sequence[tuple]]


def build_repertoire(evaluate: EvaluateFn, start: Sequence[np.ndarray], vary: Callable[[np.ndarray, np.random.Generator], np.ndarray],
                     axes: Sequence[Axis], *, batches: int, batch_size: int, rng: np.random.Generator,
                     min_fitness: float = -np.inf) -> tuple[list[Elite], dict]:
    """MAP-Elites: evaluate ``start``, then ``batches`` batches of ``batch_size`` children, each a
    ``vary``-ed copy of an elite drawn uniformly from the archive. A cell keeps the fittest gait
    that landed in it with a fitness above ``min_fitness`` (a gait that falls or stands is no
    behaviour worth keeping). Returns the elites (sorted by cell) and the history (cells filled
    and best fitness after each batch, evaluations)."""
    archive: dict[tuple[int, ...], Elite] = {}

    def add(batch):
        for p, got in zip(batch, evaluate(batch), strict=True):
            fit, desc = float(got[0]), got[1]
            prior = float(got[2]) if len(got) > 2 and np.isfinite(got[2]) else None
            d = tuple(float(v) for v in desc)
            if not np.isfinite(fit) or fit <= min_fitness or not all(np.isfinite(d)):
                continue
            cell = tuple(ax.bin(v) for ax, v in zip(axes, d, strict=True))
            if cell not in archive or fit > archive[cell].fitness:
                archive[cell] = Elite(np.asarray(p, np.float64).copy(), d, fit, cell, prior)

    start = [np.asarray(p, np.float64) for p in start]
    add(start)
    evaluations = len(start)
    history = [(len(archive), max((e.fitness for e in archive.values()), default=float("nan")))]
    for _ in range(int(batches)):
        if not archive:
            raise RuntimeError("no start gait reached the repertoire's minimum fitness: there is nothing to vary")
        cells = sorted(archive)
        parents = [archive[cells[int(rng.integers(len(cells)))]].params for _ in range(int(batch_size))]
        add([vary(p, rng) for p in parents])
        evaluations += int(batch_size)
        history.append((len(archive), max(e.fitness for e in archive.values())))
    return [archive[c] for c in sorted(archive)], {"evaluations": evaluations, "history": history,
                                                   "cells": int(np.prod([ax.bins for ax in axes]))}


def _matern52(a: np.ndarray, b: np.ndarray, length: float) -> np.ndarray:
    d = np.sqrt(np.maximum(((a[:, None, :] - b[None, :, :]) ** 2).sum(-1), 0.0)) / length
    s5 = np.sqrt(5.0) * d
    return (1.0 + s5 + 5.0 / 3.0 * d * d) * np.exp(-s5)


@attrs.frozen(eq=False)
class SearchResult:
    chosen: int | None  # index into the elites of the best trial; None: keep the incumbent gait
    trials: list[tuple[int, float]]  # (elite index, fitness) in the order tried
    stopped_by: str  # "alpha" (good enough) or "budget"
    expected_best: float  # the model's highest posterior mean at the end


def search_repertoire(elites: Sequence[Elite], axes: Sequence[Axis], trial: Callable[[int, np.ndarray], float], *, budget: int = 20,
                      alpha: float = 0.9, kappa: float = 0.05, length: float = 0.4, noise: float = 1e-3,
                      scale: float | None = None, incumbent: float | None = None) -> SearchResult:
    """Intelligent trial and error over the repertoire: a Gaussian process (Matérn 5/2 over the
    descriptors scaled to [0, 1], length ``length``) models ``fitness_damaged − prior`` (the
    elite's :attr:`Elite.expected` intact fitness);
    each trial walks the elite of highest ``mean + kappa · std`` not tried yet, ``trial(index,
    params)`` returns its fitness on the damaged robot. Stops when the best trial reaches
    ``alpha`` of the highest posterior mean (within ``1 − alpha`` of it, whatever its sign; the
    incumbent's fitness counts as reached), or after ``budget`` trials. Fitnesses are divided by
    ``scale`` (default: the spread of the intact fitnesses) so that the kernel's unit variance
    and ``kappa`` mean the same on any task. ``incumbent``: the measured fitness (on the damaged
    robot) of the gait walking when the damage struck; an elite replaces it only if its trial
    scores higher (``chosen`` None: keep it)."""
    if not elites:
        raise ValueError("the repertoire is empty")
    if int(budget) < 1:
        raise ValueError(f"the search needs a budget of at least 1 trial, got {budget}")
    if scale is not None and not float(scale) > 0:
        raise ValueError(f"scale must be positive, got {scale}")
    X = np.stack([np.array([ax.unit(v) for ax, v in zip(axes, e.descriptor, strict=True)]) for e in elites])
    prior = np.array([e.expected if np.isfinite(e.expected) else e.fitness for e in elites], np.float64)
    prior = np.where(np.isfinite(prior), prior, np.min(prior[np.isfinite(prior)], initial=0.0))
    s = float(scale) if scale else float(np.std(prior)) or float(np.max(np.abs(prior))) or 1.0
    tried: list[tuple[int, float]] = []
    mean, std = prior / s, np.ones(len(elites))
    stopped = "budget"
    for _ in range(min(int(budget), len(elites))):
        ucb = mean + kappa * std
        ucb[[i for i, _ in tried]] = -np.inf
        i = int(np.argmax(ucb))
        f = float(trial(i, elites[i].params))
        tried.append((i, f if np.isfinite(f) else -np.inf))
        idx = np.array([j for j, _ in tried])
        y = np.array([v for _, v in tried]) / s - prior[idx] / s
        y = np.where(np.isfinite(y), y, -10.0)  # a failed trial: far below its prior
        K = _matern52(X[idx], X[idx], length) + noise * np.eye(len(idx))
        k = _matern52(X, X[idx], length)
        L = np.linalg.cholesky(K)
        a = np.linalg.solve(L.T, np.linalg.solve(L, y))
        v = np.linalg.solve(L, k.T)
        mean = prior / s + k @ a
        std = np.sqrt(np.maximum(1.0 - (v * v).sum(0), 0.0))
        best = max([v for _, v in tried] + ([float(incumbent)] if incumbent is not None else []))
        expected = float(np.max(mean)) * s
        # "within 1 − alpha of the best expected": alpha × expected for a positive expectation, and
        # the same margin below it for a negative one (a fall's penalty must not make it unreachable)
        if best >= expected - (1.0 - alpha) * abs(expected):
            stopped = "alpha"
            break
    top = max(tried, key=lambda t: t[1])
    chosen: int | None = top[0] if np.isfinite(top[1]) else None  # no trial walked: nothing to switch to
    if incumbent is not None and not top[1] > float(incumbent):
        chosen = None
    return SearchResult(chosen=chosen, trials=tried, stopped_by=stopped, expected_best=float(np.max(mean)) * s)


def guarded_fitness(fitness: float, frames_progress: float, standing_progress: float) -> float:
    """The gaming guard: a trial's self-sensed ``fitness`` counts only if the camera alone saw the
    robot progress (``frames_progress``, m, along the task's direction) beyond what it reads when
    the robot stands still (``standing_progress``: a high quantile of the frames-only progress
    over standing episodes of the intact robot); otherwise the trial scores at most 0, "not
    walking" (a fall's penalty stays)."""
    return float(fitness) if float(frames_progress) > float(standing_progress) else min(float(fitness), 0.0)


__all__ = ["Axis", "Elite", "SearchResult", "build_repertoire", "guarded_fitness", "search_repertoire"]
