"""Every built-in component's configuration passes the config contract, and `describe` works for each."""

from __future__ import annotations

import pytest

from egoframe.cli import main
from egoframe.registry import Registry
from egoframe.testing import check_plugin_config

REGISTRY = Registry.from_entry_points(autoload=False)
COMPONENTS = [(c.kind, c.name) for c in REGISTRY.components()]


def test_every_builtin_plugin_loaded():
    assert [p for p in REGISTRY.plugins if p.status != "ok"] == []
    kinds = {k for k, _ in COMPONENTS}
    assert kinds == {"simulator", "texture", "randomizer", "gait", "self_model", "planner", "task", "executor"}


@pytest.mark.parametrize(("kind", "name"), COMPONENTS)
def test_builtin_config_contract(kind, name, capsys):
    example = {"path": "ground.png"} if (kind, name) == ("texture", "image") else None
    check_plugin_config(kind, name, REGISTRY, example=example)
    assert main(["describe", kind, name]) == 0
    assert "configuration" in capsys.readouterr().out
