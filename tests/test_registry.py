"""The registry: isolation of broken plugins, conflicts, lookups, strict mode, autoload switch."""

from __future__ import annotations

import types
import warnings

import attrs
import pytest

import egoframe
from egoframe.config import field
from egoframe.errors import PluginError
from egoframe.registry import Registry
from tests.conftest import cli_env, run_cli


@attrs.frozen
class _Cfg:
    size: int = field(8, "a size", ge=1)


class _Tex(egoframe.interfaces.Texture):
    def __init__(self, config):
        self.config = config

    def generate(self, seed):
        import numpy as np

        return egoframe.interfaces.TextureImage(np.zeros((4, 4), np.uint8), 0.01)


def _module(name: str, register, api: int | None = None):
    mod = types.ModuleType(name)

    @egoframe.hookimpl
    def egoframe_register(registrar):
        register(registrar)

    mod.egoframe_register = egoframe_register
    if api is not None:

        @egoframe.hookimpl
        def egoframe_api_version():
            return api

        mod.egoframe_api_version = egoframe_api_version
    return mod


def test_lookup_error_lists_known_names_and_closest_match():
    reg = Registry()
    reg.register_module(_module("m", lambda r: [r.add("texture", n, _Tex, config=_Cfg) for n in ("grass", "rug", "grids", "color_dots")]), "m")
    with pytest.raises(PluginError) as exc:
        reg.get("texture", "gras")
    assert str(exc.value) == "unknown texture 'gras'; known: color_dots, grass, grids, rug; did you mean 'grass'?"


def test_build_validates_config_and_names_the_key():
    reg = Registry()
    reg.register_module(_module("m", lambda r: r.add("texture", "t", _Tex, config=_Cfg)), "m")
    assert reg.build("texture", "t", {"size": 3}).config.size == 3
    with pytest.raises(egoframe.errors.ConfigError, match="size: must be >= 1"):
        reg.build("texture", "t", {"size": 0})
    with pytest.raises(egoframe.errors.ConfigError, match="unknown key 'colour'"):
        reg.build("texture", "t", {"colour": 1})


def test_a_plugin_that_raises_during_registration_is_isolated():
    reg = Registry()

    def bad(r):
        r.add("texture", "half", _Tex, config=_Cfg)
        raise RuntimeError("boom")

    reg.register_module(_module("bad", bad), "bad", "bad-dist", "1.0")
    reg.register_module(_module("good", lambda r: r.add("texture", "fine", _Tex, config=_Cfg)), "good")
    assert reg.names("texture") == ["fine"]  # nothing half-registered
    status = {p.plugin: p for p in reg.plugins}
    assert status["bad"].status == "broken" and "boom" in status["bad"].error
    assert status["good"].status == "ok"


def test_two_plugins_claiming_one_name_is_an_error_naming_both():
    reg = Registry()
    reg.register_module(_module("a", lambda r: r.add("texture", "same", _Tex)), "a", "dist-a", "1")
    reg.register_module(_module("b", lambda r: r.add("texture", "same", _Tex)), "b", "dist-b", "2")
    with pytest.raises(PluginError) as exc:
        reg.get("texture", "same")
    assert "dist-a" in str(exc.value) and "dist-b" in str(exc.value)


def test_unknown_kind_is_refused():
    reg = Registry()
    reg.register_module(_module("a", lambda r: r.add("teksture", "x", _Tex)), "a")
    assert reg.plugins[0].status == "broken" and "unknown kind 'teksture'" in reg.plugins[0].error


def test_api_version_mismatch_warns():
    reg = Registry()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        reg.register_module(_module("old", lambda r: None, api=0), "old", "old-dist")
    assert any("hook API 0" in str(w.message) for w in caught)


def test_builtins_are_registered_through_entry_points():
    reg = Registry.from_entry_points(autoload=False)
    builtin = {p.plugin for p in reg.plugins}
    assert {"textures", "tasks"} <= builtin
    assert all(p.distribution == "egoframe" for p in reg.plugins)


def test_broken_third_party_plugin_does_not_break_plugins_listing_or_others(plugin_site):
    env = cli_env(plugin_site / "good", plugin_site / "broken")
    res = run_cli("plugins", env=env)
    assert res.returncode == 0, res.stderr
    assert "broken (egoframe-broken 0.0.1): broken: import failed: RuntimeError: this plugin is broken on purpose" in res.stdout
    # the duplicate claim of 'stripes' is shown as a conflict naming both distributions
    assert "conflict" in res.stdout and "egoframe-stripes" in res.stdout and "egoframe-broken" in res.stdout
    assert "stand_still" in res.stdout  # the rest of the example plugin still works


def test_strict_mode_makes_a_broken_plugin_fatal(plugin_site):
    env = cli_env(plugin_site / "broken", EGOFRAME_STRICT_PLUGINS="1")
    res = run_cli("plugins", env=env)
    assert res.returncode == 2
    assert "broken plugins" in res.stderr and "Traceback" not in res.stderr


def test_disable_autoload_loads_only_builtins(plugin_site):
    env = cli_env(plugin_site / "good", EGOFRAME_DISABLE_PLUGIN_AUTOLOAD="1")
    res = run_cli("plugins", env=env)
    assert res.returncode == 0
    assert "stripes" not in res.stdout and "grass" in res.stdout


def test_a_run_that_does_not_use_a_broken_plugin_still_works(plugin_site, tmp_path):
    from pathlib import Path

    smoke = Path(__file__).parent.parent / "scenarios" / "smoke.yaml"
    env = cli_env(plugin_site / "broken")
    res = run_cli(
        "run", str(smoke), "--out", str(tmp_path), "--until", "gait",
        "--set", "stages.gait.generations=0", "--set", "stages.gait.verify_episodes=1", "--set", "stages.gait.verify_steps=2",
        "--set", "stages.collect.max_steps=2", env=env,
    )
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "smoke").is_dir() and "Traceback" not in res.stderr
