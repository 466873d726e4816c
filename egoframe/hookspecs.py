"""Hook specifications: the contract between egoframe and its plugins.

A plugin is a module named by an entry point in the ``egoframe`` group::

    [project.entry-points.egoframe]
    my_textures = "my_package.egoframe_plugin"

and that module implements hooks marked with :data:`egoframe.hookimpl`. The built-in
plugins under ``plugins/`` are registered in exactly this way.

Hook API version: :data:`egoframe.HOOK_API_VERSION`. A plugin may implement
:func:`egoframe_api_version` to say which version it was written for; when it differs from
the running egoframe's, a warning names the plugin before anything breaks.

A plugin may also add pipeline stages with :func:`egoframe_stages` (egoframe's own stages
are registered that way, by :mod:`egoframe.stages.plugin`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import pluggy

if TYPE_CHECKING:
    from .registry import Registrar
    from .stage_def import StageDef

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


@hookspec
def egoframe_stages() -> list[StageDef]:
    """Return the pipeline stages this plugin adds (optional).

    Each item is an :class:`egoframe.stage_def.StageDef` (or a mapping of its fields)::

        StageDef("rows", "my_package.rows:run", inputs=("collect",), reads=("stages.collect",),
                 doc="count the collected rows")

    ``run`` (and ``enabled``, ``config``) are ``"module:attribute"`` strings (or the objects
    themselves), imported only when the stage runs. The pipeline runs every registered stage
    of every scenario, in the order of their ``inputs`` (:mod:`egoframe.stage_def`); the
    stage function ``run(ctx)`` gets an :class:`egoframe.pipeline_context.StageContext` and
    writes its artifacts into ``ctx.out``. Two stages with one name, an input no plugin
    registers or a cycle of inputs stop every run with a message naming the plugin.
    """


@hookspec(firstresult=True)
def egoframe_api_version() -> int:
    """Return the hook API version this plugin was written for (optional)."""
