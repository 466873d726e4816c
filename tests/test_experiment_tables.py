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
