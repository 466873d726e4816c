"""Loading scenarios: YAML → validated, frozen :class:`~egoframe.scenario_schema.Scenario`.

* ``yaml.safe_load`` semantics only (no tags that construct objects); the text must be
  UTF-8. Hostile input is refused before it can cost memory or time: anything but a
  regular file, more than :data:`MAX_BYTES`, more than :data:`MAX_NODES` nodes once
  aliases are expanded (an alias bomb), nesting deeper than :data:`MAX_DEPTH`, a
  recursive alias, a key twice in one mapping.
* ``extends: other.yaml`` starts from another scenario (path relative to the file) and
  overrides its keys: mappings merge recursively, everything else (lists too) replaces.
  A chain holds at most :data:`MAX_EXTENDS` files.
* ``--set key.path=value`` overrides (value parsed as YAML; list items by index:
  ``textures.0.size=256``); ``extends`` cannot be overridden.
* A component's config may define ``scenario_checks()`` → [(key path, message)]: checks
  of the world outside its values (a file, a folder) run at validation.
* ``stages.<name>`` of a stage registered by a plugin (not one of egoframe's own, whose
  settings are :class:`~egoframe.stages.configs.StagesConfig`) is validated with that stage's
  ``StageDef.config`` class and kept in ``Scenario.stage_settings``; the stage gets it as
  ``ctx.config`` and, declaring ``stages.<name>`` in its reads, in its key. Scenarios that give
  no such settings resolve (and key) exactly as before.
* Every problem of a file is reported at once, each as ``file:line: key.path: message``.
"""

from __future__ import annotations

import copy
import difflib
import hashlib
import json
import os
import stat
from collections.abc import Hashable, Mapping, Sequence
from pathlib import Path
from typing import Any

import attrs
import yaml

from .control_setup import offline_only
from .config import format_problems, structure, unstructure
from .errors import ConfigError, PluginError
from .registry import Registry, default_registry, unknown_message
from .scenario_schema import TOP_LEVEL, ComponentSpec, Scenario, StudyConfig
from .stages.configs import StagesConfig

MAX_BYTES = 1 << 20  # 1 MiB
MAX_NODES = 100_000  # YAML nodes of one file once aliases are expanded
MAX_DEPTH = 50  # nesting levels of the YAML
MAX_EXTENDS = 16  # files in an `extends` chain
MAX_NAME = 100  # bytes (UTF-8) of the scenario name and of a model key: each names a folder
SEED_LIMIT = 2**63  # 0 <= seed < 2^63

#: (file, line) of every key path, for messages
LineMap = dict[tuple, tuple[str, int]]


class _Problems:
    def __init__(self) -> None:
        self.items: list[tuple[tuple, str]] = []

    def add(self, path: tuple, msg: str) -> None:
        self.items.append((tuple(path), msg))


def _read_bytes(path: Path, shown: str) -> bytes:
    """The bytes of a regular file, at most MAX_BYTES + 1 of them: a FIFO, a device or a
    /proc file (whose size says 0) neither blocks nor bypasses the size limit."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError as exc:
        raise ConfigError(f"{shown}: cannot read the file: {exc.strerror or exc}") from None
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode):
        os.close(fd)
        what = "a folder" if stat.S_ISDIR(st.st_mode) else "a FIFO" if stat.S_ISFIFO(st.st_mode) else "a device or special file"
        raise ConfigError(f"{shown}: not a regular file ({what}); a scenario is a plain YAML file")
    with os.fdopen(fd, "rb") as fh:
        limit = f"a scenario may be at most {MAX_BYTES // 1024} KiB"
        if st.st_size > MAX_BYTES:
            raise ConfigError(f"{shown}: file is {st.st_size / 1e6:.1f} MB; {limit}")
        raw = fh.read(MAX_BYTES + 1)
    if len(raw) > MAX_BYTES:
        raise ConfigError(f"{shown}: file holds more than {MAX_BYTES // 1024} KiB although its size says {st.st_size} bytes; {limit}")
    return raw


class _NotYaml(ConfigError):
    """The text is not (safe) YAML: a syntax error, a tag, a forbidden character."""


#: the event source: libyaml's parser when PyYAML has it (6× faster on a large file), else PyYAML's own
_PARSER = (yaml.cyaml.CParser,) if getattr(yaml, "__with_libyaml__", False) else (yaml.reader.Reader, yaml.scanner.Scanner, yaml.parser.Parser)


class _Loader(yaml.composer.Composer, *_PARSER, yaml.constructor.SafeConstructor, yaml.resolver.Resolver):
    """``yaml.SafeLoader`` semantics with PyYAML's composer (never libyaml's, which recurses
    in C) that refuses nesting deeper than :data:`MAX_DEPTH` while composing, long before
    Python's recursion limit; a value that cannot be built (a date 2020-02-30, an integer
    of 5000 digits) is a :class:`ConfigError`."""

    def __init__(self, text: str, shown: str):
        _PARSER[0].__init__(self, text)
        for base in _PARSER[1:]:
            base.__init__(self)
        yaml.composer.Composer.__init__(self)
        yaml.constructor.SafeConstructor.__init__(self)
        yaml.resolver.Resolver.__init__(self)
        self.shown = shown
        self.depth = 0
        self.paths: dict[int, tuple] = {}  # id(node) → key path, for messages (filled by _check_nodes)

    def compose_node(self, parent, index):
        self.depth += 1
        try:
            if self.depth > MAX_DEPTH:
                line = self.peek_event().start_mark.line + 1
                raise ConfigError(f"{self.shown}:{line}: YAML nested deeper than {MAX_DEPTH} levels; a scenario needs a handful")
            return super().compose_node(parent, index)
        finally:
            self.depth -= 1

    def construct_object(self, node, deep=False):
        try:
            return super().construct_object(node, deep)
        except (ValueError, TypeError, OverflowError) as exc:
            text = str(exc).splitlines()[0][:120] if str(exc) else type(exc).__name__
            where = f"{self.shown}:{node.start_mark.line + 1}"
            if id(node) in self.paths:
                where += f": {_dotted(self.paths[id(node)])}"
            raise ConfigError(f"{where}: invalid YAML value {str(node.value)[:40]!r}: {text}") from None


def parse_yaml(text: str, shown: str) -> tuple[Any, yaml.Node | None]:
    """``yaml.safe_load`` of one document, refusing what would explode or loop later: more
    than :data:`MAX_NODES` nodes once aliases are expanded, nesting deeper than
    :data:`MAX_DEPTH`, recursive aliases; and duplicate keys. Returns (data, root node)."""
    loader = None
    try:
        loader = _Loader(text, shown)
        node = loader.get_single_node()
        if node is None:
            return None, None
        _check_nodes(node, shown, loader)
        return loader.construct_document(node), node
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = f":{mark.line + 1}" if mark is not None else ""
        col = f" (column {mark.column + 1})" if mark is not None else ""
        what = "; ".join(x for x in (exc.context, exc.problem) if x) or "invalid YAML"  # "found duplicate anchor 'x'; second occurrence"
        if "maximum nesting depth" in what:  # libyaml's own limit (1000 levels), met before ours while scanning ahead
            raise ConfigError(f"{shown}{line}: YAML nested deeper than {MAX_DEPTH} levels; a scenario needs a handful") from None
        if isinstance(exc, yaml.constructor.ConstructorError):
            if "tag" in what:
                raise _NotYaml(f"{shown}{line}: unsupported YAML tag{col}: {what} (scenarios are plain data; tags that build objects are refused)") from None
            raise _NotYaml(f"{shown}{line}: invalid YAML{col}: {what}") from None
        raise _NotYaml(f"{shown}{line}: YAML syntax error{col}: {what}") from None
    except yaml.reader.ReaderError as exc:
        line = text[: exc.position].count("\n") + 1
        char = f"#x{exc.character:04x}" if isinstance(exc.character, int) else repr(exc.character)
        raise _NotYaml(f"{shown}:{line}: character {char} is not allowed in YAML ({exc.reason})") from None
    except yaml.YAMLError as exc:
        raise _NotYaml(f"{shown}: YAML error: {' '.join(str(exc).split())}") from None
    finally:
        if loader is not None:
            loader.dispose()


def _check_nodes(root: yaml.Node, shown: str, loader: _Loader) -> None:
    """Walk the composed node graph once (shared nodes, i.e. aliases, are memoised) and
    refuse an alias bomb, deep nesting, a recursive alias or a duplicate key."""
    done: dict[int, tuple[int, int]] = {}  # id(node) → (nodes, height) of its expanded tree
    on_path: set[int] = set()

    def where(node: yaml.Node, path: tuple) -> str:
        return f"{shown}:{node.start_mark.line + 1}: {_dotted(path)}"

    def visit(node: yaml.Node, path: tuple, depth: int) -> tuple[int, int]:
        if id(node) in on_path:
            raise ConfigError(f"{where(node, path)}: a YAML alias refers to its own anchor (a recursive structure); a scenario is a tree")
        if depth > MAX_DEPTH:
            raise ConfigError(f"{where(node, path)}: YAML nested deeper than {MAX_DEPTH} levels (with aliases expanded); a scenario needs a handful")
        if id(node) not in done:
            loader.paths.setdefault(id(node), path)
            on_path.add(id(node))
            size, height = 1, 0
            for child_path, child in _child_nodes(node, path, shown, loader):
                s, h = visit(child, child_path, depth + 1)
                size, height = size + s, max(height, h + 1)
                if size > MAX_NODES:
                    raise ConfigError(f"{where(node, path)}: YAML aliases expand to more than {MAX_NODES} nodes (an alias bomb?); a scenario needs a few hundred")
            on_path.discard(id(node))
            done[id(node)] = (size, height)
        size, height = done[id(node)]
        if depth + height > MAX_DEPTH:
            raise ConfigError(f"{where(node, path)}: YAML nested deeper than {MAX_DEPTH} levels (with aliases expanded); a scenario needs a handful")
        return size, height

    visit(root, (), 1)


def _child_nodes(node: yaml.Node, path: tuple, shown: str, loader: _Loader):
    """(key path, node) of a node's children; refuses a key that appears twice in a mapping
    (YAML would silently keep the last one)."""
    if isinstance(node, yaml.SequenceNode):
        yield from (((*path, i), item) for i, item in enumerate(node.value))
    elif isinstance(node, yaml.MappingNode):
        first: dict[Any, int] = {}
        for key_node, value_node in node.value:
            if isinstance(key_node, yaml.ScalarNode) and key_node.tag != "tag:yaml.org,2002:merge":
                loader.paths.setdefault(id(key_node), (*path, key_node.value))
                key = loader.construct_object(key_node)
                line = key_node.start_mark.line + 1
                if isinstance(key, Hashable) and key in first:
                    raise ConfigError(f"{shown}:{line}: {_dotted((*path, key_node.value))}: duplicate key '{key_node.value}' (first at line "
                                      f"{first[key]}); a key may appear once per mapping")
                if isinstance(key, Hashable):
                    first[key] = line
            yield (*path, key_node.value), key_node
            yield (*path, key_node.value), value_node


def _dotted(path: tuple) -> str:
    return ".".join(str(p) for p in path) or "(top level)"


def _read_yaml(path: Path, chain: tuple[Path, ...]) -> tuple[Any, LineMap]:
    shown = str(path)
    if not path.exists():
        where = f" (extended by {chain[-1]})" if chain else ""
        raise ConfigError(f"{shown}: scenario file not found{where}")
    try:
        raw = _read_bytes(path, shown)
    except ConfigError as exc:
        if not chain:
            raise
        raise ConfigError(f"{exc} (extended by {chain[-1]})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise ConfigError(f"{shown}:{line}: the file is not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start})") from None
    data, node = parse_yaml(text, shown)
    if data is None:
        raise ConfigError(f"{shown}: the scenario is empty; it needs at least `name:` (see scenarios/smoke.yaml)")
    if not isinstance(data, dict):
        kind = "a list" if isinstance(data, list) else type(data).__name__
        raise ConfigError(f"{shown}:1: a scenario must be a mapping of keys (name:, simulator:, ...), not {kind}")
    lines: LineMap = {}
    _index_lines(node, (), shown, lines)
    return data, lines


def _index_lines(node: Any, path: tuple, source: str, out: LineMap) -> None:
    if node is None:
        return
    out.setdefault(path, (source, node.start_mark.line + 1))
    if isinstance(node, yaml.MappingNode):
        for key_node, value_node in node.value:
            key = key_node.value
            out[path + (key,)] = (source, key_node.start_mark.line + 1)
            _index_lines_children(value_node, path + (key,), source, out)
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            out[path + (i,)] = (source, item.start_mark.line + 1)
            _index_lines_children(item, path + (i,), source, out)


def _index_lines_children(node: Any, path: tuple, source: str, out: LineMap) -> None:
    if isinstance(node, yaml.MappingNode | yaml.SequenceNode):
        saved = out.get(path)
        _index_lines(node, path, source, out)
        if saved is not None:
            out[path] = saved


def _merge(base: Any, over: Any) -> Any:
    if isinstance(base, dict) and isinstance(over, dict):
        out = dict(base)
        for k, v in over.items():
            out[k] = _merge(base[k], v) if k in base else copy.deepcopy(v)
        return out
    return copy.deepcopy(over)


def _resolve(path: Path, where: str) -> Path:
    """``path`` resolved when it exists; a path the OS refuses (too long, a NUL byte, a
    symlink loop) is a ConfigError naming ``where`` it came from."""
    try:
        return path.resolve() if path.exists() else path
    except (OSError, ValueError, RuntimeError) as exc:
        raise ConfigError(f"{where}: cannot use the path {str(path)[:120]!r}: {exc}") from None


def _load_tree(path: Path, chain: tuple[Path, ...] = (), via: str = "") -> tuple[dict, LineMap]:
    """The file's data merged onto the files it extends; ``chain`` lists the extending
    files, ``via`` is the ``file:line`` of the `extends` that named this one."""
    path = _resolve(path, via or str(path))
    if path in chain:
        cycle = " → ".join(str(p) for p in (*chain, path))
        raise ConfigError(f"{via or chain[-1]}: `extends` makes a cycle: {cycle}")
    if len(chain) >= MAX_EXTENDS:
        raise ConfigError(f"{via}: extends: the chain of scenario files is longer than {MAX_EXTENDS} "
                          f"({chain[0].name} → … → {path.name}); flatten some of them")
    data, lines = _read_yaml(path, chain)
    parent_ref = data.pop("extends", None)
    if parent_ref is None:
        return data, lines
    src, line = lines.get(("extends",), (str(path), 1))
    if not isinstance(parent_ref, str):
        raise ConfigError(f"{src}:{line}: extends: expected a file path, got {type(parent_ref).__name__}")
    parent_path = _resolve(path.parent / parent_ref, f"{src}:{line}: extends")
    if not parent_path.exists():
        raise ConfigError(f"{src}:{line}: extends: file not found: {parent_ref} (looked for {parent_path})")
    parent, parent_lines = _load_tree(parent_path, (*chain, path), f"{src}:{line}")
    merged = _merge(parent, data)
    merged_lines = dict(parent_lines)
    merged_lines.update(lines)
    return merged, merged_lines


def parse_override(text: str) -> tuple[list[Any], Any]:
    """``a.b.0.c=value`` → (["a", "b", 0, "c"], parsed value). ``extends`` cannot be set:
    it is resolved when the file is read, before any override."""
    if "=" not in text:
        raise ConfigError(f"--set {text!r}: expected KEY.PATH=VALUE, e.g. --set stages.collect.episodes=20")
    key, _, value = text.partition("=")
    parts: list[Any] = []
    for part in key.strip().split("."):
        if not part:
            raise ConfigError(f"--set {text!r}: empty key in path '{key}'")
        parts.append(int(part) if part.isdigit() else part)
    if parts[0] == "extends":
        raise ConfigError(f"--set {text!r}: `extends` cannot be overridden (it is resolved when the file is read); "
                          "write a scenario file that extends the one you want instead")
    try:
        parsed = parse_yaml(value, f"--set {key}")[0] if value.strip() else ""
    except _NotYaml:
        parsed = value  # not YAML: the text itself
    return parts, parsed


def _check_index(text: str, where: list, part: Any, node: list) -> None:
    """``part`` indexes the list ``node`` (at ``where``), or a ConfigError says how to."""
    name = ".".join(map(str, where)) or "(top level)"
    if not isinstance(part, int):
        raise ConfigError(f"--set {text}: '{name}' is a list of {len(node)} items: give an index, e.g. {name}.0, not {part!r}")
    if part >= len(node):
        raise ConfigError(f"--set {text}: index {part} is out of range ('{name}' has {len(node)} items)")


def apply_overrides(data: dict, overrides: Sequence[str], lines: LineMap) -> dict:
    data = copy.deepcopy(data)
    for text in overrides:
        parts, value = parse_override(text)
        node: Any = data
        for i, part in enumerate(parts[:-1]):
            nxt = parts[i + 1]
            if isinstance(node, list):
                _check_index(text, parts[:i], part, node)
                node = node[part]
                continue
            if not isinstance(node, dict):
                raise ConfigError(f"--set {text}: '{'.'.join(map(str, parts[:i]))}' is not a mapping")
            if part not in node or node[part] is None:
                node[part] = [] if isinstance(nxt, int) else {}
                lines[tuple(parts[: i + 1])] = ("--set", 0)  # a key the override brings: its problems are the override's
            node = node[part]
        last = parts[-1]
        if isinstance(node, list):
            _check_index(text, parts[:-1], last, node)
            node[last] = value
        elif isinstance(node, dict):
            node[last] = value
        else:
            raise ConfigError(f"--set {text}: cannot set a key inside a {type(node).__name__}")
        lines[tuple(parts)] = ("--set", 0)
    return data


def load_scenario(path: str | Path, overrides: Sequence[str] = (), registry: Registry | None = None) -> Scenario:
    """Load, merge, override and validate a scenario; raises :class:`ConfigError` listing
    every problem."""
    path = Path(path)
    data, lines = _load_tree(path)
    data = apply_overrides(data, overrides, lines)
    return build_scenario(data, lines, source=str(path), registry=registry)


def build_scenario(data: dict, lines: LineMap | None = None, *, source: str = "", registry: Registry | None = None) -> Scenario:
    registry = registry or default_registry()
    lines = lines or {}
    problems = _Problems()
    for key in data:
        if key not in TOP_LEVEL:
            msg = f"unknown key '{key}'; valid keys: {', '.join(TOP_LEVEL)}"
            close = difflib.get_close_matches(str(key), list(TOP_LEVEL), n=1)
            if close:
                msg += f"; did you mean '{close[0]}'?"
            problems.add((key,), msg)
    for key, (_kind, need, _help) in TOP_LEVEL.items():
        if need == "required" and key not in data:
            problems.add((), f"required key '{key}' is missing")

    def scalar(key: str, types: tuple, default: Any) -> Any:
        value = data.get(key, default)
        if not isinstance(value, types) or isinstance(value, bool):
            if key in data:
                problems.add((key,), f"expected {'a string' if str in types else 'an integer'}, got {type(value).__name__} {value!r}")
            return default
        return value

    name = scalar("name", (str,), "")
    if "name" in data and isinstance(data["name"], str):
        if not _safe_name(data["name"]):
            problems.add(("name",), "use letters, digits, '-', '_' and '.' only (it names a folder)")
        elif _too_long(data["name"]):
            problems.add(("name",), _too_long(data["name"]))
    seed = scalar("seed", (int,), 0)
    if not 0 <= seed < SEED_LIMIT:
        problems.add(("seed",), f"must be 0 <= seed < 2^63 ({SEED_LIMIT}), got {seed}")
    description = scalar("description", (str,), "")

    def component(value: Any, kind: str, path: tuple) -> ComponentSpec | None:
        if isinstance(value, str):
            value = {"plugin": value}
        if not isinstance(value, Mapping):
            problems.add(path, f"expected a mapping with `plugin: NAME` (a {kind.replace('_', ' ')}), got {_kind_of(value)}")
            return None
        if "plugin" not in value:
            problems.add(path, f"required key 'plugin' is missing (known {kind.replace('_', ' ')} plugins: {', '.join(registry.names(kind)) or 'none'})")
            return None
        plugin = value["plugin"]
        if not isinstance(plugin, str):
            problems.add(path + ("plugin",), f"expected a plugin name, got {_kind_of(plugin)}")
            return None
        try:
            cfg_cls = registry.config_class(kind, plugin)
        except PluginError as exc:
            problems.add(path + ("plugin",), str(exc))
            return None
        except Exception as exc:  # noqa: BLE001 - a plugin's config module failed to import
            problems.add(path + ("plugin",), f"plugin '{plugin}' is broken: {type(exc).__name__}: {exc}")
            return None
        rest = {k: v for k, v in value.items() if k != "plugin"}
        if cfg_cls is None:
            if rest:
                problems.add(path, f"{kind} '{plugin}' takes no configuration, got keys: {', '.join(map(str, rest))}")
            return ComponentSpec(kind, plugin, None)
        cfg, probs = structure(rest, cfg_cls, path)
        if cfg is not None:
            probs += [(path + p, m) for p, m in _scenario_checks(cfg, plugin)]
        for p, m in probs:
            problems.add(p, m)
        return ComponentSpec(kind, plugin, cfg) if cfg is not None else None

    def component_list(key: str, kind: str, required: bool) -> tuple[ComponentSpec, ...]:
        value = data.get(key, [] if not required else None)
        if value is None:
            return ()
        if not isinstance(value, list):
            problems.add((key,), f"expected a list of {kind.replace('_', ' ')} sections, got {_kind_of(value)}")
            return ()
        if required and not value:
            problems.add((key,), f"needs at least one {kind.replace('_', ' ')}")
        specs = [component(v, kind, (key, i)) for i, v in enumerate(value)]
        return tuple(s for s in specs if s is not None)

    simulator = component(data["simulator"], "simulator", ("simulator",)) if "simulator" in data else None
    gait = component(data["gait"], "gait", ("gait",)) if "gait" in data else None
    planner = component(data["planner"], "planner", ("planner",)) if "planner" in data else None
    executor = component(data.get("executor", {"plugin": "local"}), "executor", ("executor",))
    textures = component_list("textures", "texture", True)
    randomizers = component_list("randomizers", "randomizer", False)
    tasks = component_list("tasks", "task", True)
    models: dict[str, ComponentSpec] = {}
    if "models" in data:
        raw_models = data["models"]
        if not isinstance(raw_models, Mapping):
            problems.add(("models",), f"expected a mapping of model name → section (e.g. cnn: {{plugin: cnn}}), got {_kind_of(raw_models)}")
        else:
            if not raw_models:
                problems.add(("models",), "needs at least one self-model")
            for key, value in raw_models.items():
                if not isinstance(key, str) or not _safe_name(key):
                    problems.add(("models", key), "model names use letters, digits, '-', '_' and '.' only (not first), as they name folders")
                    continue
                if _too_long(key):
                    problems.add(("models", key), _too_long(key))
                    continue
                spec = component(value, "self_model", ("models", key))
                if spec is not None:
                    models[key] = spec
    stages_raw, stage_settings = _split_stage_settings(_section(data, "stages"), registry, problems)
    stages, probs = structure(stages_raw, StagesConfig, ("stages",))
    for p, m in probs:
        problems.add(p, m)
    if stages is not None:
        _check_cross_references(stages, models, textures, registry, problems, tasks)
        if stages.adapt.enabled and simulator is not None:
            for p, m in damage_problems(simulator, registry, stages.adapt.damage)[1]:
                problems.add(p, m)

    study, probs = structure(_section(data, "study"), StudyConfig, ("study",))
    for p, m in probs:
        problems.add(p, m)

    if problems.items:
        msgs = format_problems(problems.items, "", _flat_lines(lines, source))
        head = f"{source}: " if source else ""
        n = len(msgs)
        raise ConfigError(f"{head}{n} problem{'s' if n > 1 else ''} in the scenario:\n  " + "\n  ".join(msgs), msgs)
    return Scenario(
        name=name,
        seed=seed,
        simulator=simulator,
        textures=textures,
        randomizers=randomizers,
        gait=gait,
        models=models,
        planner=planner,
        tasks=tasks,
        executor=executor,
        stages=stages,
        study=study,
        description=description,
        stage_settings=stage_settings,
        raw=canonical_data(data),
        source=source,
    )


def _section(data: Mapping, key: str) -> Any:
    """A top-level section as written; {} when it is absent or left empty (``key:`` alone). Any
    other value (a list, a number, a string) goes on as is, for structure() to report."""
    value = data.get(key)
    return {} if value is None else value


def _split_stage_settings(stages_raw: Any, registry: Registry, problems: _Problems) -> tuple[Any, dict[str, Any]]:
    """The ``stages:`` section split in two: the built-in stages' part (structured into
    :class:`StagesConfig` by the caller) and {outside stage name: its settings}, an instance of
    that stage's ``StageDef.config`` class. An outside stage is one registered by a plugin whose
    name is not a field of StagesConfig; its key is validated here (problems at
    ``stages.<name>.…``); a key that names no stage at all is an unknown key listing every valid name."""
    if not isinstance(stages_raw, Mapping):
        return stages_raw, {}  # structure() reports it
    builtin = list(attrs.fields_dict(StagesConfig))
    others = [k for k in stages_raw if k not in builtin]
    if not others:
        return stages_raw, {}
    outside = {s.name: s for s in registry.stages() if s.name not in builtin}
    moved = getattr(StagesConfig, "MOVED_KEYS", None) or {}  # structure() says where an old key went
    settings: dict[str, Any] = {}
    for key in others:
        if key in moved and key not in outside:
            continue
        if key not in outside:
            valid = sorted([*builtin, *(n for n, sd in outside.items() if sd.config is not None)])  # the stages that take settings
            msg = f"unknown key '{key}'; valid keys: {', '.join(valid)}"
            close = difflib.get_close_matches(str(key), valid, n=1)
            if close:
                msg += f"; did you mean '{close[0]}'?"
            problems.add(("stages", key), msg)
            continue
        cfg = _outside_stage_settings(outside[key], stages_raw[key], registry, problems)
        if cfg is not None:
            settings[key] = cfg
    return {k: v for k, v in stages_raw.items() if k in builtin or (k in moved and k not in outside)}, dict(sorted(settings.items()))


def _outside_stage_settings(stage: Any, value: Any, registry: Registry, problems: _Problems) -> Any:
    """``stages.<name>`` of an outside stage validated with its config class (None and problems
    when it cannot be)."""
    path = ("stages", stage.name)
    try:
        if stage.deferred:  # probed in a subprocess: import its plugin here, now that its settings are needed
            stage = registry.stage(stage.name)
        cls = stage.config_class()
    except Exception as exc:  # noqa: BLE001 - a plugin's module failed to import
        problems.add(path, f"{stage.who()}: its settings class {stage.config!r} cannot be imported: {type(exc).__name__}: {exc}")
        return None
    if cls is None:
        if value not in (None, {}):
            problems.add(path, f"{stage.who()} takes no settings (its StageDef has no config class), got {_kind_of(value)}")
        return None
    if not attrs.has(cls):
        problems.add(path, f"{stage.who()}: its config {stage.config!r} is not an attrs class, so its settings cannot be validated")
        return None
    if not stage.declares(f"stages.{stage.name}"):
        problems.add(path, f"{stage.who()} does not declare 'stages.{stage.name}' in its reads, so settings given here would not "
                           "be part of its cache key; its plugin must add it to the StageDef's reads (CONTRIBUTING.md, \"Adding a stage\")")
        return None
    cfg, probs = structure({} if value is None else value, cls, path)
    if cfg is not None:
        probs += [(path + p, m) for p, m in _scenario_checks(cfg, stage.plugin)]
    for p, m in probs:
        problems.add(p, m)
    return cfg


def _check_cross_references(stages: StagesConfig, models: dict, textures: tuple, registry: Registry, problems: _Problems,
                            tasks: tuple = ()) -> None:
    names = list(models)
    _check_gait_references(stages, tasks, registry, problems)
    for i, m in enumerate(stages.train.models or ()):
        if m not in models:
            problems.add(("stages", "train", "models", i), unknown_message("model", m, names).replace("unknown model", "no model named"))
    trained = _trained(stages, models)
    untrained = "is not trained (stages.train.models leaves it out): add it there or leave it out here"
    seen: set[str] = set()
    for i, c in enumerate(stages.control.controllers or ()):
        if c in seen:
            problems.add(("stages", "control", "controllers", i), f"{c!r} is listed twice; name each controller once")
        seen.add(c)
        if c == "open_loop":
            continue
        if not c.startswith("mpc+") or c[4:] not in models:
            valid = ["open_loop", *(f"mpc+{n}" for n in names)]
            problems.add(("stages", "control", "controllers", i), unknown_message("controller", c, valid))
        elif why := offline_only(models[c[4:]]):
            problems.add(("stages", "control", "controllers", i),
                         f"'{c}': model '{c[4:]}' {why} and cannot run in a live episode; leave it out of the controllers")
        elif trained is not None and c[4:] not in trained:
            problems.add(("stages", "control", "controllers", i), f"'{c}': model '{c[4:]}' {untrained}")
    terrain = stages.control.terrain
    if terrain is not None and terrain not in [t.plugin for t in textures]:
        problems.add(("stages", "control", "terrain"), unknown_message("terrain", terrain, [t.plugin for t in textures]) + " (it must be one of `textures:`)")
    if stages.adapt.enabled and stages.adapt.model not in models:
        problems.add(("stages", "adapt", "model"), unknown_message("model", stages.adapt.model, names))
    elif stages.adapt.enabled and trained is not None and stages.adapt.model not in trained:
        problems.add(("stages", "adapt", "model"), f"model '{stages.adapt.model}' {untrained}")


def _trained(stages: StagesConfig, models: dict) -> set[str] | None:
    """The model keys the train stage trains (``stages.train.models`` and their bases); None when
    it trains every model, or when its list or the bases are broken (the train stage reports those)."""
    if stages.train.models is None:
        return None
    from .training_plan import training_order

    try:
        return set(training_order(models, tuple(m for m in stages.train.models if m in models)))
    except ConfigError:
        return None


def _check_gait_references(stages: StagesConfig, tasks: tuple, registry: Registry, problems: _Problems) -> None:
    """The gait settings name what exists: ``stages.gait.objective`` a task plugin, ``stages.gait.gaits``
    the scenario's tasks, ``stages.collect.gait_mix`` the gaits the gait stage makes."""
    from .scenario_schema import task_labels

    labels = task_labels(tasks)
    objective = stages.gait.objective
    if objective is not None:
        known = registry.names("task")
        if objective not in known:
            problems.add(("stages", "gait", "objective"), unknown_message("task plugin", objective, list(known))
                         + " (the gait objective is a task's reward; null: every task gets a gait climbed on its own reward)")
        gaits = [objective]
    else:
        gaits = labels or ["forward"]  # (a task repeated with the same configuration shares its gait: its name counts too)
        for name in stages.gait.gaits:
            if name not in labels:
                problems.add(("stages", "gait", "gaits", name), unknown_message("task", name, labels).replace("unknown task", "no task named"))
    for name in stages.collect.gait_mix:
        if name not in gaits:
            problems.add(("stages", "collect", "gait_mix", name),
                         unknown_message("gait", name, gaits).replace("unknown gait", "no gait named")
                         + " (the gait stage makes one gait per task, or one shared gait named after stages.gait.objective)")


DAMAGE_PATH = ("stages", "adapt", "damage")


def damage_problems(simulator: ComponentSpec, registry: Registry, damage: Any) -> tuple[ComponentSpec | None, list[tuple[tuple, str]]]:
    """The simulator spec with ``damage`` (simulator configuration keys) merged in, and the
    problems found: (key path, message) pairs under ``stages.adapt.damage``."""
    if not isinstance(damage, dict):
        return None, [(DAMAGE_PATH, f"expected a mapping of simulator configuration keys, got {_kind_of(damage)}")]
    if not damage:
        return None, [(DAMAGE_PATH, "empty; the adapt stage needs a damage (simulator configuration keys), e.g. {damage: {shank_scale: {leg: 3, factor: 0.5}}} for the dart simulator")]
    cls = registry.get("simulator", simulator.plugin).config_class()
    if cls is None:
        return None, [(DAMAGE_PATH, f"simulator '{simulator.plugin}' has no configuration to merge a damage into")]
    base = unstructure(simulator.config) if simulator.config is not None else {}
    inst, problems = structure(_merge(base, damage), cls, DAMAGE_PATH)
    if problems:
        return None, problems
    if inst == simulator.config:
        return None, [(DAMAGE_PATH, f"{damage} leaves the simulator configuration unchanged (no damage)")]
    return ComponentSpec("simulator", simulator.plugin, inst), []


def damaged_simulator(scenario: Scenario, registry: Registry, damage: Any) -> ComponentSpec:
    """The scenario's simulator spec with ``damage`` merged into its configuration."""
    spec, problems = damage_problems(scenario.simulator, registry, damage)
    if problems:
        msgs = format_problems(problems)
        raise ConfigError(f"invalid stages.adapt.damage for simulator '{scenario.simulator.plugin}':\n  " + "\n  ".join(msgs), msgs)
    return spec


def _flat_lines(lines: LineMap, source: str) -> dict[tuple, str]:
    """Path → "file:line" labels for format_problems (which prefixes nothing itself)."""
    return {k: (f"{src}:{ln}" if ln else src) for k, (src, ln) in lines.items()}


def _scenario_checks(cfg: Any, plugin: str) -> list[tuple[tuple, str]]:
    """The problems a config's optional ``scenario_checks()`` finds, with paths relative to
    its section: checks of the world outside the values (a file exists, a folder stays
    inside the project) that run when a scenario is validated, not when a config is
    structured (see :mod:`egoframe.config`)."""
    check = getattr(cfg, "scenario_checks", None)
    if not callable(check):
        return []
    try:
        return [(tuple(p), str(m)) for p, m in check()]
    except Exception as exc:  # noqa: BLE001 - a plugin's check is broken: report, don't crash
        return [((), f"plugin '{plugin}': its scenario check failed: {type(exc).__name__}: {exc}")]


def _too_long(name: str) -> str:
    """'' or the problem of a name longer than :data:`MAX_NAME` bytes."""
    n = len(name.encode("utf-8"))
    return f"at most {MAX_NAME} characters (UTF-8 bytes) allowed, as it names a folder; got {n}" if n > MAX_NAME else ""


def _safe_name(text: str) -> bool:
    return bool(text) and all(c.isalnum() or c in "-_." for c in text) and not text.startswith(".")


def _kind_of(value: Any) -> str:
    if isinstance(value, Mapping):
        return "a mapping"
    if isinstance(value, list):
        return "a list"
    if value is None:
        return "nothing (null)"
    return f"{type(value).__name__} {value!r}"


def canonical_data(data: Any) -> Any:
    """Plain data with sorted keys (stable for hashing and writing)."""
    return json.loads(json.dumps(data, sort_keys=True, default=str))


def scenario_to_data(scn: Scenario) -> dict:
    """The fully resolved scenario (every default filled in) as plain data."""

    def comp(spec: ComponentSpec) -> dict:
        out = {"plugin": spec.plugin}
        if spec.config is not None:
            out.update(unstructure(spec.config))
        return out

    return {
        "name": scn.name,
        "description": scn.description,
        "seed": scn.seed,
        "simulator": comp(scn.simulator),
        "textures": [comp(t) for t in scn.textures],
        "randomizers": [comp(r) for r in scn.randomizers],
        "gait": comp(scn.gait),
        "models": {k: comp(v) for k, v in scn.models.items()},
        "planner": comp(scn.planner),
        "tasks": [comp(t) for t in scn.tasks],
        "executor": comp(scn.executor),
        "stages": _stages_data(scn),
        "study": unstructure(scn.study),
    }


def _stages_data(scn: Scenario) -> dict:
    """``stages:`` resolved: the built-in stages' settings, then (only when the scenario gives
    any: every other scenario's resolved data and stage keys stay as they were) the outside
    stages', by name."""
    out = unstructure(scn.stages)
    for name, cfg in scn.stage_settings.items():
        out[name] = unstructure(cfg)
    return out


def config_hash(*parts: Any) -> str:
    text = json.dumps(parts, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()
