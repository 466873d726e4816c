"""Structured configuration: attrs config classes, structured from plain data with cattrs.

Plugins declare their configuration as a frozen attrs class whose fields use :func:`field`
(a default, a help text and optional range/choices checks)::

    @attrs.frozen
    class RugConfig:
        size: int = field(2048, "texture side in texels", ge=64, le=8192)
        texel_size: float = field(0.0025, "metres per texel", gt=0)

:func:`structure` turns a mapping into such a class and reports *every* problem at once as
``(path, message)`` pairs: unknown keys, wrong types, out-of-range values, missing fields.
A ``float`` field takes only finite numbers (no NaN, no infinity). Give every count an
upper bound (``le=``): a scenario that validates should be one that can run.

**Cross-field rules** — a rule between fields (``elites <= candidates``, every frame sub-step
within ``substeps``, ``low <= high``) — go in the class's ``__attrs_post_init__``, which
raises :class:`CrossFieldError` (through :func:`check_cross_fields`) with one
``(key, message)`` per broken rule, keyed by the field a user should change::

    def __attrs_post_init__(self):
        check_cross_fields(
            [("elites", f"must be <= candidates ({self.candidates}), got {self.elites}")] if self.elites > self.candidates else []
        )

It runs wherever a config is made — ``egoframe validate``, every run, a damage merged into a
simulator's config, ``Registry.build`` of a mapping, a config constructed in Python — so a
scenario that validates cannot fail on such a rule later inside a worker; :func:`structure`
reports each problem at its key (``file:line: simulator.frame_substeps: …``). A plain
``ValueError("'key' must …")`` from ``__attrs_post_init__`` works too (one problem, the key
read from its message).

**Moved and renamed keys.** A config class may map the keys of older scenarios to where they
live now, relative to the class: ``MOVED_KEYS: ClassVar[dict[str, str]] = {"detect_window":
"detect.window", "objective": "score_on"}``. :func:`structure` refuses such an old key with the
hint ``unknown key 'detect_window': moved to stages.adapt.detect.window`` (``renamed to …`` when
it stays in the same section) instead of the list of valid keys.

Checks that look beyond the values (a file exists and is a picture, a folder stays inside
the project) do not belong in a validator, which runs whenever a config is built; a config
class may define ``scenario_checks(self) -> [(key path, message)]``, which
:mod:`egoframe.scenario` runs when a scenario is validated.
"""

from __future__ import annotations

import difflib
import enum
import math
import re
import typing
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import attrs
import cattrs
import cattrs.cols
from cattrs.gen import make_dict_structure_fn

from .errors import ConfigError

_MISSING = attrs.NOTHING


class CrossFieldError(ConfigError, ValueError):
    """Rules between fields of one config that its values break (module docstring).

    ``fields``: ``[(key path, message)]``, the key path relative to the config (a field name,
    or a dotted / tuple path into a nested config); ``problems`` (as every ConfigError's): the
    messages, each starting with its quoted key."""

    def __init__(self, problems: Sequence[tuple[Any, str]]):
        self.fields = [(tuple(k.split(".")) if isinstance(k, str) else tuple(k), str(m)) for k, m in problems]
        msgs = [f"'{'.'.join(map(str, k))}' {m}" for k, m in self.fields]
        super().__init__("; ".join(msgs), msgs)

    def __reduce__(self):  # executors send errors back from worker processes
        return (type(self), (self.fields,))


def check_cross_fields(problems: Sequence[tuple[Any, str]]) -> None:
    """Raise :class:`CrossFieldError` when ``problems`` (``[(key, message)]``) is not empty;
    call it from a config class's ``__attrs_post_init__``."""
    problems = list(problems)
    if problems:
        raise CrossFieldError(problems)


def field(
    default: Any = _MISSING,
    help: str = "",
    *,
    ge: float | None = None,
    gt: float | None = None,
    le: float | None = None,
    lt: float | None = None,
    choices: Sequence[Any] | None = None,
    factory: Any = None,
):
    """An attrs field with a help text and optional range/choice validation."""
    meta = {"help": help}
    if choices is not None:
        meta["choices"] = tuple(choices)
    for key, bound in (("ge", ge), ("gt", gt), ("le", le), ("lt", lt)):
        if bound is not None:
            meta[key] = bound
    bounds = {"ge": ge, "gt": gt, "le": le, "lt": lt}
    validator = _checker(bounds, choices) if any(v is not None for v in bounds.values()) or choices else None
    if factory is not None:
        return attrs.field(factory=factory, validator=validator, metadata=meta)
    return attrs.field(default=default, validator=validator, metadata=meta)


_OPS = {"ge": (">=", lambda v, b: v >= b), "gt": (">", lambda v, b: v > b), "le": ("<=", lambda v, b: v <= b), "lt": ("<", lambda v, b: v < b)}


def _checker(bounds: dict, choices: Sequence[Any] | None):
    """A validator for range bounds and choices; lets ``None`` through (Optional fields)
    and checks each element of a tuple."""

    def check(inst, attribute, value):
        if value is None:
            return
        for v in value if isinstance(value, tuple | list) else (value,):
            if choices is not None and v not in choices:
                msg = f"'{attribute.name}' must be one of {', '.join(map(str, choices))}: {v!r}"
                close = difflib.get_close_matches(str(v), [str(c) for c in choices], n=1)
                if close:
                    msg += f"; did you mean '{close[0]}'?"
                raise ValueError(msg)
            for key, bound in bounds.items():
                if bound is None or not isinstance(v, int | float):
                    continue
                sym, ok = _OPS[key]
                if not ok(v, bound):
                    raise ValueError(f"'{attribute.name}' must be {sym} {bound}: {v!r}")

    return check


def _make_converter() -> cattrs.Converter:
    conv = cattrs.Converter(forbid_extra_keys=True, detailed_validation=True)

    def strict_float(value, _type):
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise TypeError(f"expected a number, got {_describe(value)}{_number_hint(value)}")
        try:
            number = float(value)
        except OverflowError:
            number = math.inf
        if not math.isfinite(number):  # YAML .nan / .inf / -.inf, 1e999, an integer beyond a float
            raise TypeError(f"must be a finite number, got {_describe(value)}")
        return number

    def strict_int(value, _type):
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                return int(value)
            raise TypeError(f"expected an integer, got {_describe(value)}{_number_hint(value)}")
        return value

    def strict_bool(value, _type):
        if not isinstance(value, bool):
            raise TypeError(f"expected true or false, got {_describe(value)}")
        return value

    def strict_str(value, _type):
        if not isinstance(value, str):
            raise TypeError(f"expected a string, got {_describe(value)}")
        return value

    conv.register_structure_hook(float, strict_float)
    conv.register_structure_hook(int, strict_int)
    conv.register_structure_hook(bool, strict_bool)
    conv.register_structure_hook(str, strict_str)

    def any_hook(value, _type):
        return value

    conv.register_structure_hook(Any, any_hook)

    def mapping_guard(cls):
        inner = make_dict_structure_fn(cls, conv, _cattrs_forbid_extra_keys=True)

        def structure(value, _type):
            if not isinstance(value, Mapping):
                raise TypeError(f"expected a mapping of keys, got {_describe(value)}")
            try:
                return inner(value, _type)
            except (ValueError, cattrs.ClassValidationError) as first:
                if isinstance(first, cattrs.ClassValidationError) and not all(isinstance(e, ValueError) for e in first.exceptions):
                    raise
                # attrs stops at the first failing validator: check every field so that all
                # problems are reported at once
                errors = []
                for f in attrs.fields(cls):
                    if f.validator is None or f.name not in value:
                        continue
                    try:
                        v = conv.structure(value[f.name], f.type)
                        f.validator(None, f, v)
                    except ValueError as exc:
                        errors.append(exc)
                    except Exception:  # noqa: BLE001 - a type problem, reported by cattrs
                        continue
                if len(errors) > 1:
                    raise cattrs.ClassValidationError(f"invalid {cls.__name__}", errors, cls) from None
                raise

        return structure

    conv.register_structure_hook_factory(attrs.has, mapping_guard)

    # cattrs would make a list of letters from a string and call dict() on a list; a user who
    # writes `models: cnn` or `gaits: forward` gets the shape the key wants instead
    plain = conv.copy()  # the hooks so far: the guards below hand the value on to them

    def is_collection(t) -> bool:
        return typing.get_origin(t) in (tuple, list, set, frozenset) or t in (tuple, list, set, frozenset)

    def inner_hook(t):
        """The structuring of ``t`` past its guard, its elements going back through ``conv`` (so a
        collection nested in a collection is guarded too) where cattrs has a factory for that."""
        origin, args = typing.get_origin(t), typing.get_args(t)
        if origin is list and args:
            return cattrs.cols.list_structure_factory(t, conv)
        if origin is tuple and len(args) == 2 and args[1] is Ellipsis:
            return cattrs.cols.homogenous_tuple_structure_factory(t, conv)
        if origin in (dict, Mapping) and len(args) == 2:
            return cattrs.cols.mapping_structure_factory(t, conv)
        return plain.get_structure_hook(t)  # bare, fixed-length and set types: their elements are plain values here

    def collection_guard(t):
        inner = inner_hook(t)

        def structure(value, _type):
            if isinstance(value, str | bytes | Mapping) or not isinstance(value, Iterable):
                hint = f" (a list of one is written [{value}])" if isinstance(value, str) else ""
                raise TypeError(f"expected a list, got {_describe(value)}{hint}")
            return inner(value, _type)

        return structure

    def is_mapping_type(t) -> bool:
        return typing.get_origin(t) in (dict, Mapping) or t in (dict, Mapping)

    def dict_guard(t):
        inner = inner_hook(t)

        def structure(value, _type):
            if not isinstance(value, Mapping):
                raise TypeError(f"expected a mapping (key: value, …), got {_describe(value)}")
            return inner(value, _type)

        return structure

    conv.register_structure_hook_factory(is_collection, collection_guard)
    conv.register_structure_hook_factory(is_mapping_type, dict_guard)
    return conv


_CONVERTER = _make_converter()


_YAML11_EXPONENT = re.compile(r"([-+]?\d+)(\.\d*)?[eE]([-+]?)(\d+)")


def _number_hint(value: Any) -> str:
    """Why a number in exponent form stayed a string: YAML 1.1 reads ``1e9`` (no dot) or ``1.0e9``
    (no exponent sign) as text. Suggests the same number written so that it reads as one."""
    m = _YAML11_EXPONENT.fullmatch(value.strip()) if isinstance(value, str) else None
    if m is None:
        return ""
    whole, frac, sign, exp = m.groups()
    if frac not in (None, ".") and sign:  # YAML reads this form as a number: the value was quoted
        return " (it is quoted: drop the quotes to give a number)"
    return f" (YAML reads {value.strip()} as text: write {whole}{frac if frac and frac != '.' else '.0'}e{sign or '+'}{exp})"


def _describe(value: Any) -> str:
    if value is None:
        return "nothing (null)"
    if isinstance(value, Mapping):
        return "a mapping"
    if isinstance(value, list | tuple):
        return "a list"
    text = repr(value)
    if len(text) > 40:
        text = text[:37] + "..."
    return f"{type(value).__name__} {text}"


def structure(data: Any, cls: type, path: tuple = ()) -> tuple[Any, list[tuple[tuple, str]]]:
    """Structure ``data`` into ``cls``. Returns (instance or None, [(key path, message)])."""
    try:
        return _CONVERTER.structure(data, cls), []
    except Exception as exc:  # noqa: BLE001 - translated into user-facing problems
        problems = []
        _collect(exc, cls, path, problems, data)
        if not problems:
            problems.append((path, str(exc)))
        return None, problems


def _fields_of(cls) -> dict[str, attrs.Attribute]:
    try:
        return {f.name: f for f in attrs.fields(cls)}
    except Exception:  # noqa: BLE001
        return {}


def _collect(exc: BaseException, cls: Any, path: tuple, out: list, data: Any) -> None:
    if isinstance(exc, cattrs.ForbiddenExtraKeysError):
        known = sorted(_fields_of(exc.cl)) if exc.cl is not None else []
        moved = getattr(exc.cl, "MOVED_KEYS", None) or {}
        for key in sorted(exc.extra_fields):
            msg = f"unknown key '{key}'"
            if key in moved:
                new = str(moved[key])
                where = ".".join(map(str, path + tuple(new.split("."))))
                out.append((path + (key,), f"{msg}: {'renamed' if '.' not in new else 'moved'} to {where}"))
                continue
            if known:
                msg += f"; valid keys: {', '.join(known)}"
                close = difflib.get_close_matches(str(key), known, n=1)
                if close:
                    msg += f"; did you mean '{close[0]}'?"
            out.append((path + (key,), msg))
        return
    if isinstance(exc, cattrs.BaseValidationError):
        for sub in exc.exceptions:
            note = _note_of(sub)
            sub_path, sub_cls = path, None
            if note is not None:
                name = note.name
                sub_path = path + (name,)
                fields = _fields_of(cls)
                if name in fields:
                    sub_cls = fields[name].type
            _collect(sub, sub_cls, sub_path, out, data)
        return
    if isinstance(exc, CrossFieldError):
        out.extend((path + k, m) for k, m in exc.fields)
        return
    if isinstance(exc, KeyError):
        # cattrs notes the missing field on the error (the caller has put it on the path already)
        noted = bool(exc.args) and _note_of(exc) is not None and path[-1:] == (exc.args[0],)
        out.append((path if noted or not exc.args else path + (exc.args[0],), "required key is missing"))
        return
    if isinstance(exc, ValueError) and "must be" in str(exc):
        text = str(exc)
        m = re.match(r"'([A-Za-z_][A-Za-z0-9_]*)' must be", text)
        out.append((path + (m.group(1),) if m else path, _validator_message(text)))
        return
    if isinstance(exc, TypeError) and str(exc).startswith("__init__() missing"):
        out.append((path, "required key is missing: " + str(exc).split(":", 1)[-1].strip()))
        return
    out.append((path, _validator_message(str(exc))))


def _note_of(exc: BaseException):
    for note in getattr(exc, "__notes__", []) or []:
        if isinstance(note, cattrs.AttributeValidationNote | cattrs.IterableValidationNote):
            if isinstance(note, cattrs.AttributeValidationNote):
                return note
            return _IndexNote(note.index)
    return None


@attrs.frozen
class _IndexNote:
    name: Any


def _validator_message(text: str) -> str:
    # attrs: "'size' must be >= 64: 12" → "must be >= 64, got 12"
    if text.startswith("'") and " must be " in text:
        rest = text.split(" must be ", 1)[1]
        if ": " in rest:
            cond, got = rest.split(": ", 1)
            return f"must be {cond}, got {got}"
        if rest.startswith("in "):
            return "must be one of " + rest[3:]
        return "must be " + rest
    return text


def unstructure(obj: Any) -> Any:
    """Plain data (dicts, lists, numbers, strings) of a config instance."""
    return _CONVERTER.unstructure(obj)


def describe_fields(cls: type) -> list[dict[str, Any]]:
    """Field descriptions of a config class for ``egoframe describe``."""
    rows = []
    for f in attrs.fields(cls):
        if f.default is attrs.NOTHING:
            default = "(required)"
        elif isinstance(f.default, attrs.Factory):  # type: ignore[arg-type]
            default = repr(f.default.factory())
        else:
            default = repr(unstructure(f.default))
        rows.append(
            {
                "name": f.name,
                "type": _type_name(f.type),
                "default": default,
                "help": f.metadata.get("help", ""),
                "constraints": _constraints(f.metadata),
            }
        )
    return rows


def _constraints(meta: Mapping) -> str:
    parts = []
    for key, sym in (("ge", ">="), ("gt", ">"), ("le", "<="), ("lt", "<")):
        if key in meta:
            parts.append(f"{sym} {meta[key]}")
    if "choices" in meta:
        parts.append("one of " + ", ".join(map(str, meta["choices"])))
    return "; ".join(parts)


def _type_name(tp: Any) -> str:
    if tp is None:
        return "any"
    if isinstance(tp, type) and not typing.get_args(tp):
        if issubclass(tp, enum.Enum):
            return "one of " + ", ".join(m.value for m in tp)
        return tp.__name__
    text = str(tp).replace("typing.", "")
    return text


def format_problems(problems: list[tuple[tuple, str]], source: str = "", lines: Mapping | None = None) -> list[str]:
    """Render (path, message) pairs as ``file:line: key.path: message``."""
    rendered = []
    for path, msg in problems:
        dotted = ".".join(str(p) for p in path) or "(top level)"
        line = None
        if lines:
            probe = tuple(path)
            while probe and probe not in lines:
                probe = probe[:-1]
            line = lines.get(probe)
        where = source
        if isinstance(line, str):
            where = line
        elif line is not None:
            where = f"{source}:{line}" if source else f"line {line}"
        rendered.append(f"{where}: {dotted}: {msg}" if where else f"{dotted}: {msg}")
    return rendered


def structure_or_raise(data: Any, cls: type, what: str = "configuration") -> Any:
    """Structure or raise :class:`ConfigError` listing every problem."""
    inst, problems = structure(data, cls)
    if problems:
        msgs = format_problems(problems)
        raise ConfigError(f"invalid {what}:\n  " + "\n  ".join(msgs), msgs)
    return inst
