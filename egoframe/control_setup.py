"""What the control episodes of a scenario are run on: its tasks and its control terrain.

The control stage and the adapt stage both walk the scenario's tasks on the control terrain;
they read both here (no stage module imports another):

* :func:`task_names` — (name, spec) of every task of ``tasks:``;
* :func:`terrain_spec` — the texture of ``stages.control.terrain`` (or the first texture);
* :func:`terrain_label` — that texture's label (the name a world knows it by).
"""

from __future__ import annotations

from typing import Any

from .errors import ConfigError


def task_names(scenario) -> list[tuple[str, Any]]:
    """(name, spec) of every task: :func:`~egoframe.scenario_schema.task_labels` (the plugin, or the
    config's ``label``; repeats get ``_2``, …)."""
    from .scenario_schema import task_labels

    specs = list(scenario.tasks)
    return list(zip(task_labels(specs), specs, strict=True))


def terrain_spec(scenario):
    """The texture spec of the control terrain: ``stages.control.terrain`` (a texture plugin named in
    ``textures:``) or else the scenario's first texture; None without textures."""
    want = getattr(scenario.stages.control, "terrain", None)
    if not scenario.textures:
        return None
    if want is None:
        return scenario.textures[0]
    for spec in scenario.textures:
        if spec.plugin == want:
            return spec
    raise ConfigError(
        f"stages.control.terrain: {want!r} is not one of the scenario's textures ({', '.join(t.plugin for t in scenario.textures)})"
    )


def terrain_label(scenario) -> str | None:
    """The label (:func:`~egoframe.world.texture_labels`) of the control terrain; None without textures."""
    from .world import texture_labels

    spec = terrain_spec(scenario)
    if spec is None:
        return None
    return texture_labels(scenario.textures)[list(scenario.textures).index(spec)]


__all__ = ["task_names", "terrain_label", "terrain_spec"]


def offline_only(spec) -> str:
    """Why a model cannot run in a live episode ('' when it can): the shuffled-frames control, or
    a config that says ``offline_only`` (a model reading privileged data, e.g. the friction oracle)."""
    if getattr(spec.config, "frames", "real") == "shuffled":
        return "sees shuffled frames, an offline control for prediction accuracy"
    if getattr(spec.config, "offline_only", False):
        return "reads privileged data (an offline bound for prediction accuracy)"
    return ""
