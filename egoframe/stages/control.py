"""Control stage: every task × every controller × K episodes, on the same seeds.

Inputs: ``gait`` (the optimised gait of every task: ``gait.json`` and ``gait_<task>.json``) and
``train`` (the trained self-models). Every task is walked around its *own* gait: the open-loop
baseline of a task is that gait, and the MPC samples around it. Outputs in ``ctx.out``:

* ``control.json`` — flat keys ``control.<task>.<controller>.<score_mean|score_std|episodes|
  falls|plan_ms_mean|x_mean|y_mean|yaw_mean>`` plus lists ``….scores`` (one per episode), the terrain
  and the episode seeds; for controllers that keep an odometry estimate ``….drift_m_mean|drift_m_max|
  drift_yaw_abs_mean`` (its distance from the true position at the end) and ``….drift_m_episodes``;
  under ``stages.control.plan_gaits: all`` ``….alternative_gait_share`` (the share of planned steps whose action
  was planned around another task's gait);
  for tasks with :meth:`~egoframe.interfaces.Task.episode_metrics` (goto: ``final_distance``,
  ``success``, ``closest_distance``, ``reached``) ``….<name>_mean|_median|_min|_max`` and ``….<name>_episodes``;
* ``trajectories.npz`` — per (task, controller, episode): true torso poses, executed actions
  and the controller's own pose estimate;
* ``trajectories_<task>.png`` — top-down true torso paths in the start heading frame, one
  colour per controller;
* ``scores.md`` — the score table (mean ± std over episodes);
* ``video_<task>_<controller>.mp4`` (GIF when ffmpeg is missing) — the egocentric camera of
  episode 0 of the first MPC controller on the first task beside a third-person view of the
  robot (torso, legs, executed and believed path), when ``stages.control.video``.

Controllers: ``open_loop`` (the gait alone) and ``mpc+<model key>`` (the scenario's planner with
that self-model). Episode ``k`` uses the seed ``derive_seed(stage seed, "control", "episode", k)``
for every task and every controller, so all controllers meet the same start states,
randomizations and planner noise streams. The terrain is ``stages.control.terrain`` (a texture
plugin named in ``textures:``) or else the first texture of the scenario, generated with a
seed of its own (``derive_seed(stage seed, "control", "texture", plugin)``): a fresh variant of
the terrain the models were trained on, placed by the randomizers like the training data.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from ..control import Controller, EpisodeResult, MPCController, OpenLoopController, parse_controller, run_control_episode
from ..control_setup import offline_only, task_names, terrain_label
from ..control_tables import goal_table
from ..errors import ArtifactError, ConfigError
from ..pipeline_context import StageContext
from ..seeding import derive_seed


# ------------------------------------------------------------------ inputs
def load_gait_from(ctx: StageContext, task: str | None = None):
    """The scenario's gait generator with the parameters the gait stage made for ``task`` (its own
    nominal gait; None: the first task's, ``gait.json``)."""
    from ..stage_artifacts import load_gait

    return load_gait(ctx, task=task)


def load_model_from(ctx: StageContext, key: str):
    folder = ctx.inputs.get("train")
    if folder is None:
        raise ArtifactError(f"control: controller 'mpc+{key}' needs the train stage's models, but there is no train input")
    from ..stage_artifacts import load_model  # written by the train stage

    return load_model(ctx.registry, ctx.scenario, Path(folder), key)


def controller_names(ctx: StageContext) -> tuple[str, ...]:
    scn = ctx.scenario
    names = scn.stages.control.controllers
    if names is None:
        from ..stage_artifacts import trained_in

        folder = (getattr(ctx, "inputs", None) or {}).get("train")
        trained = trained_in(folder) if folder is not None else None  # stages.train.models may leave some out
        names = ("open_loop",) + tuple(f"mpc+{k}" for k, spec in scn.models.items()
                                       if not offline_only(spec) and (trained is None or k in trained))
    for n in names:
        try:
            kind, model = parse_controller(n)
        except ValueError as exc:
            raise ConfigError(f"stages.control.controllers: {exc}") from exc
        if model is not None and model not in scn.models:
            known = ", ".join(scn.models) or "(none)"
            raise ConfigError(f"stages.control.controllers: {n!r} names model {model!r}, which is not a key of `models:` ({known})")
    if len(set(names)) != len(names):
        raise ConfigError(f"stages.control.controllers: duplicate controller names in {list(names)}")
    return tuple(names)


def build_world(ctx: StageContext):
    """(simulator, randomization schedule, texture image, terrain name) for the control episodes."""
    from ..world import WorldSpec

    scn = ctx.scenario
    world = WorldSpec.from_scenario(scn, ctx.registry).build()
    label = terrain_label(scn)
    texture, terrain = None, "plain"
    if label is not None:
        terrain = label
        texture = world.texture_image(label, derive_seed(ctx.seed, "control", "texture", label) % (2**31))
    return world.sim, world.schedule, texture, terrain


def gait_library(folder: Path, registry, spec) -> dict[str, Any]:
    """``{gait file: generator}`` of every distinct gait of a gait-stage folder."""
    from ..stage_artifacts import gait_files, load_gait

    return {file: load_gait(Path(folder) / file, registry, spec) for file in gait_files(Path(folder)).values()}


def alternative_gaits(folder: Path, library: dict[str, Any], task: str) -> list[Any]:
    """The gaits of ``library`` (:func:`gait_library`) other than ``task``'s own."""
    from ..stage_artifacts import GAIT_FILE, gait_index

    own = gait_index(Path(folder)).get(task, GAIT_FILE)
    return [g for file, g in library.items() if file != own]


def check_plan_gaits(cfg, planner, library: dict[str, Any], log) -> None:
    """``plan_gaits: all`` needs a one-step planner; with a single gait it changes nothing (logged)."""
    if cfg.plan_gaits != "all":
        return
    horizon = int(getattr(planner, "horizon", 1))
    if horizon != 1:
        raise ConfigError(f"stages.control.plan_gaits: 'all' compares the plans made around each gait on their first action and "
                          f"needs a one-step planner, but planner.horizon is {horizon}: use planner.mode greedy (horizon 1) or "
                          "plan_gaits: task")
    if len(library) < 2:
        log.warning("stages.control.plan_gaits is 'all' but the gait stage made a single gait: MPC plans around it alone")


def build_controller(name: str, model, planner, task, cfg, alternatives=(), control_dt: float | None = None) -> Controller:
    """The controller ``name`` (``open_loop`` or ``mpc+<model>``) as the stage runs it, under the
    control stage's settings ``cfg`` (:class:`~egoframe.stages.configs.ControlStageConfig`);
    ``control_dt``: the simulator's control period (s), which ``cfg.heading`` 'gyro' needs."""
    if parse_controller(name)[1] is None:
        return OpenLoopController()
    return MPCController(model, planner, task, name=name, score_on=cfg.score_on, tilt_cost=cfg.tilt_cost, goal_heading=cfg.goal_heading,
                         alternatives=alternatives if cfg.plan_gaits == "all" else (), heading=cfg.heading,
                         control_dt=control_dt if cfg.heading == "gyro" else None)


def check_heading(cfg, sim) -> None:
    """``heading: gyro`` needs a simulator with an IMU and a control period."""
    if cfg.heading != "gyro":
        return
    if int(getattr(sim, "imu_samples_per_step", 0) or 0) < 1 or not (control_dt(sim) or 0) > 0:
        raise ConfigError("stages.control.heading: 'gyro' integrates the IMU's gyro over each control step, but the simulator "
                          f"reports {getattr(sim, 'imu_samples_per_step', None)!r} IMU samples per step and a control period of "
                          f"{getattr(sim, 'control_dt', None)!r} s: use heading: model, or a simulator with an IMU")


def control_dt(sim) -> float | None:
    """The simulator's control period (s), None when it does not say."""
    dt = getattr(sim, "control_dt", None)
    return None if dt is None else float(dt)


# ------------------------------------------------------------------ the stage
def run(ctx: StageContext) -> None:
    scn = ctx.scenario
    cfg = scn.stages.control
    names = controller_names(ctx)
    tasks = task_names(scn)
    if not tasks:
        raise ConfigError("tasks: the control stage needs at least one task")
    gaits = {name: load_gait_from(ctx, name) for name, _ in tasks}  # every task walks around its own gait
    library = gait_library(ctx.inputs["gait"], ctx.registry, scn.gait) if cfg.plan_gaits == "all" else {}
    check_plan_gaits(cfg, ctx.build(scn.planner), library, ctx.log)
    models = {}
    for n in names:
        _, key = parse_controller(n)
        if key is not None and key not in models:
            models[key] = load_model_from(ctx, key)
            if models[key].supports("plan_precision"):
                models[key].set_plan_precision(cfg.plan_precision)
            elif cfg.plan_precision != "fp32":
                ctx.log.warning("model %s has no plan_precision ability: it plans in its own arithmetic, not %s", key, cfg.plan_precision)
    sim, schedule, texture, terrain = build_world(ctx)
    check_heading(cfg, sim)
    seeds = [derive_seed(ctx.seed, "control", "episode", k) for k in range(cfg.episodes)]
    video_done = not cfg.video
    results: dict[tuple[str, str], list[EpisodeResult]] = {}
    goals: dict[str, tuple[float, float, float]] = {}
    total = len(tasks) * len(names) * cfg.episodes
    bar = ctx.progress(total * cfg.steps, "control", unit="step")
    try:
        for task_name, task_spec in tasks:
            task = ctx.build(task_spec)
            gait = gaits[task_name]
            if getattr(task, "goal", None) is not None:
                goals[task_name] = (*(float(v) for v in task.goal), float(getattr(task.config, "radius", 0.0)))
            elif cfg.goal_heading and any(parse_controller(n)[1] is not None for n in names):
                ctx.log.warning("stages.control.goal_heading applies to tasks with a goal (goto): task %s has none, "
                                "its MPC scores candidates as without it", task_name)
            for cname in names:
                _, key = parse_controller(cname)
                controller = build_controller(cname, models.get(key), ctx.build(scn.planner) if key else None, task, cfg,
                                              alternative_gaits(ctx.inputs["gait"], library, task_name), control_dt=control_dt(sim))
                eps = []
                for k, seed in enumerate(seeds):
                    record = (not video_done) and key is not None and k == 0
                    res = run_control_episode(
                        sim, schedule, controller, gait, seed=seed, steps=cfg.steps, task=task,
                        texture=texture, episode=k, record_frames=record, on_step=lambda _t: bar.update(1),
                    )
                    bar.update(cfg.steps - res.steps)
                    if record:
                        video_done = write_video(ctx.out, f"video_{task_name}_{cname.replace('+', '_')}", res.frames, sim,
                                                 episode=res, schedule=schedule, texture=texture)
                    eps.append(res)
                results[(task_name, cname)] = eps
                ctx.log.info(
                    "control %s %s: score %.3f ± %.3f (std) over %d episodes",
                    task_name, cname, np.mean([e.score for e in eps]), np.std([e.score for e in eps]), len(eps),
                )
    finally:
        bar.close()
        try:
            sim.close()
        except Exception:  # noqa: BLE001
            pass
    write_outputs(ctx.out, results, [t for t, _ in tasks], names, terrain=terrain, seeds=seeds, goals=goals)


# ------------------------------------------------------------------ outputs
def summarise(results: dict[tuple[str, str], list[EpisodeResult]], terrain: str, seeds: list[int]) -> dict[str, Any]:
    out: dict[str, Any] = {"control.terrain": terrain, "control.seeds": [int(s) for s in seeds]}
    for (task, cname), eps in results.items():
        p = f"control.{task}.{cname}"
        scores = np.array([e.score for e in eps], dtype=np.float64)
        plan = np.concatenate([e.plan_seconds for e in eps]) if eps else np.zeros(0)
        plan = plan[np.isfinite(plan)]
        out[f"{p}.score_mean"] = float(scores.mean())
        out[f"{p}.score_std"] = float(scores.std())
        out[f"{p}.episodes"] = len(eps)
        out[f"{p}.falls"] = int(sum(e.fell or e.unstable for e in eps))
        out[f"{p}.x_mean"] = float(np.mean([e.x for e in eps]))
        out[f"{p}.y_mean"] = float(np.mean([e.y for e in eps]))
        out[f"{p}.yaw_mean"] = float(np.mean([e.yaw for e in eps]))
        out[f"{p}.steps_mean"] = float(np.mean([e.steps for e in eps]))
        if plan.size:
            out[f"{p}.plan_ms_mean"] = float(plan.mean() * 1e3)
        out[f"{p}.scores"] = [float(s) for s in scores]
        # every episode's true motion and fall, paired with `scores` (for intervals on what a task asks for)
        out[f"{p}.x_episodes"] = [float(e.x) for e in eps]
        out[f"{p}.y_episodes"] = [float(e.y) for e in eps]
        out[f"{p}.yaw_episodes"] = [float(e.yaw) for e in eps]
        out[f"{p}.fell_episodes"] = [bool(e.fell or e.unstable) for e in eps]
        # the controller's own odometry against the truth at the end (controllers that keep an estimate)
        drift = np.array([e.drift for e in eps], dtype=np.float64).reshape(-1, 2)
        if drift.size and np.isfinite(drift).all():
            out[f"{p}.drift_m_mean"] = float(drift[:, 0].mean())
            out[f"{p}.drift_m_max"] = float(drift[:, 0].max())
            out[f"{p}.drift_yaw_abs_mean"] = float(np.abs(drift[:, 1]).mean())
            out[f"{p}.drift_m_episodes"] = [float(v) for v in drift[:, 0]]
        choices = [e.gait_choices for e in eps if e.gait_choices is not None]
        c = np.concatenate(choices) if choices else np.zeros(0)
        if c.size:  # planned around several gaits: how often the step taken was another task's gait's
            out[f"{p}.alternative_gait_share"] = float(np.mean(c > 0))
        # the task's own measures (goto: final distance, success, …): mean, median, range and every episode
        for name in dict.fromkeys(k for e in eps for k in e.metrics):
            v = np.array([e.metrics.get(name, np.nan) for e in eps], dtype=np.float64)
            out[f"{p}.{name}_mean"] = float(np.mean(v))
            out[f"{p}.{name}_median"] = float(np.median(v))
            out[f"{p}.{name}_min"] = float(np.min(v))
            out[f"{p}.{name}_max"] = float(np.max(v))
            out[f"{p}.{name}_episodes"] = [float(x) for x in v]
    return out


def _fmt(v: float) -> str:
    return "nan" if not math.isfinite(v) else f"{v:.2f}"


def scores_table(summary: dict[str, Any], tasks: list[str], names: tuple[str, ...]) -> str:
    lines = [
        f"Terrain `{summary['control.terrain']}`; score mean ± std over episodes (same seeds for every controller); "
        "x, y, yaw: mean true net lateral and forward displacement (m) and heading change (rad), start heading frame; "
        "drift: mean distance between the controller's own odometry estimate and the true position at the end (m).",
        "",
        "| task | controller | score (mean ± std) | episodes | falls | x (m) | y (m) | yaw (rad) | drift (m) | plan ms/step |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for t in tasks:
        for n in names:
            p = f"control.{t}.{n}"
            if f"{p}.score_mean" not in summary:
                continue
            plan = summary.get(f"{p}.plan_ms_mean")
            drift = summary.get(f"{p}.drift_m_mean")
            lines.append(
                f"| {t} | {n} | {_fmt(summary[f'{p}.score_mean'])} ± {_fmt(summary[f'{p}.score_std'])} | "
                f"{summary[f'{p}.episodes']} | {summary[f'{p}.falls']} | {summary[f'{p}.x_mean']:.3f} | {summary[f'{p}.y_mean']:.3f} | "
                f"{summary[f'{p}.yaw_mean']:.3f} | {'—' if drift is None else f'{drift:.3f}'} | {'—' if plan is None else f'{plan:.1f}'} |"
            )
    goal_rows = goal_table(summary, tasks, names)
    return "\n".join(lines + goal_rows) + "\n"


def start_frame_path(poses: np.ndarray) -> np.ndarray:
    """Torso (x lateral, y forward) path in the start heading frame, (T, 2) (:func:`egoframe.planar.start_frame_path`)."""
    from ..planar import start_frame_path as path

    return path(poses)[:, :2]


def write_outputs(out: Path, results, tasks: list[str], names: tuple[str, ...], *, terrain: str, seeds: list[int],
                  goals: dict[str, tuple[float, float, float]] | None = None) -> dict[str, Any]:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    summary = summarise(results, terrain, seeds)
    (out / "control.json").write_text(json.dumps(summary, indent=1, sort_keys=True))
    (out / "scores.md").write_text(scores_table(summary, tasks, names))
    arrays = {}
    for (task, cname), eps in results.items():
        for e in eps:
            p = f"{task}/{cname}/{e.episode}"
            arrays[f"{p}/poses"] = e.poses
            arrays[f"{p}/actions"] = e.actions
            arrays[f"{p}/estimates"] = e.estimates
    np.savez_compressed(out / "trajectories.npz", **arrays)
    plot_trajectories(out, results, tasks, names, goals=goals)
    return summary


def plot_trajectories(out: Path, results, tasks: list[str], names: tuple[str, ...],
                      goals: dict[str, tuple[float, float, float]] | None = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..palette import controller_colour

    for task in tasks:
        fig, ax = plt.subplots(figsize=(5.5, 5.5))
        for i, cname in enumerate(names):
            eps = results.get((task, cname), [])
            for j, e in enumerate(eps):
                xy = start_frame_path(e.poses)
                ax.plot(xy[:, 0], xy[:, 1], color=controller_colour(cname), lw=1.2, alpha=0.8, label=cname if j == 0 else None)
                ax.plot(xy[-1, 0], xy[-1, 1], "o", color=controller_colour(cname), ms=3)
        ax.plot([0], [0], "k*", ms=10, label="start")
        if goals and task in goals:
            gx, gy, radius = goals[task]
            ax.plot([gx], [gy], "kx", ms=9, label="goal")
            if radius > 0:
                ax.add_patch(plt.Circle((gx, gy), radius, fill=False, ls="--", color="k", lw=0.8))
        ax.set_xlabel("x, lateral (m)")
        ax.set_ylabel("y, forward (m)")
        ax.set_title(f"{task}: true torso paths (start heading frame)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="best")
        fig.tight_layout()
        fig.savefig(out / f"trajectories_{task}.png", dpi=110)
        plt.close(fig)


def write_video(out: Path, stem: str, frames: np.ndarray | None, sim: Any = None, *, episode: EpisodeResult | None = None,
                schedule: Any = None, texture: Any = None) -> bool:
    """One episode's video, MP4 via imageio-ffmpeg (GIF when ffmpeg is missing): the egocentric
    camera and, given the ``episode``, beside it the robot seen from outside
    (:func:`egoframe.render.third_person_view`: the torso box from the true poses, the executed
    path and the controller's own estimate of it). When the simulator can report its link points
    (``record_links``), the episode is replayed — same seed, randomizations and actions, so the same
    physics; checked against the recorded poses — to draw the legs too; the replay changes nothing
    the other episodes see (each episode resets the world and the randomizers from its seed)."""
    if frames is None or frames.size == 0:
        return False
    dt = float(getattr(sim, "control_dt", 0.25) or 0.25)
    per_step = frames.shape[1] if frames.ndim == 4 else 1
    fps = max(1, int(round(per_step / dt)))
    if episode is not None:
        from ..palette import controller_colour
        from ..render import body_size_of, episode_video

        try:
            links = _replay_links(sim, schedule, texture, episode) if sim is not None else None
        except Exception:  # noqa: BLE001 - the legs are a nicety: draw the torso alone
            links = None
        est = episode.estimates if np.isfinite(episode.estimates).all() else None
        episode_video(Path(out) / stem, episode.poses, frames=frames if frames.ndim == 4 else frames[:, None], links=links,
                      estimates=est, fps=fps, body_size=body_size_of(sim), colour=controller_colour(episode.controller), dt=dt,
                      legend=f"{episode.controller} on {episode.task}, episode {episode.episode}")
        return True
    from ..render import write_video as write

    write(np.asarray(frames, dtype=np.uint8).reshape((-1,) + frames.shape[-2:]), Path(out) / stem, fps)
    return True


def _replay_links(sim: Any, schedule: Any, texture: Any, episode: EpisodeResult) -> list | None:
    """Per step, the simulator's link points of ``episode`` replayed; None when the simulator
    offers none or the replay does not reproduce the recorded torso poses."""
    if not hasattr(sim, "record_links"):
        return None
    sim.record_links = True
    try:
        if texture is not None:
            sim.set_texture(texture)
        if schedule is not None:
            schedule.begin_episode(episode.seed)
        obs = sim.reset(episode.seed)
        links, poses = [obs.info.get("links")], [np.asarray(obs.base_pose, np.float64)]
        for a in episode.actions:
            obs = sim.step(a)
            links.append(obs.info.get("links"))
            poses.append(np.asarray(obs.base_pose, np.float64))
    finally:
        sim.record_links = False
    if len(poses) != len(episode.poses) or not np.allclose(np.stack(poses), episode.poses, rtol=0, atol=1e-9):
        return None
    return links
