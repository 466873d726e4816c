"""Helpers to run the gait and collect stages on the fake world without the pipeline runner."""

from __future__ import annotations

import logging
from pathlib import Path


from tests import fakes
from egoframe.registry import Registry
from egoframe.scenario_schema import ComponentSpec, Scenario
from egoframe.stages.configs import CollectStageConfig, GaitStageConfig, StagesConfig


def registry() -> Registry:
    import egoframe_cpg.plugin
    import egoframe_local.plugin
    import egoframe_ray.plugin
    import egoframe_tasks.plugin

    reg = Registry()
    reg.register_module(fakes, "fakes")
    reg.register_module(egoframe_cpg.plugin, "cpg")
    reg.register_module(egoframe_tasks.plugin, "tasks")
    reg.register_module(egoframe_local.plugin, "local")
    reg.register_module(egoframe_ray.plugin, "ray")
    return reg


def scenario(*, executor: ComponentSpec | None = None, sim: dict | None = None, gait: dict | None = None,
             collect: dict | None = None, gait_stage: dict | None = None, seed: int = 7,
             tasks: tuple = ()) -> Scenario:
    """The fake world's scenario; ``tasks``: task plugin names or (plugin, config) pairs (none: the gait
    stage climbs one forward gait)."""
    stages = StagesConfig(
        gait=GaitStageConfig(**{"generations": 3, "population": 6, "rollout_steps": 20, "verify_episodes": 3,
                                "verify_steps": 20, **(gait_stage or {})}),
        collect=CollectStageConfig(**{"episodes": 10, "max_steps": 12, "shards": 4, "texture_seeds": 2,
                                      "holdout_texture_seeds": 1, "holdout_episodes": 2, **(collect or {})}),
    )
    return Scenario(
        name="fake",
        seed=seed,
        simulator=ComponentSpec("simulator", "fake", fakes.FakeSimConfig(**(sim or {}))),
        textures=(ComponentSpec("texture", "fake_noise", None), ComponentSpec("texture", "fake_noise", {"size": 32})),
        randomizers=(ComponentSpec("randomizer", "fake_friction", None), ComponentSpec("randomizer", "fake_brightness", None)),
        gait=ComponentSpec("gait", "cpg", gait or {"layout": "shared"}),
        models={},
        planner=ComponentSpec("planner", "none", None),
        tasks=tuple(ComponentSpec("task", *(t if isinstance(t, tuple) else (t, None))) for t in tasks),
        executor=executor or ComponentSpec("executor", "local", {"workers": 1}),
        stages=stages,
        raw={"name": "fake", "seed": seed},
    )


def context(sc: Scenario, reg: Registry, out: Path, inputs: dict | None = None):
    from egoframe.pipeline_context import StageContext

    return StageContext(scenario=sc, registry=reg, out=Path(out), inputs=dict(inputs or {}), seed=sc.seed,
                        log=logging.getLogger("test"))


def run_stage(module, sc, reg, out, inputs=None):
    ctx = context(sc, reg, out, inputs)
    try:
        return module.run(ctx)
    finally:
        ctx.close()
