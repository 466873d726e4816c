"""Pipeline stages are registered components (egoframe/stage_def.py): egoframe's own come through
the same ``egoframe_stages`` hook and entry point as an outside plugin's, which runs in a scenario
like any built-in stage; duplicate names, unknown inputs and cycles are refused by name."""

from __future__ import annotations

import ast
import importlib
import json
import sys
import types
from importlib import metadata as md
from pathlib import Path

import pytest

import egoframe
from egoframe import code_identity
from egoframe.errors import ConfigError
from egoframe.pipeline import Pipeline, run_stage, stage_table
from egoframe.registry import Registry
from egoframe.scenario import apply_overrides, build_scenario
from egoframe.stage_def import StageDef
from tests import fake_components
from tests import pipeline_fake_stages as fake
from tests.conftest import cli_env, run_cli
from tests.plugin_dists import make_distribution

BUILTIN = ("gait", "collect", "train", "evaluate", "control", "odometry", "adapt", "report")

#: an outside stage, as a third party writes it: it reads the collect stage's artifact and its own settings
ROWS_STAGE = '''
    import json

    import attrs

    from egoframe.config import field


    @attrs.frozen
    class RowsConfig:
        factor: int = field(3, "what the rows are multiplied by", ge=1)
        label: str = field("rows", "what the rows are called")


    def run(ctx):
        from tests import pipeline_fake_stages as fake

        fake.CALLS.append("rows")
        upstream = json.loads((ctx.inputs["collect"] / "out.json").read_text())
        doc = {"upstream": upstream["stage"], "episodes": ctx.scenario.stages.collect.episodes, "factor": ctx.config.factor,
               "label": ctx.config.label, "seed": ctx.seed, "inputs": sorted(ctx.inputs)}
        (ctx.out / "rows.json").write_text(json.dumps(doc))
        return doc


    def digest(ctx, timings):
        (ctx.run_dir / "digest.txt").write_text(" ".join(sorted(ctx.inputs)) + "|" + " ".join(sorted(timings)))
'''

ROWS_PLUGIN = '''
    import egoframe
    from egoframe.stage_def import StageDef


    @egoframe.hookimpl
    def egoframe_stages():
        return [
            StageDef("rows", "{pkg}.stage:run", inputs=("collect",), reads=("stages.collect", "stages.rows"), doc="count the rows",
                     config="{pkg}.stage:RowsConfig"),
            # a final stage of its own: after the report, in the run folder, with every stage's timings
            StageDef("digest", "{pkg}.stage:digest", inputs=("*",), reads=("*",), doc="digest of the run", final=True),
        ]
'''


def make_entry_point(root: Path, pkg: str, files: dict[str, str], version: str = "0.2.0") -> md.EntryPoint:
    """The ``egoframe`` entry point of a distribution written by :func:`tests.plugin_dists.make_distribution`."""
    make_distribution(root, pkg, files, version)
    (ep,) = [e for d in md.distributions(path=[str(root)]) for e in d.entry_points if e.group == "egoframe"]
    return ep


@pytest.fixture
def rows_plugin(tmp_path, monkeypatch):
    """The outside ``rows`` stage's distribution, importable (and discoverable) in this process."""
    pkg = f"egoframe_rows_{tmp_path.name.replace('-', '_')}"
    site = tmp_path / "site"
    ep = make_entry_point(site, pkg, {"plugin.py": ROWS_PLUGIN, "stage.py": ROWS_STAGE})
    monkeypatch.syspath_prepend(str(site))
    importlib.invalidate_caches()
    yield types.SimpleNamespace(ep=ep, pkg=pkg, site=site)
    for mod in [m for m in sys.modules if m == pkg or m.startswith(pkg + ".")]:
        del sys.modules[mod]
    code_identity.clear_caches()


def _registry(*modules) -> Registry:
    reg = fake_components.registry()
    for i, mod in enumerate(modules):
        reg.register_module(mod, getattr(mod, "__name__", f"m{i}"), "outside", "1.0")
    return reg


def _scenario(reg, *overrides):
    return build_scenario(apply_overrides(fake_components.SCENARIO, list(overrides), {}), registry=reg)


def _run(tmp_path, reg, *overrides, run_id="r1", **kw):
    return Pipeline(_scenario(reg, *overrides), runs_root=tmp_path / "runs", run_id=run_id, registry=reg, **kw).run()


def _stages_module(name: str, stages) -> types.ModuleType:
    mod = types.ModuleType(name)

    @egoframe.hookimpl
    def egoframe_stages():
        return list(stages)

    mod.egoframe_stages = egoframe_stages
    return mod


# ------------------------------------------------------------------ the built-ins: one hook, one entry point
def test_the_builtin_stages_come_through_the_hook_and_an_entry_point():
    (ep,) = [e for e in md.entry_points(group="egoframe") if e.name == "stages"]
    assert ep.value == "egoframe.stages.plugin" and ep.dist.name == "egoframe"
    reg = Registry.from_entry_points(autoload=False)
    table = stage_table(reg)
    assert tuple(s.name for s in table) == BUILTIN
    assert {(s.plugin, s.distribution) for s in table} == {("stages", "egoframe")}
    report = table[-1]
    assert report.final and report.reads == ("*",) and report.inputs == BUILTIN[:-1]  # "*": every other stage
    assert [s.name for s in table if s.replicate != "no"] == ["collect", "train", "evaluate", "control"]
    from egoframe.stages import plugin

    assert [s.name for s in plugin.egoframe_stages()] == list(BUILTIN)  # the hook is all there is


def test_the_adapt_stage_is_switched_by_its_enabled_predicate(tmp_path, fake_stages):
    reg = _registry()
    _run(tmp_path, reg)
    assert "adapt" not in fake.CALLS and "odometry" not in fake.CALLS
    import attrs

    scn = _scenario(reg)
    on = attrs.evolve(scn, stages=attrs.evolve(scn.stages, adapt=attrs.evolve(scn.stages.adapt, enabled=True)))
    for name in ("odometry", "adapt"):  # the odometry stage runs with the adapt stage, which reads it
        stage = next(s for s in stage_table(reg) if s.name == name)
        assert stage.enabled == "egoframe.stages.plugin:adapt_enabled"
        assert not stage.is_enabled(scn) and stage.is_enabled(on)
    table = {s.name: s for s in stage_table(reg)}
    assert table["odometry"].inputs == ("collect",) and table["odometry"].reads == ()  # keyed by the dataset alone
    assert "odometry" in table["adapt"].inputs
    _run(tmp_path, reg, "stages.adapt.enabled=true", "stages.adapt.model=m", "stages.adapt.damage.size=2", run_id="on")
    assert fake.CALLS[-2:] == ["odometry", "adapt"]


# ------------------------------------------------------------------ an outside stage in a run
def test_an_outside_stage_runs_in_a_scenario_and_its_output_lands_in_the_run(tmp_path, fake_stages, rows_plugin):
    reg = fake_components.registry()
    reg.load_entry_point(rows_plugin.ep)  # a real distribution's entry point
    names = [s.name for s in stage_table(reg)]
    assert names == ["gait", "collect", "train", "evaluate", "control", "odometry", "adapt", "rows", "report", "digest"]
    run_dir = _run(tmp_path, reg)
    assert fake.CALLS == ["gait", "collect", "train", "evaluate", "control", "rows"]
    doc = json.loads((run_dir / "rows" / "rows.json").read_text())
    assert doc["upstream"] == "collect" and doc["inputs"] == ["collect"] and doc["factor"] == 3  # ctx.config: its defaults
    assert (run_dir / "rows").is_symlink() and (run_dir / "rows").resolve().parent.name == ".cache"
    ran = [n for n in names if n not in ("odometry", "adapt")]  # adapt (and its odometry) is off in this scenario
    stages = json.loads((run_dir / "stages.json").read_text())
    assert list(stages) == [*ran, "resources"] and stages["rows"]["cached"] is False
    assert json.loads((run_dir / "metrics.json").read_text())["timings_s.rows"] >= 0  # the report sees it
    # a final outside stage: after the report, every other stage as input, every timing
    ins, timings = (run_dir / "digest.txt").read_text().split("|")
    assert ins.split() == sorted(ran[:-2]) and "rows" in timings.split() and "report" in timings.split()

    fake.CALLS.clear()
    _run(tmp_path, reg, run_id="r2")
    assert fake.CALLS == []  # cached like any stage
    _run(tmp_path, reg, "stages.collect.episodes=7", run_id="r3")
    assert fake.CALLS == ["collect", "train", "evaluate", "control", "rows"]
    assert json.loads((tmp_path / "runs" / "fakes" / "r3" / "rows" / "rows.json").read_text())["episodes"] == 7
    fake.CALLS.clear()
    _run(tmp_path, reg, run_id="r4", force=["rows"])
    assert fake.CALLS == ["rows"]  # --force takes its name
    fake.CALLS.clear()
    _run(tmp_path, reg, "stages.control.episodes=9", run_id="r5")
    assert fake.CALLS == ["control"]  # it does not read stages.control


def test_editing_an_outside_stage_reruns_it_and_nothing_else(tmp_path, fake_stages, rows_plugin):
    reg = fake_components.registry()
    reg.load_entry_point(rows_plugin.ep)
    from egoframe.pipeline import is_core_stage
    from egoframe.stages.plugin import STAGES

    pipe = Pipeline(_scenario(reg), runs_root=tmp_path / "runs", run_id="k", registry=reg)
    ident = pipe.code_identities(pipe.stage("rows"))["stage:rows"]
    assert ident["distribution"] == rows_plugin.pkg and ident["version"] == "0.2.0" and ident["source"]
    assert all(is_core_stage(s) for s in STAGES)  # the core's stages: identified by egoframe's version alone
    _run(tmp_path, reg)
    stage_py = rows_plugin.site / rows_plugin.pkg / "stage.py"
    stage_py.write_text(stage_py.read_text() + "\n# a change\n")
    fake.CALLS.clear()
    _run(tmp_path, reg, run_id="r2")
    assert fake.CALLS == ["rows"]


def test_a_probed_outside_plugin_lists_its_stages_without_being_imported(rows_plugin):
    reg = Registry.from_entry_points(timeout=30)
    rows = next(s for s in reg.stages() if s.name == "rows")
    assert rows.deferred and rows.distribution == rows_plugin.pkg and rows.version == "0.2.0"
    assert rows.inputs == ("collect",) and rows.config == f"{rows_plugin.pkg}.stage:RowsConfig"
    assert f"{rows_plugin.pkg}.plugin" not in sys.modules
    assert [s.name for s in stage_table(reg)][-3:] == ["rows", "report", "digest"]
    assert not reg.stage("rows").deferred and f"{rows_plugin.pkg}.plugin" in sys.modules  # looked up: imported now


def test_egoframe_plugins_lists_the_stages_in_run_order(rows_plugin):
    res = run_cli("plugins", "--kind", "stage", env=cli_env(rows_plugin.site))
    assert res.returncode == 0, res.stderr
    rows = [line.split()[:3] for line in res.stdout.splitlines()[1:]]
    assert [r[1] for r in rows] == [*BUILTIN[:-1], "rows", "report", "digest"]
    assert ["stage", "rows", rows_plugin.pkg] in rows and ["stage", "gait", "stages"] in rows


def test_run_stage_runs_one_stage_into_a_folder(tmp_path, rows_plugin):
    reg = fake_components.registry()
    reg.load_entry_point(rows_plugin.ep)
    collect = tmp_path / "collect"
    collect.mkdir()
    (collect / "out.json").write_text(json.dumps({"stage": "collect"}))
    scn = _scenario(reg, "stages.collect.episodes=5")
    doc = run_stage(scn, "rows", tmp_path / "out", inputs={"collect": collect}, registry=reg)
    assert doc["episodes"] == 5 and json.loads((tmp_path / "out" / "rows.json").read_text()) == doc
    from egoframe.seeding import stage_seed

    assert doc["seed"] == stage_seed(scn.seed, "rows", space=scn.study.seed_space)  # the pipeline's stage seed
    assert run_stage(scn, "rows", tmp_path / "o2", inputs={"collect": collect}, registry=reg, seed=5)["seed"] == 5
    with pytest.raises(ConfigError, match=r"stage 'rows' .* takes no input 'train' \(its inputs: collect\)"):
        run_stage(scn, "rows", tmp_path / "o3", inputs={"train": collect}, registry=reg)
    with pytest.raises(ConfigError, match="unknown stage; stages: gait, collect.*did you mean 'rows'"):
        run_stage(scn, "rowz", tmp_path / "o4", registry=reg)


def test_report_only_remakes_the_final_stages_from_the_run_folder(tmp_path, fake_stages, rows_plugin):
    reg = fake_components.registry()
    reg.load_entry_point(rows_plugin.ep)
    run_dir = _run(tmp_path, reg)
    before = (run_dir / "metrics.json").read_bytes()
    for name in ("metrics.json", "report.md", "digest.txt"):
        (run_dir / name).unlink()
    fake.CALLS.clear()
    pipe = Pipeline(_scenario(reg), runs_root=tmp_path / "runs", run_id="r1", registry=reg)
    assert pipe.report_only() == run_dir
    assert fake.CALLS == [] and (run_dir / "metrics.json").read_bytes() == before
    assert (run_dir / "report.md").is_file() and "rows" in (run_dir / "digest.txt").read_text()


# ------------------------------------------------------------------ an outside stage's settings: stages.<name>
def _scenario_file(tmp_path, stages: dict) -> Path:
    import yaml

    path = tmp_path / "rows.yaml"
    path.write_text(yaml.safe_dump({**fake_components.SCENARIO, "stages": stages}, sort_keys=False))
    return path


def _line_of(path: Path, text: str) -> int:
    return next(i for i, line in enumerate(path.read_text().splitlines(), 1) if text in line)


def test_an_outside_stages_settings_reach_it_and_only_its_key_changes(tmp_path, fake_stages, rows_plugin):
    from egoframe.scenario import load_scenario, scenario_to_data

    reg = fake_components.registry()
    reg.load_entry_point(rows_plugin.ep)
    plain = _scenario(reg)
    assert plain.stage_settings == {} and "rows" not in scenario_to_data(plain)["stages"]  # absent: resolved as before
    scn = load_scenario(_scenario_file(tmp_path, {"rows": {"factor": 5}, "collect": {"episodes": 7}}), registry=reg)
    assert scn.stage_settings["rows"].factor == 5 and scn.stages.collect.episodes == 7
    assert scenario_to_data(scn)["stages"]["rows"] == {"factor": 5, "label": "rows"}  # every default filled in

    run_dir = _run(tmp_path, reg, "stages.rows.factor=5")
    doc = json.loads((run_dir / "rows" / "rows.json").read_text())
    assert doc["factor"] == 5 and doc["label"] == "rows"
    import yaml

    assert yaml.safe_load((run_dir / "scenario.yaml").read_text())["stages"]["rows"]["factor"] == 5
    fake.CALLS.clear()
    run_dir = _run(tmp_path, reg, "stages.rows.factor=6", "stages.rows.label=lines", run_id="r2")
    assert fake.CALLS == ["rows"]  # only the stage whose settings changed reruns
    doc = json.loads((run_dir / "rows" / "rows.json").read_text())
    assert doc["factor"] == 6 and doc["label"] == "lines"
    fake.CALLS.clear()
    _run(tmp_path, reg, "stages.rows.factor=5", run_id="r3")
    assert fake.CALLS == []  # the first settings' artifact is still in the cache
    collect = tmp_path / "collect"
    collect.mkdir()
    (collect / "out.json").write_text(json.dumps({"stage": "collect"}))
    assert run_stage(_scenario(reg, "stages.rows.factor=9"), "rows", tmp_path / "one", inputs={"collect": collect},
                     registry=reg)["factor"] == 9  # run_stage hands them over too


def test_wrong_settings_of_an_outside_stage_name_the_file_line_and_key(tmp_path, rows_plugin):
    from egoframe.scenario import load_scenario

    reg = fake_components.registry()
    reg.load_entry_point(rows_plugin.ep)
    path = _scenario_file(tmp_path, {"rows": {"factr": 2, "label": ["a"]}})
    with pytest.raises(ConfigError) as err:
        load_scenario(path, registry=reg)
    text = str(err.value)
    assert f"{path}:{_line_of(path, 'factr')}: stages.rows.factr: unknown key 'factr'; valid keys: factor, label; did you mean 'factor'?" in text
    assert f"{path}:{_line_of(path, 'label')}: stages.rows.label: expected a string, got a list" in text
    path = _scenario_file(tmp_path, {"rows": {"factor": 0}})
    with pytest.raises(ConfigError) as err:
        load_scenario(path, registry=reg)
    assert f"{path}:{_line_of(path, 'factor')}: stages.rows.factor: must be >= 1, got 0" in str(err.value)
    with pytest.raises(ConfigError, match=r"--set: stages.rows.factor: .*int"):
        load_scenario(_scenario_file(tmp_path, {}), ["stages.rows.factor=many"], registry=reg)
    # a stages.<name> that names no stage lists every valid name, the outside stages' too
    path = _scenario_file(tmp_path, {"rowz": {"factor": 2}})
    with pytest.raises(ConfigError) as err:
        load_scenario(path, registry=reg)
    assert (f"{path}:{_line_of(path, 'rowz')}: stages.rowz: unknown key 'rowz'; valid keys: adapt, collect, control, evaluate, gait, "
            "report, rows, train; did you mean 'rows'?") in str(err.value)


def test_settings_for_a_stage_that_cannot_take_them_are_refused(tmp_path):
    import attrs

    from egoframe.config import field

    @attrs.frozen
    class Knobs:
        n: int = field(1, "a knob", ge=0)

    reg = _registry(_stages_module("tests.knob_stages", [
        StageDef("plain", "m:run", inputs=("collect",)),  # no config class
        StageDef("silent", "m:run", reads=("seed",), config=Knobs),  # settings, but not declared in its reads
        StageDef("part", "m:run", reads=("stages.part.n",), config=Knobs),  # a part of them declared: fine
    ]))
    with pytest.raises(ConfigError) as err:
        _scenario(reg, "stages.plain.x=1", "stages.silent.n=2", "stages.part.n=3")
    text = str(err.value)
    assert "stages.plain: stage 'plain' (plugin 'tests.knob_stages', outside 1.0) takes no settings" in text
    assert "stages.silent: stage 'silent' (plugin 'tests.knob_stages', outside 1.0) does not declare 'stages.silent' in its reads" in text
    assert "stages.part" not in text
    assert _scenario(reg, "stages.part.n=3").stage_settings == {"part": Knobs(3)}


def test_an_outside_stage_reads_its_settings_through_its_declared_reads(tmp_path):
    import attrs

    from egoframe.config import field
    from egoframe.pipeline import stage_config
    from egoframe.pipeline_context import ScenarioView, UndeclaredReadError

    @attrs.frozen
    class Knobs:
        n: int = field(1, "a knob", ge=0)
        m: int = field(2, "another knob", ge=0)

    part = StageDef("part", "m:run", reads=("stages.part.n",), config=Knobs)
    reg = _registry(_stages_module("tests.view_stages", [part]))
    scn = _scenario(reg, "stages.part.n=3")
    cfg = stage_config(part, ScenarioView.of(scn, "part", part.reads))
    assert cfg.n == 3
    with pytest.raises(UndeclaredReadError, match="stages.part.m"):
        cfg.m  # noqa: B018 - not declared: not in the key
    other = StageDef("part", "m:run", reads=("seed",), config=Knobs)  # a definition that changed after validation
    with pytest.raises(UndeclaredReadError, match="does not declare in reads; add 'stages.part'"):
        stage_config(other, ScenarioView.of(scn, "part", other.reads))
    assert stage_config(other, ScenarioView.of(_scenario(reg), "part", other.reads)) == Knobs()  # none given: the defaults


def test_egoframe_validate_checks_an_installed_stages_settings(rows_plugin):
    env = cli_env(rows_plugin.site)
    ok = run_cli("validate", "scenarios/smoke.yaml", "--set", "stages.rows.factor=4", env=env, cwd=Path(egoframe.__file__).parent.parent)
    assert ok.returncode == 0, ok.stderr
    bad = run_cli("validate", "scenarios/smoke.yaml", "--set", "stages.rows.factor=0", env=env, cwd=Path(egoframe.__file__).parent.parent)
    assert bad.returncode == 2 and "--set: stages.rows.factor: must be >= 1, got 0" in bad.stderr and "Traceback" not in bad.stderr


# ------------------------------------------------------------------ refusals, by name
def test_two_plugins_claiming_one_stage_name_stop_the_pipeline_naming_both(tmp_path):
    mod = _stages_module("tests.dup_stages", [StageDef("gait", "tests.dup_stages:run", doc="another gait")])
    reg = _registry(mod)
    assert [s.name for s in reg.stages()] == list(BUILTIN[1:])  # the name is in conflict, the rest stand
    assert [s.plugin for s in reg.stage_conflicts()["gait"]] == ["stages", "tests.dup_stages"]
    with pytest.raises(ConfigError, match=r"stage 'gait' is registered more than once: stage 'gait' \(plugin 'stages', egoframe .*\) "
                                          r"and stage 'gait' \(plugin 'tests.dup_stages', outside 1.0\)"):
        Pipeline(_scenario(reg), runs_root=tmp_path, run_id="x", registry=reg)
    with pytest.raises(egoframe.errors.PluginError, match="more than one plugin"):
        reg.stage("gait")


def test_a_stage_with_an_unknown_input_is_refused_with_the_closest_name(tmp_path):
    reg = _registry(_stages_module("tests.typo_stages", [StageDef("extra", "tests.typo_stages:run", inputs=("trian",))]))
    with pytest.raises(ConfigError, match=r"stage 'extra' \(plugin 'tests.typo_stages', outside 1.0\) takes input 'trian', which no "
                                          r"installed plugin registers as a stage .*did you mean 'train'\?"):
        Pipeline(_scenario(reg), runs_root=tmp_path, run_id="x", registry=reg)


def test_a_cycle_of_inputs_is_refused_naming_its_stages(tmp_path):
    reg = _registry(_stages_module("tests.cycle_stages", [
        StageDef("a", "m:run", inputs=("train", "b")), StageDef("b", "m:run", inputs=("a",)), StageDef("c", "m:run", inputs=("b",)),
    ]))
    with pytest.raises(ConfigError, match=r"the inputs of stages a → b → a form a cycle .*stage 'a' \(plugin 'tests.cycle_stages'"):
        stage_table(reg)


def test_a_stage_may_not_read_the_final_stage_nor_an_unknown_section(tmp_path):
    reg = _registry(_stages_module("tests.late_stages", [StageDef("late", "m:run", inputs=("report",))]))
    with pytest.raises(ConfigError, match="takes input 'report', a final stage"):
        stage_table(reg)
    reg = _registry(_stages_module("tests.reads_stages", [StageDef("r", "m:run", reads=("stage.collect",))]))
    with pytest.raises(ConfigError, match=r"stage 'r' .*reads 'stage.collect': not a scenario section"):
        stage_table(reg)
    reg = _registry(_stages_module("tests.dotted_stages", [StageDef("d", "m:run", reads=("simulator.camera",))]))
    with pytest.raises(ConfigError, match="a component section is read whole"):
        stage_table(reg)


@pytest.mark.parametrize("bad, problem", [
    ({"name": "two words"}, "must be an identifier"),
    ({"name": "replicates"}, "is reserved"),
    ({"inputs": ("*",)}, "is for a final stage"),
    ({"replicate": "sometimes"}, "replicate must be one of no, yes, unshared"),
    ({"run": 3}, "run must be a 'module:function' text or a function"),
    ({"inputs": ("x", 2)}, "inputs must be a list of names"),
])
def test_a_malformed_definition_breaks_only_its_plugin(bad, problem):
    fields = {"name": "ok", "run": "m:run", **bad}
    reg = _registry(_stages_module("tests.bad_stages", [StageDef(**fields)]))
    (status,) = [p for p in reg.plugins if p.plugin == "tests.bad_stages"]
    assert status.status == "broken" and problem in status.error and "stage" in status.error
    assert [s.name for s in stage_table(reg)] == list(BUILTIN)  # the others keep working


def test_a_mapping_and_a_callable_are_definitions_too(tmp_path, fake_stages):
    seen = []

    def extra(ctx):
        seen.append(sorted(ctx.inputs))
        (ctx.out / "x.txt").write_text("x")

    off = types.SimpleNamespace(calls=0)

    def never(scenario):
        off.calls += 1
        return False

    reg = _registry(_stages_module("tests.map_stages", [
        {"name": "extra", "run": extra, "inputs": ["gait", "train"], "reads": ["seed"], "replicate": "yes"},
        StageDef("off", extra, enabled=never),
    ]))
    run_dir = _run(tmp_path, reg, "study.replicates=2")
    assert seen == [["gait", "train"], ["gait", "train"]]  # replicate 0 and replicate 1
    assert (run_dir / "extra" / "x.txt").is_file() and (run_dir / "replicates" / "r1" / "extra" / "x.txt").is_file()
    assert off.calls == 1 and not (run_dir / "off").exists()
    reg = _registry(_stages_module("tests.map2", [{"name": "y", "run": "m:run", "colour": "red"}]))
    (status,) = [p for p in reg.plugins if p.plugin == "tests.map2"]
    assert status.status == "broken" and "stage 'y': unknown fields colour" in status.error


# ------------------------------------------------------------------ stage modules: no imports of one another
STAGES_DIR = Path(egoframe.__file__).parent / "stages"
#: imports of another stage's modules that remain: none (shared code lives in neutral modules:
#: egoframe/stage_artifacts.py, collection.py, control_setup.py, control_tables.py)
KNOWN: set[tuple[str, str]] = set()


def _module_name(path: Path) -> str:
    parts = path.relative_to(STAGES_DIR.parent.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imported(node: ast.AST, module: str, is_package: bool) -> list[str]:
    """The absolute names of the modules an import statement imports (``from . import x``: ``pkg.x``)."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    if not isinstance(node, ast.ImportFrom):
        return []
    if node.level == 0:
        base = node.module or ""
    else:
        package = module if is_package else module.rpartition(".")[0]
        for _ in range(node.level - 1):
            package = package.rpartition(".")[0]
        base = f"{package}.{node.module}" if node.module else package
    return [base] + [f"{base}.{a.name}" for a in node.names]


def test_no_stage_module_imports_another_stage_modules_readers():
    from egoframe.stages.plugin import STAGES

    homes = {s.module: s.name for s in STAGES}  # the adapt stage's package holds the odometry stage's module too

    def owner(module: str) -> str | None:
        hits = [m for m in homes if module == m or module.startswith(m + ".")]
        return homes[max(hits, key=len)] if hits else None

    assert {m.rsplit(".", 1)[-1] for m in homes} == set(BUILTIN)
    found = set()
    for path in sorted(STAGES_DIR.rglob("*.py")):
        module = _module_name(path)
        mine = owner(module)
        if mine is None:  # plugin.py, configs.py, __init__.py: no stage's
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            for name in _imported(node, module, path.name == "__init__.py"):
                theirs = owner(name)
                if theirs is not None and theirs != mine:
                    found.add((mine, theirs))
    assert found == KNOWN, (f"a stage module imports another stage's module: {sorted(found - KNOWN)}; readers of stage outputs "
                            "belong in egoframe/stage_artifacts.py, shared code in a neutral module")
    assert owner("egoframe.stages.adapt.regait") == "adapt" and owner("egoframe.stages.adapt.odometry") == "odometry"
    from egoframe import stage_artifacts
    from egoframe.stages import gait, train

    assert gait.load_gait is stage_artifacts.load_gait and train.load_split is stage_artifacts.load_split  # still importable there
