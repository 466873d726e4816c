"""A component whose factory or config class cannot be used is caught before anything runs.

A third-party distribution (made in tmp_path, found through its entry point as an installed
one is) registers textures with every kind of broken reference: a factory module that does not
exist, an attribute its module lacks, a class that is not a Texture, a config class that is not
an attrs class, a factory function that returns something else. ``egoframe plugins`` lists what
it can tell without importing more than the plugin module (``find_spec``; the attributes of the
modules already imported), ``validate`` / ``describe`` / ``Registry.build`` check the rest, each
with one line naming the component, its plugin and what to do; never a traceback.
"""

from __future__ import annotations

import importlib
import subprocess
import sys
from pathlib import Path

import attrs
import pytest

from egoframe.config import field, structure
from egoframe.errors import ConfigError, PluginError
from egoframe.registry import Registry, component_problem
from egoframe.scenario import load_scenario
from tests.conftest import REPO, cli_env, run_cli
from tests.plugin_dists import make_distribution

PLUGIN_PY = '''
    import attrs

    import egoframe
    from egoframe.config import field
    from egoframe.interfaces import Texture, TextureImage


    @egoframe.hookimpl
    def egoframe_register(registrar):
        add = registrar.add
        add("texture", "missing_module", "{pkg}.nothere:Ghost")
        add("texture", "missing_attr", "{pkg}.plugin:Ghost")
        add("texture", "not_texture", "{pkg}.plugin:NotATexture", config="{pkg}.plugin:Cfg")
        add("texture", "cfg_not_attrs", "{pkg}.plugin:Good", config="{pkg}.plugin:NotAttrs")
        add("texture", "missing_config", "{pkg}.plugin:Good", config="{pkg}.nothere:Cfg")
        # in a module the plugin does not import: found by find_spec, checked in full by validate
        add("texture", "deep_missing_attr", "{pkg}.components:Missing", config="{pkg}.components:FineConfig")
        add("texture", "deep_not_texture", "{pkg}.components:NotATexture", config="{pkg}.components:FineConfig")
        add("texture", "deep_cfg_not_attrs", "{pkg}.components:Fine", config="{pkg}.components:NotAttrs")
        add("texture", "makes_wrong", "{pkg}.components:make_wrong", config="{pkg}.components:FineConfig")
        add("texture", "nodefault", "{pkg}.components:Fine", config="{pkg}.components:NoDefault")
        add("texture", "fine", "{pkg}.components:Fine", config="{pkg}.components:FineConfig")


    class NotATexture:
        def __init__(self, config):
            self.config = config


    class Good(Texture):
        def __init__(self, config=None):
            self.config = config

        def generate(self, seed):
            import numpy as np

            return TextureImage(np.zeros((16, 16), np.uint8), 0.01)


    @attrs.frozen
    class Cfg:
        x: int = field(1, "x", ge=0, le=10)


    class NotAttrs:
        def __init__(self, x=1):
            self.x = x
'''

COMPONENTS_PY = '''
    import attrs
    import numpy as np

    from egoframe.config import field
    from egoframe.interfaces import Texture, TextureImage


    @attrs.frozen
    class FineConfig:
        size: int = field(16, "texels", ge=4, le=64)


    @attrs.frozen
    class NoDefault:
        x: int = attrs.field()


    class NotAttrs:
        pass


    class Fine(Texture):
        def __init__(self, config):
            self.config = config

        def generate(self, seed):
            return TextureImage(np.zeros((16, 16), np.uint8), 0.01)


    class NotATexture:
        def __init__(self, config):
            self.config = config


    def make_wrong(config):
        return NotATexture(config)
'''

#: what ``egoframe plugins`` (the registration check) finds, by component
LISTED = {
    "missing_module": "cannot import its factory '{pkg}.nothere:Ghost' (ModuleNotFoundError: No module named '{pkg}.nothere')",
    "missing_attr": "cannot import its factory '{pkg}.plugin:Ghost' (AttributeError: module '{pkg}.plugin' has no attribute 'Ghost')",
    "not_texture": "its factory '{pkg}.plugin:NotATexture' is not a Texture: it neither subclasses egoframe.interfaces.Texture nor has generate()",
    "cfg_not_attrs": "its config '{pkg}.plugin:NotAttrs' is not an attrs class",
    "missing_config": "cannot import its config class '{pkg}.nothere:Cfg' (ModuleNotFoundError: No module named '{pkg}.nothere')",
}
#: what only the full check (validate, describe, build) finds: the module is not imported by the plugin
DEEP = {
    "deep_missing_attr": "cannot import its factory '{pkg}.components:Missing' (AttributeError: module '{pkg}.components' has no attribute 'Missing')",
    "deep_not_texture": "its factory '{pkg}.components:NotATexture' is not a Texture",
    "deep_cfg_not_attrs": "its config '{pkg}.components:NotAttrs' is not an attrs class",
}


@pytest.fixture
def ghosts(tmp_path, monkeypatch):
    """The distribution of broken textures, discoverable in this process (and by the CLI: ``ghosts.env``)."""
    pkg = f"egoframe_ghosts_{tmp_path.name.replace('-', '_')}"
    site = make_distribution(tmp_path / "site", pkg, {"plugin.py": PLUGIN_PY, "components.py": COMPONENTS_PY})
    monkeypatch.syspath_prepend(str(site))
    importlib.invalidate_caches()

    class Ghosts:
        pass

    g = Ghosts()
    g.pkg, g.site, g.env, g.tmp = pkg, site, cli_env(site), tmp_path
    yield g
    for mod in [m for m in sys.modules if m == pkg or m.startswith(pkg + ".")]:
        del sys.modules[mod]


def _scenario_file(tmp_path: Path, texture: str, extra: str = "") -> Path:
    path = tmp_path / f"use_{texture}.yaml"
    path.write_text(f"extends: {REPO / 'scenarios' / 'smoke.yaml'}\nname: use_{texture}\ntextures:\n  - {{plugin: {texture}{extra}}}\n")
    return path


@pytest.mark.parametrize("timeout", [None, 0], ids=["probed", "in-process"])
def test_the_registration_check_marks_what_it_can_tell_without_importing_more(ghosts, timeout):
    reg = Registry.from_entry_points(timeout=timeout)
    mine = {c.name: c for c in reg.components("texture") if c.plugin == ghosts.pkg}
    assert set(mine) == {*LISTED, *DEEP, "makes_wrong", "nodefault", "fine"}
    for name, problem in LISTED.items():
        assert problem.format(pkg=ghosts.pkg) in mine[name].problem, name
        with pytest.raises(PluginError) as err:
            reg.get("texture", name)
        text = str(err.value)
        assert "\n" not in text and f"texture '{name}' (plugin '{ghosts.pkg}', {ghosts.pkg} 0.3.0) is broken" in text
        assert f"fix plugin '{ghosts.pkg}'" in text and f"leave texture '{name}' out of the scenario" in text
    # a module the plugin does not import is only looked for (and found): nothing of it is run
    assert all(not mine[n].problem for n in (*DEEP, "makes_wrong", "nodefault", "fine"))
    if timeout is None:  # probed: the broken ones are refused without importing the plugin here
        assert f"{ghosts.pkg}.plugin" not in sys.modules
    assert f"{ghosts.pkg}.components" not in sys.modules
    # the rest of the plugin works, and the plugin itself is not broken
    assert reg.build("texture", "fine", {"size": 8}).generate(0).pixels.shape == (16, 16)
    assert [p.status for p in reg.plugins if p.plugin == ghosts.pkg] == ["ok"]


def test_the_full_check_imports_a_third_party_factory_and_config(ghosts):
    reg = Registry.from_entry_points()
    for name, problem in DEEP.items():
        assert reg.get("texture", name).problem == ""
        with pytest.raises(PluginError) as err:
            reg.verify("texture", name)
        assert problem.format(pkg=ghosts.pkg) in str(err.value) and "\n" not in str(err.value)
        # then it is known as broken: listed so, and refused by get
        assert problem.format(pkg=ghosts.pkg) in {c.name: c for c in reg.components("texture")}[name].problem
        with pytest.raises(PluginError, match="is broken"):
            reg.get("texture", name)
    assert reg.verify("texture", "fine").name == "fine"


def test_a_factory_that_does_not_produce_its_kind_is_refused_when_built(ghosts):
    reg = Registry.from_entry_points()
    with pytest.raises(PluginError) as err:
        reg.build("texture", "makes_wrong")
    text = str(err.value)
    assert f"texture 'makes_wrong' (plugin '{ghosts.pkg}'" in text
    assert f"its factory '{ghosts.pkg}.components:make_wrong' does not produce a Texture: it returned NotATexture, which lacks generate()" in text


@pytest.mark.parametrize("name", [*LISTED, *DEEP])
def test_a_scenario_that_uses_a_broken_component_fails_validation_with_one_line(ghosts, name):
    reg = Registry.from_entry_points()
    with pytest.raises(ConfigError) as err:
        load_scenario(_scenario_file(ghosts.tmp, name), registry=reg)
    (line,) = err.value.problems
    problem = {**LISTED, **DEEP}[name].format(pkg=ghosts.pkg)
    assert f"textures.0.plugin: texture '{name}' (plugin '{ghosts.pkg}', {ghosts.pkg} 0.3.0) is broken: " in line
    assert problem in line and "Register a structure hook" not in line


def test_a_required_config_field_is_reported_at_its_own_key(ghosts):
    reg = Registry.from_entry_points()
    with pytest.raises(ConfigError) as err:
        load_scenario(_scenario_file(ghosts.tmp, "nodefault"), registry=reg)
    (line,) = err.value.problems
    assert line.endswith("textures.0.x: required key is missing"), line
    scn = load_scenario(_scenario_file(ghosts.tmp, "nodefault", ", x: 3"), registry=reg)
    assert scn.textures[0].config.x == 3


@attrs.frozen
class Inner:
    x: int = attrs.field()


@attrs.frozen
class Outer:
    y: int = attrs.field()
    x: Inner = field(None, "a nested config")


def test_missing_key_paths_name_each_key_once():
    assert structure({}, Inner, ("textures", 0))[1] == [(("textures", 0, "x"), "required key is missing")]
    assert structure({}, Inner)[1] == [(("x",), "required key is missing")]
    # a nested config's own missing key: outer key, then inner key (each once)
    assert sorted(structure({"x": {}}, Outer, ("a",))[1]) == [(("a", "x", "x"), "required key is missing"),
                                                               (("a", "y"), "required key is missing")]


def test_the_cli_lists_validates_and_describes_broken_components_in_one_line(ghosts):
    res = run_cli("plugins", "--kind", "texture", env=ghosts.env)
    assert res.returncode == 0, res.stderr
    rows = {line.split()[1]: line for line in res.stdout.splitlines() if line.startswith("texture ")}
    for name, problem in LISTED.items():
        assert ("broken: " + problem.format(pkg=ghosts.pkg)) in rows[name], rows[name]
    for name in (*DEEP, "fine", "grass"):
        assert rows[name].rstrip().endswith(" ok"), rows[name]
    assert "broken components" in res.stdout

    scenario = _scenario_file(ghosts.tmp, "missing_module")
    res = run_cli("validate", str(scenario), env=ghosts.env)
    assert res.returncode == 2 and "Traceback" not in res.stderr and "ok" not in res.stdout
    assert f"textures.0.plugin: texture 'missing_module' (plugin '{ghosts.pkg}'" in res.stderr
    assert f"No module named '{ghosts.pkg}.nothere'" in res.stderr

    for name, problem in [("cfg_not_attrs", LISTED["cfg_not_attrs"]), ("deep_cfg_not_attrs", DEEP["deep_cfg_not_attrs"]),
                          ("missing_module", LISTED["missing_module"])]:
        res = run_cli("describe", "texture", name, env=ghosts.env)
        assert res.returncode == 2 and res.stdout == "", res.stdout
        (line,) = res.stderr.splitlines()
        assert line.startswith("egoframe: error: ") and problem.format(pkg=ghosts.pkg) in line
    res = run_cli("describe", "texture", "fine", env=ghosts.env)
    assert res.returncode == 0 and "size: int = 16" in res.stdout

    # run (and render) load the scenario as validate does: refused up front, not in a worker
    res = run_cli("run", str(scenario), "--out", str(ghosts.tmp / "runs"), env=ghosts.env)
    assert res.returncode == 2 and "Traceback" not in res.stderr and "is broken: cannot import its factory" in res.stderr
    assert not (ghosts.tmp / "runs" / "use_missing_module").exists()

    res = run_cli("plugins", env={**ghosts.env, "EGOFRAME_STRICT_PLUGINS": "1"})
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert "EGOFRAME_STRICT_PLUGINS" in res.stderr and "texture 'missing_attr'" in res.stderr


def test_the_builtins_pass_the_checks_and_validate_imports_neither_torch_nor_dartpy():
    reg = Registry.from_entry_points(autoload=False)
    assert [c.name for c in reg.components() if c.problem] == []
    code = (
        "import sys\n"
        "from egoframe.cli import main\n"
        "assert main(['validate', 'scenarios/forward_grass.yaml']) == 0\n"
        "heavy = sorted({m.split('.')[0] for m in sys.modules} & {'torch', 'dartpy'})\n"
        "assert not heavy, heavy\n"
    )
    res = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr


def test_the_shared_checks(ghosts):
    import egoframe.interfaces as ifaces

    class Abstract(ifaces.Texture):
        pass

    assert component_problem("texture", Abstract, None) == (
        f"its factory {Abstract!r} is an abstract Texture: it does not implement generate()")
    assert component_problem("texture", 42, None) == "its factory 42 is int, not a class or function"
    assert component_problem("texture", lambda c: None, None) == ""  # a function: checked when it is built
    assert "cannot import its factory 'no_such_module_xyz:X' (ModuleNotFoundError" in component_problem("texture", "no_such_module_xyz:X", None)
    # a module not imported yet is only looked for (found, not run) unless the check is deep
    ref = f"{ghosts.pkg}.components:Nothing"
    assert component_problem("texture", ref, None) == "" and f"{ghosts.pkg}.components" not in sys.modules
    assert f"module '{ghosts.pkg}.components' has no attribute 'Nothing'" in component_problem("texture", ref, None, deep_factory=True)
    assert "is not an attrs class" in component_problem("texture", None, f"{ghosts.pkg}.components:NotAttrs", deep_config=True)
