"""Contract checks every plugin's configuration must pass, whatever its kind."""

from __future__ import annotations

import pickle
from collections.abc import Callable
from typing import Any

import attrs

from ..config import structure, unstructure
from ..errors import ConfigError
from ..registry import Registry, default_registry


def make_factory(kind: str, name: str, config: Any = None, registry: Registry | None = None) -> Callable[[], Any]:
    """A zero-argument factory building ``kind``/``name`` through the registry."""
    reg = registry or default_registry()

    def factory():
        return reg.build(kind, name, config)

    return factory


def check_plugin_config(
    kind: str, name: str, registry: Registry | None = None, *, bad: dict[str, Any] | None = None, example: dict[str, Any] | None = None
) -> None:
    """The component is registered, its config class is a frozen attrs class whose every
    field has a help text (and a default, unless ``example`` gives a value for it), it
    round-trips through (un)structure and pickle, unknown keys are refused with the key
    named, and ``bad`` (key → invalid value) values are refused with the key named."""
    reg = registry or default_registry()
    comp = reg.get(kind, name)
    cls = comp.config_class()
    if cls is None:
        return
    assert attrs.has(cls), f"{kind} '{name}': config {cls!r} is not an attrs class"
    assert getattr(cls, "__attrs_attrs__", None) is not None
    for f in attrs.fields(cls):
        assert f.metadata.get("help"), f"{kind} '{name}': config field '{f.name}' has no help text (use egoframe.config.field)"
        assert f.default is not attrs.NOTHING or f.name in (example or {}), (
            f"{kind} '{name}': config field '{f.name}' has no default (pass example={{'{f.name}': ...}} if it is required)"
        )
    default, problems = structure(dict(example or {}), cls)
    assert not problems, f"{kind} '{name}': the example config is invalid: {problems}"
    fields = attrs.fields(cls)
    if fields:
        try:
            setattr(default, fields[0].name, getattr(default, fields[0].name))
        except attrs.exceptions.FrozenInstanceError:
            pass
        else:
            raise AssertionError(f"{kind} '{name}': config class must be frozen (@attrs.frozen)")
    data = unstructure(default)
    again, problems = structure(data, cls)
    assert not problems, f"{kind} '{name}': default config does not round-trip: {problems}"
    assert again == default, f"{kind} '{name}': round-trip changed the config: {default} != {again}"
    assert pickle.loads(pickle.dumps(default)) == default
    _, problems = structure({**data, "no_such_key_xyz": 1}, cls)
    assert problems, f"{kind} '{name}': an unknown key was accepted"
    assert any("no_such_key_xyz" in str(p) + m for p, m in problems), f"{kind} '{name}': an unknown key was accepted"
    for key, value in (bad or {}).items():
        _, problems = structure({**data, key: value}, cls)
        assert any(key in p for p, _ in problems), f"{kind} '{name}': invalid {key}={value!r} was accepted"
        try:
            reg.build(kind, name, {**(example or {}), key: value})
        except ConfigError as exc:
            assert key in str(exc)
        else:
            raise AssertionError(f"{kind} '{name}': build accepted invalid {key}={value!r}")
