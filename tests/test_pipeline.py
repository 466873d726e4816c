"""The pipeline mechanism: cached artifacts keyed by config, resume after interruption,
atomic stage folders, --force and --until. Stage bodies are stand-ins (tests/pipeline_fake_stages.py)."""

from __future__ import annotations

import json

import pytest

from egoframe.pipeline import Pipeline
from egoframe.scenario import apply_overrides, build_scenario
from tests import fake_components
from tests import pipeline_fake_stages as fake


def _run(tmp_path, *overrides, **kw):
    reg = fake_components.registry()
    data = apply_overrides(fake_components.SCENARIO, list(overrides), {})
    scn = build_scenario(data, registry=reg)
    return Pipeline(scn, runs_root=tmp_path, run_id=kw.pop("run_id", "r1"), registry=reg, **kw).run()


def test_second_run_reuses_every_artifact(tmp_path, fake_stages):
    run_dir = _run(tmp_path)
    assert fake.CALLS == ["gait", "collect", "train", "evaluate", "control"]
    assert (run_dir / "metrics.json").exists() and (run_dir / "report.md").exists()
    assert json.loads((run_dir / "collect" / "out.json").read_text())["upstream"] == ["gait"]
    fake.CALLS.clear()
    _run(tmp_path, run_id="r2")
    assert fake.CALLS == []
    metrics = json.loads((tmp_path / "fakes" / "r2" / "metrics.json").read_text())
    assert set(metrics) >= {"timings_s.gait", "timings_s.control"}


def test_changing_a_stage_setting_reruns_that_stage_and_downstream_only(tmp_path, fake_stages):
    _run(tmp_path)
    fake.CALLS.clear()
    _run(tmp_path, "stages.control.episodes=3", run_id="r2")
    assert fake.CALLS == ["control"]
    fake.CALLS.clear()
    _run(tmp_path, "stages.collect.episodes=5", run_id="r3")
    assert fake.CALLS == ["collect", "train", "evaluate", "control"]  # control depends on train


def test_scenario_name_is_not_part_of_the_key(tmp_path, fake_stages):
    _run(tmp_path)
    fake.CALLS.clear()
    _run(tmp_path, "name=other")
    assert fake.CALLS == []


def test_interrupted_run_resumes_at_the_first_missing_stage_and_leaves_nothing_half_written(tmp_path, fake_stages):
    fake.INTERRUPT_AT.add("train")
    with pytest.raises(KeyboardInterrupt):
        _run(tmp_path)
    cache = tmp_path / ".cache"
    assert sorted(p.name.split("-")[0] for p in cache.iterdir()) == ["collect", "gait"]  # no train folder at all
    fake.INTERRUPT_AT.clear()
    fake.CALLS.clear()
    _run(tmp_path, run_id="r2")
    assert fake.CALLS == ["train", "evaluate", "control"]


def test_force_and_until(tmp_path, fake_stages):
    _run(tmp_path)
    fake.CALLS.clear()
    _run(tmp_path, run_id="r2", force=["train"])
    assert fake.CALLS == ["train", "evaluate", "control"]
    fake.CALLS.clear()
    _run(tmp_path, run_id="r3", force=["gait"], until="collect")
    assert fake.CALLS == ["gait", "collect"]


def test_unknown_stage_names_are_user_errors(tmp_path, fake_stages):
    from egoframe.errors import ConfigError

    with pytest.raises(ConfigError, match="did you mean 'train'"):
        _run(tmp_path, force=["trian"])
