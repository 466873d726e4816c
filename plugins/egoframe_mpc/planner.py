"""The ``mpc`` planner. It sees only a score function over action sequences, never a model."""

from __future__ import annotations

import time

import numpy as np

from egoframe.interfaces import Planner, ScoreFn

from .config import MPCConfig


class SamplingMPC(Planner):
    """Greedy one-step sampling (the reference), CEM or MPPI over ``horizon``-step sequences.

    ``last_plan_seconds`` is the wall time of the latest :meth:`plan` call (scoring included);
    ``last_best_score`` the score of the chosen sequence (NaN for MPPI's mean).
    """

    def __init__(self, config: MPCConfig | None = None):
        self.config = config or MPCConfig()
        self.horizon = self.config.horizon
        self.last_plan_seconds = float("nan")
        self.last_best_score = float("nan")
        self._prev: np.ndarray | None = None  # previous plan (H, n_joints), absolute actions

    def reset(self) -> None:
        self._prev = None

    # ---------------------------------------------------------------- helpers
    def _nominal(self, nominal: np.ndarray) -> np.ndarray:
        nom = np.asarray(nominal, dtype=np.float64)
        if nom.ndim == 1:
            nom = nom[None, :]
        if nom.ndim != 2:
            raise ValueError(f"nominal must have shape (H, n_joints), got {nom.shape}")
        H = self.horizon
        if nom.shape[0] < H:  # repeat the last nominal step
            nom = np.concatenate([nom, np.repeat(nom[-1:], H - nom.shape[0], axis=0)], axis=0)
        return np.clip(nom[:H], -1.0, 1.0)

    def _score(self, score: ScoreFn, seqs: np.ndarray, nom: np.ndarray) -> np.ndarray:
        r = np.asarray(score(seqs), dtype=np.float64).reshape(-1)
        if r.shape[0] != seqs.shape[0]:
            raise ValueError(f"score function returned {r.shape[0]} rewards for {seqs.shape[0]} sequences")
        if self.config.action_cost > 0:
            r = r - self.config.action_cost * np.mean((seqs - nom[None]) ** 2, axis=(1, 2))
        return np.where(np.isfinite(r), r, -np.inf)

    def _initial_mean(self, nom: np.ndarray) -> np.ndarray:
        if not self.config.warm_start or self._prev is None or self._prev.shape != nom.shape:
            return nom.copy()
        mean = np.empty_like(nom)
        mean[:-1] = self._prev[1:]
        mean[-1] = nom[-1]
        return mean

    def _sample(self, mean: np.ndarray, std, rng: np.random.Generator, nom: np.ndarray) -> np.ndarray:
        c = self.config
        seqs = np.clip(mean[None] + rng.normal(0.0, 1.0, size=(c.candidates,) + mean.shape) * std, -1.0, 1.0)
        if c.include_nominal:
            seqs = np.concatenate([nom[None], seqs], axis=0)
        return seqs

    # ------------------------------------------------------------------ plan
    def plan(self, score: ScoreFn, nominal: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        t0 = time.perf_counter()
        nom = self._nominal(nominal)
        mode = self.config.mode
        if mode == "greedy":
            plan = self._greedy(score, nom, rng)
        elif mode == "cem":
            plan = self._cem(score, nom, rng)
        else:
            plan = self._mppi(score, nom, rng)
        self._prev = plan
        self.last_plan_seconds = time.perf_counter() - t0
        return np.clip(plan[0], -1.0, 1.0).astype(np.float64)

    def _greedy(self, score, nom, rng):
        seqs = self._sample(nom, self.config.sigma, rng, nom)
        r = self._score(score, seqs, nom)
        best = int(np.argmax(r))
        self.last_best_score = float(r[best])
        return seqs[best]

    def _cem(self, score, nom, rng):
        c = self.config
        mean = self._initial_mean(nom)
        std = np.full_like(mean, c.sigma)
        best_seq, best_r = mean.copy(), -np.inf
        for _ in range(c.iterations):
            seqs = self._sample(mean, std, rng, nom)
            r = self._score(score, seqs, nom)
            order = np.argsort(-r, kind="stable")
            if r[order[0]] > best_r:
                best_r, best_seq = float(r[order[0]]), seqs[order[0]].copy()
            elite = seqs[order[: c.elites]]
            mean = c.momentum * mean + (1 - c.momentum) * elite.mean(axis=0)
            std = np.maximum(c.momentum * std + (1 - c.momentum) * elite.std(axis=0), c.min_sigma)
        self.last_best_score = best_r
        return best_seq

    def _mppi(self, score, nom, rng):
        c = self.config
        mean = self._initial_mean(nom)
        for _ in range(c.iterations):
            seqs = self._sample(mean, c.sigma, rng, nom)
            r = self._score(score, seqs, nom)
            finite = np.isfinite(r)
            if not finite.any():
                break
            rf = np.where(finite, r, np.min(r[finite]))
            scale = c.temperature * max(float(np.std(rf)), 1e-12)
            w = np.exp((rf - rf.max()) / scale) * finite
            w /= w.sum()
            mean = np.clip(np.tensordot(w, seqs, axes=1), -1.0, 1.0)
        self.last_best_score = float("nan")
        return mean
