"""Same scenario, same seed → the same metrics.json (timings excepted) and the same checkpoint
bytes: twice from an empty cache, after a Ctrl-C and resume, and with replicates run on the
executor instead of one after another. Real plugins at tiny size."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from egoframe.stages.report import is_timing
from tests.conftest import run_cli

SMOKE = (Path(__file__).parent.parent / "scenarios" / "smoke.yaml").resolve()


def _scenario(tmp_path: Path) -> Path:
    p = tmp_path / "tiny.yaml"
    p.write_text(
        f"extends: {SMOKE}\n"
        "name: tiny\n"
        "models:\n"
        "  action_only: {max_epochs: 4}\n"
        "  imu_ekf: {max_epochs: 4}\n"
        "  cnn: {max_epochs: 1, input_size: 32, channels: [4, 8, 8, 16], pair_dim: 32, emb_dim: 32}\n"
        "  cnn_imu: {max_epochs: 1, input_size: 32, channels: [4, 8, 8, 16], pair_dim: 32, emb_dim: 32}\n"
        "stages:\n"
        "  train: {threads: 1}\n"
        "  collect: {episodes: 8, max_steps: 10, holdout_episodes: 2}\n"
        "  control: {episodes: 2, steps: 4, video: false}\n"
        "study: {replicates: 2, bootstrap: 200}\n"
    )
    return p


def _results(run_dir: Path) -> tuple[dict, dict]:
    metrics = {k: v for k, v in json.loads((run_dir / "metrics.json").read_text()).items() if not is_timing(k)}
    ckpts = {}
    for link in [run_dir / "train", *sorted((run_dir / "replicates").glob("r*/train"))]:
        for p in sorted(link.resolve().rglob("model.pt")):
            ckpts[f"{link.parent.name}/{p.parent.name}"] = hashlib.sha256(p.read_bytes()).hexdigest()
    return metrics, ckpts


@pytest.mark.slow
def test_two_runs_a_resumed_run_and_a_parallel_run_agree_exactly(tmp_path):
    scn = _scenario(tmp_path)
    res = run_cli("run", str(scn), "--out", str(tmp_path / "a"), "--run-id", "x")
    assert res.returncode == 0, res.stdout + res.stderr
    first = _results(tmp_path / "a" / "tiny" / "x")
    assert len(first[1]) == 8 and not first[0]["budget_limited"]
    assert any(k.startswith("compare.prediction.all.") for k in first[0])

    res = run_cli("run", str(scn), "--out", str(tmp_path / "b"), "--run-id", "x")
    assert res.returncode == 0, res.stdout + res.stderr
    assert _results(tmp_path / "b" / "tiny" / "x") == first

    # Ctrl-C while the first replicate trains, then the same command again
    cmd = [sys.executable, "-m", "egoframe.cli", "run", str(scn), "--out", str(tmp_path / "c"), "--run-id", "x"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=dict(os.environ))
    deadline = time.monotonic() + 300
    for line in proc.stdout:
        if line.startswith("[train r1]") or time.monotonic() > deadline:
            proc.send_signal(signal.SIGINT)
            break
    out, _ = proc.communicate(timeout=120)
    assert proc.returncode == 130, out
    assert "resume" in out
    res = run_cli("run", str(scn), "--out", str(tmp_path / "c"), "--run-id", "x")
    assert res.returncode == 0, res.stdout + res.stderr
    assert "[train] reusing cached artifacts" in res.stdout and "[train r1] train every self-model" in res.stdout
    assert _results(tmp_path / "c" / "tiny" / "x") == first

    res = run_cli("run", str(scn), "--out", str(tmp_path / "d"), "--run-id", "x", "--set", "study.parallel=true")
    assert res.returncode == 0, res.stdout + res.stderr
    assert "on the local executor" in res.stdout
    par = _results(tmp_path / "d" / "tiny" / "x")
    assert par[1] == first[1]
    assert {k: v for k, v in par[0].items() if k != "study.parallel"} == first[0]


@pytest.mark.slow
def test_a_wall_clock_cap_marks_the_run_budget_limited(tmp_path):
    scn = _scenario(tmp_path)
    res = run_cli("run", str(scn), "--out", str(tmp_path / "r"), "--run-id", "x", "--until", "train",
                  "--set", "models.action_only.max_seconds=0.001", "--set", "study.replicates=1")
    assert res.returncode == 0, res.stdout + res.stderr
    res = run_cli("run", str(scn), "--out", str(tmp_path / "r"), "--run-id", "x",
                  "--set", "models.action_only.max_seconds=0.001", "--set", "study.replicates=1", "--set", "stages.control.episodes=1")
    assert res.returncode == 0, res.stdout + res.stderr
    run = tmp_path / "r" / "tiny" / "x"
    assert json.loads((run / "metrics.json").read_text())["budget_limited"] is True
    assert "Budget-limited: not reproducible" in (run / "report.md").read_text()
