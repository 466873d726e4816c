"""Stage ``gait``: optimise the scenario's gait generator by hill climbing, then verify it.

Candidate rollouts fan out through the scenario's Executor (one job per candidate; the
jobs are module-level functions with picklable arguments). The objective uses the torso's
*true* motion — privileged simulator information. That is allowed here: gait design is the
robot's own offline design step, done once in simulation before any learning, and no
controller reads privileged state at run time.

Objectives (per step, summed over the rollout; displacements in the heading frame of the
episode's start, so drifting sideways or turning away costs):

* ``forward``    100·Δy − 50·|Δx|   (supplement eq. 2)
* ``backward``  −100·Δy − 50·|Δx|
* ``turn_left``  100·Δyaw − 50·(|Δx| + |Δy|)
* ``turn_right`` −100·Δyaw − 50·(|Δx| + |Δy|)

A fall (or unstable physics) ends the rollout and subtracts ``fall_penalty``.

Artifacts in ``ctx.out``: ``gait.json`` (plugin, params, reward, history, evaluations,
seconds, verify) and ``gait_history.png`` (best reward per generation).
"""

from __future__ import annotations

import inspect
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ArtifactError
from ..interfaces import GaitGenerator, Job
from ..records import heading_of, quat_to_matrix
from ..rollout import run_episode
from ..seeding import derive_seed, rng_for
from ..world import WorldSpec

GAIT_FILE = "gait.json"


# ---------------------------------------------------------------- per-episode measures
def step_reward(objective: str, dx: float, dy: float, dyaw: float) -> float:
    """One step's objective (module docstring) from its displacement (dx, dy) in the heading
    frame of the episode's start and its yaw change."""
    if objective == "forward":
        return 100.0 * dy - 50.0 * abs(dx)
    if objective == "backward":
        return -100.0 * dy - 50.0 * abs(dx)
    if objective == "turn_left":
        return 100.0 * dyaw - 50.0 * (abs(dx) + abs(dy))
    if objective == "turn_right":
        return -100.0 * dyaw - 50.0 * (abs(dx) + abs(dy))
    raise ValueError(f"unknown objective {objective!r}")


class _Tracker:
    """Accumulates the objective and displacement in the start heading frame."""

    def __init__(self, pose0: np.ndarray, objective: str):
        self.objective = objective
        psi = heading_of(quat_to_matrix(pose0[3:7]))
        c, s = math.cos(psi), math.sin(psi)
        self.H = np.array([[c, s], [-s, c]])  # world xy -> start heading frame (x right, y fwd)
        self.p0 = np.asarray(pose0[:2], np.float64)
        self.last = self.p0.copy()
        self.reward = 0.0
        self.yaw = 0.0

    def step(self, obs) -> None:
        p = np.asarray(obs.base_pose[:2], np.float64)
        dx, dy = self.H @ (p - self.last)
        self.last = p
        dyaw = float(obs.motion[5])
        self.yaw += dyaw
        self.reward += step_reward(self.objective, float(dx), float(dy), dyaw)

    @property
    def displacement(self) -> np.ndarray:
        return self.H @ (self.last - self.p0)


def gait_episode(
    world_spec: WorldSpec,
    gait: GaitGenerator,
    params: np.ndarray | None,
    seed: int,
    steps: int,
    objective: str = "forward",
    sigma: float = 0.0,
    randomize: bool = False,
    fall_penalty: float = 1000.0,
) -> dict[str, Any]:
    """Job: one episode of ``gait`` (with ``params``), optionally noisy and randomized.

    Returns the objective's reward and the start-frame displacement, yaw change and fall.
    """
    world = world_spec.world(randomize=randomize)
    if params is not None:
        gait = gait.with_params(np.asarray(params, np.float64))
    world.use_texture(None)
    rng = rng_for(seed, "gait-noise")
    tracker: list[_Tracker] = []

    def policy(t, obs):
        if not tracker:
            tracker.append(_Tracker(np.asarray(obs.base_pose), objective))
        else:
            tracker[0].step(obs)
        return gait.sample(t, rng, sigma) if sigma > 0 else gait.action(t)

    obs, acts, rec = run_episode(
        world.sim, world.schedule if randomize else None, policy, seed=seed, max_steps=steps, keep_observations=False
    )
    if not tracker:
        tracker.append(_Tracker(np.asarray(obs[0].base_pose), objective))
    if acts:
        tracker[0].step(obs[-1])
    tr = tracker[0]
    fell = rec.fell or rec.unstable
    dx, dy = tr.displacement
    return {
        "reward": tr.reward - (fall_penalty if fell else 0.0),
        "fell": bool(fell),
        "steps": rec.steps,
        "dx": float(dx),
        "dy": float(dy),
        "dyaw": float(tr.yaw),
        "dt": float(world.sim.control_dt),
    }


def evaluate_candidate(world_spec, gait, params, seeds, steps, objective, fall_penalty) -> float:
    """Job: mean reward of one candidate over the rollout seeds."""
    rs = [gait_episode(world_spec, gait, params, s, steps, objective, 0.0, False, fall_penalty)["reward"] for s in seeds]
    return float(np.mean(rs))


# ---------------------------------------------------------------- verification
def summarize(episodes: list[dict[str, Any]]) -> dict[str, Any]:
    steps = np.array([e["steps"] for e in episodes], float)
    dt = episodes[0]["dt"] if episodes else 0.0  # no episodes: no time (every rate below is 0)
    dy = np.array([e["dy"] for e in episodes])
    dx = np.array([e["dx"] for e in episodes])
    yaw = np.array([e["dyaw"] for e in episodes])
    total_t = float(steps.sum() * dt)
    return {
        "episodes": len(episodes),
        "steps": int(steps.max()) if len(steps) else 0,
        "total_steps": int(steps.sum()),
        "forward_speed_mps": float(dy.sum() / total_t) if total_t > 0 else 0.0,
        "forward_mm_per_s": float(1000 * dy.sum() / total_t) if total_t > 0 else 0.0,
        "forward_m_mean": float(dy.mean()),
        "lateral_drift_m": float(np.abs(dx).mean()),
        "lateral_over_forward": float(np.abs(dx).sum() / max(abs(dy.sum()), 1e-9)),
        "yaw_drift_rad": float(np.abs(yaw).mean()),
        "fall_rate": float(np.mean([e["fell"] for e in episodes])),
    }


def verify_gait(executor, world_spec, gait, root_seed, *, episodes, steps, sigma, noisy_steps, randomize) -> dict[str, Any]:
    """Measure a gait: ``episodes`` seeded episodes without noise (``steps`` each) and with
    σ noise (``noisy_steps`` each), both with and without the scenario's randomizers."""
    plans = [("clean", 0.0, False, steps), ("with_noise", sigma, False, noisy_steps)]
    if randomize:
        plans.append(("with_noise_randomized", sigma, True, noisy_steps))
    jobs, tags = [], []
    for tag, sig, rnd, n in plans:
        for i in range(episodes):
            seed = derive_seed(root_seed, "gait", "verify", i)
            jobs.append(Job(gait_episode, (world_spec, gait, None, seed, n, "forward", sig, rnd), key=f"verify-{tag}-{i}"))
            tags.append(tag)
    res = executor.map(jobs)
    out: dict[str, Any] = {}
    for tag, sig, rnd, n in plans:
        s = summarize([r for r, t in zip(res, tags, strict=True) if t == tag])
        s["sigma"] = sig
        s["randomized"] = rnd
        if tag == "clean":
            out.update(s)
        else:
            out[tag] = s
    return out


# ---------------------------------------------------------------- the stage
def _plot(history, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.2), dpi=100)
    ax.plot(range(len(history)), history, marker=".")
    ax.set_xlabel("generation")
    ax.set_ylabel("best reward")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def run(ctx) -> dict[str, Any]:
    sc = ctx.scenario
    cfg = sc.stages.gait
    gait: GaitGenerator = ctx.build(sc.gait)
    if cfg.initial is not None:
        gait.with_params(np.asarray(cfg.initial, np.float64))
    world_spec = WorldSpec.from_scenario(sc, ctx.registry, textures=False)  # rollouts on the plain ground
    ex = ctx.executor()
    seeds = [derive_seed(ctx.seed, "gait", "rollout", k) for k in range(cfg.rollout_episodes)]

    def evaluate(batch):
        jobs = [
            Job(evaluate_candidate, (world_spec, gait, np.asarray(p), seeds, cfg.rollout_steps, cfg.objective, cfg.fall_penalty), key=f"candidate-{i}")
            for i, p in enumerate(batch)
        ]
        return ex.map(jobs)

    t0 = time.perf_counter()
    bar = ctx.progress(cfg.generations, "gait: hill climbing", unit="gen")

    def progress(gen, best):
        bar.update(1)
        bar.set_postfix(best=f"{best:.1f}")
        ctx.log.info("gait generation %d: best reward %.2f", gen, best)

    kwargs: dict[str, Any] = {"generations": cfg.generations, "wall_time_s": cfg.wall_time_s, "progress": progress}
    if "population" in inspect.signature(gait.optimize).parameters:
        kwargs["population"] = cfg.population
    try:
        result = gait.optimize(evaluate, rng_for(ctx.seed, "gait", "optimize"), **kwargs)
    finally:
        bar.close()
    seconds = time.perf_counter() - t0
    gait.with_params(result.params)

    t1 = time.perf_counter()
    verify = verify_gait(
        ex, world_spec, gait, ctx.seed,
        episodes=cfg.verify_episodes, steps=cfg.verify_steps, sigma=sc.stages.collect.sigma,
        noisy_steps=sc.stages.collect.max_steps, randomize=bool(sc.randomizers),
    )
    verify["seconds"] = time.perf_counter() - t1
    doc = {
        "plugin": sc.gait.plugin,
        "params": [float(v) for v in result.params],
        "param_names": list(getattr(gait, "param_names", ()) or ()),
        "reward": float(result.reward),
        "objective": cfg.objective,
        "history": [float(h) for h in result.history],
        "evaluations": int(result.evaluations),
        "generations": len(result.history),
        "seconds": seconds,
        "generations_per_min": (60.0 * len(result.history) / seconds) if seconds > 0 and result.history else None,
        "rollout_steps": cfg.rollout_steps,
        "info": {k: v for k, v in result.info.items() if isinstance(v, int | float | str | list | bool)},
        "verify": verify,
        "privileged": "the objective and the verification read the simulator's true torso pose (offline gait design)",
    }
    ctx.out.mkdir(parents=True, exist_ok=True)
    tmp = ctx.out / (GAIT_FILE + ".tmp")
    tmp.write_text(json.dumps(doc, indent=1))
    tmp.replace(ctx.out / GAIT_FILE)
    _plot([float(result.reward)] if not result.history else list(result.history), ctx.out / "gait_history.png",
          f"{sc.gait.plugin} gait, objective {cfg.objective}")
    ctx.log.info(
        "gait: reward %.1f after %d generations (%.0f s); clean %.3f m/s, noisy %.1f mm/s, falls %.0f%%",
        result.reward, len(result.history), seconds, verify["forward_speed_mps"],
        verify["with_noise"]["forward_mm_per_s"], 100 * verify["with_noise"]["fall_rate"],
    )
    return doc


def load_gait(ctx_or_path, registry=None, spec=None) -> GaitGenerator:
    """The gait generator of a ``gait`` artifact with its optimised parameters set.

    ``load_gait(ctx)`` reads ``ctx.inputs["gait"]`` and builds ``ctx.scenario.gait``;
    ``load_gait(path, registry, spec)`` reads a folder or a ``gait.json`` file.
    """
    if hasattr(ctx_or_path, "inputs"):
        ctx = ctx_or_path
        if "gait" not in ctx.inputs:
            raise ArtifactError("this stage needs the 'gait' stage's artifact (ctx.inputs['gait'] is missing)")
        path = Path(ctx.inputs["gait"])
        registry = registry or ctx.registry
        spec = spec or ctx.scenario.gait
    else:
        path = Path(ctx_or_path)
    if registry is None or spec is None:
        raise TypeError("load_gait(path, registry, spec) needs a registry and the gait's ComponentSpec")
    file = path / GAIT_FILE if path.is_dir() else path
    try:
        doc = json.loads(file.read_text())
        params = np.asarray(doc["params"], np.float64)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ArtifactError(f"{file}: not a readable gait artifact ({exc})") from exc
    if params.ndim != 1 or not np.all(np.isfinite(params)):
        raise ArtifactError(f"{file}: gait parameters are not finite numbers ({params.tolist()}); rerun with --force gait")
    if doc.get("plugin") != spec.plugin:
        raise ArtifactError(f"{file}: gait was optimised with plugin '{doc.get('plugin')}', the scenario uses '{spec.plugin}'")
    gait = spec.build(registry)
    try:
        return gait.with_params(params)
    except ValueError as exc:
        raise ArtifactError(f"{file}: {exc} (was the gait layout changed? re-run the gait stage)") from exc
