"""The pipeline mechanism: cached artifacts keyed by config, resume after interruption,
atomic stage folders, --force and --until. Stage bodies are stand-ins (tests/pipeline_fake_stages.py)."""

from __future__ import annotations

import json
import os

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


def test_until_a_disabled_stage_stops_there(tmp_path, fake_stages):
    run_dir = _run(tmp_path, until="adapt")  # adapt is off in this scenario: nothing to run, and no report after it
    assert fake.CALLS == ["gait", "collect", "train", "evaluate", "control"]
    assert not (run_dir / "report.md").exists() and (run_dir / "stages.json").exists()


def test_until_the_last_stage_is_a_whole_run(tmp_path, fake_stages):
    from egoframe.runs import run_status

    run_dir = _run(tmp_path, until="report")
    assert (run_dir / "report.md").exists() and run_status(run_dir) == "complete"
    assert run_status(_run(tmp_path, until="collect", run_id="r2")) == "stopped"


def test_unknown_stage_names_are_user_errors(tmp_path, fake_stages):
    from egoframe.errors import ConfigError

    with pytest.raises(ConfigError, match="did you mean 'train'"):
        _run(tmp_path, force=["trian"])


def test_a_rerun_with_another_configuration_never_leaves_a_folder_mixing_two(tmp_path, fake_stages):
    run_dir = _run(tmp_path)
    assert (run_dir / "control").is_symlink() and (run_dir / "report.md").is_file()
    fake.INTERRUPT_AT.add("control")
    with pytest.raises(KeyboardInterrupt):
        _run(tmp_path, "stages.train.threads=1")  # same run id, another configuration, stops in control
    fake.INTERRUPT_AT.clear()
    assert [p.name for p in (tmp_path / ".cache").iterdir() if p.name.startswith("control-")]  # the old artifact is kept
    assert not (run_dir / "control").exists() and not (run_dir / "control").is_symlink()
    for name in ("report.md", "metrics.json", "stages.json"):
        assert not (run_dir / name).exists(), name
    assert (run_dir / "train").is_symlink() and "threads: 1" in (run_dir / "scenario.yaml").read_text()
    _run(tmp_path, "stages.train.threads=1")
    assert (run_dir / "control").is_symlink() and (run_dir / "report.md").is_file()


def test_a_rerun_that_changes_no_stage_keeps_the_links(tmp_path, fake_stages):
    run_dir = _run(tmp_path)
    before = {p.name: os.readlink(p) for p in run_dir.iterdir() if p.is_symlink()}
    (run_dir / "replicates" / "r9").mkdir(parents=True)  # the user's, empty
    _run(tmp_path, until="collect")  # the same configuration: the folder as it was
    assert {p.name: os.readlink(p) for p in run_dir.iterdir() if p.is_symlink()} == before
    assert (run_dir / "report.md").is_file() and (run_dir / "replicates" / "r9").is_dir()
    _run(tmp_path, "description=edited", until="collect")  # read by the report alone: the links stay, its report goes
    assert {p.name: os.readlink(p) for p in run_dir.iterdir() if p.is_symlink()} == before
    assert not (run_dir / "report.md").exists() and not (run_dir / "metrics.json").exists()
    assert (run_dir / "replicates" / "r9").is_dir()


def test_an_interrupted_drop_is_redone(tmp_path, fake_stages, monkeypatch):
    run_dir = _run(tmp_path)
    real = os.unlink

    def interrupt_at_metrics(path, *a, **kw):
        if str(path).endswith("metrics.json"):
            raise KeyboardInterrupt
        return real(path, *a, **kw)

    monkeypatch.setattr(os, "unlink", interrupt_at_metrics)
    with pytest.raises(KeyboardInterrupt):
        _run(tmp_path, "stages.train.threads=1", until="collect")
    monkeypatch.setattr(os, "unlink", real)
    _run(tmp_path, "stages.train.threads=1", until="collect")
    assert not (run_dir / "metrics.json").exists() and not (run_dir / "report.md").exists()
    assert not (run_dir / "train").is_symlink() and (run_dir / "collect").is_symlink()


def test_dropping_stale_links_leaves_what_the_user_made(tmp_path, fake_stages):
    run_dir = _run(tmp_path, "study.replicates=2")
    assert (run_dir / "replicates" / "r1" / "train").is_symlink()
    mine = run_dir / "replicates" / "review"
    mine.mkdir()
    (run_dir / "replicates" / "r1" / "best").symlink_to(os.readlink(run_dir / "replicates" / "r1" / "train"))
    (run_dir / "notes.md").write_text("mine")
    (run_dir / "plots" / "mine.png").write_bytes(b"x")
    fake.INTERRUPT_AT.add("collect")
    with pytest.raises(KeyboardInterrupt):
        _run(tmp_path, "study.replicates=2", "stages.collect.episodes=5")
    fake.INTERRUPT_AT.clear()
    assert not (run_dir / "replicates" / "r1" / "train").is_symlink() and not (run_dir / "train").is_symlink()
    assert (run_dir / "gait").is_symlink()  # unchanged by the new setting: kept
    assert mine.is_dir() and (run_dir / "replicates" / "r1" / "best").is_symlink()
    assert (run_dir / "notes.md").read_text() == "mine" and (run_dir / "plots" / "mine.png").is_file()
    assert not (run_dir / "report.md").exists() and not (run_dir / "stages.json").exists()
