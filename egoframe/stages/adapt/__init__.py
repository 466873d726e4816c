"""Stage ``adapt``: a damaged robot notices that its self-model no longer fits and repairs it.

Inputs: ``gait`` (the gait), ``train`` (the trained self-models) and ``odometry`` (the robot's own
motion estimate, fitted on the intact dataset by the odometry stage,
:mod:`egoframe.stages.adapt.odometry`). Settings: ``stages.adapt`` — the damage, the monitored
model and the control episodes per condition at its top, then ``detect``, ``fine_tune`` and
``regait`` (:class:`~egoframe.stages.configs.AdaptStageConfig`). Steps (method and figures:
docs/adaptation.md), one module each:

1. **Worlds.** The intact world is the scenario's; the damaged world uses the scenario's
   simulator configuration with ``stages.adapt.damage`` merged in (a nested mapping of the
   simulator plugin's own configuration keys, validated by its config class). Damage is
   present from step 0 of every damaged episode (a damaged robot is switched on); the
   detection delay is therefore counted in steps from the episode's start.
2. **Calibration** (:mod:`.monitor`). ``episodes`` MPC episodes with the monitored model
   (``stages.adapt.model``) on the intact robot, on seeds of their own. Per executed step the
   monitor records ``prediction for the executed action − odometry of the observed motion``; the
   running statistic is ``detect.statistic`` (default: a CUSUM of the squared standardised
   error; :mod:`egoframe.odometry`), the threshold the ``detect.calibration_quantile`` of its
   intact values times ``detect.threshold_margin``.
3. **Intact and damaged episodes.** ``episodes`` more MPC episodes on the intact robot (the
   false-alarm set and the intact score) and the same seeds on the damaged robot (detection
   delay and the damaged score before adaptation).
4. **A new gait** (:mod:`.regait`, with ``regait.generations > 0``): the gait re-optimised on the
   damaged robot (fitness from the robot's odometry or, as an upper bound, the truth); the new
   gait drives everything that follows.
5. **Adaptation data** (:mod:`.data`). ``fine_tune.episodes`` episodes of the noisy gait (as in
   ``collect``) on the damaged robot on the control terrain, labelled by the odometry
   (``fine_tune.labels: odometry``, the robot's own estimate) or by the simulator's truth
   (``privileged``, an upper bound); 80 % of the episodes train, 20 % validate (checkpoint
   selection on the same kind of labels). ``fine_tune.heldout_episodes`` more damaged episodes
   with true labels measure the prediction error before and after.
6. **Fine-tuning** (:mod:`.finetune`): the monitored model, from its trained weights.
7. **Control again** on the damaged robot with the adapted model, same seeds (and, with a new
   gait, once more with the unadapted model: ``adaptation.score.regait_only``).

Outputs in ``ctx.out`` (:mod:`.report`): ``adapt.json`` (flat ``adaptation.*`` keys),
``adapt.md`` (the report section), ``discrepancy.png`` (statistic over steps, intact vs damaged,
threshold), ``calibration.json``, ``finetune.json``, ``adapted_gait.json`` (with a new gait),
``episodes.npz`` (per-step predictions, odometry estimates and true motions of every episode:
``<group>/<k>/<field>``, groups calibration, intact, damaged, adapted, regait_only (with a new
gait) and, when monitoring runs open loop, monitor_intact, monitor_damaged, monitor_adapted) and
``adapted_model/`` (the fine-tuned checkpoint).
"""

from __future__ import annotations

import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np

from ...control_setup import task_names, terrain_label
from ...errors import ArtifactError, ConfigError
from ...scenario import damaged_simulator  # noqa: F401 - egoframe.stages.adapt.damaged_simulator, as before
from ...scenario_schema import ComponentSpec
from ...seeding import derive_seed, stage_seed
from ...stage_artifacts import CHECKPOINT, load_gait, load_model, load_odometry
from ...world import WorldSpec
from . import data, report
from .finetune import fine_tune
from .monitor import GaitPlanner, calibrate, run_monitored

#: the stages whose artifacts the adapt stage reads
INPUTS = ("gait", "train", "odometry")


def run(ctx) -> dict[str, Any]:
    t_stage = time.perf_counter()
    scn = ctx.scenario
    cfg = scn.stages.adapt
    for need in INPUTS:
        if need not in ctx.inputs:
            raise ArtifactError(f"adapt: needs the '{need}' stage's artifacts")
    if cfg.model not in scn.models:
        raise ConfigError(f"stages.adapt.model: '{cfg.model}' is not a key of models: ({', '.join(scn.models) or 'none'})")
    tasks = task_names(scn)
    if not tasks:
        raise ConfigError("tasks: the adapt stage needs a task (the first one of `tasks:` is used)")
    task_name, task_spec = tasks[0]
    damaged_spec = damaged_simulator(scn, ctx.registry, cfg.damage)
    out = Path(ctx.out)
    out.mkdir(parents=True, exist_ok=True)

    gait = load_gait(ctx, task=task_name)  # the task's own gait
    odo = load_odometry(ctx.inputs["odometry"])
    odo_test = dict(odo.info.get("test", {}))

    intact_ws = WorldSpec.from_scenario(scn, ctx.registry)
    damaged_ws = WorldSpec.from_scenario(scn, ctx.registry, simulator=damaged_spec)
    intact = intact_ws.build()
    damaged = damaged_ws.build()
    control_dt = float(intact.sim.sensor_timing()["control_dt"])
    terrain = terrain_label(scn)
    texture = None
    tseed = 0
    if terrain is not None:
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
    open_loop = cfg.detect.monitor == "open_loop"
    score_on = scn.stages.control.score_on

    def monitor_planner():
        return GaitPlanner() if open_loop else ctx.build(scn.planner)

    def monitored(world, mdl, planner, g, seed_list):
        return run_monitored(world, texture, mdl, planner, task, g, odo, seed_list, steps, bar, score_on)

    regait = cfg.regait.generations > 0
    bar = ctx.progress(((7 if open_loop else 4) + regait) * K * steps, "adapt: control", unit="step")
    try:
        # calibration and intact (false-alarm) episodes, then the damaged robot, monitored
        cal = monitored(intact, model, monitor_planner(), gait, cal_seeds)
        calib = calibrate(cal, cfg.detect, ctx.log)
        ctx.log.info("calibration: threshold %.3f (quantile %.3f × margin %.2f)", calib.threshold, calib.quantile_value, calib.margin)
        ok_m = monitored(intact, model, monitor_planner(), gait, seeds)
        dmg_m = monitored(damaged, model, monitor_planner(), gait, seeds)
        # task scores: MPC episodes on the same seeds
        if open_loop:
            ok = monitored(intact, model, ctx.build(scn.planner), gait, seeds)
            dmg = monitored(damaged, model, ctx.build(scn.planner), gait, seeds)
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
            population = cfg.regait.population if cfg.regait.population is not None else scn.stages.gait.population
            new_gait, regait_info = reoptimize_gait(ctx, cfg.regait, population, damaged_ws, gait, odo, task, terrain, tseed, objective_task,
                                                    scn.stages.gait.fall_penalty, scn.stages.gait.reward_scale)
            ctx.log.info("adapt: new gait %s; true forward %.1f → %.1f mm/step in its rollouts", "found" if regait_info["changed"] else "not found",
                         regait_info["forward_mm_per_step_before"], regait_info["forward_mm_per_step_after"])
        t_regait = time.perf_counter()
        n_train, n_held = cfg.fine_tune.episodes, cfg.fine_tune.heldout_episodes
        work = out / "_data"
        work.mkdir(exist_ok=True)
        truth_ds = data.collect_damaged(ctx, damaged_ws, new_gait, terrain, n_train, n_held, work / "damaged")
        t_collected = time.perf_counter()
        rows = data.split_rows(truth_ds, n_train, n_held)
        odo_est, odo_damaged = data.odometry_estimates(odo, truth_ds, rows.adapt)
        train_ds = data.training_data(truth_ds, cfg.fine_tune.labels, odo_est, rows, work / "damaged_odometry_labels")
        t_labelled = time.perf_counter()

        # prediction error before/after on held-out damaged data (true labels)
        y_held = np.asarray(truth_ds.motion[rows.heldout], np.float64)
        pred_before = model.predict_rows(truth_ds, rows.heldout) if len(rows.heldout) else np.zeros((0, 6))
        adapted = load_model(ctx.registry, scn, train_dir, cfg.model)
        ft_cfg = cfg.fine_tune
        ft = fine_tune(adapted, train_ds, rows.fit, rows.val, mode=ft_cfg.mode, seconds=ft_cfg.seconds, epochs=ft_cfg.epochs,
                       seed=derive_seed(ctx.seed, "adapt", "finetune"), lr=ft_cfg.lr, log=ctx.log)
        t_tuned = time.perf_counter()
        pred_after = adapted.predict_rows(truth_ds, rows.heldout) if len(rows.heldout) else np.zeros((0, 6))
        (out / "adapted_model").mkdir(exist_ok=True)
        adapted.save(out / "adapted_model" / CHECKPOINT)

        # control again on the damaged robot
        post = monitored(damaged, adapted, ctx.build(scn.planner), new_gait, seeds)
        post_m = monitored(damaged, adapted, monitor_planner(), new_gait, seeds) if open_loop else post
        if regait:  # ablation: the new gait with the model before fine-tuning
            regait_only = monitored(damaged, model, ctx.build(scn.planner), new_gait, seeds)
    finally:
        bar.close()
        for w in (intact, damaged):
            try:
                w.close()
            except Exception:  # noqa: BLE001
                pass
    shutil.rmtree(out / "_data", ignore_errors=True)

    outcome = report.Outcome(
        task=task_name, cfg=cfg, calib=calib, cal=cal, ok_m=ok_m, dmg_m=dmg_m, post_m=post_m, ok=ok, dmg=dmg, post=post,
        regait_only=regait_only, regait_info=regait_info, fine_tune=ft, odometry_intact=odo_test, odometry_damaged=odo_damaged,
        data_episodes=n_train, data_steps=len(rows.adapt), heldout_steps=len(rows.heldout), y_held=y_held, pred_before=pred_before,
        pred_after=pred_after,
        times={"stage": t_stage, "adapt": t_adapt, "regait": t_regait, "collected": t_collected, "labelled": t_labelled, "tuned": t_tuned},
        control_dt=control_dt,
    )
    metrics = report.metric_keys(outcome, time.perf_counter())
    report.write(out, outcome, metrics, scn)
    ctx.log.info("adapt: intact %.2f, damaged %.2f, adapted %.2f; delay %s; false alarms %.2f",
                 metrics["adaptation.score.intact"], metrics["adaptation.score.damaged"], metrics["adaptation.score.adapted"],
                 metrics["adaptation.detection_delay_steps"], metrics["adaptation.false_alarm_rate"])
    return metrics
