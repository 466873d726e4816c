"""egoframe's own pipeline stages; each module has ``run(ctx)`` (see :class:`egoframe.pipeline_context.StageContext`).

They are registered by the built-in plugin :mod:`egoframe.stages.plugin` (through its entry
point, as a third party's stages are: :mod:`egoframe.stage_def`). What a stage reads of
another stage's artifacts lives in :mod:`egoframe.stage_artifacts` (and the gait objective in
:mod:`egoframe.gait_objective`), not in the stage that writes them, and no stage module imports
another's: what two stages share is in a neutral module (:mod:`egoframe.collection`, the sharded
collection of collect and adapt; :mod:`egoframe.control_setup`, the tasks and terrain of control
and adapt; :mod:`egoframe.control_tables`, the goal table of control and report). The adapt
stage is a package (:mod:`egoframe.stages.adapt`) that also holds the odometry stage's module.
"""
