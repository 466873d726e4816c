"""Rules between fields of one config are checked when the config is made — at `egoframe validate`
— each reported at its key with file:line (egoframe/config.py, "Cross-field rules")."""

from __future__ import annotations

import pickle
from pathlib import Path

import pytest

from egoframe.config import CrossFieldError, structure
from egoframe.errors import ConfigError
from egoframe.scenario import load_scenario

SMOKE = Path(__file__).resolve().parents[1] / "scenarios" / "smoke.yaml"


def _scenario(tmp_path, body: str) -> Path:
    p = tmp_path / "s.yaml"
    p.write_text(f"extends: {SMOKE}\nname: rules\n{body}")
    return p


def test_validate_refuses_frames_after_the_last_substep(tmp_path, capsys):
    from egoframe.cli import main

    path = _scenario(tmp_path, "simulator: {plugin: dart, substeps: 10}\n")
    with pytest.raises(ConfigError) as err:
        load_scenario(path)
    assert f"{path}:3: simulator.frame_substeps: must each be <= substeps (10): [20, 30, 40, 50, 60]" in str(err.value)
    assert main(["validate", str(path)]) == 2
    assert "simulator.frame_substeps" in capsys.readouterr().err
    ok = _scenario(tmp_path, "simulator: {plugin: dart, substeps: 10, frame_substeps: [2, 4, 6, 8, 10]}\n")
    assert load_scenario(ok).simulator.config.substeps == 10


def test_every_dart_rule_is_reported_at_its_key_at_once():
    from egoframe_dart.config import DartConfig

    _, problems = structure({"substeps": 20, "frame_substeps": [30, 10], "torque_limits": [1.0, 2.0], "camera_link": "cam",
                             "damage": {"weak_motor": {"joint": 5}}}, DartConfig)
    keys: dict[str, str] = {}
    for p, m in problems:
        keys[".".join(p)] = keys.get(".".join(p), "") + m + "\n"
    assert set(keys) == {"frame_substeps", "torque_limits", "camera_link"}
    assert "[30] are later" in keys["frame_substeps"] and "strictly increasing, got (30, 10)" in keys["frame_substeps"]
    assert "one value per joint (12), got 2" in keys["torque_limits"]
    _, problems = structure({"urdf": "robot.urdf"}, DartConfig)
    assert [(".".join(p), m.split(":")[0]) for p, m in problems] == [("joint_map", "required with urdf")]
    _, problems = structure({"urdf": "r.urdf", "joint_map": ["a", "b"], "damage": {"frozen_joint": 3, "shank_scale": {}}}, DartConfig)
    assert {".".join(p) for p, _ in problems} == {"damage.frozen_joint", "damage.shank_scale"}
    _, problems = structure({"frame_substeps": []}, DartConfig)
    assert "at least one" in problems[0][1]
    # made in Python: the same rules, as a ConfigError (and a ValueError) naming the key
    with pytest.raises(ConfigError, match="'frame_substeps' must each be <= substeps"):
        DartConfig(substeps=10)
    with pytest.raises(ValueError, match="joint_map"):
        DartConfig(joint_map=("a",))


def test_a_damage_that_breaks_a_rule_is_reported_under_the_damage(tmp_path):
    path = _scenario(tmp_path, "stages:\n  adapt: {enabled: true, model: cnn, damage: {substeps: 30}}\n")
    with pytest.raises(ConfigError, match=r"stages\.adapt\.damage\.frame_substeps: must each be <= substeps \(30\)"):
        load_scenario(path)


def test_the_other_builtin_rules():
    from egoframe_cpg.config import LAYOUT_SIZES, CPGConfig
    from egoframe_cpg.gait import LAYOUTS
    from egoframe_mpc.config import MPCConfig
    from egoframe_randomizers.config import BlurConfig

    from egoframe.stages.configs import CollectStageConfig

    assert LAYOUT_SIZES == {k: v.n for k, v in LAYOUTS.items()}
    cases = [
        (CPGConfig, {"layout": "trot", "initial": [0.0] * 16}, "initial", "must have 10 values for layout 'trot', got 16"),
        (MPCConfig, {"mode": "cem", "candidates": 10, "elites": 20}, "elites", "must be <= candidates (10)"),
        (BlurConfig, {"kernel_min": 9, "kernel_max": 5}, "kernel_min", "must be <= 'kernel_max'"),
        (CollectStageConfig, {"val_fraction": 0.5, "test_fraction": 0.5}, "test_fraction", "val_fraction + test_fraction must be < 1"),
    ]
    for cls, data, key, text in cases:
        _, problems = structure(data, cls)
        assert [".".join(p) for p, _ in problems] == [key], (cls, problems)
        assert text in problems[0][1], problems


def test_the_error_survives_a_worker_process():
    err = pickle.loads(pickle.dumps(CrossFieldError([("frame_substeps", "must be …"), ("a.b", "must be …")])))
    assert err.fields == [(("frame_substeps",), "must be …"), (("a", "b"), "must be …")]
    assert isinstance(err, ConfigError) and isinstance(err, ValueError)
