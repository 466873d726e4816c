"""`egoframe validate` on malformed scenarios: one clear message each, exit code 2, no traceback."""

from __future__ import annotations

from pathlib import Path

import pytest

from egoframe.cli import main
from egoframe.scenario import load_scenario
from tests.conftest import run_cli

SMOKE = (Path(__file__).parent.parent / "scenarios" / "smoke.yaml").resolve()


def _validate(path: Path, capsys) -> tuple[int, str]:
    code = main(["validate", str(path)])
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return code, err


def _write(tmp_path: Path, text: str | bytes, name: str = "bad.yaml") -> Path:
    p = tmp_path / name
    if isinstance(text, bytes):
        p.write_bytes(text)
    else:
        p.write_text(text)
    return p


CASES = {
    "yaml_syntax": ("name: x\nsimulator: {plugin: dart\n", ["bad.yaml:", "YAML syntax error"]),
    "unknown_key": (f"extends: {SMOKE}\nname: x\nsimulatr: {{plugin: dart}}\n", ["bad.yaml:3", "simulatr", "unknown key", "did you mean 'simulator'?"]),
    "wrong_type": (f"extends: {SMOKE}\nname: x\nstages:\n  collect:\n    episodes: many\n", ["bad.yaml:5", "stages.collect.episodes", "expected an integer, got str 'many'"]),
    "out_of_range": (f"extends: {SMOKE}\nname: x\nstages:\n  collect:\n    sigma: -0.5\n", ["bad.yaml:5", "stages.collect.sigma", "must be >= 0, got -0.5"]),
    "unknown_plugin": (f"extends: {SMOKE}\nname: x\ntextures:\n  - plugin: gras\n", ["bad.yaml:4", "textures.0.plugin", "unknown texture 'gras'", "did you mean 'grass'?"]),
    "missing_required": ("name: x\nseed: 1\n", ["required key 'simulator' is missing", "required key 'models' is missing"]),
    "extends_cycle": (None, ["cycle"]),
    "missing_extends": ("extends: nowhere.yaml\nname: x\n", ["bad.yaml:1", "extends: file not found: nowhere.yaml"]),
    "empty_file": ("", ["the scenario is empty"]),
    "list_not_mapping": ("- name: x\n- seed: 1\n", ["must be a mapping", "not a list"]),
    "non_utf8": (b"name: caf\xe9\n", ["not UTF-8", "bad.yaml:1"]),
    "huge_file": (None, ["may be at most 1024 KiB"]),
    "mapping_where_list": (f"extends: {SMOKE}\nname: x\ntasks: {{plugin: forward}}\n", ["bad.yaml:3", "tasks", "expected a list"]),
    "unknown_plugin_key": (f"extends: {SMOKE}\nname: x\ngait:\n  plugin: cpg\n  no_such_option: 3\n", ["bad.yaml:5", "gait.no_such_option", "unknown key"]),
    "python_tag": ("name: !!python/object/apply:os.system ['echo hi']\n", ["bad.yaml:1", "unsupported YAML tag"]),
    "bad_damage_key": (f"extends: {SMOKE}\nname: x\nstages:\n  adapt:\n    enabled: true\n    damage: {{damage: {{shank_scal: {{leg: 3}}}}}}\n", ["bad.yaml:6", "stages.adapt.damage.damage.shank_scal", "did you mean 'shank_scale'?"]),
    "bad_controller": (f"extends: {SMOKE}\nname: x\nstages:\n  control:\n    controllers: [mpc+cnnn]\n", ["stages.control.controllers.0", "unknown controller 'mpc+cnnn'", "did you mean 'mpc+cnn'?"]),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_malformed_scenario_gives_one_clear_message(case, tmp_path, capsys):
    text, expected = CASES[case]
    if case == "extends_cycle":
        _write(tmp_path, "extends: b.yaml\nname: a\n", "a.yaml")
        _write(tmp_path, "extends: a.yaml\nname: b\n", "b.yaml")
        path = tmp_path / "a.yaml"
    elif case == "huge_file":
        path = _write(tmp_path, "name: x\n" + "# padding\n" * 120_000)
    else:
        path = _write(tmp_path, text)
    code, err = _validate(path, capsys)
    assert code == 2
    assert err.startswith("egoframe: error:")
    for piece in expected:
        assert piece in err, f"{piece!r} not in {err!r}"


def test_all_problems_of_a_file_are_reported_at_once(tmp_path, capsys):
    path = _write(tmp_path, f"extends: {SMOKE}\nname: x\nsimulatr: 1\nstages:\n  collect:\n    sigma: -1\n    episodes: 0\n")
    code, err = _validate(path, capsys)
    assert code == 2
    assert "3 problems" in err and "simulatr" in err and "sigma" in err and "episodes" in err


def test_set_overrides_and_their_errors(tmp_path):
    scn = load_scenario(SMOKE, ["stages.collect.episodes=7", "textures.0.plugin=grass", "seed=5"])
    assert scn.stages.collect.episodes == 7 and scn.textures[0].plugin == "grass" and scn.seed == 5
    with pytest.raises(Exception, match="--set"):
        load_scenario(SMOKE, ["stages.collect.sigma=-1"])
    with pytest.raises(Exception, match="expected KEY.PATH=VALUE"):
        load_scenario(SMOKE, ["stages.collect.sigma"])


def test_extends_merges_mappings_and_replaces_lists(tmp_path):
    path = _write(tmp_path, f"extends: {SMOKE}\nname: child\ntextures: [{{plugin: grass}}]\nstages:\n  collect: {{episodes: 3}}\n")
    scn = load_scenario(path)
    assert [t.plugin for t in scn.textures] == ["grass"]
    assert scn.stages.collect.episodes == 3
    assert scn.stages.collect.max_steps == 20  # inherited from smoke.yaml


def test_cli_user_error_exits_2_without_traceback(tmp_path):
    path = _write(tmp_path, "name: [\n")
    res = run_cli("validate", str(path))
    assert res.returncode == 2 and "Traceback" not in res.stderr and "YAML syntax error" in res.stderr
    res = run_cli("run", str(tmp_path / "missing.yaml"))
    assert res.returncode == 2 and "scenario file not found" in res.stderr and "Traceback" not in res.stderr
