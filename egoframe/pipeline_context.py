"""What a pipeline stage receives: :class:`StageContext`, with its :class:`ScenarioView`."""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import attrs

from .errors import EgoframeError
from .registry import Registry
from .scenario_schema import TOP_LEVEL, ComponentSpec, Scenario


class UndeclaredReadError(EgoframeError):
    """A stage read a scenario setting that its ``StageDef.reads`` does not declare (so the
    setting is not part of its cache key and could change its result unnoticed)."""


#: a granted subtree: the whole value
_ALL = True


def read_tree(stage: str, reads: Sequence[str]) -> dict[str, Any]:
    """The settings ``reads`` grants, as a tree of attribute names (leaves: the whole value).

    ``"-a.b"`` entries (left out of the key) grant nothing and take nothing away; a dotted
    entry into a component section is refused (a component is built with its whole section)."""
    tree: dict[str, Any] = {}
    for entry in reads:
        if entry.startswith("-"):
            continue
        parts = entry.split(".")
        kind = TOP_LEVEL.get(parts[0], (None,))[0]
        if kind is not None and len(parts) > 1:
            raise ValueError(
                f"stage {stage}: reads entry {entry!r}: a component section is read whole (its component is built "
                f"with its whole configuration); declare '{parts[0]}' and leave sub-keys out of the key with '-{entry}'"
            )
        node = tree
        for i, part in enumerate(parts):
            if node.get(part) is _ALL:
                break
            if i == len(parts) - 1:
                node[part] = _ALL
            else:
                node = node.setdefault(part, {})
    return tree


class ScenarioView:
    """The part of a :class:`~egoframe.scenario_schema.Scenario` a stage declared it reads.

    The pipeline gives every stage whose ``reads`` is not ``("*",)`` this view as
    ``ctx.scenario``. Rules (how strict, and why):

    * **Top-level sections** (``seed``, ``simulator``, ``models``, ``stages``, ``study``, … and
      also ``name``, ``description``, ``source``, ``raw``): an attribute the stage did not
      declare raises :class:`UndeclaredReadError` naming the stage, the section and the fix.
      ``raw`` (the whole scenario) is only for ``"*"`` readers; ``name`` is deliberately not in
      any key (scenarios share artifacts), so a stage that wrote it into an artifact would
      make the artifact depend on which scenario computed it first.
    * **Dotted entries** (``stages.collect.sigma``, ``study.seed_space``) grant that path only:
      ``ctx.scenario.stages.collect.sigma`` reads, ``ctx.scenario.stages.collect.episodes``
      raises; the parents on the way (``stages``, ``stages.collect``) are views themselves.
      A declared path grants everything under it.
    * **Component sections** (``simulator``, ``textures``, …) are granted whole (their
      :class:`ComponentSpec` objects are the real ones: a component is built with its whole
      configuration); a dotted entry into one is refused when the view is made.
    * **``-`` exclusions** (``-simulator.camera``) are *not* enforced: they leave sub-keys
      out of the key because the stage's result does not depend on them (the gait stage's
      rollouts read only the torso pose, yet its simulator is built with its whole
      configuration, camera included). An exclusion is a claim the stage's author makes and
      tests, not something the view can check.
    * ``"*"`` (the report stage): the real scenario, no view.
    """

    __slots__ = ("_obj", "_tree", "_stage", "_path")

    def __init__(self, obj: Any, tree: dict[str, Any], stage: str, path: str = ""):
        object.__setattr__(self, "_obj", obj)
        object.__setattr__(self, "_tree", tree)
        object.__setattr__(self, "_stage", stage)
        object.__setattr__(self, "_path", path)

    @classmethod
    def of(cls, scenario: Scenario, stage: str, reads: Sequence[str]) -> ScenarioView:
        return cls(scenario, read_tree(stage, reads), stage)

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__"):
            raise AttributeError(name)
        sub = self._tree.get(name)
        where = f"{self._path}.{name}" if self._path else name
        if sub is None:
            if not hasattr(self._obj, name):
                raise AttributeError(f"{type(self._obj).__name__} has no attribute {name!r}")
            what = "scenario section" if not self._path else "scenario setting"
            raise UndeclaredReadError(
                f"stage {self._stage} read {what} {where}, which it does not declare in reads; add it to StageDef.reads "
                f"(the stage's definition, registered by its plugin's egoframe_stages hook; egoframe's own are in "
                f"egoframe/stages/plugin.py) so that it is part of the stage's cache key, or stop reading it"
            )
        value = getattr(self._obj, name)
        if sub is _ALL or not attrs.has(type(value)):
            return value
        return ScenarioView(value, sub, self._stage, where)

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError("the scenario is read-only")

    def __dir__(self) -> list[str]:
        return sorted(self._tree)

    def __repr__(self) -> str:
        return f"ScenarioView(stage={self._stage!r}, path={self._path!r}, declared={sorted(self._tree)})"


@attrs.define
class StageContext:
    """Everything a stage function ``run(ctx)`` may use.

    A stage writes its artifacts into ``out`` (a temporary folder renamed into the cache
    when the stage returns) and reads its upstream stages' artifacts from ``inputs``.

    With ``reads`` (the pipeline passes the stage's ``StageDef.reads``), ``ctx.scenario`` is a
    :class:`ScenarioView` that hands out only the declared settings; without it (a stage
    called directly, as tests and benchmarks do) it is the scenario itself.
    """

    scenario: Scenario
    registry: Registry
    out: Path
    inputs: dict[str, Path]
    seed: int
    log: logging.Logger
    run_dir: Path | None = None
    #: which replicate of a study this stage computes (0: the plain run)
    replicate: int = 0
    #: for the report stage: every replicate's stage folders (index 0 is ``inputs``' own)
    replicates: tuple[dict[str, Path], ...] = ()
    _executor: Any = None
    #: the stage's declared reads (None: no view; ``("*",)``: everything)
    reads: tuple[str, ...] | None = None
    #: the stage's name (for messages) and its cache key (None outside the pipeline)
    stage: str = ""
    key: str | None = None
    _full_scenario: Any = None
    #: the stage's settings: an instance of its ``StageDef.config`` class (the scenario's
    #: ``stages.<name>``; for an outside stage the class's defaults when the scenario gives none), or None
    config: Any = None

    def __attrs_post_init__(self) -> None:
        self._full_scenario = self.scenario
        if self.reads is not None and tuple(self.reads) != ("*",) and not isinstance(self.scenario, ScenarioView):
            self.scenario = ScenarioView.of(self.scenario, self.stage or "?", self.reads)

    def build(self, spec: ComponentSpec) -> Any:
        return spec.build(self.registry)

    def executor(self):
        """The scenario's executor (built once per stage, closed by the pipeline). Where jobs
        run never changes a result, so every stage may use it without declaring it."""
        if self._executor is None:
            self._executor = self.build(self._full_scenario.executor)
        return self._executor

    def close(self) -> None:
        if self._executor is not None:
            self._executor.close()
            self._executor = None

    def progress(self, total: int | None, desc: str, unit: str = "it"):
        """A tqdm progress bar (to stderr; silent when not a terminal unless EGOFRAME_PROGRESS=1)."""
        from .progress import progress_bar

        return progress_bar(total=total, desc=desc, unit=unit)
