"""Stage ``gait``: one nominal gait per task, each optimised by hill climbing, then verified.

Candidate rollouts fan out through the scenario's Executor (one job per candidate; the
jobs are module-level functions with picklable arguments). The objective uses the torso's
*true* motion — privileged simulator information. That is allowed here: gait design is the
robot's own offline design step, done once in simulation before any learning, and no
controller reads privileged state at run time.

Gaits per task. Every task of ``tasks:`` gets its own gait, climbed on **that task's step
reward** (:meth:`egoframe.interfaces.Task.reward`) of every step's true motion — no second copy
of the rewards lives here. The motion handed to the task is the step's displacement in the
heading frame of the episode's start (so drifting sideways or turning away costs, as in the
supplement's eq. 2) with the true dz, droll, dpitch and dyaw, from ``TaskState(x, y, 0)``, the
true position before the step (the heading is already folded into the motion). The sum over the
rollout is multiplied by ``stages.gait.reward_scale`` (50: forward's 2δy − |δx| becomes eq. 2's
100Δy − 50|Δx|). So, per step:

* ``forward``    50·(2Δy − |Δx|)       (= supplement eq. 2)
* ``backward``   50·(−2Δy − |Δx|)
* ``turn_left``  50·Δyaw;  ``turn_right`` −50·Δyaw
* ``goto``       50·2·(d_before − d_after) (the progress toward the goal; the sum telescopes to
  the distance gained over the rollout)

A fall (or unstable physics) ends the rollout and subtracts ``fall_penalty``. Every task's
climb uses the same generator and rollout seeds (common random numbers), so a task's gait does
not depend on which other tasks the scenario has: a scenario whose only task is ``forward``
gets exactly the one forward gait it always had. ``stages.gait.gaits`` names a gait for a task
instead (parameters or a ``gait.json``); ``stages.gait.objective: <task plugin>`` restores the
old behaviour (one gait, climbed on that task's reward, for every task).

Artifacts in ``ctx.out``: ``gait.json`` (the first task's gait: plugin, params, reward, history,
evaluations, seconds, verify, and ``gaits``: task name → the file of its gait), ``gait_<task>.json``
for the other tasks' gaits, ``gait_history.png`` / ``gait_history_<task>.png`` (best reward per
generation).
"""

from __future__ import annotations

import inspect
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError, PluginError
from ..gait_objective import finite_objectives, task_step_reward  # noqa: F401 - finite_objectives re-exported
from ..interfaces import GaitGenerator, Job, Task
from ..rollout import run_episode
from ..scenario_schema import ComponentSpec, task_labels
from ..seeding import derive_seed, rng_for
from ..stage_artifacts import GAIT_FILE, gait_files, gait_index, gait_name_of, load_gait, load_gaits  # noqa: F401 - re-exported
from ..world import WorldSpec

#: the task plugin whose reward climbs the gait of a scenario without tasks
DEFAULT_OBJECTIVE = "forward"


# ---------------------------------------------------------------- per-episode measures
def step_reward(objective: str, dx: float, dy: float, dyaw: float) -> float:
    """Removed: the gait objective is a task's reward now (:func:`task_step_reward`)."""
    raise ConfigError(
        f"egoframe.stages.gait.step_reward({objective!r}, …) is gone: the gait objective is the task's own step reward "
        "(egoframe.stages.gait.task_step_reward(task, motion, x, y, scale)); build the task plugin "
        f"(registry.build('task', {objective!r})) and pass it")


class _Tracker:
    """Accumulates the objective and displacement in the start heading frame."""

    def __init__(self, pose0: np.ndarray, task: Task | None, scale: float = 1.0):
        from ..planar import frame_matrix, heading

        self.task, self.scale = task, float(scale)
        self.H = frame_matrix(heading(pose0))  # world xy -> start heading frame (x right, y fwd), applied with @
        self.p0 = np.asarray(pose0[:2], np.float64)
        self.last = self.p0.copy()
        self.reward = 0.0
        self.yaw = 0.0

    def step(self, obs) -> None:
        p = np.asarray(obs.base_pose[:2], np.float64)
        x, y = self.H @ (self.last - self.p0)  # true position before the step
        dx, dy = self.H @ (p - self.last)
        self.last = p
        m = np.asarray(obs.motion, np.float64)
        dyaw = float(m[5])
        self.yaw += dyaw
        if self.task is not None:
            motion = [dx, dy, m[2], m[3], m[4], dyaw]
            r = task_step_reward(self.task, motion, x, y, self.scale)
            if not math.isfinite(r) and all(math.isfinite(v) for v in (*motion, x, y)):
                raise PluginError(f"task {type(self.task).__name__}: reward {r!r} for the finite step motion "
                                  f"{np.round(motion, 4).tolist()} from ({x:.3f}, {y:.3f}); a reward must be finite for every "
                                  "motion (egoframe.testing.check_task probes for this)")
            self.reward += r

    @property
    def displacement(self) -> np.ndarray:
        return self.H @ (self.last - self.p0)


def gait_episode(
    world_spec: WorldSpec,
    gait: GaitGenerator,
    params: np.ndarray | None,
    seed: int,
    steps: int,
    task: Task | None = None,
    sigma: float = 0.0,
    randomize: bool = False,
    fall_penalty: float = 1000.0,
    reward_scale: float = 50.0,
) -> dict[str, Any]:
    """Job: one episode of ``gait`` (with ``params``), optionally noisy and randomized.

    Returns the task's objective (0 without a task, minus the fall penalty) and the start-frame
    displacement, yaw change and fall.
    """
    if isinstance(task, str):
        raise TypeError(f"gait_episode: pass the task itself (a Task built from its plugin), not its name {task!r}")
    world = world_spec.world(randomize=randomize)
    if params is not None:
        gait = gait.with_params(np.asarray(params, np.float64))
    world.use_texture(None)
    rng = rng_for(seed, "gait-noise")
    tracker: list[_Tracker] = []

    def policy(t, obs):
        if not tracker:
            tracker.append(_Tracker(np.asarray(obs.base_pose), task, reward_scale))
        else:
            tracker[0].step(obs)
        return gait.sample(t, rng, sigma) if sigma > 0 else gait.action(t)

    obs, acts, rec = run_episode(
        world.sim, world.schedule if randomize else None, policy, seed=seed, max_steps=steps, keep_observations=False
    )
    if not tracker:
        tracker.append(_Tracker(np.asarray(obs[0].base_pose), task, reward_scale))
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


def evaluate_candidate(world_spec, gait, params, seeds, steps, task, fall_penalty, reward_scale=50.0, sigma=0.0) -> float:
    """Job: mean objective of one candidate over the rollout seeds (with action noise ``sigma``
    drawn from each seed: every candidate meets the same noise)."""
    rs = [gait_episode(world_spec, gait, params, s, steps, task, sigma, False, fall_penalty, reward_scale)["reward"] for s in seeds]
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
        "lateral_m_mean": float(dx.mean()),
        "yaw_rad_mean": float(yaw.mean()),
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
            jobs.append(Job(gait_episode, (world_spec, gait, None, seed, n, None, sig, rnd), key=f"verify-{tag}-{i}"))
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


def gait_plan(scenario, registry) -> tuple[list[tuple[str, ComponentSpec]], dict[str, str]]:
    """The gaits the stage makes, ``[(gait name, task spec whose reward climbs it)]`` in order, and
    which gait every task walks with (``{task name: gait name}``).

    Default: one gait per task, named like the task (:func:`~egoframe.scenario_schema.task_labels`);
    with ``stages.gait.objective: P`` one gait named ``P``, climbed on task plugin ``P``'s reward (its
    default configuration), for every task; a scenario without tasks gets one ``forward`` gait."""
    cfg = scenario.stages.gait
    tasks = list(scenario.tasks)
    labels = task_labels(tasks)
    if cfg.objective is not None or not tasks:
        name = cfg.objective or DEFAULT_OBJECTIVE
        try:
            registry.get("task", name)
        except Exception as exc:  # noqa: BLE001 - an unknown plugin: say what the setting means now
            raise ConfigError(
                f"stages.gait.objective: {name!r} is not a task plugin ({exc}). The gait objective is a task's reward now: "
                "set objective: null to give every task of `tasks:` its own gait, or name a task plugin") from exc
        return [(name, ComponentSpec("task", name, None))], {t: name for t in labels}
    unknown = sorted(set(cfg.gaits) - set(labels))
    if unknown:
        raise ConfigError(f"stages.gait.gaits: {', '.join(map(repr, unknown))} name no task of the scenario (tasks: {', '.join(labels)})")
    plan: list[tuple[str, ComponentSpec]] = []
    task_gait: dict[str, str] = {}
    seen: dict[str, str] = {}  # the same task twice (same plugin and configuration): one gait
    for label, spec in zip(labels, tasks, strict=True):
        same = repr((spec.plugin, spec.config))
        if same in seen and label not in cfg.gaits and seen[same] not in cfg.gaits:
            task_gait[label] = seen[same]
            continue
        seen.setdefault(same, label)
        plan.append((label, spec))
        task_gait[label] = label
    return plan, task_gait


def gait_file(index: int, name: str) -> str:
    """The file of the ``index``-th gait of the stage: ``gait.json`` for the first, ``gait_<name>.json`` after."""
    return GAIT_FILE if index == 0 else f"gait_{name}.json"


def given_params(entry: dict, registry, spec) -> tuple[np.ndarray, dict[str, Any]]:
    """Parameters of a ``stages.gait.gaits`` entry ({params: …} or {path: gait.json}) and a record of where they came from."""
    if "params" in entry:
        return np.asarray(entry["params"], np.float64), {"params": [float(v) for v in entry["params"]]}
    g = load_gait(Path(entry["path"]), registry, spec)
    return np.asarray(g.params, np.float64), {"path": str(entry["path"])}


def run(ctx) -> dict[str, Any]:
    sc = ctx.scenario
    cfg = sc.stages.gait
    plan, task_gait = gait_plan(sc, ctx.registry)
    world_spec = WorldSpec.from_scenario(sc, ctx.registry, textures=False)  # rollouts on the plain ground
    ex = ctx.executor()
    # the same rollout seeds and generator for every task's climb (common random numbers)
    seeds = [derive_seed(ctx.seed, "gait", "rollout", k) for k in range(cfg.rollout_episodes)]
    files = {name: gait_file(i, name) for i, (name, _spec) in enumerate(plan)}
    index = {t: files[g] for t, g in task_gait.items()}
    climbed = [name for name, _ in plan if name not in cfg.gaits]
    bar = ctx.progress(cfg.generations * len(climbed), "gait: hill climbing", unit="gen")
    ctx.out.mkdir(parents=True, exist_ok=True)
    docs: dict[str, dict[str, Any]] = {}
    try:
        for i, (name, task_spec) in enumerate(plan):
            docs[name] = optimise_one(ctx, i, name, task_spec, world_spec, ex, seeds, bar)
    finally:
        bar.close()
    for i, (name, _spec) in enumerate(plan):
        doc = docs[name]
        if i == 0:
            doc["gaits"] = index  # task → the file of its gait
        tmp = ctx.out / (files[name] + ".tmp")
        tmp.write_text(json.dumps(doc, indent=1))
        tmp.replace(ctx.out / files[name])
    return docs[plan[0][0]]


def optimise_one(ctx, i: int, name: str, task_spec: ComponentSpec, world_spec, ex, seeds, bar) -> dict[str, Any]:
    """Climb (or take from ``stages.gait.gaits``) and verify the gait ``name`` on ``task_spec``'s reward."""
    sc = ctx.scenario
    cfg = sc.stages.gait
    gait: GaitGenerator = ctx.build(sc.gait)
    if cfg.initial is not None:
        gait.with_params(np.asarray(cfg.initial, np.float64))
    task: Task = ctx.build(task_spec)

    def evaluate(batch):
        jobs = [
            Job(evaluate_candidate, (world_spec, gait, np.asarray(p), seeds, cfg.rollout_steps, task, cfg.fall_penalty, cfg.reward_scale,
                                     cfg.rollout_sigma),
                key=f"{name}-candidate-{i}")
            for i, p in enumerate(batch)
        ]
        return finite_objectives(ex.map(jobs), task_spec.plugin)

    t0 = time.perf_counter()
    given = None
    if name in cfg.gaits:
        params, given = given_params(cfg.gaits[name], ctx.registry, sc.gait)
        try:
            gait.with_params(params)
        except ValueError as exc:
            raise ConfigError(f"stages.gait.gaits.{name}: {exc}") from exc
        reward = float(evaluate([params])[0])
        params, history, evaluations, info = np.asarray(gait.params, np.float64), (), 1, {"given": True}
    else:
        def progress(gen, best):
            bar.update(1)
            bar.set_postfix(task=name, best=f"{best:.1f}")
            ctx.log.info("gait %s generation %d: best reward %.2f", name, gen, best)

        kwargs: dict[str, Any] = {"generations": cfg.generations, "wall_time_s": cfg.wall_time_s, "progress": progress}
        if "population" in inspect.signature(gait.optimize).parameters:
            kwargs["population"] = cfg.population
        result = gait.optimize(evaluate, rng_for(ctx.seed, "gait", "optimize"), **kwargs)
        params, reward, history, evaluations, info = result.params, result.reward, result.history, result.evaluations, result.info
    seconds = time.perf_counter() - t0
    gait.with_params(params)

    t1 = time.perf_counter()
    verify = verify_gait(
        ex, world_spec, gait, ctx.seed,
        episodes=cfg.verify_episodes, steps=cfg.verify_steps, sigma=sc.stages.collect.sigma,
        noisy_steps=sc.stages.collect.max_steps, randomize=bool(sc.randomizers),
    )
    verify["seconds"] = time.perf_counter() - t1
    doc = {
        "plugin": sc.gait.plugin,
        "name": name,
        "params": [float(v) for v in params],
        "param_names": list(getattr(gait, "param_names", ()) or ()),
        "reward": float(reward),
        "objective": name,
        "objective_task": task_spec.plugin,
        "reward_scale": float(cfg.reward_scale),
        "history": [float(h) for h in history],
        "evaluations": int(evaluations),
        "generations": len(history),
        "seconds": seconds,
        "generations_per_min": (60.0 * len(history) / seconds) if seconds > 0 and history else None,
        "rollout_steps": cfg.rollout_steps,
        "rollout_sigma": float(cfg.rollout_sigma),
        "info": {k: v for k, v in info.items() if isinstance(v, int | float | str | list | bool)},
        "verify": verify,
        "privileged": "the objective and the verification read the simulator's true torso pose (offline gait design)",
    }
    if given is not None:
        doc["given"] = given
    png = "gait_history.png" if i == 0 else f"gait_history_{name}.png"
    _plot([float(reward)] if not history else list(history), ctx.out / png, f"{sc.gait.plugin} gait, objective {name}")
    ctx.log.info(
        "gait %s: reward %.1f after %d generations (%.0f s); clean %.3f m/s forward, %.2f rad yaw; noisy %.1f mm/s, falls %.0f%%",
        name, reward, len(history), seconds, verify["forward_speed_mps"], verify["yaw_rad_mean"],
        verify["with_noise"]["forward_mm_per_s"], 100 * verify["with_noise"]["fall_rate"],
    )
    return doc
