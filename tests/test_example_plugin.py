"""A real third-party distribution, installed with pip, registers a texture and a task."""

from __future__ import annotations

from egoframe.registry import Registry
from egoframe.testing import check_plugin_config, check_task, check_texture, make_factory
from tests.conftest import cli_env, run_cli


def test_listed_by_egoframe_plugins(plugin_site):
    res = run_cli("plugins", env=cli_env(plugin_site / "good"))
    assert res.returncode == 0, res.stderr
    lines = [line.split() for line in res.stdout.splitlines()]
    assert ["texture", "stripes", "stripes", "egoframe-stripes", "0.3.1", "ok"] in lines
    assert ["task", "stand_still", "stripes", "egoframe-stripes", "0.3.1", "ok"] in lines


def test_describe_shows_its_config(plugin_site):
    res = run_cli("describe", "texture", "stripes", env=cli_env(plugin_site / "good"))
    assert res.returncode == 0, res.stderr
    assert "stripes: int = 32  [>= 1]" in res.stdout and "number of stripes" in res.stdout


def test_passes_the_contract_suites(example_path):
    reg = Registry.from_entry_points()
    check_plugin_config("texture", "stripes", reg, bad={"size": 2, "texel_size": -1.0})
    check_plugin_config("task", "stand_still", reg, bad={"yaw_weight": -1.0})
    check_texture(make_factory("texture", "stripes", {"size": 64}, reg))
    check_task(make_factory("task", "stand_still", None, reg))
