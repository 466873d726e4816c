"""The built-in plugin of egoframe's own pipeline stages.

Registered through the ``egoframe`` entry-point group (``stages = "egoframe.stages.plugin"`` in
pyproject.toml), exactly as a third party's stages are: its ``egoframe_stages`` hook returns
:data:`STAGES`. Each stage's ``reads`` and ``inputs`` are part of its cache key: changing them
changes the key of every artifact the stage made (see :mod:`egoframe.pipeline`).
"""

from __future__ import annotations

from .. import hookimpl
from ..stage_def import StageDef

#: simulator settings that change how fast a result is computed, never the result: left out of
#: cache keys so that tuning them reuses artifacts
NOT_RESULTS = ("-simulator.camera.pyramid_cache",)


def adapt_enabled(scenario) -> bool:
    """The adapt stage (and the odometry stage it reads) runs when ``stages.adapt.enabled`` is set."""
    return scenario.stages.adapt.enabled


STAGES: tuple[StageDef, ...] = (
    # the gait's rollouts read only the torso pose: its key leaves out the sensors' settings
    # one gait per task, each climbed on its task's reward: the tasks are part of the gait's key
    StageDef("gait", "egoframe.stages.gait:run", (), ("seed", "study.seed_space", "simulator", "-simulator.imu", "-simulator.camera", "gait", "randomizers", "tasks", "stages.gait", "stages.collect.sigma", "stages.collect.max_steps"), "optimise a gait per task (hill climbing)",
             config="egoframe.stages.configs:GaitStageConfig"),
    # collect and control drive the gait generator (its plugin's code is part of their keys)
    StageDef("collect", "egoframe.stages.collect:run", ("gait",), ("seed", "study.seed_space", "simulator", *NOT_RESULTS, "textures", "randomizers", "gait", "stages.collect"), "collect the dataset",
             config="egoframe.stages.configs:CollectStageConfig", replicate="unshared"),
    StageDef("train", "egoframe.stages.train:run", ("collect",), ("seed", "study.seed_space", "models", "randomizers", "stages.train"), "train every self-model",
             config="egoframe.stages.configs:TrainStageConfig", replicate="yes"),
    StageDef("evaluate", "egoframe.stages.evaluate:run", ("collect", "train"), ("models", "stages.evaluate"), "prediction accuracy on held-out data",
             config="egoframe.stages.configs:EvaluateStageConfig", replicate="yes"),
    StageDef("control", "egoframe.stages.control:run", ("gait", "train"), ("seed", "study.seed_space", "simulator", *NOT_RESULTS, "textures", "randomizers", "gait", "planner", "tasks", "models", "stages.control"), "MPC task control",
             config="egoframe.stages.configs:ControlStageConfig", replicate="yes"),
    # the adapt wing (egoframe/stages/adapt/): the odometry model, fitted on the intact dataset, reads no setting (its
    # key is the dataset's: shared by every damage scenario on one dataset); both run when stages.adapt.enabled
    StageDef("odometry", "egoframe.stages.adapt.odometry:run", ("collect",), (), "fit the robot's own motion estimate (odometry)",
             enabled="egoframe.stages.plugin:adapt_enabled"),
    StageDef("adapt", "egoframe.stages.adapt:run", ("gait", "train", "odometry"), ("seed", "study.seed_space", "simulator", *NOT_RESULTS, "textures", "randomizers", "gait", "planner", "tasks", "models", "stages.adapt", "stages.collect.sigma", "stages.collect.max_steps", "stages.collect.shards", "stages.control.score_on", "stages.control.terrain", "stages.gait.objective", "stages.gait.reward_scale", "stages.gait.fall_penalty", "stages.gait.population"), "damage detection and adaptation",
             enabled="egoframe.stages.plugin:adapt_enabled", config="egoframe.stages.configs:AdaptStageConfig"),
    # the report: after every other stage (and the replicates), into the run folder itself
    StageDef("report", "egoframe.stages.report:run", ("*",), ("*",), "metrics.json, report.md and plots",
             config="egoframe.stages.configs:ReportStageConfig", final=True),
)


@hookimpl
def egoframe_stages() -> list[StageDef]:
    return list(STAGES)
