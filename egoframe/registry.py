"""The plugin registry: loads entry points in isolation and looks components up by kind and name.

* Each entry point of the ``egoframe`` group is imported and registered on its own; one that
  raises is kept as a *broken* plugin with its error, and the others keep working.
  ``EGOFRAME_STRICT_PLUGINS=1`` turns any broken plugin into an error.
* ``EGOFRAME_DISABLE_PLUGIN_AUTOLOAD=1`` loads only the built-in plugins (those of the
  ``egoframe`` distribution itself).
* Two components claiming the same kind and name: the second is refused, the name is marked
  conflicting, and looking it up raises an error naming both distributions.

**A third-party plugin can neither stall nor kill a command.** Built-in plugins are imported
in this process. A third-party entry point whose module is not imported yet is first
imported and registered in a *probe* subprocess (one for all of them, started while the
built-ins load), each under a time limit of ``EGOFRAME_PLUGIN_TIMEOUT`` seconds (default
10; ``0`` imports them in this process, unprobed, as before). An import that outlives the
limit is reported as ``import timed out after 10 s``, one that ends the process
(``os._exit``, a crash) as ``the process exited (os._exit(3)) while importing``: both are
broken plugins, like one that raises, and the probe goes on with the others. A plugin that
passed the probe is known by the components it registered there (``names``, ``components``
and ``egoframe plugins`` need nothing more) and is imported in this process only when one of
its components is looked up with :meth:`Registry.get` — so ``validate``, ``run`` and
``describe`` import exactly the third-party plugins the scenario or command uses, each
already checked by the probe.

**Pipeline stages** are registered the same way, through the ``egoframe_stages`` hook
(:mod:`egoframe.stage_def`): :meth:`Registry.stages` lists them (a probed plugin's from what
the probe recorded, without importing it), :meth:`Registry.stage` looks one up (importing a
probed plugin then). Two stages with one name are kept as a conflict, like components; the
pipeline refuses to run while one exists.
"""

from __future__ import annotations

import difflib
import importlib
import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
import warnings
from collections.abc import Callable, Iterable
from importlib.metadata import EntryPoint, entry_points
from typing import Any

import attrs
import pluggy

from . import HOOK_API_VERSION, hookspecs
from .errors import PluginError
from .interfaces import KINDS

ENTRY_POINT_GROUP = "egoframe"
BUILTIN_DISTRIBUTION = "egoframe"
#: seconds a third-party plugin may take to import (and register) in the probe subprocess
PLUGIN_TIMEOUT_ENV = "EGOFRAME_PLUGIN_TIMEOUT"
DEFAULT_PLUGIN_TIMEOUT = 10.0
#: seconds the probe subprocess may take to start (Python and egoframe's hook module)
PROBE_STARTUP_TIMEOUT = 60.0


def _truthy(name: str) -> bool:
    return os.environ.get(name, "").strip().lower() in {"1", "true", "yes", "on"}


def plugin_timeout() -> float:
    """``EGOFRAME_PLUGIN_TIMEOUT`` in seconds (default 10); ``0`` turns the probe off."""
    raw = os.environ.get(PLUGIN_TIMEOUT_ENV, "").strip()
    if not raw:
        return DEFAULT_PLUGIN_TIMEOUT
    try:
        value = float(raw)
    except ValueError:
        value = float("nan")
    if not value >= 0 or value == float("inf"):
        raise PluginError(f"{PLUGIN_TIMEOUT_ENV}={raw!r}: expected a number of seconds (0 imports plugins unprobed)")
    return value


# The checks of a component's references (module docstring). Plain Python and the standard
# library only: the same text runs here and, prepended to its code, in the probe subprocess.
_CHECKS_CODE = r'''
import importlib
import importlib.util
import sys


def ref_problem(ref, deep):
    """(object or None, "" or the error text) of a factory or config reference. A "module:attr"
    text is imported when ``deep`` or when its module is imported already; else its module is only
    looked for (found, not run), and the object is None. An object is returned as it is."""
    if not isinstance(ref, str):
        return ref, ""
    module, _, attr = ref.partition(":")
    try:
        if not deep and module not in sys.modules:
            if importlib.util.find_spec(module) is None:
                raise ModuleNotFoundError("No module named %r" % module)
            return None, ""
        obj = importlib.import_module(module)
        for part in attr.split(".") if attr else ():
            obj = getattr(obj, part)
    except KeyboardInterrupt:
        raise
    except BaseException as exc:  # noqa: BLE001 - any failure of a plugin's module is a problem of it
        text = " ".join(str(exc).split())
        return None, "%s: %s" % (type(exc).__name__, text[:300]) if text else type(exc).__name__
    return obj, ""


def lacks(obj, methods):
    """The names of ``methods`` (an interface's abstract methods) that ``obj`` has not."""
    return [m for m in methods if not hasattr(obj, m)]


def component_problem(factory, config, interface, deep_factory, deep_config):
    """"" or what is wrong with a component's factory and config class ("; " between the two).
    ``interface``: (name, abstract methods) of its kind's interface, or None."""
    problems = []
    obj, error = ref_problem(factory, deep_factory)
    if error:
        problems.append("cannot import its factory %r (%s)" % (factory, error))
    elif obj is not None and not callable(obj):
        problems.append("its factory %r is %s, not a class or function" % (factory, type(obj).__name__))
    elif isinstance(obj, type) and interface is not None:
        missing = lacks(obj, interface[1])
        abstract = sorted(getattr(obj, "__abstractmethods__", None) or ())
        if missing:
            problems.append("its factory %r is not a %s: it neither subclasses egoframe.interfaces.%s nor has %s"
                            % (factory, interface[0], interface[0], ", ".join(m + "()" for m in missing)))
        elif abstract:
            problems.append("its factory %r is an abstract %s: it does not implement %s"
                            % (factory, interface[0], ", ".join(m + "()" for m in abstract)))
    if config is not None:
        cls, error = ref_problem(config, deep_config)
        if error:
            problems.append("cannot import its config class %r (%s)" % (config, error))
        elif cls is not None and not (isinstance(cls, type) and getattr(cls, "__attrs_attrs__", None) is not None):
            problems.append("its config %r is not an attrs class (declare it with @attrs.frozen and egoframe.config.field, "
                            "see CONTRIBUTING.md)" % (config,))
    return "; ".join(problems)
'''
_CHECKS: dict[str, Any] = {}
exec(compile(_CHECKS_CODE, "<egoframe.registry checks>", "exec"), _CHECKS)  # noqa: S102 - our own text

#: kind → (interface name, its abstract methods): what a factory class must have
INTERFACES: dict[str, tuple[str, tuple[str, ...]]] = {
    kind: (cls.__name__, tuple(sorted(getattr(cls, "__abstractmethods__", ())))) for kind, cls in KINDS.items()
}


def component_problem(kind: str, factory: Any, config: Any, *, deep_factory: bool = False, deep_config: bool = False) -> str:
    """"" or what is wrong with a component's factory and config class (module docstring).
    ``deep_factory`` / ``deep_config``: import the reference even where its module is not
    imported yet (else such a module is only looked for)."""
    return _CHECKS["component_problem"](factory, config, INTERFACES.get(kind), deep_factory, deep_config)


def resolve(ref: Any) -> Any:
    """Resolve ``"module:attr"`` to the object (objects are returned unchanged)."""
    if not isinstance(ref, str):
        return ref
    module, _, attr = ref.partition(":")
    obj = importlib.import_module(module)
    for part in attr.split(".") if attr else []:
        obj = getattr(obj, part)
    return obj


@attrs.frozen
class Component:
    """One registered component."""

    kind: str
    name: str
    factory: Any
    config: Any
    description: str
    plugin: str  # entry-point name (or the name given to register_module)
    distribution: str
    version: str
    #: known from the probe subprocess only: its plugin is imported here on ``Registry.get``
    #: (``factory`` and ``config`` are then "module:attr" texts, for display)
    deferred: bool = False
    #: "" or why the component cannot be used (module docstring): ``egoframe plugins`` lists it
    #: as broken, :meth:`Registry.get` refuses it
    problem: str = ""

    def who(self) -> str:
        """``texture 'grass' (plugin 'textures', egoframe 0.1.0)`` for messages."""
        return f"{self.kind.replace('_', ' ')} '{self.name}' (plugin '{self.plugin}', {self.distribution} {self.version})"

    def broken_message(self) -> str:
        """The one-line error of a broken component: what is wrong and what to do."""
        return (f"{self.who()} is broken: {self.problem}; fix plugin '{self.plugin}' (its egoframe_register hook or "
                f"the code it names) or reinstall {self.distribution}, or leave {self.kind.replace('_', ' ')} '{self.name}' "
                "out of the scenario")

    def config_class(self) -> type | None:
        return None if self.config is None else resolve(self.config)

    def factory_callable(self) -> Callable[..., Any]:
        return resolve(self.factory)


@attrs.frozen
class PluginStatus:
    """A loaded (or broken) plugin module, for ``egoframe plugins``."""

    plugin: str
    distribution: str
    version: str
    status: str  # "ok" or "broken"
    error: str = ""


class Registrar:
    """The object handed to a plugin's ``egoframe_register`` hook."""

    def __init__(self, registry: Registry, plugin: str, distribution: str, version: str, *, deferred: bool = False):
        self._registry = registry
        self._plugin = plugin
        self._distribution = distribution
        self._version = version
        self._deferred = deferred
        #: an installed plugin's (an entry point's) components are checked as they are added
        self._checked = (plugin, distribution) in registry._installed

    def add(self, kind: str, name: str, factory: Any, *, config: Any = None, description: str = "") -> None:
        self._add(kind, name, factory, config, description, None)

    def _add(self, kind: str, name: str, factory: Any, config: Any, description: str, problem: str | None) -> None:
        """``problem``: what the probe subprocess found (a deferred component), or None: check it here."""
        if kind not in KINDS:
            raise PluginError(f"plugin '{self._plugin}' registers unknown kind '{kind}'; known kinds: {', '.join(KINDS)}")
        if not isinstance(name, str) or not name.isidentifier():
            raise PluginError(f"plugin '{self._plugin}': component name {name!r} must be an identifier")
        if problem is None:
            problem = component_problem(kind, factory, config) if self._checked and not self._deferred else ""
        comp = Component(kind, name, factory, config, description, self._plugin, self._distribution, self._version, self._deferred,
                         str(problem or ""))
        self._registry._add(comp)

    def add_stage(self, stage: Any) -> None:
        """Register a pipeline stage (a :class:`~egoframe.stage_def.StageDef` or a mapping of its fields)."""
        from .stage_def import stage_from

        self._registry._add_stage(stage_from(stage, self._plugin, self._distribution, self._version, deferred=self._deferred))


class Registry:
    """Components by (kind, name), plus the status of every plugin module."""

    def __init__(self) -> None:
        self.pm = pluggy.PluginManager("egoframe")
        self.pm.add_hookspecs(hookspecs)
        self._components: dict[tuple[str, str], Component] = {}
        self._conflicts: dict[tuple[str, str], list[Component]] = {}
        #: pipeline stages by name (registration order), and names claimed more than once
        self._stages: dict[str, Any] = {}
        self._stage_conflicts: dict[str, list[Any]] = {}
        self.plugins: list[PluginStatus] = []
        #: probed plugins not imported in this process yet: (plugin, distribution) → entry point
        self._deferred: dict[tuple[str, str], EntryPoint] = {}
        #: (plugin, distribution) of the plugins loaded from entry points: their components are checked
        self._installed: set[tuple[str, str]] = set()
        #: (kind, name) of the components :meth:`verify` has checked
        self._verified: set[tuple[str, str]] = set()

    # ------------------------------------------------------------------ loading
    @classmethod
    def from_entry_points(
        cls, *, strict: bool | None = None, autoload: bool | None = None, timeout: float | None = None
    ) -> Registry:
        """The registry of the installed entry points (module docstring).

        ``timeout``: seconds each third-party plugin may take in the probe subprocess
        (default ``EGOFRAME_PLUGIN_TIMEOUT``, 10 s); ``0`` imports them here, unprobed."""
        reg = cls()
        strict = _truthy("EGOFRAME_STRICT_PLUGINS") if strict is None else strict
        autoload = not _truthy("EGOFRAME_DISABLE_PLUGIN_AUTOLOAD") if autoload is None else autoload
        timeout = plugin_timeout() if timeout is None else float(timeout)
        eps = []
        for ep in sorted(entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name):
            dist = ep.dist.name if ep.dist is not None else "?"
            if not autoload and dist != BUILTIN_DISTRIBUTION:
                continue
            eps.append(ep)
        probed = [ep for ep in eps if timeout > 0 and _needs_probe(ep)]
        probe = PluginProbe(probed, timeout) if probed else None  # runs while the built-ins load
        for ep in eps:
            if probe is None or ep not in probed:
                reg.load_entry_point(ep)
        if probe is not None:
            for ep, outcome in zip(probed, probe.outcomes(), strict=True):
                reg._apply_probe(ep, outcome)
        reg.plugins.sort(key=lambda p: (p.plugin, p.distribution))
        if strict:
            broken = [f"{p.plugin} ({p.distribution}): {p.error}" for p in reg.plugins if p.status != "ok"]
            broken += [f"{c.plugin} ({c.distribution}): {c.kind} '{c.name}': {c.problem}" for c in reg.components() if c.problem]
            if broken:
                raise PluginError(f"broken plugins (EGOFRAME_STRICT_PLUGINS is set): {'; '.join(broken)}")
        return reg

    def _apply_probe(self, ep: EntryPoint, outcome: dict[str, Any]) -> None:
        """Record what the probe subprocess found for ``ep``: its components (deferred), or
        why it is broken; an entry point the probe could not check is imported here."""
        dist = ep.dist.name if ep.dist is not None else "?"
        version = ep.dist.version if ep.dist is not None else "?"
        if outcome["event"] == "unchecked":
            self.load_entry_point(ep)
            return
        if outcome["event"] != "ok":
            self.plugins.append(PluginStatus(ep.name, dist, version, "broken", outcome["error"]))
            return
        self._installed.add((ep.name, dist))
        try:
            _warn_api(outcome.get("api"), ep.name, dist)
            registrar = Registrar(self, ep.name, dist, version, deferred=True)
            for kind, name, factory, config, description, *problem in outcome["components"]:
                registrar._add(kind, name, factory, config, description, problem[0] if problem else "")
            for row in outcome.get("stages") or ():
                registrar.add_stage(row)
        except Exception as exc:  # noqa: BLE001 - same isolation as an in-process registration
            self._forget(ep.name, dist)  # no half-registered plugin
            self.plugins.append(PluginStatus(ep.name, dist, version, "broken", f"{type(exc).__name__}: {exc}"))
            return
        self._deferred[(ep.name, dist)] = ep
        self.plugins.append(PluginStatus(ep.name, dist, version, "ok"))

    def _forget(self, plugin: str, distribution: str) -> None:
        """Drop the deferred components and the status of a probed plugin."""
        mine = lambda c: c.deferred and c.plugin == plugin and c.distribution == distribution  # noqa: E731
        for key in [k for k, c in self._components.items() if mine(c)]:
            del self._components[key]
        for key, comps in list(self._conflicts.items()):
            rest = [c for c in comps if not mine(c)]
            if len(rest) == len(comps):
                continue
            del self._conflicts[key]
            if len(rest) == 1:
                self._components[key] = rest[0]
            elif rest:
                self._conflicts[key] = rest
        self._drop_stages(mine)
        self.plugins = [p for p in self.plugins if (p.plugin, p.distribution) != (plugin, distribution)]

    def _materialize(self, plugin: str, distribution: str) -> None:
        """Import a probed plugin in this process, replacing its deferred components."""
        ep = self._deferred.pop((plugin, distribution), None)
        if ep is None:
            return
        self._forget(plugin, distribution)
        self.load_entry_point(ep)

    def load_all(self) -> None:
        """Import every probed plugin in this process (normally each is imported when one of
        its components is looked up)."""
        for plugin, distribution in list(self._deferred):
            self._materialize(plugin, distribution)

    def load_entry_point(self, ep: EntryPoint) -> None:
        dist = ep.dist.name if ep.dist is not None else "?"
        version = ep.dist.version if ep.dist is not None else "?"
        self._installed.add((ep.name, dist))
        try:
            module = ep.load()
        except BaseException as exc:  # noqa: BLE001 - isolate any failure of a plugin import
            if isinstance(exc, KeyboardInterrupt):
                raise
            self.plugins.append(PluginStatus(ep.name, dist, version, "broken", f"import failed: {type(exc).__name__}: {exc}"))
            return
        self.register_module(module, ep.name, dist, version)

    def register_module(self, module: Any, plugin: str, distribution: str = "?", version: str = "?") -> None:
        """Register one plugin module (or object) carrying hook implementations."""
        try:
            self.pm.register(module, name=plugin)
        except Exception as exc:  # noqa: BLE001
            self.plugins.append(PluginStatus(plugin, distribution, version, "broken", f"invalid hooks: {exc}"))
            return
        try:
            _warn_api(self._call_one(module, "egoframe_api_version"), plugin, distribution)
            registrar = Registrar(self, plugin, distribution, version)
            before = set(self._components)
            try:
                self._call_one(module, "egoframe_register", registrar=registrar)
                stages = self._call_one(module, "egoframe_stages")
                if stages is not None and not isinstance(stages, list | tuple):
                    raise PluginError(f"plugin '{plugin}': egoframe_stages must return a list of stages, got {type(stages).__name__}")
                for stage in stages or ():
                    registrar.add_stage(stage)
            except Exception:
                for key in set(self._components) - before:  # no half-registered plugin
                    del self._components[key]
                self._drop_stages(lambda s: not s.deferred and s.plugin == plugin and s.distribution == distribution)
                raise
        except Exception as exc:  # noqa: BLE001
            self.pm.unregister(module)
            self.plugins.append(PluginStatus(plugin, distribution, version, "broken", f"{type(exc).__name__}: {exc}"))
            return
        self.plugins.append(PluginStatus(plugin, distribution, version, "ok"))

    def _call_one(self, module: Any, hook: str, **kwargs: Any) -> Any:
        caller = self.pm.subset_hook_caller(hook, remove_plugins=[p for p in self.pm.get_plugins() if p is not module])
        result = caller(**kwargs)
        if isinstance(result, list):
            return result[0] if result else None
        return result

    def _add(self, comp: Component) -> None:
        key = (comp.kind, comp.name)
        if key in self._conflicts:
            self._conflicts[key].append(comp)
            return
        if key in self._components:
            first = self._components.pop(key)
            self._conflicts[key] = [first, comp]
            return
        self._components[key] = comp

    def _add_stage(self, stage: Any) -> None:
        name = stage.name
        if name in self._stage_conflicts:
            self._stage_conflicts[name].append(stage)
        elif name in self._stages:
            self._stage_conflicts[name] = [self._stages.pop(name), stage]
        else:
            self._stages[name] = stage

    def _drop_stages(self, which: Callable[[Any], bool]) -> None:
        """Forget the stages ``which`` selects (a plugin's, when it is forgotten or fails)."""
        for name in [n for n, s in self._stages.items() if which(s)]:
            del self._stages[name]
        for name, claims in list(self._stage_conflicts.items()):
            rest = [s for s in claims if not which(s)]
            if len(rest) == len(claims):
                continue
            del self._stage_conflicts[name]
            if len(rest) == 1:
                self._stages[name] = rest[0]
            elif rest:
                self._stage_conflicts[name] = rest

    # ------------------------------------------------------------------ lookup
    def stages(self) -> list[Any]:
        """Every registered pipeline stage (:class:`~egoframe.stage_def.StageDef`) not in conflict,
        in priority order: the built-in distribution's first, then by plugin name, each plugin's
        in its own order (the pipeline orders them by their inputs: :func:`~egoframe.stage_def.order_stages`)."""
        return sorted(self._stages.values(), key=lambda s: (s.distribution != BUILTIN_DISTRIBUTION, s.plugin))

    def stage_conflicts(self) -> dict[str, list[Any]]:
        """Stage name → every definition claiming it (two plugins, or one plugin twice)."""
        return {k: list(v) for k, v in self._stage_conflicts.items()}

    def stage(self, name: str) -> Any:
        """The stage ``name``, its plugin imported in this process if only the probe had seen it."""
        if name in self._stage_conflicts:
            who = " and ".join(f"'{s.plugin}' ({s.distribution} {s.version})" for s in self._stage_conflicts[name])
            raise PluginError(f"stage '{name}' is registered by more than one plugin: {who}; uninstall or disable one")
        if name not in self._stages:
            raise PluginError(unknown_message("stage", name, list(self._stages)))
        stage = self._stages[name]
        if stage.deferred:
            self._materialize(stage.plugin, stage.distribution)
            return self.stage(name)
        return stage

    def names(self, kind: str) -> list[str]:
        return sorted(n for (k, n) in self._components if k == kind)

    def components(self, kind: str | None = None) -> list[Component]:
        return sorted(
            (c for c in self._components.values() if kind is None or c.kind == kind),
            key=lambda c: (c.kind, c.name),
        )

    def conflicts(self) -> dict[tuple[str, str], list[Component]]:
        return dict(self._conflicts)

    def get(self, kind: str, name: str) -> Component:
        if kind not in KINDS:
            raise PluginError(f"unknown component kind '{kind}'; known: {', '.join(KINDS)}")
        key = (kind, name)
        if key in self._conflicts:
            who = " and ".join(f"'{c.plugin}' ({c.distribution} {c.version})" for c in self._conflicts[key])
            raise PluginError(f"{kind} '{name}' is registered by more than one plugin: {who}; uninstall or disable one")
        if key not in self._components:
            msg = unknown_message(kind, name, self.names(kind))
            broken = [p for p in self.plugins if p.status != "ok"]
            if broken:
                msg += "; not loaded (broken): " + "; ".join(f"plugin '{p.plugin}' ({p.distribution}): {p.error}" for p in broken)
            raise PluginError(msg)
        comp = self._components[key]
        if comp.problem:  # (a probed plugin's: known without importing it here)
            raise PluginError(comp.broken_message())
        if comp.deferred:  # probed in a subprocess: import its plugin here, now that it is needed
            self._materialize(comp.plugin, comp.distribution)
            return self.get(kind, name)
        return comp

    def verify(self, kind: str, name: str) -> Component:
        """:meth:`get`, with the component of an installed plugin checked in full (module
        docstring): its config class imported, and a third-party plugin's factory; a
        :class:`PluginError` naming the component, its plugin and what to do when one cannot be
        used. What a command a scenario uses goes through (:meth:`config_class`, :meth:`build`)."""
        comp = self.get(kind, name)
        key = (kind, name)
        if key in self._verified or (comp.plugin, comp.distribution) not in self._installed:
            return comp
        problem = component_problem(kind, comp.factory, comp.config, deep_factory=comp.distribution != BUILTIN_DISTRIBUTION, deep_config=True)
        self._verified.add(key)
        if problem:
            comp = attrs.evolve(comp, problem=problem)
            self._components[key] = comp
            raise PluginError(comp.broken_message())
        return comp

    def config_class(self, kind: str, name: str) -> type | None:
        return self.verify(kind, name).config_class()

    def code_identity(self, kind: str, name: str) -> dict[str, Any] | None:
        """What identifies the code of ``kind``/``name`` in stage keys: its distribution, version
        and (for built-in and locally installed plugins) a hash of its package's source files
        (:mod:`egoframe.code_identity`). Imports nothing: a probed plugin stays deferred. None
        for an unknown or conflicting name (the stage that builds it reports that)."""
        from .code_identity import component_identity

        comp = self._components.get((kind, name))
        if comp is None:
            return None
        return component_identity(comp.distribution, comp.version, comp.factory, comp.config)

    def build(self, kind: str, name: str, config: Any = None) -> Any:
        """Instantiate a component; ``config`` is an instance of its config class, a mapping
        (structured and validated) or None (the defaults)."""
        from .config import structure_or_raise

        comp = self.verify(kind, name)
        cfg_cls = comp.config_class()
        if cfg_cls is not None and not isinstance(config, cfg_cls):
            config = structure_or_raise(config or {}, cfg_cls, what=f"{kind} '{name}' configuration")
        try:
            factory = comp.factory_callable()
        except Exception as exc:  # noqa: BLE001 - a plugin's module: one clear error, also from a worker
            raise PluginError(attrs.evolve(comp, problem=f"cannot import its factory {comp.factory!r} "
                                                         f"({type(exc).__name__}: {exc})").broken_message()) from None
        obj = factory(config) if cfg_cls is not None else factory()
        interface = KINDS[kind]
        if (comp.plugin, comp.distribution) in self._installed and not isinstance(obj, interface):
            missing = _CHECKS["lacks"](obj, INTERFACES[kind][1])
            if missing:
                raise PluginError(attrs.evolve(comp, problem=(
                    f"its factory {comp.factory!r} does not produce a {interface.__name__}: it returned "
                    f"{type(obj).__name__}, which lacks {', '.join(m + '()' for m in missing)}")).broken_message())
        try:
            obj.name = name
        except AttributeError:
            pass
        return obj


def _warn_api(api: Any, plugin: str, distribution: str) -> None:
    if api is not None and api != HOOK_API_VERSION:
        warnings.warn(
            f"plugin '{plugin}' ({distribution}) was written for egoframe hook API {api}, "
            f"this egoframe provides {HOOK_API_VERSION}; it may not work",
            stacklevel=3,
        )


def unknown_message(kind: str, name: str, known: Iterable[str]) -> str:
    known = sorted(known)
    label = kind.replace("_", " ")
    msg = f"unknown {label} '{name}'; known: {', '.join(known) if known else '(none installed)'}"
    close = difflib.get_close_matches(str(name), known, n=1)
    if close:
        msg += f"; did you mean '{close[0]}'?"
    return msg


# ---------------------------------------------------------------------- the probe subprocess
def _needs_probe(ep: EntryPoint) -> bool:
    """A third-party entry point whose module is not imported in this process yet."""
    dist = ep.dist.name if ep.dist is not None else "?"
    return dist != BUILTIN_DISTRIBUTION and ep.module not in sys.modules


# Runs in the probe subprocess (``python -c``). It imports only pluggy and egoframe's hook
# module, then each entry point in turn, and reports on a private copy of stdout: one JSON
# line per event ("ready", "start", "imported", "ok" | "error", "done"). File descriptor 1
# points to /dev/null, so a plugin printing at import cannot garble the report.
_PROBE_CODE = _CHECKS_CODE + r"""
import json, os, sys
spec = json.loads(sys.argv[1])
sys.path[:] = spec["path"]
out = os.dup(1)
null = os.open(os.devnull, os.O_RDWR)
os.dup2(null, 0)
os.dup2(null, 1)

def send(**msg):
    os.write(out, (json.dumps(msg) + "\n").encode())

def ref(obj):
    if obj is None or isinstance(obj, str):
        return obj
    module, qual = getattr(obj, "__module__", None), getattr(obj, "__qualname__", None)
    if isinstance(module, str) and isinstance(qual, str):
        return module + ":" + qual
    return "<%s object>" % type(obj).__name__

import importlib.metadata as md
import pluggy
from egoframe import hookspecs
send(event="ready")
for name, value in spec["eps"]:
    send(event="start", name=name)
    try:
        module = md.EntryPoint(name, value, spec["group"]).load()
    except BaseException as exc:
        send(event="error", name=name, error="import failed: %s: %s" % (type(exc).__name__, exc))
        continue
    send(event="imported", name=name)
    pm = pluggy.PluginManager("egoframe")
    pm.add_hookspecs(hookspecs)
    try:
        pm.register(module, name=name)
    except Exception as exc:
        send(event="error", name=name, error="invalid hooks: %s" % (exc,))
        continue
    rows = []
    stages = []

    def plain(value):
        if value is None or isinstance(value, (bool, int, float, str)):
            return value
        if isinstance(value, (list, tuple)):
            return [plain(v) for v in value]
        return ref(value) if callable(value) else repr(value)

    def stage_row(item):
        if isinstance(item, dict):
            return {str(k): (ref(v) if k in ("run", "enabled", "config") else plain(v)) for k, v in item.items()}
        if not hasattr(item, "name") or not hasattr(item, "run"):
            raise TypeError("egoframe_stages returned %s %r, not a StageDef (egoframe.stage_def)" % (type(item).__name__, item))
        row = {}
        for k in ("name", "run", "inputs", "reads", "doc", "enabled", "config", "final", "replicate"):
            if hasattr(item, k):
                v = getattr(item, k)
                row[k] = ref(v) if k in ("run", "enabled", "config") else plain(v)
        return row

    class Recorder:
        def add(self, kind, name, factory, *, config=None, description=""):
            interface = spec["interfaces"].get(kind) if isinstance(kind, str) else None
            problem = component_problem(factory, config, interface, False, False)
            rows.append([kind, name, ref(factory), ref(config), str(description), problem])

        def add_stage(self, stage):
            stages.append(stage_row(stage))

    try:
        api = pm.hook.egoframe_api_version()
        recorder = Recorder()
        pm.hook.egoframe_register(registrar=recorder)
        for result in pm.hook.egoframe_stages():
            if not isinstance(result, (list, tuple)):
                raise TypeError("egoframe_stages must return a list of stages, got %s" % type(result).__name__)
            for item in result:
                recorder.add_stage(item)
    except Exception as exc:
        send(event="error", name=name, error="%s: %s" % (type(exc).__name__, exc))
        continue
    send(event="ok", name=name, api=api if api is None or isinstance(api, int) else repr(api), components=rows, stages=stages)
send(event="done")
os._exit(0)
"""


class PluginProbe:
    """Imports and registers entry points in a subprocess, each under a time limit.

    Started by the constructor (so the caller can do other work meanwhile); :meth:`outcomes`
    waits and returns, per entry point, ``{"event": "ok", "api": ..., "components": [...]}``,
    ``{"event": "error", "error": "..."}`` (raised, timed out, or the process ended while
    importing or registering) or ``{"event": "unchecked"}`` (the probe itself could not
    run: import that entry point here, as without a probe). A probe that hangs or dies is
    killed and a fresh one goes on with the entry points after it.
    """

    def __init__(self, eps: list[EntryPoint], timeout: float):
        self.eps = list(eps)
        self.timeout = float(timeout)
        self._results: dict[int, dict[str, Any]] = {}
        self._proc: subprocess.Popen | None = None
        self._lines: queue.Queue = queue.Queue()
        self._todo: list[int] = list(range(len(self.eps)))
        self._start()

    def _start(self) -> None:
        spec = {
            "path": list(sys.path),
            "group": ENTRY_POINT_GROUP,
            "interfaces": INTERFACES,
            "eps": [[self.eps[i].name, self.eps[i].value] for i in self._todo],
        }
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-c", _PROBE_CODE, json.dumps(spec)],
                stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                start_new_session=hasattr(os, "setsid"),
            )
        except OSError:
            self._proc = None
            return
        self._lines = queue.Queue()
        threading.Thread(target=self._read, args=(self._proc.stdout, self._lines), daemon=True, name="egoframe-plugin-probe").start()

    @staticmethod
    def _read(stream, lines: queue.Queue) -> None:
        try:
            for raw in stream:
                lines.put(raw)
        finally:
            lines.put(None)

    def _kill(self) -> int | None:
        proc = self._proc
        self._proc = None
        if proc is None:
            return None
        if proc.poll() is None:
            try:
                if hasattr(os, "killpg"):
                    os.killpg(proc.pid, signal.SIGKILL)  # its own session: the probe and anything it started
                else:  # pragma: no cover - not POSIX
                    proc.kill()
            except OSError:
                pass
        try:
            return proc.wait(timeout=10)
        except subprocess.TimeoutExpired:  # pragma: no cover - unkillable
            return None

    def outcomes(self) -> list[dict[str, Any]]:
        try:
            while self._todo:
                if self._proc is None:
                    for i in self._todo:
                        self._results[i] = {"event": "unchecked"}
                    break
                self._run_one_process()
        finally:  # Ctrl-C while waiting: the probe (in its own session) must not outlive us
            self._kill()
        return [self._results[i] for i in range(len(self.eps))]

    def _run_one_process(self) -> None:
        """Follow the current probe until it is done, hangs or ends; record what it reported."""
        current: int | None = None  # index into self.eps of the entry point being imported
        phase = "importing"
        ready = False
        progressed = False  # an entry point got a result from this process
        deadline = time.monotonic() + max(PROBE_STARTUP_TIMEOUT, self.timeout)
        names = {self.eps[i].name: i for i in self._todo}
        while True:
            try:
                raw = self._lines.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                raw = "timeout"
            if raw == "timeout" or raw is None:
                ended = raw is None
                code = self._kill()
                if current is None:
                    if not ready or not progressed:
                        # the probe could not start (or could not get to the next entry point):
                        # those left are imported here, as without a probe
                        for i in self._todo:
                            self._results[i] = {"event": "unchecked"}
                        self._todo = []
                    self._start_if_needed()  # (ended between two entry points: a fresh probe goes on)
                    return
                if ended:
                    error = f"the process {_exit_text(code)} while {phase}"
                else:
                    error = f"{'import' if phase == 'importing' else 'registration'} timed out after {self.timeout:g} s"
                self._done(current, {"event": "error", "error": error})
                self._start_if_needed()
                return
            try:
                msg = json.loads(raw)
            except ValueError:
                continue
            event = msg.get("event")
            if event == "ready":
                ready = True
                deadline = time.monotonic() + self.timeout
            elif event == "start":
                current = names.get(msg.get("name"))
                phase = "importing"
                deadline = time.monotonic() + self.timeout
            elif event == "imported":
                phase = "registering"
            elif event in ("ok", "error"):
                i = names.get(msg.get("name"))
                if i is not None:
                    self._done(i, msg)
                    progressed = True
                current = None
                deadline = time.monotonic() + self.timeout
            elif event == "done":
                self._kill()
                for i in self._todo:  # (none, unless the names were not unique)
                    self._results[i] = {"event": "unchecked"}
                self._todo = []
                return

    def _done(self, i: int, outcome: dict[str, Any]) -> None:
        self._results[i] = outcome
        if i in self._todo:
            self._todo.remove(i)

    def _start_if_needed(self) -> None:
        self._proc = None
        if self._todo:
            self._start()


def _exit_text(code: int | None) -> str:
    if code is None:
        return "ended"
    if code < 0:
        try:
            return f"was killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"was killed by signal {-code}"
    return f"exited (os._exit({code}))"


_DEFAULT: Registry | None = None


def default_registry(refresh: bool = False) -> Registry:
    """The process-wide registry loaded from entry points (cached)."""
    global _DEFAULT
    if _DEFAULT is None or refresh:
        _DEFAULT = Registry.from_entry_points()
    return _DEFAULT
