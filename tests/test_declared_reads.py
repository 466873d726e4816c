"""A stage sees only the scenario settings it declares in StageDef.reads (egoframe/pipeline_context.py)."""

from __future__ import annotations

import logging
import sys

import attrs
import pytest

from egoframe.pipeline import Pipeline
from egoframe.pipeline_context import ScenarioView, StageContext, UndeclaredReadError, read_tree
from egoframe.scenario import build_scenario
from egoframe.stages import collect, gait
from egoframe.stages.plugin import STAGES
from tests import fake_components
from tests import pipeline_fake_stages as fake
from tests import stage_helpers as h

READS = {s.name: s.reads for s in STAGES}


def _scenario():
    return build_scenario(dict(fake_components.SCENARIO), registry=fake_components.registry())


def test_the_view_hands_out_declared_settings_only():
    scn = _scenario()
    view = ScenarioView.of(scn, "gait", READS["gait"])
    assert view.seed == scn.seed and view.simulator is scn.simulator and view.gait is scn.gait
    assert view.stages.gait is scn.stages.gait  # a declared path: the real object
    assert view.stages.collect.sigma == scn.stages.collect.sigma  # dotted entries grant exactly their path
    assert view.study.seed_space == "confirmation"
    with pytest.raises(UndeclaredReadError, match=r"stage gait read scenario section textures, which it does not declare in reads; "
                                                  r"add it to StageDef\.reads"):
        view.textures
    with pytest.raises(UndeclaredReadError, match=r"stage gait read scenario setting stages\.collect\.episodes"):
        view.stages.collect.episodes
    with pytest.raises(UndeclaredReadError, match=r"stages\.train"):
        view.stages.train
    assert view.tasks is scn.tasks  # a gait per task, climbed on the task's reward: the tasks are in the gait's key
    for section in ("name", "raw", "models", "planner", "executor"):
        with pytest.raises(UndeclaredReadError, match=section):
            getattr(view, section)
    with pytest.raises(AttributeError, match="no attribute"):  # a typo is an AttributeError, as on the scenario
        view.simulatr
    with pytest.raises(AttributeError):
        view.seed = 3


def test_exclusions_grant_the_whole_component_and_dotted_component_reads_are_refused():
    scn = _scenario()
    view = ScenarioView.of(scn, "collect", ("simulator", "-simulator.camera.pyramid_cache"))
    assert view.simulator is scn.simulator  # a component is built with its whole configuration
    with pytest.raises(ValueError, match="a component section is read whole"):
        read_tree("x", ("simulator.kv",))


def test_the_pipeline_gives_every_stage_its_view_and_the_report_everything(tmp_path):
    scn = _scenario()
    ctx = StageContext(scn, fake_components.registry(), tmp_path, {}, 0, logging.getLogger("t"), reads=READS["evaluate"], stage="evaluate")
    assert isinstance(ctx.scenario, ScenarioView)
    with pytest.raises(UndeclaredReadError, match="stage evaluate read scenario section seed"):
        ctx.scenario.seed
    report = StageContext(scn, fake_components.registry(), tmp_path, {}, 0, logging.getLogger("t"), reads=("*",), stage="report")
    assert report.scenario is scn
    direct = StageContext(scn, fake_components.registry(), tmp_path, {}, 0, logging.getLogger("t"))
    assert direct.scenario is scn  # a stage called directly (tests, benchmarks): no view


def test_an_undeclared_read_stops_the_run_naming_stage_and_section(tmp_path, fake_stages, monkeypatch):
    def sneaky_train(ctx, **_):
        fake.CALLS.append("train")
        ctx.scenario.stages.control.episodes  # a setting of another stage: not in train's key

    monkeypatch.setattr(sys.modules["tests.pipeline_fake_stages_train"], "run", sneaky_train)
    reg = fake_components.registry()
    pipe = Pipeline(build_scenario(dict(fake_components.SCENARIO), registry=reg), runs_root=tmp_path, run_id="r", registry=reg)
    with pytest.raises(UndeclaredReadError, match=r"stage train read scenario setting stages\.control"):
        pipe.run()
    assert not list((tmp_path / ".cache").glob("train-*"))  # nothing cached


def test_the_real_gait_and_collect_stages_read_only_what_they_declare(tmp_path):
    """The stages themselves under their views (fake world; the smoke scenario runs every stage so)."""
    reg = h.registry()
    sc = h.scenario(tasks=("forward", "backward"))  # a gait per task, mixed in the data
    sc = attrs.evolve(sc, stages=attrs.evolve(sc.stages, gait=attrs.evolve(sc.stages.gait, generations=1, population=2, verify_episodes=1),
                                              collect=attrs.evolve(sc.stages.collect, episodes=2, holdout_episodes=1, shards=1)))

    def run(module, name, out, inputs):
        ctx = StageContext(sc, reg, out, inputs, sc.seed, logging.getLogger("t"), reads=READS[name], stage=name)
        try:
            return module.run(ctx)
        finally:
            ctx.close()

    run(gait, "gait", tmp_path / "gait", {})
    summary = run(collect, "collect", tmp_path / "collect", {"gait": tmp_path / "gait"})
    assert summary["episodes"] == 3 and set(summary["per_gait_episodes"]) == {"forward", "backward"}
    assert "scenario" not in summary["provenance"]  # the name is no input of collect: it is not recorded
