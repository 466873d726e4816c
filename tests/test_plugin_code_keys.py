"""Stage keys cover the plugins' code: a pip-installed plugin whose code or version changes
reruns exactly the stages that use it (egoframe/pipeline.py, "Plugin code"; egoframe/code_identity.py)."""

from __future__ import annotations

import importlib
import importlib.metadata as md
import sys
import textwrap
from pathlib import Path

import pytest

from egoframe import code_identity
from egoframe.pipeline import Pipeline
from egoframe.scenario import build_scenario
from tests import fake_components
from tests import pipeline_fake_stages as fake
from tests.conftest import pip_install_target

PLUGIN = "egoframe_tinytask"


def _write_distribution(root: Path, version: str, weight: float) -> Path:
    """A one-task plugin distribution (source folder) with the given version and reward weight."""
    pkg = root / PLUGIN
    pkg.mkdir(parents=True)
    (root / "pyproject.toml").write_text(textwrap.dedent(f"""\
        [build-system]
        requires = ["setuptools>=68"]
        build-backend = "setuptools.build_meta"

        [project]
        name = "egoframe-tinytask"
        version = "{version}"
        dependencies = ["egoframe"]

        [project.entry-points.egoframe]
        tinytask = "{PLUGIN}.plugin"

        [tool.setuptools]
        packages = ["{PLUGIN}"]
        """))
    (pkg / "__init__.py").write_text("")
    (pkg / "plugin.py").write_text(textwrap.dedent(f"""\
        import egoframe

        @egoframe.hookimpl
        def egoframe_register(registrar):
            registrar.add("task", "tiny", "{PLUGIN}.components:TinyTask", config="{PLUGIN}.components:TinyConfig")
        """))
    (pkg / "components.py").write_text(textwrap.dedent(f"""\
        import attrs
        import numpy as np

        from egoframe.config import field
        from egoframe.interfaces import Task

        WEIGHT = {weight!r}

        @attrs.frozen
        class TinyConfig:
            a: float = field(1.0, "score weight")

        class TinyTask(Task):
            reward_signs = {{"dy": 1.0}}
            score_signs = {{"y": 1.0}}

            def __init__(self, config):
                self.config = config

            def reward(self, motion, state):
                return WEIGHT * np.asarray(motion, float)[:, 1]

            def score(self, x, y, yaw):
                return float(self.config.a * y)
        """))
    return root


def _install(tmp_path: Path, name: str, version: str, weight: float) -> Path:
    src = _write_distribution(tmp_path / f"{name}-dist", version, weight)
    target = tmp_path / name
    pip_install_target(src, target)
    return target


@pytest.fixture
def plugin_path(monkeypatch):
    """Put a target folder first on sys.path (undone after the test)."""

    def use(target: Path) -> Path:
        monkeypatch.syspath_prepend(str(target))
        for mod in [m for m in sys.modules if m == PLUGIN or m.startswith(PLUGIN + ".")]:
            monkeypatch.delitem(sys.modules, mod)
        importlib.invalidate_caches()
        code_identity.clear_caches()
        return target

    return use


def _registry(target: Path):
    reg = fake_components.registry()
    (ep,) = [e for d in md.distributions(path=[str(target)]) for e in d.entry_points if e.group == "egoframe"]
    reg.load_entry_point(ep)
    return reg


def _scenario(reg):
    data = dict(fake_components.SCENARIO, tasks=[{"plugin": "tiny"}])
    return build_scenario(data, registry=reg)


def _run(tmp_path, reg, run_id):
    fake.CALLS.clear()
    Pipeline(_scenario(reg), runs_root=tmp_path / "runs", run_id=run_id, registry=reg).run()
    return list(fake.CALLS)


def test_editing_or_bumping_an_installed_plugin_reruns_exactly_the_stages_that_use_it(tmp_path, fake_stages, plugin_path):
    target = plugin_path(_install(tmp_path, "site1", "0.1.0", 1.0))
    reg = _registry(target)
    ident = reg.code_identity("task", "tiny")
    assert ident["distribution"] == "egoframe-tinytask" and ident["version"] == "0.1.0"
    assert ident["source"]  # installed from a local folder (direct_url.json): its source is hashed
    assert _run(tmp_path, reg, "r1") == ["gait", "collect", "train", "evaluate", "control"]
    assert _run(tmp_path, reg, "r2") == []  # nothing changed: everything from the cache

    # the author halves the reward in the installed code, same version: the gait stage climbs the task's
    # gait on that reward and control plans with it, so the gait reruns and everything downstream of it
    components = target / PLUGIN / "components.py"
    components.write_text(components.read_text().replace("WEIGHT = 1.0", "WEIGHT = 0.5"))
    edited = reg.code_identity("task", "tiny")["source"]
    assert edited != ident["source"]  # noticed in the same process
    assert _run(tmp_path, reg, "r3") == ["gait", "collect", "train", "evaluate", "control"]
    assert _run(tmp_path, reg, "r4") == []

    # a new release with that code: the version alone changes the keys of the stages that read the task
    target2 = plugin_path(_install(tmp_path, "site2", "0.2.0", 0.5))
    reg2 = _registry(target2)
    ident2 = reg2.code_identity("task", "tiny")
    assert ident2["version"] == "0.2.0" and ident2["source"] == edited  # the same code
    assert _run(tmp_path, reg2, "r5") == ["gait", "collect", "train", "evaluate", "control"]


def test_an_index_release_is_identified_by_its_version(tmp_path, fake_stages, plugin_path):
    target = plugin_path(_install(tmp_path, "site", "1.0.0", 1.0))
    (direct_url,) = target.glob("*.dist-info/direct_url.json")
    direct_url.unlink()  # as pip leaves a release installed from a package index
    reg = _registry(target)
    assert reg.code_identity("task", "tiny") == {"distribution": "egoframe-tinytask", "version": "1.0.0", "source": None}
    assert _run(tmp_path, reg, "r1") == ["gait", "collect", "train", "evaluate", "control"]
    components = target / PLUGIN / "components.py"
    components.write_text(components.read_text() + "\n# edited inside site-packages\n")
    assert _run(tmp_path, reg, "r2") == []  # documented: a release's code is its version


def test_builtin_plugins_are_hashed_the_core_is_not(tmp_path):
    from egoframe.registry import Registry

    reg = Registry.from_entry_points(autoload=False)
    cnn = reg.code_identity("self_model", "cnn")
    assert cnn["distribution"] == "egoframe" and cnn["source"]  # egoframe's version does not follow its plugins' code
    assert reg.code_identity("self_model", "ridge")["source"] != cnn["source"]  # each package its own hash
    # a component whose code lives in the core: identified by egoframe's version only
    core = code_identity.component_identity("egoframe", "0.1.0", "egoframe.control:OpenLoopController", None)
    assert core["source"] is None
    assert reg.code_identity("texture", "no_such_texture") is None


def test_a_probed_plugin_stays_deferred(example_path, monkeypatch):
    from egoframe.registry import Registry

    for mod in [m for m in sys.modules if m.startswith("egoframe_stripes")]:
        monkeypatch.delitem(sys.modules, mod)  # imported by an earlier test: it would not be probed

    reg = Registry.from_entry_points(timeout=10)
    assert any(c.deferred for c in reg.components("texture") if c.name == "stripes")
    before = set(sys.modules)
    ident = reg.code_identity("texture", "stripes")
    assert ident["distribution"] == "egoframe-stripes" and ident["version"] == "0.3.1" and ident["source"]
    assert "egoframe_stripes.components" not in set(sys.modules) - before  # nothing imported
    assert any(c.deferred for c in reg.components("texture") if c.name == "stripes")


def test_which_stages_carry_which_components(tmp_path, fake_stages):
    from egoframe.pipeline import components_read

    scn = build_scenario(dict(fake_components.SCENARIO), registry=fake_components.registry())
    pipe = Pipeline(scn, runs_root=tmp_path, run_id="x", registry=fake_components.registry())
    kinds = {s.name: sorted({k for k, _ in components_read(s, pipe.resolved)}) for s in pipe.stages}
    assert kinds["gait"] == ["gait", "randomizer", "simulator", "task"]  # a gait per task, on its reward
    assert kinds["train"] == ["randomizer", "self_model"]
    assert kinds["evaluate"] == ["self_model"]
    assert "task" in kinds["control"] and "task" not in kinds["collect"]
    assert "executor" in kinds["report"]  # "*": every section
