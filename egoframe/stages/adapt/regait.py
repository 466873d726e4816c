"""Re-optimising the gait on the damaged robot (stage ``adapt``, settings ``stages.adapt.regait``).

A shortened shank can break the gait itself: under the intact gait the 50 %-shank robot makes a
quarter of its intact forward motion per step, and no self-model can plan its way out of a gait
that does not walk (docs/adaptation.md). So after detection the robot re-runs the gait plugin's
own hill climbing (``GaitGenerator.optimize``) on its damaged body, starting from the intact
gait, with the gait stage's objective — the task's own step reward, scaled by
``stages.gait.reward_scale`` (:func:`egoframe.stages.gait.task_step_reward`) — computed from

* ``odometry`` (the default): the robot's own estimate of every step's motion (camera + IMU,
  :mod:`egoframe.odometry`), composed in the plane — nothing privileged. A fall ends the
  rollout with the fall penalty; the robot senses it (``SensedObservation.fallen``: the body
  tilt past the limit, what its IMU's gravity reading shows);
* ``privileged``: the simulator's true torso motion (an upper bound).

Both are computed for every rollout (the one not optimised is recorded), so the report can say
how well the self-sensed fitness ranks candidates against the truth. Rollouts run on the
control terrain with action noise σ (``regait.sigma``) drawn from the rollout's seed — the same
noise for every candidate — so the winner is robust to the perturbations the MPC applies.
``regait.population`` is the gait stage's ``stages.gait.population`` unless given.
"""

from __future__ import annotations

import copy
import inspect
import time
from typing import Any

import numpy as np

from ...control import Controller, run_control_episode
from ...gait_objective import finite_objectives, task_step_reward
from ...interfaces import Job
from ...odometry import Odometry, OnlineOdometry
from ...records import step_motions
from ...seeding import derive_seed, rng_for


class NoisyGaitController(Controller):
    """Executes the gait with N(0, σ) action noise and keeps the odometry estimate of every step."""

    name = "noisy_gait"

    def __init__(self, odometry: Odometry | None, sigma: float):
        self.online = OnlineOdometry(odometry) if odometry is not None else None
        self.sigma = float(sigma)
        self.estimates: list[np.ndarray] = []
        self._started = False

    def start_episode(self) -> None:
        self.estimates, self._started = [], False

    def observe(self, obs, action) -> None:
        if self.online is None:
            return
        if not self._started:
            self.online.start_episode(obs)
            self._started = True
        else:
            self.estimates.append(np.asarray(self.online.update(obs), np.float64))

    def act(self, t, nominal, rng):
        a = np.asarray(nominal, np.float64)[0]
        return np.clip(a + rng.normal(0.0, self.sigma, size=a.shape), -1.0, 1.0) if self.sigma > 0 else a


def objective_of_motions(motions: np.ndarray, task, scale: float = 50.0) -> float:
    """The gait objective summed over step motions (T, 6), each in the body frame at its start:
    every step's (dx, dy) is rotated into the heading frame of the episode's start and rewarded by
    ``task`` from the position reached so far (as the gait stage does)."""
    if isinstance(task, str):
        raise TypeError(f"objective_of_motions: pass the task (a Task built from its plugin), not its name {task!r}")
    from ...planar import integrate, start_frame_steps

    m = np.asarray(motions, np.float64).reshape(-1, 6)
    dx, dy, _ = start_frame_steps(m)  # each step in the start heading frame
    path = integrate(m)  # the position before each step
    return float(sum(task_step_reward(task, [dx[k], dy[k], m[k, 2], m[k, 3], m[k, 4], m[k, 5]], path[k, 0], path[k, 1], scale)
                     for k in range(len(m))))


def regait_rollout(world_spec, gait, params, seeds, steps, objective, sigma, fall_penalty, odometry, task, terrain, texture_seed,
                   reward_scale: float = 50.0) -> dict[str, Any]:
    """Job: one candidate's rollouts on the damaged robot; both fitnesses (mean over ``seeds``)."""
    world = world_spec.world(randomize=False)
    g = copy.deepcopy(gait).with_params(np.asarray(params, np.float64))
    texture = world.texture_image(terrain, texture_seed) if terrain else None
    ctrl = NoisyGaitController(odometry, sigma)
    fit: dict[str, list[float]] = {"odometry": [], "privileged": []}
    forward, falls, walked = [], 0, 0
    for seed in seeds:
        res = run_control_episode(world.sim, None, ctrl, g, seed=int(seed), steps=int(steps), task=task, texture=texture)
        fell = bool(res.fell or res.unstable)
        truth = step_motions(res.poses)
        n = len(truth)
        est = np.asarray(ctrl.estimates, np.float64).reshape(-1, 6)
        penalty = fall_penalty if fell else 0.0
        fit["privileged"].append(objective_of_motions(truth, objective, reward_scale) - penalty)
        fit["odometry"].append(objective_of_motions(est, objective, reward_scale) - penalty if odometry is not None else float("nan"))
        forward.append(1000.0 * float(res.y) / max(n, 1))
        falls += fell
        walked += int(res.steps)
    return {"odometry": float(np.mean(fit["odometry"])), "privileged": float(np.mean(fit["privileged"])),
            "forward_mm_per_step": float(np.mean(forward)), "falls": int(falls), "steps_walked": walked}


def _spearman(a, b) -> float:
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 3:
        return float("nan")
    ra, rb = np.argsort(np.argsort(a[ok])), np.argsort(np.argsort(b[ok]))
    if ra.std() == 0 or rb.std() == 0:
        return float("nan")
    return float(np.corrcoef(ra, rb)[0, 1])


def reoptimize_gait(ctx, cfg, population: int, world_spec, gait, odometry, task, terrain, texture_seed, objective, fall_penalty: float,
                    reward_scale: float = 50.0):
    """Hill-climb ``gait`` on ``world_spec`` (the damaged robot) with the step reward of the task
    ``objective`` (a Task: the one whose reward climbed the intact gait). ``cfg``: ``stages.adapt.regait``;
    ``population``: its population, resolved (the gait stage's unless it gives one). Returns (new gait, info)."""
    ex = ctx.executor()
    seeds = [derive_seed(ctx.seed, "adapt", "regait", k) for k in range(cfg.episodes)]
    g = copy.deepcopy(gait)
    tried: list[dict[str, Any]] = []
    params_tried: list[np.ndarray] = []

    def evaluate(batch):
        jobs = [Job(regait_rollout, (world_spec, g, np.asarray(p, np.float64), seeds, cfg.steps, objective, cfg.sigma,
                                     fall_penalty, odometry, task, terrain, texture_seed, reward_scale), key=f"regait-{len(tried) + i}")
                for i, p in enumerate(batch)]
        res = ex.map(jobs)
        tried.extend(res)
        params_tried.extend(np.asarray(p, np.float64) for p in batch)
        return finite_objectives([r[cfg.fitness] for r in res], getattr(task, "name", None) or type(task).__name__,
                                 "estimated motion" if cfg.fitness == "odometry" else "motion")

    def progress(gen, best):
        ctx.log.info("adapt: gait generation %d on the damaged robot: best %s fitness %.1f", gen, cfg.fitness, best)

    kwargs: dict[str, Any] = {"generations": cfg.generations, "progress": progress}
    if "population" in inspect.signature(g.optimize).parameters:
        kwargs["population"] = int(population)
    t0 = time.perf_counter()
    result = g.optimize(evaluate, rng_for(ctx.seed, "adapt", "regait", "optimize"), **kwargs)
    seconds = time.perf_counter() - t0
    g.with_params(result.params)
    best = next((i for i, p in enumerate(params_tried) if np.array_equal(p, result.params)), 0)
    before, after = tried[0], tried[best]
    info = {
        "fitness": cfg.fitness,
        "generations": len(result.history),
        "evaluations": int(result.evaluations),
        "seconds": seconds,
        "steps": int(cfg.steps),
        # the robot time the search cost: every step walked on the damaged robot (a rollout ends at a fall)
        "steps_walked": int(sum(r["steps_walked"] for r in tried)),
        "rollouts": int(len(tried) * len(seeds)),
        "sigma": float(cfg.sigma),
        "history": [float(h) for h in result.history],
        "params_before": [float(v) for v in np.asarray(gait.params)],
        "params": [float(v) for v in result.params],
        "changed": bool(best != 0),
        "odometry_before": before["odometry"], "odometry_after": after["odometry"],
        "privileged_before": before["privileged"], "privileged_after": after["privileged"],
        "forward_mm_per_step_before": before["forward_mm_per_step"], "forward_mm_per_step_after": after["forward_mm_per_step"],
        "falls_before": before["falls"], "falls_after": after["falls"],
        "fitness_rank_correlation": _spearman([r["odometry"] for r in tried], [r["privileged"] for r in tried]),
    }
    return g, info
