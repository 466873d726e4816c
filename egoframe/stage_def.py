"""Pipeline stages as registered components: :class:`StageDef` and the order of a pipeline.

A stage is registered like any other component: a plugin module (named by an entry point
of the ``egoframe`` group) implements the ``egoframe_stages`` hook
(:func:`egoframe.hookspecs.egoframe_stages`) and returns its stage definitions. egoframe's
own stages (gait → collect → train → evaluate → control → odometry → adapt → report) come from the
built-in plugin :mod:`egoframe.stages.plugin`, reached through its entry point exactly as a
third party's stage is. The pipeline (:mod:`egoframe.pipeline`) runs every registered stage:

* **Order.** Stages run in the topological order of their ``inputs``; among the stages
  whose inputs are all done, the built-in distribution's come first, then the others by
  plugin name, each plugin's in the order it returned them (so the built-in order is kept
  and an outside stage runs as soon as its inputs are done, after the built-ins that are
  ready too). A ``final`` stage runs after every other stage.
* **Refusals.** Two plugins (or one, twice) registering the same stage name, an input that
  names no registered stage, a cycle of inputs, a non-final stage taking a final one as
  input: a :class:`~egoframe.errors.ConfigError` naming the stage and its plugin, raised
  when a pipeline is made (:func:`order_stages`).
* **Final stages** (``final=True``, the report): they run after every other stage and the
  replicates, into the run folder itself (not cached), and are called as
  ``run(ctx, timings=...)`` with every stage's timings; ``ctx.replicates`` holds every
  replicate's stage folders. ``inputs=("*",)`` (only for a final stage) means every
  non-final stage, in pipeline order.

This module imports nothing heavy (a plugin may import it while it is checked in the probe
subprocess of :mod:`egoframe.registry`).
"""

from __future__ import annotations

import difflib
from collections.abc import Mapping, Sequence
from typing import Any

import attrs

from .errors import ConfigError, PluginError

#: ``StageDef.replicate``: never rerun by replicates, always, or only when replicates do not
#: share the dataset (``study.share_dataset: false``)
REPLICATE_CHOICES = ("no", "yes", "unshared")

#: names a stage may not take: folders the pipeline or the report make in a run folder
RESERVED_NAMES = frozenset({"replicates", "plots"})

#: ``inputs=("*",)``: every non-final stage (final stages only)
EVERY_STAGE = "*"


def _names(value: Any) -> tuple[str, ...]:
    if isinstance(value, str):
        return (value,)
    return tuple(value) if isinstance(value, Sequence) else value


def resolve_ref(ref: Any) -> Any:
    """``"module:attr"`` → the object (imported now); objects are returned unchanged."""
    from .registry import resolve

    return resolve(ref)


@attrs.frozen
class StageDef:
    """One pipeline stage, as a plugin's ``egoframe_stages`` hook returns it.

    ``plugin``, ``distribution``, ``version`` and ``deferred`` are filled in by the registry.
    """

    name: str
    #: the stage function ``run(ctx)``: ``"module:function"`` (imported when the stage runs;
    #: a bare ``"module"`` means ``"module:run"``) or the function itself
    run: Any
    #: names of the stages whose artifacts it reads (``ctx.inputs[name]`` is their folder)
    inputs: tuple[str, ...] = attrs.field(default=(), converter=_names)
    #: which parts of the resolved scenario the stage reads (top-level keys or dotted paths;
    #: "-a.b" leaves a.b out of what an earlier entry selected; ``("*",)``: everything). They
    #: are hashed into the key, and the stage's ``ctx.scenario`` hands out nothing else
    #: (:class:`~egoframe.pipeline_context.ScenarioView`)
    reads: tuple[str, ...] = attrs.field(default=(), converter=_names)
    #: one line, echoed while the stage runs
    doc: str = ""
    #: ``enabled(scenario) -> bool`` (``"module:function"`` or the function); None: always on
    enabled: Any = None
    #: the attrs class of the stage's settings (``"module:Class"`` or the class), handed to the
    #: stage as ``ctx.config``: the scenario's ``stages.<name>`` (validated with this class when
    #: the scenario is loaded), or an instance with the class's defaults when the scenario gives
    #: none. A stage with settings declares ``stages.<name>`` in ``reads`` (so that they are in its
    #: key); a scenario that gives an outside stage settings it does not declare is refused
    config: Any = None
    #: runs after every other stage, into the run folder, uncached (module docstring)
    final: bool = False
    #: rerun by every replicate of a study: "no", "yes", or "unshared" (only when replicates
    #: do not share the dataset)
    replicate: str = "no"
    plugin: str = ""
    distribution: str = ""
    version: str = ""
    deferred: bool = False

    @property
    def module(self) -> str:
        """The module of the stage function (older code's ``StageDef.module``)."""
        if isinstance(self.run, str):
            return self.run.partition(":")[0]
        return getattr(self.run, "__module__", "") or ""

    def run_ref(self) -> Any:
        """``run`` as ``resolve`` takes it: a bare module name means its ``run``."""
        if isinstance(self.run, str) and ":" not in self.run:
            return f"{self.run}:run"
        return self.run

    def run_callable(self):
        return resolve_ref(self.run_ref())

    def config_class(self) -> type | None:
        return None if self.config is None else resolve_ref(self.config)

    def declares(self, dotted: str) -> bool:
        """Whether ``reads`` grants the setting ``dotted`` (``"stages.rows"``) or a part of it: ``"*"``,
        the path itself, a parent of it (``"stages"``) or a path inside it (``"stages.rows.factor"``)."""
        if self.reads == ("*",):
            return True
        return any(r == dotted or dotted.startswith(r + ".") or r.startswith(dotted + ".") for r in self.reads if not r.startswith("-"))

    def is_enabled(self, scenario: Any) -> bool:
        if self.enabled is None:
            return True
        return bool(resolve_ref(self.enabled)(scenario))

    def who(self) -> str:
        """``stage 'name' (plugin 'p', dist version)`` for messages."""
        origin = f"plugin '{self.plugin}'" if self.plugin else "no plugin"
        if self.distribution:
            origin += f", {self.distribution} {self.version}".rstrip()
        return f"stage '{self.name}' ({origin})"


STAGE_FIELDS = tuple(a.name for a in attrs.fields(StageDef) if a.name not in ("plugin", "distribution", "version", "deferred"))


def stage_problems(stage: StageDef) -> list[str]:
    """What is wrong with the fields of one definition (each alone; the pipeline checks the rest)."""
    out: list[str] = []
    if not isinstance(stage.name, str) or not stage.name.isidentifier():
        out.append(f"name {stage.name!r} must be an identifier (it names a cache folder and a run-folder link)")
    elif stage.name in RESERVED_NAMES:
        out.append(f"name {stage.name!r} is reserved (a folder of the run folder: {', '.join(sorted(RESERVED_NAMES))})")
    if not (isinstance(stage.run, str) and stage.run.strip()) and not callable(stage.run):
        out.append(f"run must be a 'module:function' text or a function, got {stage.run!r}")
    for what in ("inputs", "reads"):
        value = getattr(stage, what)
        if not isinstance(value, tuple) or not all(isinstance(v, str) and v for v in value):
            out.append(f"{what} must be a list of names, got {value!r}")
    if isinstance(stage.inputs, tuple):
        if EVERY_STAGE in stage.inputs and (stage.inputs != (EVERY_STAGE,) or not stage.final):
            out.append("inputs '*' (every other stage) is for a final stage, and alone")
        if isinstance(stage.name, str) and stage.name in stage.inputs:
            out.append("takes itself as input")
    if isinstance(stage.reads, tuple) and "*" in stage.reads and stage.reads != ("*",):
        out.append("reads '*' (the whole scenario) stands alone")
    if not isinstance(stage.doc, str):
        out.append(f"doc must be a text, got {stage.doc!r}")
    for what in ("enabled", "config"):
        value = getattr(stage, what)
        if value is not None and not (isinstance(value, str) and ":" in value) and not callable(value):
            out.append(f"{what} must be None, a 'module:attribute' text or the object, got {value!r}")
    if not isinstance(stage.final, bool):
        out.append(f"final must be true or false, got {stage.final!r}")
    if stage.replicate not in REPLICATE_CHOICES:
        out.append(f"replicate must be one of {', '.join(REPLICATE_CHOICES)}, got {stage.replicate!r}")
    elif stage.final is True and stage.replicate != "no":
        out.append("a final stage is not replicated (it sees every replicate)")
    return out


def stage_from(obj: Any, plugin: str = "", distribution: str = "", version: str = "", *, deferred: bool = False) -> StageDef:
    """A checked :class:`StageDef` from what a hook returned (a StageDef or a mapping of its
    fields), with its origin filled in; a PluginError naming the stage and what is wrong."""
    if isinstance(obj, StageDef):
        stage = obj
    elif isinstance(obj, Mapping):
        unknown = sorted(set(map(str, obj)) - set(STAGE_FIELDS))
        name = obj.get("name", "?")
        if unknown:
            raise PluginError(f"plugin '{plugin}': stage {name!r}: unknown fields {', '.join(unknown)}; fields: {', '.join(STAGE_FIELDS)}")
        if "name" not in obj or "run" not in obj:
            raise PluginError(f"plugin '{plugin}': stage {name!r}: 'name' and 'run' are required")
        try:
            stage = StageDef(**{str(k): v for k, v in obj.items()})
        except (TypeError, ValueError) as exc:
            raise PluginError(f"plugin '{plugin}': stage {name!r}: {exc}") from exc
    else:
        raise PluginError(f"plugin '{plugin}': egoframe_stages returned {type(obj).__name__} {obj!r}, not a StageDef (egoframe.stage_def)")
    stage = attrs.evolve(stage, plugin=plugin, distribution=distribution, version=version, deferred=deferred)
    problems = stage_problems(stage)
    if problems:
        raise PluginError(f"plugin '{plugin}': stage {stage.name!r}: " + "; ".join(problems))
    return stage


def order_stages(stages: Sequence[StageDef]) -> tuple[StageDef, ...]:
    """The pipeline order of ``stages`` (given in priority order: module docstring), with a final
    stage's ``("*",)`` inputs spelled out; a ConfigError for an unknown input or a cycle."""
    by_name: dict[str, StageDef] = {}
    for s in stages:
        if s.name in by_name:
            raise ConfigError(f"{s.who()} and {by_name[s.name].who()} have the same name; uninstall or disable one")
        by_name[s.name] = s
    names = list(by_name)
    for s in stages:
        for i in s.inputs:
            if i == EVERY_STAGE:
                continue
            if i not in by_name:
                close = difflib.get_close_matches(i, names, n=1)
                hint = f"; did you mean '{close[0]}'?" if close else ""
                raise ConfigError(f"{s.who()} takes input '{i}', which no installed plugin registers as a stage "
                                  f"(stages: {', '.join(names)}){hint}")
            if by_name[i].final and not s.final:
                raise ConfigError(f"{s.who()} takes input '{i}', a final stage (it runs after every other stage); "
                                  "only a final stage may read another final stage")
    done: list[str] = []
    for group in ([s for s in stages if not s.final], [s for s in stages if s.final]):
        todo = list(group)
        while todo:
            ready = next((s for s in todo if all(i == EVERY_STAGE or i in done for i in s.inputs)), None)
            if ready is None:
                raise ConfigError(_cycle_message(todo, by_name))
            todo.remove(ready)
            done.append(ready.name)
    every = tuple(n for n in done if not by_name[n].final)
    return tuple(
        attrs.evolve(by_name[n], inputs=every) if by_name[n].inputs == (EVERY_STAGE,) else by_name[n] for n in done
    )


def _cycle_message(todo: list[StageDef], by_name: dict[str, StageDef]) -> str:
    left = {s.name for s in todo}
    path = [todo[0].name]
    while True:
        nxt = next(i for i in by_name[path[-1]].inputs if i in left)
        if nxt in path:
            cycle = path[path.index(nxt):] + [nxt]
            break
        path.append(nxt)
    shown = " → ".join(cycle)
    who = "; ".join(by_name[n].who() for n in dict.fromkeys(cycle))
    return f"the inputs of stages {shown} form a cycle (a stage's inputs must run before it): {who}"


__all__ = ["EVERY_STAGE", "REPLICATE_CHOICES", "StageDef", "order_stages", "stage_from", "stage_problems"]
