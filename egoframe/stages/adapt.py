"""Stage ``adapt``: a damaged robot notices that its self-model no longer fits and repairs it.

Inputs: ``gait`` (the gait), ``collect`` (the intact dataset and its split), ``train`` (the
trained self-models). Steps (method and figures: docs/adaptation.md):

1. **Worlds.** The intact world is the scenario's; the damaged world uses the scenario's
   simulator configuration with ``stages.adapt.damage`` merged in (a nested mapping of the
   simulator plugin's own configuration keys, validated by its config class). Damage is
   present from step 0 of every damaged episode (a damaged robot is switched on); the
   detection delay is therefore counted in steps from the episode's start.
2. **Odometry** (:mod:`egoframe.odometry`): a ridge regression from the step's own frames and
   IMU to its motion, fitted on the intact dataset's training rows (ridge strength picked on
   validation rows), its R² per output measured on the test rows. It is shared through the
   cache by every damage scenario that uses the same dataset.
3. **Calibration.** ``episodes`` MPC episodes with the monitored model (``stages.adapt.model``)
   on the intact robot, on seeds of their own. Per executed step the monitor records
   ``prediction for the executed action − odometry of the observed motion``; the running
   statistic is ``stages.adapt.statistic`` (default: a CUSUM of the squared standardised
   error; :mod:`egoframe.odometry`), the threshold the ``calibration_quantile`` of its intact
   values times ``threshold_margin``.
4. **Intact and damaged episodes.** ``episodes`` more MPC episodes on the intact robot (the
   false-alarm set and the intact score) and the same seeds on the damaged robot (detection
   delay and the damaged score before adaptation).
5. **Adaptation.** ``adapt_episodes`` episodes of the noisy gait (as in ``collect``) on the
   damaged robot on the control terrain, labelled by the odometry (``labels: odometry``, the
   robot's own estimate) or by the simulator's truth (``labels: privileged``, an upper bound);
   80 % of the episodes train, 20 % validate (checkpoint selection on the same kind of
   labels). ``heldout_episodes`` more damaged episodes with true labels measure the
   prediction error before and after. The monitored model is fine-tuned from its trained
   weights (:func:`fine_tune`). With ``regait_generations > 0`` the gait is first re-optimised
   on the damaged robot (:mod:`egoframe.stages.regait`, fitness from the robot's odometry or,
   as an upper bound, the truth), and the new gait drives everything that follows.
6. **Control again** on the damaged robot with the adapted model, same seeds (and, with a new
   gait, once more with the unadapted model: ``adaptation.score.regait_only``).

Outputs in ``ctx.out``: ``adapt.json`` (flat ``adaptation.*`` keys), ``adapt.md`` (the report
section), ``discrepancy.png`` (statistic over steps, intact vs damaged, threshold),
``odometry.npz`` (the odometry model), ``calibration.json``, ``adapted_gait.json`` (with a new
gait), ``episodes.npz`` (per-step predictions, odometry estimates and true motions of every
episode: ``<group>/<k>/<field>``, groups calibration, intact, damaged, adapted, regait_only
(with a new gait) and, when monitoring runs open loop, monitor_intact, monitor_damaged,
monitor_adapted) and ``adapted_model/`` (the fine-tuned checkpoint).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import time
from pathlib import Path
from typing import Any

import attrs
import numpy as np

from .. import __version__
from ..control import Controller, MPCController, run_control_episode
from ..dataset import Dataset, merge
from ..errors import ArtifactError, ConfigError
from ..interfaces import Job
from ..odometry import FEATURE_VERSION, Calibration, Odometry, OnlineOdometry, dataset_features, first_alarm, rmse_per_output
from ..records import MOTION_NAMES, step_motions
from ..scenario import damaged_simulator
from ..scenario_schema import ComponentSpec
from ..seeding import derive_seed, stage_seed
from ..world import WorldSpec, texture_labels

#: share of the adaptation episodes used for training (the rest validates)
TRAIN_SHARE = 0.8


# ------------------------------------------------------------------ damage
# ------------------------------------------------------------------ monitoring
class MonitoredController(Controller):
    """Wraps an MPC controller; records per executed step the model's prediction for the
    executed action (in the context it was chosen in) and the odometry estimate of the
    motion then observed. Reads only sensed data (the loop hands it SensedObservations)."""

    def __init__(self, inner: MPCController, odometry: Odometry):
        self.inner = inner
        self.name = inner.name
        self.horizon = inner.horizon
        self.online = OnlineOdometry(odometry)
        self.predictions: list[np.ndarray] = []
        self.odometry: list[np.ndarray] = []
        self._started = False

    @property
    def estimate(self):
        return self.inner.estimate

    def start_episode(self) -> None:
        self.inner.start_episode()
        self.predictions, self.odometry = [], []
        self._started = False

    def observe(self, obs, action) -> None:
        if not self._started:
            self.online.start_episode(obs)
            self._started = True
        else:
            self.odometry.append(np.asarray(self.online.update(obs), np.float64))
        self.inner.observe(obs, action)

    def act(self, t, nominal, rng):
        a = self.inner.act(t, nominal, rng)
        self.last_plan_seconds = self.inner.last_plan_seconds
        self.predictions.append(np.asarray(self.inner.model.predict(np.asarray(a, np.float64)[None]), np.float64)[0])
        return a


@attrs.frozen(eq=False)
class MonitoredEpisode:
    seed: int
    score: float
    steps: int
    fell: bool
    predictions: np.ndarray  # (n, 6) model prediction per observed step
    odometry: np.ndarray  # (n, 6) odometry estimate
    truth: np.ndarray  # (n, 6) PRIVILEGED true motion (evaluation only)
    y: float
    x: float
    yaw: float

    @property
    def errors(self) -> np.ndarray:
        return self.predictions - self.odometry


class GaitPlanner:
    """A planner that executes the gait's nominal action: monitoring under the open-loop gait
    (the model still predicts every executed action; it does not choose them)."""

    name = "gait"
    horizon = 1

    def reset(self) -> None:
        pass

    def plan(self, score, nominal, rng):
        return np.asarray(nominal, np.float64)[0]


def run_monitored(world, texture, model, planner, task, gait, odometry, seeds, steps, bar=None, objective="step") -> list[MonitoredEpisode]:
    out = []
    ctrl = MonitoredController(MPCController(model, planner, task, name="mpc", objective=objective), odometry)
    for k, seed in enumerate(seeds):
        res = run_control_episode(world.sim, world.schedule, ctrl, gait, seed=int(seed), steps=steps, task=task, texture=texture,
                                  episode=k, on_step=(lambda _t: bar.update(1)) if bar is not None else None)
        if bar is not None:
            bar.update(steps - res.steps)
        n = len(ctrl.odometry)
        preds = np.asarray(ctrl.predictions[:n], np.float64).reshape(-1, 6)
        odo = np.asarray(ctrl.odometry, np.float64).reshape(-1, 6)
        truth = step_motions(res.poses, n)
        out.append(MonitoredEpisode(int(seed), float(res.score), int(res.steps), bool(res.fell or res.unstable), preds, odo, truth,
                                    float(res.y), float(res.x), float(res.yaw)))
    return out


# ------------------------------------------------------------------ fine-tuning
def fine_tune(model, dataset: Dataset, train_rows: np.ndarray, val_rows: np.ndarray, *, mode: str, seconds: float,
              epochs: float, seed: int, lr: float | None = None, log=None) -> dict[str, Any]:
    """Fine-tune ``model`` in place on dataset rows, starting from its current weights.

    * a model with a ``fine_tune(dataset, train_rows, val_rows, *, mode, max_seconds,
      max_epochs, seed, lr)`` method (every torch self-model: see
      :func:`egoframe.learn.fine_tune.fine_tune`) continues from its current weights;
    * anything else is re-fitted from scratch on the new rows (``SelfModel.fit``).
    """
    t0 = time.perf_counter()
    if hasattr(model, "fine_tune"):
        info = model.fine_tune(dataset, train_rows, val_rows, mode=mode, max_seconds=seconds, max_epochs=epochs, seed=seed, lr=lr)
        out = {"method": "model.fine_tune", **(info if isinstance(info, dict) else {})}
    else:
        rep = model.fit(dataset, train_rows, val_rows, seed=seed)
        out = {"method": "refit", "best_val_loss": float(rep.best_val_loss), "epochs": float(rep.epochs)}
    out["seconds"] = time.perf_counter() - t0
    if log is not None:
        log.info("fine-tune: %s", {k: v for k, v in out.items() if k != "curve"})
    return out


# ------------------------------------------------------------------ data
def _collect_damaged(ctx, world_spec: WorldSpec, gait, terrain: str | None, n_train: int, n_heldout: int, out: Path) -> Dataset:
    from .collect import EpisodePlan, collect_shard, default_shards, merged_sensor

    scn = ctx.scenario
    cc = scn.stages.collect
    plans = []
    for i in range(n_train + n_heldout):
        ts = derive_seed(ctx.seed, "adapt", "texture", i) % (2**31) if terrain else 0
        plans.append(EpisodePlan(i, terrain or "", ts, derive_seed(ctx.seed, "adapt", "collect", i), heldout=i >= n_train))
    ex = ctx.executor()
    n_shards = max(1, min(default_shards(cc, ex), len(plans)))
    bounds = np.linspace(0, len(plans), n_shards + 1).round().astype(int)
    shard_root = out.with_name(out.name + "_shards")
    if shard_root.exists():
        shutil.rmtree(shard_root)
    shard_root.mkdir(parents=True)
    textures = texture_labels(scn.textures)
    prov = {"egoframe_version": __version__, "damaged": True, "sigma": float(cc.sigma), "max_steps": int(cc.max_steps)}
    jobs = [Job(collect_shard, (world_spec, gait, plans[lo:hi], float(cc.sigma), int(cc.max_steps), str(shard_root / f"shard-{k:04d}"), textures, prov),
                key=f"adapt-collect-{k}")
            for k, (lo, hi) in enumerate(zip(bounds[:-1], bounds[1:], strict=True)) if hi > lo]
    results = ex.map(jobs)
    prov.update(merged_sensor(results))  # the damaged simulator's own timing
    ds = merge([Path(r["path"]) for r in results], out, provenance=prov)
    shutil.rmtree(shard_root, ignore_errors=True)
    return ds


def _relabelled(ds: Dataset, labels: np.ndarray, out: Path) -> Dataset:
    """A view of ``ds`` whose motion labels are ``labels`` (other arrays linked, not copied)."""
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    for f in ds.path.iterdir():
        if f.name in ("motion.npy", "prev_motion.npy"):
            continue
        os.symlink(os.path.relpath(f.resolve(), out), out / f.name)
    motion = np.asarray(labels, np.float32)
    prev = np.zeros_like(motion)
    valid = np.asarray(ds.prev_valid, bool)
    prev[1:] = motion[:-1]
    prev[~valid] = 0.0
    np.save(out / "motion.npy", motion)
    np.save(out / "prev_motion.npy", prev)
    return Dataset(out)


def _odometry(ctx, ds: Dataset, split) -> tuple[Odometry, dict[str, Any]]:
    """Fit (or reuse from the runs cache, keyed by the collect artifact) the odometry model."""
    collect_dir = Path(ctx.inputs["collect"]).resolve()
    shared = Path(ctx.out).resolve().parent / f"odometry-{collect_dir.name}-f{FEATURE_VERSION}-{__version__}.npz"
    if shared.is_file():
        try:
            odo = Odometry.load(shared)
            ctx.log.info("odometry: reusing %s", shared)
            return odo, dict(odo.info.get("test", {}))
        except ArtifactError:
            pass
    def cap(rows, n):
        rows = np.asarray(rows, np.int64)
        return rows[np.linspace(0, len(rows) - 1, n).round().astype(int)] if len(rows) > n else rows

    train, val = cap(split.train, 30000), cap(split.val, 5000)
    test_rows = cap(split.test if len(split.test) else split.val, 8000)
    t0 = time.perf_counter()
    bar = ctx.progress(len(train) + len(val) + len(test_rows), "adapt: odometry features", unit="step")
    try:
        odo = Odometry.fit(ds, train, val, progress=bar.update)
        test = odo.evaluate(ds, test_rows, features=dataset_features(ds, test_rows, control_dt=odo.control_dt, progress=bar.update))
    finally:
        bar.close()
    odo.info["test"] = test
    odo.info["fit_seconds"] = time.perf_counter() - t0
    try:
        tmp = shared.with_name(shared.name + f".tmp-{os.getpid()}.npz")
        odo.save(tmp)
        os.replace(tmp, shared)
    except OSError:
        pass
    ctx.log.info("odometry: test R² %s", {k: round(v, 3) for k, v in test.items() if k.startswith("r2.")})
    return odo, test


# ------------------------------------------------------------------ the stage
def run(ctx) -> dict[str, Any]:
    from .control import load_gait_from, task_names, terrain_spec
    from .train import CHECKPOINT, load_model, load_split

    t_stage = time.perf_counter()
    scn = ctx.scenario
    cfg = scn.stages.adapt
    for need in ("gait", "collect", "train"):
        if need not in ctx.inputs:
            raise ArtifactError(f"adapt: needs the '{need}' stage's artifacts")
    if cfg.model not in scn.models:
        raise ConfigError(f"stages.adapt.model: '{cfg.model}' is not a key of models: ({', '.join(scn.models) or 'none'})")
    tasks = task_names(ctx)
    if not tasks:
        raise ConfigError("tasks: the adapt stage needs a task (the first one of `tasks:` is used)")
    task_name, task_spec = tasks[0]
    damaged_spec = damaged_simulator(scn, ctx.registry, cfg.damage)
    out = Path(ctx.out)
    out.mkdir(parents=True, exist_ok=True)

    gait = load_gait_from(ctx, task_name)  # the task's own gait
    ds, split = load_split(ctx.inputs["collect"])
    odo, odo_test = _odometry(ctx, ds, split)
    odo.save(out / "odometry.npz")

    intact_ws = WorldSpec.from_scenario(scn, ctx.registry)
    damaged_ws = WorldSpec.from_scenario(scn, ctx.registry, simulator=damaged_spec)
    intact = intact_ws.build()
    damaged = damaged_ws.build()
    tspec = terrain_spec(ctx)
    terrain = None
    texture = None
    tseed = 0
    if tspec is not None:
        terrain = texture_labels(scn.textures)[list(scn.textures).index(tspec)]
        tseed = derive_seed(ctx.seed, "adapt", "control-texture", terrain) % (2**31)
        texture = intact.texture_image(terrain, tseed)

    train_dir = Path(ctx.inputs["train"])
    model = load_model(ctx.registry, scn, train_dir, cfg.model)
    task = ctx.build(task_spec)
    K, steps = cfg.episodes, cfg.steps
    # the detector's threshold is calibrated on episodes of the tuning seed space, never on the reported ones
    cal_root = stage_seed(ctx.scenario.seed, "adapt", space="tuning", replicate=ctx.replicate)
    cal_seeds = [derive_seed(cal_root, "adapt", "calibration", k) for k in range(K)]
    seeds = [derive_seed(ctx.seed, "adapt", "episode", k) for k in range(K)]
    open_loop = cfg.monitor == "open_loop"
    objective = scn.stages.control.objective

    def monitor_planner():
        return GaitPlanner() if open_loop else ctx.build(scn.planner)

    regait = cfg.regait_generations > 0
    bar = ctx.progress(((7 if open_loop else 4) + regait) * K * steps, "adapt: control", unit="step")
    try:
        # calibration and intact (false-alarm) episodes, then the damaged robot, monitored
        cal = run_monitored(intact, texture, model, monitor_planner(), task, gait, odo, cal_seeds, steps, bar, objective)
        calib = _calibrate(ctx, cal, cfg)
        ctx.log.info("calibration: threshold %.3f (quantile %.3f × margin %.2f)", calib.threshold, calib.quantile_value, calib.margin)
        ok_m = run_monitored(intact, texture, model, monitor_planner(), task, gait, odo, seeds, steps, bar, objective)
        dmg_m = run_monitored(damaged, texture, model, monitor_planner(), task, gait, odo, seeds, steps, bar, objective)
        # task scores: MPC episodes on the same seeds
        if open_loop:
            ok = run_monitored(intact, texture, model, ctx.build(scn.planner), task, gait, odo, seeds, steps, bar, objective)
            dmg = run_monitored(damaged, texture, model, ctx.build(scn.planner), task, gait, odo, seeds, steps, bar, objective)
        else:
            ok, dmg = ok_m, dmg_m

        # a new gait for the damaged body (optional), then adaptation data with it
        t_adapt = time.perf_counter()
        new_gait, regait_info, regait_only = gait, None, None
        if regait:
            from .regait import reoptimize_gait

            # the reward that climbed the intact gait: the task's own (or the shared stages.gait.objective's)
            goal = scn.stages.gait.objective
            objective_task = ctx.build(ComponentSpec("task", goal, None)) if goal is not None else task
            new_gait, regait_info = reoptimize_gait(ctx, cfg, damaged_ws, gait, odo, task, terrain, tseed, objective_task,
                                                    scn.stages.gait.fall_penalty, scn.stages.gait.reward_scale)
            ctx.log.info("adapt: new gait %s; true forward %.1f → %.1f mm/step in its rollouts", "found" if regait_info["changed"] else "not found",
                         regait_info["forward_mm_per_step_before"], regait_info["forward_mm_per_step_after"])
        t_regait = time.perf_counter()
        n_train = cfg.adapt_episodes
        n_held = cfg.heldout_episodes
        work = out / "_data"
        work.mkdir(exist_ok=True)
        truth_ds = _collect_damaged(ctx, damaged_ws, new_gait, terrain, n_train, n_held, work / "damaged")
        t_collected = time.perf_counter()
        ep_of_row = np.asarray(truth_ds.episode)
        train_eps = list(range(n_train))
        n_fit = max(1, int(round(TRAIN_SHARE * n_train))) if n_train > 1 else 1
        fit_rows = truth_ds.rows_of_episodes(train_eps[:n_fit])
        val_rows = truth_ds.rows_of_episodes(train_eps[n_fit:]) if n_train > 1 else fit_rows
        held_rows = truth_ds.rows_of_episodes(range(n_train, n_train + n_held))
        adapt_rows = np.flatnonzero(ep_of_row < n_train)
        odo_est = np.zeros((len(truth_ds), 6))
        odo_est[adapt_rows] = odo.estimate_rows(truth_ds, adapt_rows)
        odo_damaged = {f"r2.{n}": float(v) for n, v in zip(MOTION_NAMES, _r2(np.asarray(truth_ds.motion[adapt_rows]), odo_est[adapt_rows]), strict=True)}
        if cfg.labels == "odometry":
            labels = np.asarray(truth_ds.motion, np.float64).copy()
            labels[adapt_rows] = odo_est[adapt_rows]
            train_ds = _relabelled(truth_ds, labels, work / "damaged_odometry_labels")
        else:
            train_ds = truth_ds
        t_labelled = time.perf_counter()

        # prediction error before/after on held-out damaged data (true labels)
        y_held = np.asarray(truth_ds.motion[held_rows], np.float64)
        pred_before = model.predict_rows(truth_ds, held_rows) if len(held_rows) else np.zeros((0, 6))
        adapted = load_model(ctx.registry, scn, train_dir, cfg.model)
        ft = fine_tune(adapted, train_ds, fit_rows, val_rows, mode=cfg.finetune, seconds=cfg.finetune_seconds, epochs=cfg.finetune_epochs,
                       seed=derive_seed(ctx.seed, "adapt", "finetune"), lr=cfg.finetune_lr, log=ctx.log)
        t_tuned = time.perf_counter()
        pred_after = adapted.predict_rows(truth_ds, held_rows) if len(held_rows) else np.zeros((0, 6))
        (out / "adapted_model").mkdir(exist_ok=True)
        adapted.save(out / "adapted_model" / CHECKPOINT)
        adapt_seconds = t_tuned - t_adapt

        # control again on the damaged robot
        post = run_monitored(damaged, texture, adapted, ctx.build(scn.planner), task, new_gait, odo, seeds, steps, bar, objective)
        post_m = run_monitored(damaged, texture, adapted, monitor_planner(), task, new_gait, odo, seeds, steps, bar, objective) if open_loop else post
        if regait:  # ablation: the new gait with the model before fine-tuning
            regait_only = run_monitored(damaged, texture, model, ctx.build(scn.planner), task, new_gait, odo, seeds, steps, bar, objective)
    finally:
        bar.close()
        for w in (intact, damaged):
            try:
                w.close()
            except Exception:  # noqa: BLE001
                pass
    shutil.rmtree(out / "_data", ignore_errors=True)

    # ------------------------------------------------------------ figures
    def scores(eps):
        s = np.array([e.score for e in eps], np.float64)
        return float(s.mean()), float(s.std())

    stats_ok = [calib.statistic(e.errors) for e in ok_m]
    stats_dmg = [calib.statistic(e.errors) for e in dmg_m]
    stats_post = [calib.statistic(e.errors) for e in post_m]
    alarms_ok = [first_alarm(s, calib.threshold) for s in stats_ok]
    alarms_dmg = [first_alarm(s, calib.threshold) for s in stats_dmg]
    alarms_post = [first_alarm(s, calib.threshold) for s in stats_post]
    delays = [a + 1 for a in alarms_dmg if a is not None]
    si, sd, sa = scores(ok), scores(dmg), scores(post)
    gap = si[0] - sd[0]
    metrics: dict[str, Any] = {
        "adaptation.task": task_name,
        "adaptation.model": cfg.model,
        "adaptation.damage": json.dumps(cfg.damage, sort_keys=True),
        "adaptation.labels": cfg.labels,
        "adaptation.finetune": cfg.finetune,
        "adaptation.episodes": K,
        "adaptation.steps": steps,
        "adaptation.score.intact": si[0],
        "adaptation.score.intact_std": si[1],
        "adaptation.score.damaged": sd[0],
        "adaptation.score.damaged_std": sd[1],
        "adaptation.score.adapted": sa[0],
        "adaptation.score.adapted_std": sa[1],
        "adaptation.score.calibration": scores(cal)[0],
        "adaptation.recovered_fraction": float((sa[0] - sd[0]) / gap) if abs(gap) > 1e-12 else float("nan"),
        "adaptation.detection_delay_steps": float(np.mean(delays)) if delays else float("nan"),
        "adaptation.detection_delay_steps_max": float(np.max(delays)) if delays else float("nan"),
        "adaptation.monitor": cfg.monitor,
        "adaptation.detected_fraction": float(len(delays) / max(len(dmg_m), 1)),
        # a monitored damaged episode that ended in a fall before any alarm (the fall itself is sensed)
        "adaptation.fell_before_alarm_fraction": float(np.mean([e.fell and a is None for e, a in zip(dmg_m, alarms_dmg, strict=True)])) if dmg_m else float("nan"),
        "adaptation.fell_before_alarm_steps_median": _median_steps([e for e, a in zip(dmg_m, alarms_dmg, strict=True) if e.fell and a is None]),
        "adaptation.falls.monitor_intact": int(sum(e.fell for e in ok_m)),
        "adaptation.false_alarm_rate": float(np.mean([a is not None for a in alarms_ok])),
        "adaptation.false_alarm_step_rate": _step_rate(stats_ok, calib.threshold),
        "adaptation.alarm_rate_after_adaptation": float(np.mean([a is not None for a in alarms_post])),
        "adaptation.threshold": calib.threshold,
        "adaptation.detect_window": calib.window,
        "adaptation.statistic": calib.kind,
        "adaptation.cusum_drift": calib.drift,
        "adaptation.calibration_steps": calib.steps,
        "adaptation.data_steps": int(len(adapt_rows)),
        "adaptation.data_episodes": int(n_train),
        "adaptation.heldout_steps": int(len(held_rows)),
        "adaptation.wall_time_s": float(adapt_seconds),
        "adaptation.regait_time_s": float(t_regait - t_adapt),
        "adaptation.collect_time_s": float(t_collected - t_regait),
        "adaptation.label_time_s": float(t_labelled - t_collected),
        "adaptation.finetune_time_s": float(t_tuned - t_labelled),
        "adaptation.finetune_method": ft.get("method", ""),
        "adaptation.falls.intact": int(sum(e.fell for e in ok)),
        "adaptation.falls.damaged": int(sum(e.fell for e in dmg)),
        "adaptation.falls.adapted": int(sum(e.fell for e in post)),
        "adaptation.y.intact": float(np.mean([e.y for e in ok])),
        "adaptation.y.damaged": float(np.mean([e.y for e in dmg])),
        "adaptation.y.adapted": float(np.mean([e.y for e in post])),
    }
    metrics["adaptation.regait"] = bool(regait)
    if regait_info is not None:
        for k in ("fitness", "generations", "evaluations", "seconds", "changed", "odometry_before", "odometry_after", "privileged_before",
                  "privileged_after", "forward_mm_per_step_before", "forward_mm_per_step_after", "falls_before", "falls_after",
                  "fitness_rank_correlation"):
            metrics[f"adaptation.regait.{k}"] = regait_info[k]
        metrics["adaptation.score.regait_only"], metrics["adaptation.score.regait_only_std"] = scores(regait_only)
        metrics["adaptation.falls.regait_only"] = int(sum(e.fell for e in regait_only))
        metrics["adaptation.y.regait_only"] = float(np.mean([e.y for e in regait_only]))
    if len(held_rows):
        for n, b, a in zip(MOTION_NAMES, rmse_per_output(y_held, pred_before), rmse_per_output(y_held, pred_after), strict=True):
            metrics[f"adaptation.prediction_rmse_before.{n}"] = float(b)
            metrics[f"adaptation.prediction_rmse_after.{n}"] = float(a)
    for k, v in odo_test.items():
        if k.startswith("r2."):
            metrics[f"adaptation.odometry_r2_intact.{k[3:]}"] = float(v)
    for k, v in odo_damaged.items():
        metrics[f"adaptation.odometry_r2_damaged.{k[3:]}"] = float(v)
    # model-vs-truth error during control (privileged, evaluation only)
    for label, eps in (("intact", ok), ("damaged", dmg), ("adapted", post)):
        P = np.concatenate([e.predictions for e in eps]) if eps else np.zeros((0, 6))
        Y = np.concatenate([e.truth for e in eps]) if eps else np.zeros((0, 6))
        if len(P):
            metrics[f"adaptation.control_rmse_{label}.dy"] = float(rmse_per_output(Y, P)[1])
    metrics["adaptation.stage_time_s"] = float(time.perf_counter() - t_stage)

    (out / "calibration.json").write_text(json.dumps(calib.to_json(), indent=1))
    (out / "finetune.json").write_text(json.dumps(ft, indent=1, default=float))
    if regait_info is not None:
        gait_doc = {"plugin": scn.gait.plugin, "params": regait_info["params"], "regait": regait_info,
                    "privileged": "only with regait_fitness: privileged does the optimisation read the simulator's truth"}
        (out / "adapted_gait.json").write_text(json.dumps(gait_doc, indent=1))
    (out / "adapt.json").write_text(json.dumps(metrics, indent=1, sort_keys=True, default=_nan_json))
    arrays = {}
    groups = [("calibration", cal), ("intact", ok), ("damaged", dmg), ("adapted", post)]
    if regait_only is not None:
        groups.append(("regait_only", regait_only))
    if open_loop:  # the monitored (open-loop) episodes that detection was measured on
        groups += [("monitor_intact", ok_m), ("monitor_damaged", dmg_m), ("monitor_adapted", post_m)]
    for label, eps in groups:
        for k, e in enumerate(eps):
            for field in ("predictions", "odometry", "truth"):
                arrays[f"{label}/{k}/{field}"] = getattr(e, field)
    np.savez_compressed(out / "episodes.npz", **arrays)
    _plot(out / "discrepancy.png", stats_ok, stats_dmg, stats_post, calib.threshold, title=f"{cfg.model}, damage {metrics['adaptation.damage']}")
    (out / "adapt.md").write_text(_markdown(metrics, cfg, calib, odo_test, odo_damaged, ft, alarms_ok, alarms_dmg, scn, regait_info))
    ctx.log.info("adapt: intact %.2f, damaged %.2f, adapted %.2f; delay %s; false alarms %.2f",
                 si[0], sd[0], sa[0], metrics["adaptation.detection_delay_steps"], metrics["adaptation.false_alarm_rate"])
    return metrics


def _calibrate(ctx, cal: list[MonitoredEpisode], cfg) -> Calibration:
    """The intact calibration; when no calibration episode lasted ``detect_window`` steps (the
    intact robot fell early) there is no statistic to calibrate on: the threshold is then
    infinite (no detection is claimed) and the log says so."""
    try:
        return Calibration.from_episodes([e.errors for e in cal], window=cfg.detect_window, quantile=cfg.calibration_quantile,
                                         margin=cfg.threshold_margin, kind=cfg.statistic, drift=cfg.cusum_drift)
    except ValueError as exc:
        ctx.log.warning("adapt: calibration impossible (%s); detection disabled (threshold = inf)", exc)
        errs = [e.errors for e in cal if len(e.errors)]
        allv = np.concatenate(errs) if errs else np.zeros((0, 6))
        mu = allv.mean(axis=0) if len(allv) else np.zeros(6)
        sd = allv.std(axis=0) if len(allv) > 1 else np.ones(6)
        sd = np.where(sd > 1e-9, sd, 1e-9)
        return Calibration(tuple(map(float, mu)), tuple(map(float, sd)), int(cfg.detect_window), float(cfg.calibration_quantile),
                           float(cfg.threshold_margin), float("inf"), float("inf"), int(len(allv)), cfg.statistic, float(cfg.cusum_drift),
                           float("inf"))


def _r2(y, p):
    from ..odometry import r2_per_output

    return r2_per_output(y, p) if len(y) else np.full(6, np.nan)


def _median_steps(eps) -> float:
    return float(np.median([e.steps for e in eps])) if eps else float("nan")


def _step_rate(stats: list[np.ndarray], thr: float) -> float:
    vals = np.concatenate([s[np.isfinite(s)] for s in stats]) if stats else np.zeros(0)
    return float(np.mean(vals > thr)) if vals.size else float("nan")


def _nan_json(o):
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(type(o).__name__)


def _plot(path: Path, ok, dmg, post, thr, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    any_data = False
    for group, colour, label in ((ok, "tab:blue", "intact"), (dmg, "tab:red", "damaged"), (post, "tab:green", "damaged, adapted model")):
        for i, s in enumerate(group):
            s = np.asarray(s, np.float64)
            if not np.isfinite(s).any():
                continue
            any_data = True
            t = np.arange(1, len(s) + 1)
            ax.plot(t, np.maximum(s, 1e-3), color=colour, lw=1.0, alpha=0.75, label=label if i == 0 else None)
    if math.isfinite(thr):
        ax.axhline(thr, color="k", ls="--", lw=1.2, label=f"threshold {thr:.1f}")
    if any_data:
        ax.set_yscale("log")
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, "no episode lasted a full detection window", ha="center", va="center", transform=ax.transAxes)
    ax.set_xlabel("control step (damage present from step 1)")
    ax.set_ylabel("discrepancy statistic")
    ax.set_title(title)
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _f(v, digits=2) -> str:
    return "nan" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.{digits}f}"


def _statistic_words(calib) -> str:
    if calib.kind == "cusum":
        return f"`cusum` statistic (CUSUM of the per-step squared standardised error, reference {_f(calib.cusum_k)} = {calib.drift:g} × the intact mean)"
    return f"`{calib.kind}` statistic over a {calib.window}-step window"


def _regait_lines(r) -> list[str]:
    return [
        f"New gait: {r['generations']} generations of hill climbing on the damaged robot ({r['evaluations']} rollouts of {r['steps']} steps, "
        f"action noise σ {r['sigma']}, {r['seconds']:.0f} s), fitness `{r['fitness']}`"
        + (" (the robot's own odometry; nothing privileged)" if r["fitness"] == "odometry" else " (the simulator's truth: an upper bound)")
        + f". Fitness {_f(r[r['fitness'] + '_before'], 1)} → {_f(r[r['fitness'] + '_after'], 1)}; true forward motion in those rollouts "
        f"{_f(r['forward_mm_per_step_before'], 1)} → {_f(r['forward_mm_per_step_after'], 1)} mm/step "
        f"(falls {r['falls_before']} → {r['falls_after']}); rank correlation of the odometry fitness with the true one over all "
        f"candidates {_f(r['fitness_rank_correlation'])}. The adaptation data below is collected with the new gait.",
        "",
    ]


def _markdown(m, cfg, calib, odo_test, odo_damaged, ft, alarms_ok, alarms_dmg, scn, regait_info=None) -> str:
    lines = [
        f"Damage `{m['adaptation.damage']}` on simulator `{scn.simulator.plugin}`, present from step 0; task `{m['adaptation.task']}`, "
        f"monitored model `{cfg.model}`, {cfg.episodes} episodes × {cfg.steps} steps per condition on the same seeds.",
        "",
        "| condition | score (mean ± std) | forward y (m) | falls |",
        "|---|---|---|---|",
    ]
    rows = [("intact", "intact"), ("damaged", "damaged, before adaptation")]
    if regait_info is not None:
        rows += [("regait_only", "damaged, new gait, original model"), ("adapted", "damaged, new gait, adapted model")]
    else:
        rows += [("adapted", "damaged, adapted model")]
    for k, name in rows:
        lines.append(f"| {name} | {_f(m[f'adaptation.score.{k}'])} ± {_f(m[f'adaptation.score.{k}_std'])} | "
                     f"{_f(m[f'adaptation.y.{k}'], 3)} | {m[f'adaptation.falls.{k}']} |")
    lines += [
        "",
        f"Recovered fraction of the gap (adapted − damaged)/(intact − damaged): **{_f(m['adaptation.recovered_fraction'])}**.",
        "",
        f"Detection (monitored under {'the open-loop gait' if cfg.monitor == 'open_loop' else 'the MPC'}; "
        f"scores above from MPC episodes on the same seeds): {_statistic_words(calib)}, threshold {_f(calib.threshold)} "
        f"(quantile {calib.quantile} of {calib.steps} intact calibration steps = {_f(calib.quantile_value)}, × margin {calib.margin}"
        f"{'; raised to the floor κ' if calib.kind == 'cusum' and calib.threshold > calib.quantile_value * calib.margin else ''}). "
        f"Damaged episodes detected: {_f(m['adaptation.detected_fraction'])} "
        f"(first alarm after {', '.join('—' if a is None else str(a + 1) for a in alarms_dmg)} steps; "
        f"mean {_f(m['adaptation.detection_delay_steps'], 1)}). "
        f"False alarms on the intact robot: {sum(a is not None for a in alarms_ok)} of {len(alarms_ok)} episodes "
        f"(step rate {_f(m['adaptation.false_alarm_step_rate'], 3)}). "
        f"Alarms with the adapted model: {_f(m['adaptation.alarm_rate_after_adaptation'])} of the episodes."
        + (f" {_f(m['adaptation.fell_before_alarm_fraction'])} of the damaged monitored episodes ended in a fall before any alarm "
           f"(median after {_f(m['adaptation.fell_before_alarm_steps_median'], 0)} steps; the fall itself is sensed; "
           f"intact monitored episodes that fell: {m['adaptation.falls.monitor_intact']})."
           if m["adaptation.fell_before_alarm_fraction"] > 0 else ""),
        "",
        "Odometry (ridge on frame-shift + IMU features) R² on the intact test split: "
        + ", ".join(f"{n} {_f(odo_test.get('r2.' + n), 2)}" for n in MOTION_NAMES)
        + "; on the damaged adaptation data: "
        + ", ".join(f"{n} {_f(odo_damaged.get('r2.' + n), 2)}" for n in MOTION_NAMES) + ".",
        "",
        *(_regait_lines(regait_info) if regait_info is not None else []),
        f"Adaptation: {m['adaptation.data_episodes']} episodes, {m['adaptation.data_steps']} steps of the noisy gait on the damaged robot, "
        f"labels `{cfg.labels}`, fine-tuning `{cfg.finetune}` ({ft.get('method', '')}, {ft.get('epochs', '?')} epochs, "
        f"stopped by {ft.get('stopped_by', '?')}); time {_f(m['adaptation.wall_time_s'], 1)} s "
        f"({'new gait ' + _f(m['adaptation.regait_time_s'], 1) + ', ' if m['adaptation.regait'] else ''}collect {_f(m['adaptation.collect_time_s'], 1)}, label {_f(m['adaptation.label_time_s'], 1)}, fine-tune {_f(m['adaptation.finetune_time_s'], 1)}).",
        "",
    ]
    if not math.isfinite(calib.threshold):
        lines += [f"**Detection disabled:** no intact calibration episode lasted {calib.window} steps (the robot fell), "
                  "so there was no statistic to calibrate a threshold on.", ""]
    if "adaptation.prediction_rmse_before.dy" in m:
        lines += ["Prediction RMSE on held-out damaged data (true labels):", "", "| output | before | after |", "|---|---|---|"]
        for n in MOTION_NAMES:
            lines.append(f"| {n} | {m[f'adaptation.prediction_rmse_before.{n}']:.4f} | {m[f'adaptation.prediction_rmse_after.{n}']:.4f} |")
        lines.append("")
    lines.append("![discrepancy statistic](plots/adapt_discrepancy.png)")
    return "\n".join(lines) + "\n"
