"""`egoframe bench` and its harness (egoframe/bench.py) run and print figures with the machine they came
from. Nothing here asserts a speed: only that a figure was measured (positive, finite)."""

from __future__ import annotations

import json
import math
import re

import pytest

from egoframe import bench
from tests.conftest import run_cli


def test_egoframe_bench_prints_the_machine_and_a_positive_figure(tmp_path):
    out = tmp_path / "bench.json"
    res = run_cli("bench", "--quick", "--only", "camera", "--json", str(out))
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    assert lines[0].startswith("egoframe bench: the quick suite (camera) on one core")
    machine = next(line for line in lines if line.startswith("machine: "))
    assert "logical CPUs" in machine and "load" in machine
    for name in ("python", "egoframe", "numpy", "torch", "dartpy"):
        assert re.search(rf"\b{name} \S+", machine), machine
    (figure,) = [line for line in lines if "camera frames" in line]
    value = float(figure.split()[2].replace(",", ""))
    assert value > 0 and "frames/CPU-s" in figure
    assert any(line.startswith("load average ") and " at start, " in line for line in lines)
    doc = json.loads(out.read_text())
    assert doc["items"] == ["camera"] and doc["machine"]["versions"]["egoframe"]
    (r,) = doc["results"]
    assert r["name"] == "camera frames" and r["value"] > 0 and r["per_core"] is True and r["wall"] > 0


def test_an_unknown_benchmark_is_refused_with_the_names():
    res = run_cli("bench", "--only", "camra")
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert "--only: unknown benchmark 'camra'; benchmarks: physics, control, camera, collect, train, plan; did you mean 'camera'?" in res.stderr


def test_every_item_of_the_suite_measures_at_a_tiny_size(tmp_path):
    """The whole suite (physics, control, camera, the collect stage through run_stage, training,
    MPC planning) at a size of seconds: each item gives finite positive figures."""
    suite = bench.Suite(quick=True, scratch=tmp_path, overrides=["textures.0.size=256"])
    suite.size = {"physics": 4, "control": 3, "camera": 5, "collect": (1, 4), "train": (4, 6), "cnn_epochs": 0.5,
                  "mlp_epochs": 1.0, "plan": 2}
    results = [r for item in bench.ITEMS for r in getattr(suite, item)()]
    names = [r.name for r in results]
    assert names == ["physics: DART sub-steps", "physics limit", "full control steps", "camera frames", "collection samples",
                     "training samples: cnn", "training samples: action_only", "MPC plan (cnn)",
                     "MPC plan TD-MPC2 sizes (fp32)", "MPC plan TD-MPC2 sizes (bf16)"]
    for r in results:
        assert math.isfinite(r.value) and r.value > 0 and r.wall > 0, r
        assert r.name in r.line() and r.unit in r.line()
        assert ("[reference: " in r.line()) == (r.name in bench.REFERENCE)
    assert "4 rows" in results[4].notes  # one episode of 4 steps (the built-in trot does not fall in 4)
    share = results[4].value / results[1].value
    assert f"{share:.0%} of the physics limit" in results[4].notes
    assert set(bench.REFERENCE) <= set(names)  # every reference figure sits beside a measured one


def test_the_harness_pieces():
    with bench.Timer() as tm:
        sum(i * i for i in range(20000))
    assert tm.wall > 0 and tm.cpu >= 0 and "per CPU-second" in tm.rate(10)
    facts = bench.machine_facts()
    assert facts["cores"] >= 1 and set(facts["versions"]) >= {"python", "egoframe", "numpy", "torch", "dartpy"}
    assert bench.machine_line(facts).startswith("machine: ")
    assert bench.check_items(["plan", "physics"]) == ("physics", "plan") and bench.check_items(None) == bench.ITEMS
    with pytest.raises(ValueError, match="unknown benchmark 'x'"):
        bench.check_items(["x"])
    r = bench.Result("plan", 3.0, "ms CPU/plan", wall=4.5, notes="n")
    assert r.line().split()[:3] == ["plan", "3.00", "ms"] and "wall 4.50" in r.line()
