"""Shared fixtures: third-party plugin distributions really installed with pip."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).parent
REPO = HERE.parent


def pip_install_target(src: Path, target: Path) -> None:
    """``pip install`` a copy of ``src`` (so the build leaves nothing in the source tree)."""
    import shutil

    copy = target.with_name(target.name + "-src")
    shutil.copytree(src, copy)
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation", "--target", str(target), str(copy)],
        check=True,
        capture_output=True,
    )


@pytest.fixture(scope="session")
def plugin_site(tmp_path_factory) -> Path:
    """A folder where the example (and the broken) plugin distributions are pip-installed;
    also ``hang`` (its import never returns) and ``exit`` (its import calls ``os._exit(3)``)."""
    target = tmp_path_factory.mktemp("site")
    pip_install_target(HERE / "example_plugin", target / "good")
    pip_install_target(HERE / "broken_plugin", target / "broken")
    pip_install_target(HERE / "hang_plugin", target / "hang")
    pip_install_target(HERE / "exit_plugin", target / "exit")
    return target


def cli_env(*paths: Path, **extra: str) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([*(str(p) for p in paths), env.get("PYTHONPATH", "")]).strip(os.pathsep)
    env.update(extra)
    return env


def run_cli(*args: str, env: dict[str, str] | None = None, cwd: Path | None = None, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "egoframe.cli", *args],
        env=env or dict(os.environ),
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.fixture
def example_path(plugin_site, monkeypatch) -> Path:
    """Make the example plugin importable and discoverable in this process."""
    good = plugin_site / "good"
    monkeypatch.syspath_prepend(str(good))
    import importlib

    importlib.invalidate_caches()
    return good


@pytest.fixture
def fake_stages(monkeypatch):
    """Stand-in stage modules (tests/pipeline_fake_stages.py) in place of the real ones (all but
    the report): every pipeline's table of registered stages has their functions swapped."""
    import egoframe.pipeline as pipeline_mod
    from egoframe.stages.plugin import STAGES
    from tests import pipeline_fake_stages as fake

    fake.CALLS.clear()
    fake.INTERRUPT_AT.clear()
    swapped = {}
    for s in STAGES:
        if not s.final:
            mod = type(sys)("tests.pipeline_fake_stages_" + s.name)
            mod.run = getattr(fake, s.name)
            monkeypatch.setitem(sys.modules, mod.__name__, mod)
            swapped[s.name] = mod.__name__ + ":run"
    monkeypatch.setattr(pipeline_mod, "stage_table", swap_stage_functions(pipeline_mod.stage_table, swapped))
    return fake


def swap_stage_functions(table, runs: dict):
    """``table`` (``egoframe.pipeline.stage_table``) with the built-in stages named in ``runs``
    running the function ``runs[name]`` instead."""
    import attrs

    def swapped(registry=None):
        return tuple(
            attrs.evolve(s, run=runs[s.name]) if s.name in runs and s.distribution == "egoframe" else s for s in table(registry)
        )

    return swapped


@pytest.fixture(scope="module")
def one_torch_thread():
    """Tiny models: one torch thread is fastest, and robust when the cores are shared
    (use with ``pytestmark = pytest.mark.usefixtures("one_torch_thread")``)."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
