"""Sinusoidal CPG gait (supplement eq. 1) and elitist hill climbing (supplement §3).

Every joint follows θ_i(t) = a_i·sin(2π·t/T + b_i) + c_i in *normalised action units*
(the simulator maps an action u to the joint target u·π/3), clipped to [-1, 1]. ``t`` is the
integer control-step index and ``T`` the period in control steps.

Joint order (the robot's, see docs/world.md): leg-major, 4 legs × (inner, middle, outer),
legs in the order LH, LF, RF, RH (the reference's order: joints 0-2 left hind, 3-5 left
front, 6-8 right front, 9-11 right hind).

Layouts (the parameter vector → per-joint a, b, c):

``shared`` (16, the reference's ``sin_move``; original_spec.md §4.1)
    p0/p1 inner amplitude hind/front; p2-p5 one phase per leg (LH, LF, RF, RH), shared by
    the leg's three joints; p6/p7 middle amplitude hind/front; p8/p9 outer amplitude
    hind/front; p10/p11 inner offset hind/front (config ``inner_offsets``: 'mirrored' puts
    + on the left leg and − on the right as the reference's numbers do; 'symmetric', the
    default, uses the same value on both sides, because the dart robot's joint signs are
    already mirrored so that inner > 0 splays every leg outward); p12/p13 middle offset
    hind/front; p14/p15 outer offset hind/front.
``free`` (36)
    a (12), then b (12), then c (12), one per joint.
``trot`` (10)
    a diagonal trot: p0 inner splay (offset, same sign on every leg), p1 inner amplitude, p2 middle
    offset, p3 middle amplitude, p4 front/hind middle offset difference (front +p4, hind
    −p4), p5 outer offset, p6 outer amplitude, p7 outer phase lag behind the middle joint,
    p8 phase of the LF/RH pair relative to LH/RF (π: a trot), p9 left/right middle
    amplitude balance (left ×(1+p9), right ×(1−p9): a steering trim).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import attrs
import numpy as np

from egoframe.interfaces import GaitGenerator, GaitResult
from egoframe.interfaces.gait import EvaluateFn

from .config import CPGConfig

TWO_PI = 2.0 * math.pi
N_JOINTS = 12
# legs in joint order
LH, LF, RF, RH = 0, 1, 2, 3
HIND = (LH, RH)
FRONT = (LF, RF)
LEFT = (LH, LF)
#: joint permutation of the mirror image: each leg takes the commands of its left/right twin
MIRROR = np.array([3 * twin + k for twin in (RH, RF, LF, LH) for k in range(3)])


@attrs.frozen
class Layout:
    name: str
    names: tuple[str, ...]
    low: np.ndarray
    high: np.ndarray
    initial: np.ndarray  # a hand-tuned gait (the starting point of the hill climbing)
    expand: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]
    period: float = 8.0  # the period (control steps) ``initial`` was tuned at (CPGConfig.period None)

    @property
    def n(self) -> int:
        return len(self.names)


def _j(leg: int, k: int) -> int:
    return 3 * leg + k


def _expand_shared(p: np.ndarray, mirrored: bool = False):
    a, b, c = np.zeros(N_JOINTS), np.zeros(N_JOINTS), np.zeros(N_JOINTS)
    for leg in range(4):
        hind = leg in HIND
        side = 1.0 if (leg in LEFT or not mirrored) else -1.0
        b[_j(leg, 0) : _j(leg, 0) + 3] = p[2 + leg]
        a[_j(leg, 0)] = p[0] if hind else p[1]
        a[_j(leg, 1)] = p[6] if hind else p[7]
        a[_j(leg, 2)] = p[8] if hind else p[9]
        c[_j(leg, 0)] = side * (p[10] if hind else p[11])
        c[_j(leg, 1)] = p[12] if hind else p[13]
        c[_j(leg, 2)] = p[14] if hind else p[15]
    return a, b, c


def _expand_free(p: np.ndarray):
    return p[0:12].copy(), p[12:24].copy(), p[24:36].copy()


def _expand_trot(p: np.ndarray):
    splay, a_in, c_mid, a_mid, fh, c_out, a_out, lag, pair, trim = p
    a, b, c = np.zeros(N_JOINTS), np.zeros(N_JOINTS), np.zeros(N_JOINTS)
    for leg in range(4):
        left = leg in LEFT
        phase = 0.0 if leg in (LH, RF) else pair
        i, m, o = _j(leg, 0), _j(leg, 1), _j(leg, 2)
        a[i], b[i], c[i] = a_in, phase, splay  # inner > 0 splays outward on every leg
        a[m], b[m] = a_mid * (1.0 + trim if left else 1.0 - trim), phase
        c[m] = c_mid + (fh if leg in FRONT else -fh)
        a[o], b[o], c[o] = a_out, phase - lag, c_out
    return a, b, c


_PI = math.pi
LAYOUTS: dict[str, Layout] = {
    "shared": Layout(
        "shared",
        (
            "inner_amp_hind", "inner_amp_front", "phase_LH", "phase_LF", "phase_RF", "phase_RH",
            "middle_amp_hind", "middle_amp_front", "outer_amp_hind", "outer_amp_front",
            "inner_off_hind", "inner_off_front", "middle_off_hind", "middle_off_front",
            "outer_off_hind", "outer_off_front",
        ),
        np.array([-1, -1, 0, 0, 0, 0] + [-1] * 10, float),
        np.array([1, 1, TWO_PI, TWO_PI, TWO_PI, TWO_PI] + [1] * 10, float),
        # a diagonal trot of the hips, knees in phase (this layout cannot lag them): it stands
        # and sways but barely walks on the dart robot; the hill climbing must find the rest
        np.array([0.0, 0.0, 0.0, _PI, 0.0, _PI, 0.4, 0.4, 0.2, 0.2, 0.0, 0.0, 0.0, 0.0, 0.1, 0.1]),
        _expand_shared,
    ),
    "free": Layout(
        "free",
        tuple(f"a{i}" for i in range(12)) + tuple(f"b{i}" for i in range(12)) + tuple(f"c{i}" for i in range(12)),
        np.array([-1.0] * 12 + [0.0] * 12 + [-1.0] * 12),
        np.array([1.0] * 12 + [TWO_PI] * 12 + [1.0] * 12),
        np.zeros(36),  # replaced below by the expansion of the trot's initial gait
        _expand_free,
    ),
    "trot": Layout(
        "trot",
        ("inner_splay", "inner_amp", "middle_off", "middle_amp", "middle_front_hind", "outer_off",
         "outer_amp", "outer_lag", "pair_phase", "left_right_trim"),
        # middle_front_hind ≥ 0.25: the front feet stay ahead of the front hips and the hind feet
        # behind the hind hips; with the feet right under the hips (0) σ = 0.2 action noise tips
        # the robot over its front feet within a few steps (docs/gait_and_data.md)
        # pair_phase within π ± 0.2π: the layout stays a (near-)diagonal trot
        np.array([-0.5, -0.3, -1.0, 0.0, 0.25, -1.0, 0.0, 0.0, 0.8 * _PI, -0.5]),
        np.array([0.5, 0.3, 1.0, 1.0, 0.5, 1.0, 1.0, TWO_PI, 1.2 * _PI, 0.5]),
        # the noise-aware tuned trot on the dart robot at kv 2.2, T = 4 (experiments/tune_gait.py;
        # docs/gait_and_data.md "Walking")
        np.array([0.273, 0.062, -0.156, 0.829, 0.289, -0.163, 0.356, 5.421, _PI, 0.0]),
        _expand_trot,
        4.0,
    ),
}


def _free_from_abc(a, b, c) -> np.ndarray:
    # fold negative amplitudes into the phase so the vector lies inside the free ranges
    b = np.where(a < 0, b + _PI, b)
    return np.concatenate([np.abs(a), np.mod(b, TWO_PI), c])


LAYOUTS["free"] = attrs.evolve(
    LAYOUTS["free"], initial=_free_from_abc(*_expand_trot(LAYOUTS["trot"].initial)), period=LAYOUTS["trot"].period
)


class CPGGait(GaitGenerator):
    """``θ_i(t) = a_i·sin(2π t/T + b_i) + c_i`` per joint, clipped to [-1, 1]."""

    n_joints = N_JOINTS

    def __init__(self, config: CPGConfig | None = None):
        self.config = config or CPGConfig()
        self.layout = LAYOUTS[self.config.layout]
        self.period = float(self.layout.period if self.config.period is None else self.config.period)
        init = self.layout.initial if self.config.initial is None else np.asarray(self.config.initial, float)
        self.params = np.array(init, dtype=np.float64)
        if self.params.shape != (self.layout.n,):
            from egoframe.errors import ConfigError

            raise ConfigError(
                f"gait 'cpg': initial has {self.params.size} values, layout '{self.layout.name}' needs {self.layout.n}"
            )

    # ------------------------------------------------------------------ gait
    @property
    def n_params(self) -> int:
        return self.layout.n

    @property
    def param_names(self) -> tuple[str, ...]:
        return self.layout.names

    def coefficients(self, params: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per-joint (a, b, c) of eq. 1 (with ``mirror``: the left and right legs' swapped)."""
        p = self.params if params is None else np.asarray(params, np.float64)
        if self.layout.name == "shared":
            abc = _expand_shared(p, self.config.inner_offsets == "mirrored")
        else:
            abc = self.layout.expand(p)
        if self.config.mirror:
            return tuple(v[MIRROR] for v in abc)
        return abc

    def action(self, t: int, params: np.ndarray | None = None) -> np.ndarray:
        a, b, c = self.coefficients(params)
        theta = a * np.sin(TWO_PI * (float(t) % self.period) / self.period + b) + c  # exactly periodic
        return np.clip(theta, -1.0, 1.0)

    def random_params(self, rng: np.random.Generator) -> np.ndarray:
        return rng.uniform(self.layout.low, self.layout.high)

    def _mutate(self, parent: np.ndarray, idx: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        child = parent.copy()
        lo, hi = self.layout.low[idx], self.layout.high[idx]
        if self.config.mutation == "redraw":
            child[idx] = rng.uniform(lo, hi)
        else:
            child[idx] = np.clip(child[idx] + rng.normal(0.0, self.config.mutation_std, len(idx)) * (hi - lo), lo, hi)
        return child

    # ------------------------------------------------------------------ hill climbing
    def propose(self, parent: np.ndarray, rng: np.random.Generator, population: int | None = None) -> list[np.ndarray]:
        """One generation's candidates (without the parent): copies of ``parent`` with one
        coefficient re-drawn each, plus ``from_scratch`` random individuals."""
        pop = int(population or self.config.population)
        scratch = min(self.config.from_scratch, pop - 1)
        n_copies = pop - 1 - scratch  # the parent itself is the elite (already evaluated)
        # every coefficient gets its turn before any repeats (16 copies ↔ 16 coefficients)
        order = np.concatenate([rng.permutation(self.n_params) for _ in range(n_copies // self.n_params + 1)])
        k = min(self.config.mutate_coefficients, self.n_params)
        out = []
        for i in range(n_copies):
            idx = order[i * k : i * k + k] if k > 1 else order[i : i + 1]
            if len(idx) < k:
                idx = rng.choice(self.n_params, k, replace=False)
            out.append(self._mutate(parent, np.asarray(idx), rng))
        out.extend(self.random_params(rng) for _ in range(scratch))
        return out

    def optimize(
        self,
        evaluate: EvaluateFn,
        rng: np.random.Generator,
        *,
        generations: int,
        wall_time_s: float | None = None,
        progress: Callable[[int, float], None] | None = None,
        population: int | None = None,
    ) -> GaitResult:
        """Elitist hill climbing (supplement §3).

        Generation 0 evaluates the current parameters. Each generation evaluates
        ``population - 1`` new candidates (``population - 1 - from_scratch`` copies of the
        best with one coefficient re-drawn, ``from_scratch`` drawn from scratch); the best
        of the candidates and the kept parent survives, so the best reward never drops.
        """
        t0 = time.perf_counter()
        best = np.array(self.params, np.float64)
        best_r = float(evaluate([best])[0])
        evaluations = 1
        history: list[float] = []
        gen_done = 0
        improvements = 0
        for g in range(int(generations)):
            if wall_time_s is not None and time.perf_counter() - t0 >= wall_time_s:
                break
            cands = self.propose(best, rng, population)
            rewards = [float(r) for r in evaluate(cands)]
            evaluations += len(cands)
            if len(rewards) != len(cands):
                raise ValueError(f"evaluate returned {len(rewards)} rewards for {len(cands)} candidates")
            i = int(np.nanargmax(rewards)) if not all(np.isnan(rewards)) else -1
            if i >= 0 and rewards[i] > best_r:
                best, best_r = np.array(cands[i], np.float64), rewards[i]
                improvements += 1
            history.append(best_r)
            gen_done = g + 1
            if progress is not None:
                progress(gen_done, best_r)
        self.params = best
        return GaitResult(
            params=best.copy(),
            reward=best_r,
            history=tuple(history),
            evaluations=evaluations,
            info={
                "generations": gen_done,
                "improvements": improvements,
                "seconds": time.perf_counter() - t0,
                "layout": self.layout.name,
                "param_names": list(self.layout.names),
            },
        )

    def __getstate__(self):
        return {"config": self.config, "params": self.params}

    def __setstate__(self, state):
        self.__init__(state["config"])
        self.params = np.array(state["params"], np.float64)
