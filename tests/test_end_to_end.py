"""The whole pipeline on real plugins at tiny size, with a third-party texture and task
(the example distribution, installed with pip) in the scenario."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from tests.conftest import cli_env, run_cli

SMOKE = (Path(__file__).parent.parent / "scenarios" / "smoke.yaml").resolve()


@pytest.mark.slow
def test_tiny_scenario_with_a_third_party_texture_and_task_runs_end_to_end(plugin_site, tmp_path):
    scenario = tmp_path / "tiny.yaml"
    scenario.write_text(
        f"extends: {SMOKE}\n"
        "name: tiny\n"
        "textures: [{plugin: stripes, size: 256}, {plugin: grass, size: 512}]\n"
        "randomizers: [{plugin: friction}, {plugin: torque_limit}]\n"
        "tasks: [{plugin: stand_still}, {plugin: forward}]\n"
        "models:\n"
        "  action_only: {max_epochs: 4}\n"
        "  imu_ekf: {max_epochs: 4}\n"
        "  cnn: {max_epochs: 1}\n"
        "  cnn_imu: {max_epochs: 1}\n"
        "stages:\n"
        "  collect: {episodes: 6, max_steps: 8, holdout_episodes: 2}\n"
        "  control: {episodes: 1, steps: 4, terrain: stripes, video: false}\n"
        "study: {replicates: 1}\n"
    )
    env = cli_env(plugin_site / "good")
    res = run_cli("run", str(scenario), "--out", str(tmp_path / "runs"), "--run-id", "a", env=env)
    assert res.returncode == 0, res.stdout + res.stderr
    run_dir = tmp_path / "runs" / "tiny" / "a"
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert all(math.isfinite(v) for v in metrics.values() if isinstance(v, float))
    assert "control.stand_still.open_loop.score_mean" in metrics
    assert "control.forward.mpc+cnn.episodes" in metrics
    assert any(k.startswith("prediction.stripes.cnn.r2.") for k in metrics)
    assert (run_dir / "report.md").read_text().startswith("# egoframe report: tiny")
    # a second run reuses every cached stage
    res = run_cli("run", str(scenario), "--out", str(tmp_path / "runs"), "--run-id", "b", env=env)
    assert res.returncode == 0, res.stderr
    assert res.stdout.count("reusing cached artifacts") == 5
