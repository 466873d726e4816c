"""The physical inputs of a world are what they claim to be: stage keys follow the mesh files a
URDF names; link masses and inertias that DART cannot simulate are refused at validation; every
WorldKnobs value a randomizer (or a hand) sets is checked, naming the randomizer and the knob."""

from __future__ import annotations

import math
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from egoframe.errors import ConfigError
from egoframe.interfaces import Randomizer, WorldKnobs
from egoframe.randomization import RandomizationSchedule, check_knobs, knob_problems
from egoframe.testing.randomizer import check_randomizer
from egoframe_dart.config import CameraConfig, DartConfig
from egoframe_dart.urdf_info import read_urdf, resolve_urdf, urdf_files_digest

from tests.fakes import FakeSimulator
from tests.urdf_quad import JOINTS, OCTAHEDRON_OBJ, write_package_robot, write_urdf

REPO = Path(__file__).resolve().parents[1]
SNAKE_JOINTS = tuple(f"j{i}" for i in range(12))
NOCAM = CameraConfig(enabled=False)

# a 12-joint snake whose base collides through a mesh (the adversarial probe's fixture)
_LINK = ('<link name="l{i}"><inertial><mass value="{mass}"/><inertia ixx="0.001" iyy="0.001" izz="0.001" ixy="0" ixz="0" '
         'iyz="0"/></inertial><collision><geometry><box size="0.05 0.05 0.05"/></geometry></collision></link>'
         '<joint name="j{i}" type="revolute"><parent link="{parent}"/><child link="l{i}"/><origin xyz="0.05 0 0"/>'
         '<axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="2" velocity="5"/></joint>')


def _snake(path: Path, *, base_geometry: str = '<mesh filename="body.stl"/>', mass: str = "0.1", extra: str = "") -> Path:
    links = "".join(_LINK.format(i=i, mass=mass, parent="base" if i == 0 else f"l{i - 1}") for i in range(12))
    path.write_text(f'<robot name="snake"><link name="base"><inertial><mass value="1.0"/><inertia ixx="0.001" iyy="0.001" '
                    f'izz="0.001" ixy="0" ixz="0" iyz="0"/></inertial><collision><geometry>{base_geometry}</geometry>'
                    f'</collision></link>{links}{extra}</robot>')
    return path


def _stl_box(path: Path, half: tuple[float, float, float]) -> None:
    """An ASCII STL box of the given half sizes (12 triangles)."""
    x, y, z = half
    v = [(sx * x, sy * y, sz * z) for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]
    faces = [(0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1), (2, 3, 7), (2, 7, 6), (0, 2, 6), (0, 6, 4),
             (1, 5, 7), (1, 7, 3)]
    rows = ["solid box"]
    for f in faces:
        rows += [" facet normal 0 0 0", "  outer loop", *(f"   vertex {v[k][0]} {v[k][1]} {v[k][2]}" for k in f),
                 "  endloop", " endfacet"]
    path.write_text("\n".join(rows + ["endsolid box", ""]))


# ------------------------------------------------------------------ 1. mesh files in the keys
def test_an_edited_mesh_changes_the_digest_and_a_touch_does_not(tmp_path):
    urdf = _snake(tmp_path / "snake.urdf")
    _stl_box(tmp_path / "body.stl", (0.15, 0.05, 0.025))
    d1 = DartConfig(urdf=str(urdf), joint_map=SNAKE_JOINTS).urdf_files_digest
    assert d1 is not None and d1.startswith("sha256:")
    os.utime(tmp_path / "body.stl", ns=(1, 1))  # a touch: content, not mtime, is the key
    assert DartConfig(urdf=str(urdf), joint_map=SNAKE_JOINTS).urdf_files_digest == d1
    _stl_box(tmp_path / "body.stl", (0.15, 0.05, 0.25))  # a taller body: other physics
    d2 = DartConfig(urdf=str(urdf), joint_map=SNAKE_JOINTS).urdf_files_digest
    assert d2 != d1
    # what the field carries is egoframe's to fill in: a value written by hand is replaced
    assert DartConfig(urdf=str(urdf), joint_map=SNAKE_JOINTS, urdf_files_digest="sha256:0").urdf_files_digest == d2
    assert DartConfig().urdf_files_digest is None  # the built-in robot reads no file


def test_an_edited_mesh_reruns_the_stages_that_read_the_simulator(tmp_path):
    """The probe's failure: editing body.stl left "[gait] reusing cached artifacts"."""
    from egoframe.pipeline import Pipeline
    from egoframe.scenario import load_scenario

    _snake(tmp_path / "snake_mesh.urdf")
    _stl_box(tmp_path / "body.stl", (0.15, 0.05, 0.025))
    scenario = tmp_path / "s.yaml"
    scenario.write_text(f"extends: {REPO / 'scenarios' / 'smoke.yaml'}\nname: mesh\nsimulator:\n  plugin: dart\n"
                        f"  urdf: {tmp_path / 'snake_mesh.urdf'}\n  joint_map: [{', '.join(SNAKE_JOINTS)}]\n")

    def keys():
        pipe = Pipeline(load_scenario(scenario), runs_root=tmp_path / "runs")
        return {n: pipe.stage_key(pipe.stage(n)) for n in ("gait", "collect", "train")}

    k1 = keys()
    assert keys() == k1  # stable
    _stl_box(tmp_path / "body.stl", (0.15, 0.05, 0.25))
    k2 = keys()
    assert k2["gait"] != k1["gait"] and k2["collect"] != k1["collect"]
    assert k2["train"] == k1["train"]  # train reads no simulator (its inputs' keys are not set here)


def test_package_and_relative_mesh_names_are_followed(tmp_path):
    urdf = write_package_robot(tmp_path)
    pkg = tmp_path / "quadpkg"
    d1 = urdf_files_digest(str(urdf))
    (pkg / "meshes" / "foot.obj").write_text(OCTAHEDRON_OBJ.replace("0.012", "0.02"))
    assert urdf_files_digest(str(urdf)) != d1
    # the name as written is hashed, not where the checkout lies: a moved project keeps its digest
    moved = tmp_path / "elsewhere" / "quadpkg"
    shutil.copytree(pkg, moved)
    assert urdf_files_digest(str(moved / "urdf" / "q.urdf")) == urdf_files_digest(str(urdf))
    # a missing mesh enters the digest as missing (and validate reports it, as before)
    (pkg / "meshes" / "foot.obj").unlink()
    assert urdf_files_digest(str(urdf)) not in (d1, None)
    cfg = DartConfig(urdf=str(urdf), joint_map=JOINTS)
    assert any("foot.obj" in m for _k, m in cfg.scenario_checks())
    assert urdf_files_digest(str(tmp_path / "none.urdf")) is None


def test_a_simulator_in_one_process_sees_the_edited_mesh(tmp_path):
    """The parsed-skeleton cache of a worker follows the meshes too (not only the URDF's stat)."""
    pytest.importorskip("dartpy")
    from egoframe_dart.simulator import DartSimulator

    urdf = _snake(tmp_path / "snake.urdf")
    _stl_box(tmp_path / "body.stl", (0.15, 0.05, 0.025))
    cfg = dict(urdf=str(urdf), joint_map=SNAKE_JOINTS, camera=NOCAM, collision_detector="fcl", settle_substeps=30)
    low = DartSimulator(DartConfig(**cfg)).reset(0).base_pose[2]
    _stl_box(tmp_path / "body.stl", (0.15, 0.05, 0.25))
    high = DartSimulator(DartConfig(**cfg)).reset(0).base_pose[2]
    assert low == pytest.approx(0.025, abs=0.01) and high == pytest.approx(0.25, abs=0.02)


def test_preset_meshes_are_hashed_once_per_process(monkeypatch):
    pytest.importorskip("pybullet_data")
    import egoframe.artifacts as artifacts
    from egoframe_dart.presets import PRESETS

    for cls, _ in PRESETS.values():
        assert cls().urdf_files_digest.startswith("sha256:")
    calls = []
    real = artifacts.sha256_file
    monkeypatch.setattr(artifacts, "sha256_file", lambda p, *a, **k: calls.append(p) or real(p, *a, **k))
    for cls, _ in PRESETS.values():
        again = cls()
        assert again.urdf_files_digest == cls().urdf_files_digest
    assert calls == []  # only stat-ed: the content hashes are memoised per (path, size, mtime, inode)


# ------------------------------------------------------------------ 2. masses and inertias
def _problems(urdf: Path, joints=SNAKE_JOINTS) -> list[str]:
    return [m for k, m in DartConfig(urdf=str(urdf), joint_map=joints).scenario_checks() if k == ("urdf",)]


@pytest.mark.parametrize(("mass", "said"), [("0", "mass 0"), ("nan", "'nan' is not a finite number"),
                                            ("-0.1", "'-0.1' is negative"), ("inf", "'inf' is not a finite number"),
                                            ("abc", "'abc' is not a finite number")])
def test_a_bad_link_mass_is_refused_naming_the_file_the_link_and_the_value(tmp_path, mass, said):
    urdf = _snake(tmp_path / "bad.urdf", base_geometry='<box size="0.3 0.1 0.05"/>', mass=mass)
    problems = _problems(urdf)
    assert len(problems) == 1, problems
    assert problems[0].startswith("bad.urdf: ") and "'l0'" in problems[0] and said in problems[0]
    assert "\n" not in problems[0]
    pytest.importorskip("dartpy")
    from egoframe_dart.simulator import DartSimulator

    with pytest.raises(ConfigError, match=r"bad\.urdf.*l0"):  # also without `egoframe validate`
        DartSimulator(DartConfig(urdf=str(urdf), joint_map=SNAKE_JOINTS, camera=NOCAM)).reset(0)


@pytest.mark.parametrize(("inertia", "said"), [
    ('ixx="nan" iyy="0.001" izz="0.001" ixy="0" ixz="0" iyz="0"', "ixx 'nan' is not a finite number"),
    ('ixx="0.001" iyy="-0.001" izz="0.001" ixy="0" ixz="0" iyz="0"', "iyy '-0.001' is negative"),
    ('ixx="0.001" iyy="0.001" izz="1e400" ixy="0" ixz="0" iyz="0"', "izz '1e400' is not a finite number"),
    ('ixx="0.001" iyy="0.001" izz="0.001" ixy="inf" ixz="0" iyz="0"', "ixy 'inf' is not a finite number"),
    ('ixx="0.001" iyy="0.001" izz="0.001"', "ixy is missing"),
])
def test_a_bad_inertia_is_refused(tmp_path, inertia, said):
    text = _snake(tmp_path / "i.urdf", base_geometry='<box size="0.3 0.1 0.05"/>').read_text()
    first = 'ixx="0.001" iyy="0.001" izz="0.001" ixy="0" ixz="0" iyz="0"'
    at = text.index(first, text.index('<link name="l3"'))
    (tmp_path / "i.urdf").write_text(text[:at] + inertia + text[at + len(first):])
    problems = _problems(tmp_path / "i.urdf")
    assert len(problems) == 1 and "'l3'" in problems[0] and said in problems[0], problems


def test_massless_frames_welded_to_a_body_are_fine_and_massless_moving_links_are_not(tmp_path):
    frames = ('<link name="imu_link"><inertial><mass value="0"/><inertia ixx="0" iyy="0" izz="0" ixy="0" ixz="0" iyz="0"/>'
              '</inertial></link><joint name="imu" type="fixed"><parent link="base"/><child link="imu_link"/></joint>'
              '<link name="tip"><inertial><mass value="0"/><inertia ixx="0" iyy="0" izz="0" ixy="0" ixz="0" iyz="0"/></inertial>'
              '</link><joint name="tip_joint" type="fixed"><parent link="l11"/><child link="tip"/></joint>')
    ok = _snake(tmp_path / "ok.urdf", base_geometry='<box size="0.3 0.1 0.05"/>', extra=frames)
    assert _problems(ok) == []
    # a massless root is welded to a massive body too (URDFs of real robots start at a "base" frame)
    x = tmp_path / "x.urdf"
    write_urdf(x, facing_x=True)
    x.write_text(x.read_text().replace('<mass value="0.001"/><inertia ixx="1e-8" iyy="1e-8" izz="1e-8"',
                                       '<mass value="0"/><inertia ixx="0" iyy="0" izz="0"'))
    assert _problems(x, JOINTS) == []
    # a massless link on a revolute joint, with only another massless link welded to it, moves on its own
    hollow = ('<link name="arm"><inertial><mass value="0"/><inertia ixx="0.001" iyy="0.001" izz="0.001" ixy="0" ixz="0" iyz="0"/>'
              '</inertial></link><joint name="arm_joint" type="revolute"><parent link="l11"/><child link="arm"/>'
              '<axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>'
              '<link name="hand"><inertial><mass value="0"/><inertia ixx="0" iyy="0" izz="0" ixy="0" ixz="0" iyz="0"/></inertial>'
              '</link><joint name="wrist" type="fixed"><parent link="arm"/><child link="hand"/></joint>')
    problems = _problems(_snake(tmp_path / "h.urdf", base_geometry='<box size="0.3 0.1 0.05"/>', extra=hollow))
    assert len(problems) == 1 and "'arm' (revolute joint 'arm_joint'; mass 0)" in problems[0] and "'hand'" in problems[0]


def test_the_probes_urdfs_and_the_presets(tmp_path):
    """The probe's snakes (every moving link of mass 0, or NaN) are refused in one line each, the
    presets' URDFs (tiny masses on fixed dummy links, as in a1) and the built-in robot pass."""
    for name, mass, said in (("snake_zeromass", "0", "'l0' (revolute joint 'j0'; mass 0)"),
                             ("snake_nan", "nan", "link 'l0': mass 'nan' is not a finite number")):
        urdf = _snake(tmp_path / f"{name}.urdf", base_geometry='<box size="0.3 0.1 0.05"/>', mass=mass)
        problems = _problems(urdf)
        assert len(problems) == 1 and problems[0].startswith(f"{name}.urdf: ") and said in problems[0] and "8 more" in problems[0]
    assert DartConfig().scenario_checks() == []  # the built-in robot
    pytest.importorskip("pybullet_data")
    for urdf in ("a1/a1.urdf", "laikago/laikago_toes_zup.urdf", "mini_cheetah/mini_cheetah.urdf", "quadruped/minitaur.urdf"):
        assert read_urdf(resolve_urdf(f"python://pybullet_data/{urdf}")).inertia_problems() == [], urdf


def test_validate_refuses_a_zero_mass_urdf(tmp_path, capsys):
    from egoframe.cli import main

    urdf = _snake(tmp_path / "zm.urdf", base_geometry='<box size="0.3 0.1 0.05"/>', mass="0")
    scenario = tmp_path / "zm.yaml"
    scenario.write_text(f"extends: {REPO / 'scenarios' / 'smoke.yaml'}\nname: zm\nsimulator:\n  plugin: dart\n"
                        f"  urdf: {urdf}\n  joint_map: [{', '.join(SNAKE_JOINTS)}]\n")
    assert main(["validate", str(scenario)]) == 2
    err = capsys.readouterr().err
    assert "simulator.urdf: zm.urdf: " in err and "'l0' (revolute joint 'j0'; mass 0)" in err


# ------------------------------------------------------------------ 3. knobs
class SetsKnob(Randomizer):
    """A world randomizer that writes ``value`` to ``knob`` (module level: the contract pickles it)."""

    moment = "episode"

    def __init__(self, knob="friction", value=0.7, name="sets_knob", every=1):
        self.knob, self.value, self.name, self.every = knob, value, name, every

    def sample(self, rng):
        return {"u": float(rng.uniform(0.5, 1.0))}

    def apply(self, knobs, values):
        bad = int(values["u"] * 1000) % self.every == 0
        setattr(knobs, self.knob, self.value if bad else values["u"])


BROKEN = [("friction", math.nan, "knobs.friction = nan: must be finite and > 0"),
          ("friction", -1.0, "knobs.friction = -1.0: must be finite and > 0"),
          ("friction", 0.0, "knobs.friction = 0.0"),
          ("torque_scale", -1.0, "knobs.torque_scale = -1.0: must be finite and >= 0"),
          ("torque_scale", np.r_[np.ones(11), np.nan], "knobs.torque_scale = 12 values, nan at [11]"),
          ("torque_limit", -2.0, "knobs.torque_limit = -2.0"),
          ("torque_limit", np.ones(8), "knobs.torque_limit has shape (8,): must be one number or one per joint, 12"),
          ("position_noise_std", math.nan, "knobs.position_noise_std = nan"),
          ("position_noise_std", -0.05, "knobs.position_noise_std = -0.05"),
          ("texture_crop", 0.0, "knobs.texture_crop = 0.0: must be finite and in (0, 1]"),
          ("texture_crop", 1.5, "knobs.texture_crop = 1.5"),
          ("texture_rotation", math.inf, "knobs.texture_rotation = inf: must be finite"),
          ("texture_translation", (0.0, math.nan), "knobs.texture_translation = [0.0, nan]"),
          ("texture_translation", (1.0,), "must be two numbers")]


@pytest.mark.parametrize(("knob", "value", "said"), BROKEN)
def test_a_randomizer_that_sets_a_bad_knob_stops_the_run_naming_itself_and_the_knob(knob, value, said):
    sim = FakeSimulator()
    schedule = RandomizationSchedule(sim, [SetsKnob(), SetsKnob(knob, value, name="badrand")])
    with pytest.raises(ConfigError, match="randomizer 'badrand' set ") as err:
        schedule.begin_episode(0)
    assert said in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize(("knob", "value"), [("friction", None), ("torque_scale", 0.0), ("torque_scale", np.zeros(12)),
                                             ("torque_limit", None), ("torque_limit", np.full(12, 1.5)),
                                             ("position_noise_std", 0.0), ("position_noise_std", None),
                                             ("texture_crop", 1.0), ("texture_rotation", -3.0), ("texture_translation", (3.0, -3.0))])
def test_knobs_in_range_pass(knob, value):
    knobs = WorldKnobs()
    setattr(knobs, knob, value)
    assert knob_problems(knobs, 12) == []
    assert knob_problems(WorldKnobs()) == []  # the defaults


def test_the_builtin_randomizers_keep_their_knobs_in_range():
    from egoframe.registry import Registry

    reg = Registry.from_entry_points(autoload=False)
    sim = FakeSimulator()
    schedule = RandomizationSchedule(sim, [reg.build("randomizer", c.name) for c in reg.components("randomizer")])
    for seed in range(5):
        schedule.begin_episode(seed)
        sim.reset(seed)
        for _ in range(3):
            sim.step(np.zeros(12))


def test_the_dart_simulator_checks_knobs_set_by_hand():
    pytest.importorskip("dartpy")
    from egoframe_dart.simulator import DartSimulator

    sim = DartSimulator(DartConfig(camera=NOCAM, settle_substeps=10))
    sim.reset(0)
    for knob, value in (("torque_scale", -1.0), ("position_noise_std", math.nan), ("torque_limit", np.ones(5))):
        sim.knobs.reset()
        setattr(sim.knobs, knob, value)
        with pytest.raises(ConfigError, match=rf"^dart: knobs\.{knob}"):
            sim.step(np.zeros(12))
    sim.knobs.reset()
    sim.knobs.friction = math.nan
    with pytest.raises(ConfigError, match=r"^dart: knobs\.friction = nan"):
        sim.reset(1)
    sim.knobs.reset()
    sim.reset(1)
    sim.step(np.zeros(12))


def test_check_knobs_names_who():
    knobs = WorldKnobs(friction=-1.0, torque_scale=-1.0)
    with pytest.raises(ConfigError, match=r"^mysim: knobs\.friction = -1\.0.*\(and 1 more knobs\)") as err:
        check_knobs(knobs, 12, "mysim")
    assert len(err.value.problems) == 2


@pytest.mark.parametrize(("knob", "value"), [("friction", math.nan), ("friction", -1.0), ("torque_scale", -1.0)])
def test_the_randomizer_contract_catches_a_bad_knob(knob, value):
    with pytest.raises(AssertionError, match=rf"apply\(\) set a knob out of its range.*knobs\.{knob}"):
        check_randomizer(lambda: SetsKnob(knob, value))


def test_the_randomizer_contract_catches_a_bad_knob_on_some_draws_only():
    check_randomizer(SetsKnob)  # a sound one passes
    with pytest.raises(AssertionError, match=r"for the draw of seed \d+ .*knobs\.torque_scale = -1\.0"):
        check_randomizer(lambda: SetsKnob("torque_scale", -1.0, every=5))


def test_a_zero_moment_of_inertia_on_a_link_with_mass_is_accepted(tmp_path):
    """Such URDFs simulate (pybullet_data's laikago.urdf has all-zero inertias on massive links)."""
    text = _snake(tmp_path / "i.urdf", base_geometry='<box size="0.3 0.1 0.05"/>').read_text()
    first = 'ixx="0.001" iyy="0.001" izz="0.001" ixy="0" ixz="0" iyz="0"'
    at = text.index(first, text.index('<link name="l3"'))
    (tmp_path / "i.urdf").write_text(text[:at] + 'ixx="0.001" iyy="0" izz="0.001" ixy="0" ixz="0" iyz="0"' + text[at + len(first):])
    assert _problems(tmp_path / "i.urdf") == []
