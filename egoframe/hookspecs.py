"""Hook specifications: the contract between egoframe and its plugins.

A plugin is a module named by an entry point in the ``egoframe`` group::

    [project.entry-points.egoframe]
    my_textures = "my_package.egoframe_plugin"

and that module implements hooks marked with :data:`egoframe.hookimpl`. The built-in
plugins under ``plugins/`` are registered in exactly this way.

Hook API version: :data:`egoframe.HOOK_API_VERSION`. A plugin may implement
:func:`egoframe_api_version` to say which version it was written for; when it differs from
the running egoframe's, a warning names the plugin before anything breaks.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import pluggy

if TYPE_CHECKING:
    from .registry import Registrar

hookspec = pluggy.HookspecMarker("egoframe")


@hookspec
def egoframe_register(registrar: Registrar) -> None:
    """Register components.

    Call ``registrar.add(kind, name, factory, config=..., description=...)`` once per
    component. ``kind`` is one of :data:`egoframe.interfaces.KINDS`; ``factory`` and
    ``config`` are ``"module:attribute"`` strings (or the objects themselves), so that
    heavy modules (torch, dartpy, ray) are imported only when the component is built.
    ``factory(config_instance)`` must return an instance of the kind's interface, and
    ``config`` must be an attrs class (see :mod:`egoframe.config`).
    """


@hookspec(firstresult=True)
def egoframe_api_version() -> int:
    """Return the hook API version this plugin was written for (optional)."""
