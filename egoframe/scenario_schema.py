"""The structure of a scenario (a frozen attrs tree). Loading and validation: :mod:`egoframe.scenario`.

A scenario names one plugin per component slot and gives it configuration::

    simulator: {plugin: dart, kv: 3.0}
    textures:  [{plugin: rug}, {plugin: grass, size: 1024}]
    models:    {cnn: {plugin: cnn, preset: small}, action_only: {plugin: action_only}}

Inside a component section, ``plugin`` picks the plugin and every other key belongs to that
plugin's own config class (validated by it).
"""

from __future__ import annotations

from typing import Any

import attrs

from .config import field
from .stages.configs import StagesConfig


@attrs.frozen
class ComponentSpec:
    """A plugin choice and its validated configuration (an instance of the plugin's config class)."""

    kind: str
    plugin: str
    config: Any = None

    def build(self, registry) -> Any:
        return registry.build(self.kind, self.plugin, self.config)


def task_labels(tasks) -> list[str]:
    """The name of every task of a scenario (``tasks:`` specs, in order): the task config's ``label``
    when it has one, else the plugin's name; a repeated name gets ``_2``, ``_3`` … (the names of
    ``control.<task>.…`` metrics, of the per-task gaits and of the collected gaits)."""
    out, seen = [], {}
    for spec in tasks:
        cfg = spec.config
        name = (cfg.get("label") if isinstance(cfg, dict) else getattr(cfg, "label", None)) or spec.plugin
        seen[name] = seen.get(name, 0) + 1
        out.append(name if seen[name] == 1 else f"{name}_{seen[name]}")
    return out


#: the two disjoint seed spaces: settings are chosen on ``tuning`` seeds, figures reported on ``confirmation`` seeds
SEED_SPACES = ("confirmation", "tuning")  # = egoframe.seeding.SEED_SPACES (not imported: keeps numpy out of start-up)


@attrs.frozen
class StudyConfig:
    """Replicates, seed space and the statistics of comparisons (the ``study:`` section)."""

    replicates: int = field(
        1, "independent replicates: each trains every model with its own seed and meets fresh control episodes; "
        "they share the gait and (unless share_dataset is false) the dataset", ge=1, le=100)
    seed_space: str = field(
        "confirmation", "which seed space every stage draws its seeds from: 'tuning' for choosing settings (grids, "
        "sweeps, calibration), 'confirmation' for reported figures; the two never share an episode seed", choices=SEED_SPACES)
    share_dataset: bool = field(True, "replicates share the collected dataset (false: each collects its own)")
    parallel: bool = field(False, "run replicates 1 … N−1 as jobs of the scenario's executor (local processes or Ray) instead of "
                           "one after another; the results are the same bytes either way")
    bootstrap: int = field(2000, "bootstrap resamples behind every interval", ge=100, le=100000)
    level: float = field(0.95, "confidence level of the intervals", gt=0.5, lt=1)


@attrs.frozen
class Scenario:
    name: str
    seed: int
    simulator: ComponentSpec
    textures: tuple[ComponentSpec, ...]
    randomizers: tuple[ComponentSpec, ...]
    gait: ComponentSpec
    models: dict[str, ComponentSpec]
    planner: ComponentSpec
    tasks: tuple[ComponentSpec, ...]
    executor: ComponentSpec
    stages: StagesConfig = field(factory=StagesConfig)
    study: StudyConfig = field(factory=StudyConfig)
    description: str = ""
    #: the settings ``stages.<name>`` of outside stages (registered by a plugin other than
    #: egoframe's built-in one), each an instance of that stage's ``StageDef.config`` class, by
    #: stage name; only the stages the scenario gives settings for (:func:`egoframe.scenario.build_scenario`)
    stage_settings: dict[str, Any] = attrs.field(factory=dict)
    #: the plain data the scenario was built from (after extends and --set), for hashing
    raw: dict = attrs.field(factory=dict, eq=False, repr=False)
    source: str = ""


#: top-level keys: name → (component kind or None, required, help)
TOP_LEVEL: dict[str, tuple[str | None, str, str]] = {
    "name": (None, "required", "scenario name (runs go to runs/<name>/)"),
    "description": (None, "optional", "one line describing the scenario"),
    "extends": (None, "optional", "path of a scenario this one starts from (relative to this file)"),
    "seed": (None, "optional", "the one seed; every component's seed is split from it"),
    "simulator": ("simulator", "required", "the physics world: {plugin: NAME, ...config}"),
    "textures": ("texture", "required", "list of ground textures"),
    "randomizers": ("randomizer", "optional", "list of randomizers"),
    "gait": ("gait", "required", "the gait generator"),
    "models": ("self_model", "required", "mapping: report name → self-model"),
    "planner": ("planner", "required", "the planner used by MPC controllers"),
    "tasks": ("task", "required", "list of tasks evaluated in the control stage"),
    "executor": ("executor", "optional", "where independent jobs run (default: local)"),
    "stages": (None, "optional", "per-stage settings"),
    "study": (None, "optional", "replicates, seed space (tuning / confirmation) and interval settings"),
}
