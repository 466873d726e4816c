"""The plugin registry: loads entry points in isolation and looks components up by kind and name.

* Each entry point of the ``egoframe`` group is imported and registered on its own; one that
  raises is kept as a *broken* plugin with its error, and the others keep working.
  ``EGOFRAME_STRICT_PLUGINS=1`` turns any broken plugin into an error.
* ``EGOFRAME_DISABLE_PLUGIN_AUTOLOAD=1`` loads only the built-in plugins (those of the
  ``egoframe`` distribution itself).
* Two components claiming the same kind and name: the second is refused, the name is marked
  conflicting, and looking it up raises an error naming both distributions.
"""

from __future__ import annotations

import difflib
import importlib
import os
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


def _truthy(name: str) -> bool:
    return os.environ.get(name, "").strip().lower() in {"1", "true", "yes", "on"}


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

    def __init__(self, registry: Registry, plugin: str, distribution: str, version: str):
        self._registry = registry
        self._plugin = plugin
        self._distribution = distribution
        self._version = version

    def add(self, kind: str, name: str, factory: Any, *, config: Any = None, description: str = "") -> None:
        if kind not in KINDS:
            raise PluginError(f"plugin '{self._plugin}' registers unknown kind '{kind}'; known kinds: {', '.join(KINDS)}")
        if not isinstance(name, str) or not name.isidentifier():
            raise PluginError(f"plugin '{self._plugin}': component name {name!r} must be an identifier")
        comp = Component(kind, name, factory, config, description, self._plugin, self._distribution, self._version)
        self._registry._add(comp)


class Registry:
    """Components by (kind, name), plus the status of every plugin module."""

    def __init__(self) -> None:
        self.pm = pluggy.PluginManager("egoframe")
        self.pm.add_hookspecs(hookspecs)
        self._components: dict[tuple[str, str], Component] = {}
        self._conflicts: dict[tuple[str, str], list[Component]] = {}
        self.plugins: list[PluginStatus] = []

    # ------------------------------------------------------------------ loading
    @classmethod
    def from_entry_points(cls, *, strict: bool | None = None, autoload: bool | None = None) -> Registry:
        reg = cls()
        strict = _truthy("EGOFRAME_STRICT_PLUGINS") if strict is None else strict
        autoload = not _truthy("EGOFRAME_DISABLE_PLUGIN_AUTOLOAD") if autoload is None else autoload
        for ep in sorted(entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name):
            dist = ep.dist.name if ep.dist is not None else "?"
            if not autoload and dist != BUILTIN_DISTRIBUTION:
                continue
            reg.load_entry_point(ep)
        if strict:
            broken = [p for p in reg.plugins if p.status != "ok"]
            if broken:
                lines = "; ".join(f"{p.plugin} ({p.distribution}): {p.error}" for p in broken)
                raise PluginError(f"broken plugins (EGOFRAME_STRICT_PLUGINS is set): {lines}")
        return reg

    def load_entry_point(self, ep: EntryPoint) -> None:
        dist = ep.dist.name if ep.dist is not None else "?"
        version = ep.dist.version if ep.dist is not None else "?"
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
            api = self._call_one(module, "egoframe_api_version")
            if api is not None and api != HOOK_API_VERSION:
                warnings.warn(
                    f"plugin '{plugin}' ({distribution}) was written for egoframe hook API {api}, "
                    f"this egoframe provides {HOOK_API_VERSION}; it may not work",
                    stacklevel=2,
                )
            registrar = Registrar(self, plugin, distribution, version)
            before = set(self._components)
            try:
                self._call_one(module, "egoframe_register", registrar=registrar)
            except Exception:
                for key in set(self._components) - before:  # no half-registered plugin
                    del self._components[key]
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

    # ------------------------------------------------------------------ lookup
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
            raise PluginError(unknown_message(kind, name, self.names(kind)))
        return self._components[key]

    def config_class(self, kind: str, name: str) -> type | None:
        return self.get(kind, name).config_class()

    def build(self, kind: str, name: str, config: Any = None) -> Any:
        """Instantiate a component; ``config`` is an instance of its config class, a mapping
        (structured and validated) or None (the defaults)."""
        from .config import structure_or_raise

        comp = self.get(kind, name)
        cfg_cls = comp.config_class()
        if cfg_cls is not None and not isinstance(config, cfg_cls):
            config = structure_or_raise(config or {}, cfg_cls, what=f"{kind} '{name}' configuration")
        obj = comp.factory_callable()(config) if cfg_cls is not None else comp.factory_callable()()
        try:
            obj.name = name
        except AttributeError:
            pass
        return obj


def unknown_message(kind: str, name: str, known: Iterable[str]) -> str:
    known = sorted(known)
    label = kind.replace("_", " ")
    msg = f"unknown {label} '{name}'; known: {', '.join(known) if known else '(none installed)'}"
    close = difflib.get_close_matches(str(name), known, n=1)
    if close:
        msg += f"; did you mean '{close[0]}'?"
    return msg


_DEFAULT: Registry | None = None


def default_registry(refresh: bool = False) -> Registry:
    """The process-wide registry loaded from entry points (cached)."""
    global _DEFAULT
    if _DEFAULT is None or refresh:
        _DEFAULT = Registry.from_entry_points()
    return _DEFAULT
