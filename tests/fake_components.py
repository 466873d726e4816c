"""Registration of do-nothing components of every kind, for testing the core alone."""

from __future__ import annotations

import attrs

import egoframe
from egoframe.config import field
from egoframe.registry import Registry


@attrs.frozen
class FakeConfig:
    size: int = field(1, "a size", ge=0)


class Fake:
    def __init__(self, config=None):
        self.config = config


@egoframe.hookimpl
def egoframe_register(registrar):
    for kind in ("simulator", "texture", "randomizer", "gait", "self_model", "planner", "task", "executor"):
        registrar.add(kind, "fake", Fake, config=FakeConfig)


def registry() -> Registry:
    """The fake components and egoframe's own stages (its built-in plugin, as the entry point registers it)."""
    import sys

    import egoframe.stages.plugin

    reg = Registry()
    reg.register_module(sys.modules[__name__], "fakes", "tests", "0")
    reg.register_module(egoframe.stages.plugin, "stages", "egoframe", egoframe.__version__)
    return reg


SCENARIO = {
    "name": "fakes",
    "seed": 3,
    "simulator": {"plugin": "fake"},
    "textures": [{"plugin": "fake"}],
    "randomizers": [{"plugin": "fake"}],
    "gait": {"plugin": "fake"},
    "models": {"m": {"plugin": "fake"}},
    "planner": {"plugin": "fake"},
    "tasks": [{"plugin": "fake"}],
    "executor": {"plugin": "fake"},
}
