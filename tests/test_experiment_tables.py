"""The docs-table scripts of experiments/ refuse a run of the wrong scenario and write nothing."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent


def _run_folder(root: Path, scenario: dict) -> Path:
    run = root / scenario["name"] / "r1"
    run.mkdir(parents=True)
    import yaml

    (run / "scenario.yaml").write_text(yaml.safe_dump(scenario))
    (run / "metrics.json").write_text(json.dumps({"study.replicates": 2}))
    (run / "stages.json").write_text("{}")
    (run / "report.md").write_text("a finished run's report")
    return run


@pytest.mark.parametrize("script, doc_args", [
    ("study_tables.py", ["--readme", "{doc}", "--results", "{doc}"]),
    ("mixed_tables.py", ["--doc", "{doc}"]),
    ("robot_tables.py", ["--doc", "{doc}"]),
])
def test_a_table_script_refuses_a_run_of_another_scenario(tmp_path, script, doc_args):
    doc = tmp_path / "doc.md"
    doc.write_text("<!-- study:begin -->\nx\n<!-- study:end -->\n<!-- mixed:begin -->\n<!-- mixed:end -->\n"
                   "<!-- robots:begin -->\n<!-- robots:end -->\n")
    before = doc.read_text()
    run = _run_folder(tmp_path, {"name": "smoke", "simulator": {"plugin": "dart"}, "textures": [{"plugin": "rug"}],
                                 "study": {"replicates": 2}})
    args = [a.format(doc=doc) for a in doc_args]
    p = subprocess.run([sys.executable, str(REPO / "experiments" / script), str(run), *args], capture_output=True, text=True, timeout=120)
    assert p.returncode != 0 and "nothing was written" in p.stderr and "Traceback" not in p.stderr, p.stderr
    assert doc.read_text() == before
    p = subprocess.run([sys.executable, str(REPO / "experiments" / script), str(tmp_path / "missing"), *args],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode != 0 and "not a finished run folder" in p.stderr and "Traceback" not in p.stderr, p.stderr


def _measurement(path: Path, clean: float, noisy: float, falls: float) -> Path:
    part = {"forward_speed_mps": noisy, "fall_rate": falls}
    path.write_text(json.dumps({"scenario": "scenarios/forward_rug.yaml", "overrides": [], "seed": None, "reward": 1.0,
                                "verify": {"forward_speed_mps": clean, "lateral_over_forward": 0.1, "fall_rate": 0.0,
                                           "with_noise": part, "with_noise_randomized": part}}))
    return path


def test_verify_gait_pairs_measurements_seed_by_seed(tmp_path):
    a = [_measurement(tmp_path / f"a{k}.json", 0.15, 0.080 + 0.001 * k, 0.05) for k in range(4)]
    b = [_measurement(tmp_path / f"b{k}.json", 0.15, 0.060 + 0.001 * k, 0.05) for k in range(4)]
    run = [sys.executable, str(REPO / "experiments" / "verify_gait.py")]
    out = subprocess.run([*run, "--paired", *map(str, a), "--against", *map(str, b)], capture_output=True, text=True, check=True).stdout
    rows = {line.split(" | ")[0].strip("| "): line for line in out.splitlines()[2:]}
    assert "+20.0 [+20.0, +20.0] | better" in rows["σ: forward, mm/s"]  # every pair 20 mm/s apart
    assert "no detectable difference" in rows["no noise: forward, m/s"]
    bad = subprocess.run([*run, "--paired", *map(str, a), "--against", *map(str, b[:3])], capture_output=True, text=True)
    assert bad.returncode == 2 and "the same number of files" in bad.stderr
