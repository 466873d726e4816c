"""Contract suites: run them on your own components from your pytest.

One ``check_*`` function per interface; each takes a *factory* (a zero-argument callable
returning a fresh component, or a ``(kind, name, config)`` tuple resolved through the
registry) and raises ``AssertionError`` with a precise message on the first violation::

    from egoframe.testing import check_texture

    def test_my_texture_honours_the_contract():
        check_texture(lambda: MyTexture(MyTextureConfig()))

=====================================  ==============================================
:func:`check_simulator`                :mod:`egoframe.testing.simulator`
:func:`check_texture`                  :mod:`egoframe.testing.texture`
:func:`check_randomizer`               :mod:`egoframe.testing.randomizer`
:func:`check_gait_generator`           :mod:`egoframe.testing.gait`
:func:`check_self_model`               :mod:`egoframe.testing.selfmodel`
:func:`check_planner`                  :mod:`egoframe.testing.planner`
:func:`check_task`                     :mod:`egoframe.testing.task`
:func:`check_executor`                 :mod:`egoframe.testing.executor`
:func:`check_plugin_config`            :mod:`egoframe.testing.config`
=====================================  ==============================================

Installing egoframe also installs a pytest plugin (:mod:`egoframe.testing.pytest_plugin`)
with the fixture ``egoframe_registry``.
"""

from __future__ import annotations

import importlib

_WHERE = {
    "check_simulator": "simulator",
    "check_texture": "texture",
    "check_randomizer": "randomizer",
    "check_distribution": "randomizer",
    "check_gait_generator": "gait",
    "check_self_model": "selfmodel",
    "check_planner": "planner",
    "check_task": "task",
    "check_executor": "executor",
    "check_plugin_config": "config",
    "make_factory": "config",
}

__all__ = sorted(_WHERE)


def __getattr__(name: str):
    if name in _WHERE:
        module = importlib.import_module(f"{__name__}.{_WHERE[name]}")
        return getattr(module, name)
    raise AttributeError(name)
