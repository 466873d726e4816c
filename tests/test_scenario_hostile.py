"""Hostile scenario files and pictures: each is refused at validation with one clear line
(file:line, key path, what is allowed), quickly and in bounded memory, never a traceback.

Cases that used to cost GiBs or block for ever run `egoframe validate` in a subprocess
with a memory and time limit, so that a regression fails the test instead of the machine.
"""

from __future__ import annotations

import os
import resource
import struct
import subprocess
import sys
import threading
import time
import zlib
from pathlib import Path

import attrs
import cv2
import numpy as np
import pytest
import yaml

from egoframe.config import structure
from egoframe.errors import ConfigError
from egoframe.registry import Registry
from egoframe.scenario import MAX_DEPTH, MAX_EXTENDS, MAX_NODES, load_scenario
from egoframe.scenario_schema import Scenario
from egoframe.stages import configs as stage_configs

REPO = Path(__file__).parent.parent
SMOKE = (REPO / "scenarios" / "smoke.yaml").resolve()


def _write(tmp_path: Path, text: str, name: str = "bad.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _refused(path: Path, *pieces: str, overrides: tuple[str, ...] = ()) -> str:
    """load_scenario raises ConfigError whose every problem is one line and one of them
    holds every piece; returns that line."""
    with pytest.raises(ConfigError) as info:
        load_scenario(path, overrides)
    lines = info.value.problems
    assert all("\n" not in line for line in lines), lines
    hits = [line for line in lines if all(p in line for p in pieces)]
    assert hits, f"{pieces} not in {lines}"
    return hits[0]


def _validate_limited(*args: str, timeout: float = 30, memory: int = 3 << 30) -> tuple[subprocess.CompletedProcess, float]:
    """`egoframe validate ARGS` in a child limited to ``memory`` bytes of address space."""

    def limit():
        resource.setrlimit(resource.RLIMIT_AS, (memory, memory))

    t0 = time.perf_counter()
    try:
        res = subprocess.run([sys.executable, "-m", "egoframe.cli", "validate", *args], capture_output=True, text=True,
                             timeout=timeout, preexec_fn=limit, cwd=REPO)
    except subprocess.TimeoutExpired:
        pytest.fail(f"egoframe validate {' '.join(args)[:200]} ran past {timeout} s")
    return res, time.perf_counter() - t0


def _assert_clean_refusal(res: subprocess.CompletedProcess, *pieces: str) -> None:
    err = res.stderr.strip()
    assert res.returncode == 2, (res.returncode, err[-2000:])
    assert "Traceback" not in err and err.startswith("egoframe: error:"), err[-2000:]
    assert len(err.splitlines()) == 1, err
    for piece in pieces:
        assert piece in err, (piece, err)


def _bomb(levels: int = 9) -> str:
    lines = ["name: lol", 'a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    lines += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]" for i in range(1, levels + 1)]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------- 1. aliases and nesting
def test_alias_bomb_is_refused_fast_in_bounded_memory(tmp_path):
    text = _bomb()
    assert len(text) < 1100  # 1 KB that expands to 10^10 nodes
    res, seconds = _validate_limited(str(_write(tmp_path, text)))
    _assert_clean_refusal(res, "bad.yaml:", f"YAML aliases expand to more than {MAX_NODES} nodes (an alias bomb?)")
    assert seconds < 15  # the child's start-up included; the check itself takes milliseconds


def test_alias_bomb_through_merge_keys_is_refused(tmp_path):
    lines = ["name: x", "m0: &m0 {k0: 1, k1: 1, k2: 1, k3: 1, k4: 1, k5: 1, k6: 1, k7: 1, k8: 1, k9: 1}"]
    lines += [f"m{i}: &m{i} {{<<: [" + ", ".join([f"*m{i - 1}"] * 10) + "]}" for i in range(1, 9)]
    res, _ = _validate_limited(str(_write(tmp_path, "\n".join(lines) + "\n")))
    _assert_clean_refusal(res, "bad.yaml:", "an alias bomb?")


def test_alias_bomb_in_a_set_value_is_refused():
    value = "[&a0 [1, 1, 1, 1, 1, 1, 1, 1, 1, 1], " + ", ".join(f"&a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]" for i in range(1, 9)) + "]"
    res, _ = _validate_limited(str(SMOKE), "--set", f"description={value}")
    _assert_clean_refusal(res, "--set description", "an alias bomb?")


def test_recursive_alias_is_refused(tmp_path):
    line = _refused(_write(tmp_path, "name: x\nloop: &a [1, *a]\n"), "bad.yaml:2", "loop.1", "refers to its own anchor")
    assert "recursive" in line
    _refused(_write(tmp_path, "name: x\nloop: &m {self: *m}\n"), "bad.yaml:2", "loop.self", "recursive")


@pytest.mark.parametrize("shape", ["flow_lists", "block_mappings", "through_aliases"])
def test_deep_nesting_is_refused_without_recursion_error(shape, tmp_path):
    if shape == "flow_lists":
        text = "name: x\ndeep: " + "[" * 100_000 + "]" * 100_000 + "\n"
    elif shape == "block_mappings":
        text = "name: x\n" + "".join("  " * i + f"k{i}:\n" for i in range(300)) + "  " * 300 + "end\n"
    else:  # each level is shallow, the expanded tree is not
        text = "name: x\na: &a " + "[" * 30 + "]" * 30 + "\nb: [" + "[" * 30 + "*a" + "]" * 30 + "]\n"
    t0 = time.perf_counter()
    _refused(_write(tmp_path, text), "bad.yaml:", f"nested deeper than {MAX_DEPTH} levels")
    assert time.perf_counter() - t0 < 5


def test_the_limits_leave_real_scenarios_alone(tmp_path):
    # aliases and merge keys as people use them stay fine
    text = (f"extends: {SMOKE}\nname: anchors\n"
            "stages:\n  control: &ctl {episodes: 3, steps: 8}\n  adapt:\n    <<: *ctl\n    enabled: false\n")
    scn = load_scenario(_write(tmp_path, text))
    assert scn.stages.control.episodes == 3 and scn.stages.adapt.episodes == 3


# ---------------------------------------------------------------- 2. extends chains
def test_long_extends_chain_is_refused_with_a_clear_message(tmp_path):
    n = MAX_EXTENDS + 4
    for i in range(n):
        parent = f"c{i + 1}.yaml" if i < n - 1 else str(SMOKE)
        _write(tmp_path, f"extends: {parent}\nname: c{i}\n", f"c{i}.yaml")
    line = _refused(tmp_path / "c0.yaml", f"c{MAX_EXTENDS - 1}.yaml:1", f"longer than {MAX_EXTENDS}")
    assert "c0.yaml → … →" in line
    k = n - (MAX_EXTENDS - 2)  # c_k … c_{n-1}, smoke.yaml and base.yaml: 16 files, fine
    assert load_scenario(tmp_path / f"c{k}.yaml").name == f"c{k}"
    _refused(tmp_path / f"c{k - 1}.yaml", f"longer than {MAX_EXTENDS}")


def test_extends_cycles_and_odd_paths(tmp_path):
    _refused(_write(tmp_path, "extends: self.yaml\nname: x\n", "self.yaml"), "cycle")
    _refused(_write(tmp_path, "extends: " + "a" * 5000 + "\nname: x\n"), "bad.yaml:1", "extends")
    _refused(_write(tmp_path, "extends: /dev/zero\nname: x\n"), "/dev/zero", "not a regular file", "extended by")


# ---------------------------------------------------------------- 3. duplicate keys
def test_duplicate_keys_are_refused_with_both_lines(tmp_path):
    text = f"extends: {SMOKE}\nname: x\nstages:\n  collect: {{episodes: 3}}\n  control: {{episodes: 2}}\n  collect: {{episodes: 4}}\n"
    line = _refused(_write(tmp_path, text), "bad.yaml:6", "stages.collect", "duplicate key 'collect'", "first at line 4")
    assert "once" in line
    _refused(_write(tmp_path, "name: a\nname: b\n"), "bad.yaml:2", "duplicate key 'name'")
    _refused(_write(tmp_path, "name: x\nm: {true: 1, yes: 2}\n"), "duplicate key 'yes'")  # the same key spelt twice


# ---------------------------------------------------------------- 4. --set extends
def test_set_extends_is_refused_not_ignored():
    with pytest.raises(ConfigError, match="`extends` cannot be overridden"):
        load_scenario(SMOKE, ["extends=base.yaml"])
    with pytest.raises(ConfigError, match="`extends` cannot be overridden"):
        load_scenario(SMOKE, ["extends.x=1"])


# ---------------------------------------------------------------- 5. and 6. names and seeds
def test_long_names_are_refused_at_validation(tmp_path):
    _refused(_write(tmp_path, f"extends: {SMOKE}\nname: {'n' * 300}\n"), "bad.yaml:2", "name", "at most 100 characters", "got 300")
    _refused(_write(tmp_path, f"extends: {SMOKE}\nname: {'é' * 60}\n"), "name", "at most 100 characters", "got 120")
    key = "m" * 150
    _refused(_write(tmp_path, f"extends: {SMOKE}\nname: x\nmodels:\n  {key}: {{plugin: action_only}}\n"), f"models.{key}", "at most 100")
    assert load_scenario(_write(tmp_path, f"extends: {SMOKE}\nname: {'n' * 100}\n")).name == "n" * 100


@pytest.mark.parametrize("seed", [2**64, 2**63, -1, 10**30])
def test_seed_out_of_range_is_refused(seed, tmp_path):
    _refused(_write(tmp_path, f"extends: {SMOKE}\nname: x\nseed: {seed}\n"), "bad.yaml:3", "seed", "0 <= seed < 2^63", str(seed))


def test_largest_seed_is_fine():
    assert load_scenario(SMOKE, [f"seed={2**63 - 1}"]).seed == 2**63 - 1


# ---------------------------------------------------------------- 7. special files
def test_special_files_are_refused_before_reading(tmp_path):
    fifo = tmp_path / "pipe.yaml"
    os.mkfifo(fifo)
    _refused(fifo, "pipe.yaml", "not a regular file (a FIFO)")
    _refused(Path("/dev/zero"), "not a regular file")
    _refused(tmp_path, "not a regular file (a folder)")


@pytest.mark.skipif(not Path("/proc/self/pagemap").exists(), reason="needs Linux /proc")
def test_a_file_whose_size_says_0_cannot_bypass_the_size_limit():
    # /proc/self/pagemap is a regular file of st_size 0 that reads on for terabytes
    res, seconds = _validate_limited("/proc/self/pagemap")
    _assert_clean_refusal(res, "may be at most 1024 KiB")
    assert seconds < 15


# ---------------------------------------------------------------- 8. folders
@pytest.mark.parametrize("folder", ["/tmp/tiles", "../tiles", "runs/../../tiles", "~/tiles"])
def test_cache_dir_outside_the_project_is_refused(folder, tmp_path):
    text = f"extends: {SMOKE}\nname: x\ntextures:\n  - {{plugin: grass, cache_dir: '{folder}'}}\n"
    _refused(_write(tmp_path, text), "bad.yaml:4", "textures.0.cache_dir", "must be a relative folder inside the working directory",
             "EGOFRAME_TEXTURE_CACHE")


def test_relative_cache_dir_is_fine(tmp_path):
    text = f"extends: {SMOKE}\nname: x\ntextures:\n  - {{plugin: grass, cache_dir: runs/.cache/tiles}}\n"
    assert load_scenario(_write(tmp_path, text)).textures[0].config.cache_dir == "runs/.cache/tiles"


# ---------------------------------------------------------------- 9. NaN and infinity
@pytest.mark.parametrize(("snippet", "key"), [
    ("stages:\n  gait: {fall_penalty: .inf}", "stages.gait.fall_penalty"),
    ("stages:\n  gait: {initial: [0.1, .nan]}", "stages.gait.initial.1"),
    ("stages:\n  adapt: {detect: {cusum_drift: .Inf}}", "stages.adapt.detect.cusum_drift"),
    ("planner: {plugin: mpc, temperature: .inf}", "planner.temperature"),
    ("tasks:\n  - {plugin: forward, progress_weight: .NaN}", "tasks.0.progress_weight"),
    ("simulator: {plugin: dart, kv: -.inf}", "simulator.kv"),
    ("stages:\n  gait: {fall_penalty: 1" + "0" * 400 + "}", "stages.gait.fall_penalty"),  # an integer no float holds
])
def test_non_finite_numbers_are_refused(snippet, key, tmp_path):
    _refused(_write(tmp_path, f"extends: {SMOKE}\nname: x\n{snippet}\n"), "bad.yaml:", key, "must be a finite number")


def test_no_config_field_defaults_to_a_non_finite_number():
    for cls in _config_classes():
        for f in attrs.fields(cls):
            d = f.default
            values = d if isinstance(d, tuple) else (d,)
            assert all(not isinstance(v, float) or np.isfinite(v) for v in values), (cls, f.name)


# ---------------------------------------------------------------- 10. upper bounds
def _config_classes() -> list[type]:
    reg = Registry.from_entry_points(autoload=False)
    classes = {c.config_class() for c in reg.components()} - {None}
    classes |= {getattr(stage_configs, n) for n in dir(stage_configs) if n.endswith("StageConfig")}
    nested = list(classes)
    while nested:  # the sections of a config (stages.adapt.detect, …): config classes too
        cls = nested.pop()
        for f in attrs.fields(attrs.resolve_types(cls)):
            if isinstance(f.type, type) and attrs.has(f.type) and f.type not in classes:
                classes.add(f.type)
                nested.append(f.type)
    return sorted(classes, key=lambda c: c.__qualname__)


def _is_count(tp) -> bool:
    text = tp if isinstance(tp, str) else getattr(tp, "__name__", None) if tp is int else str(tp)
    return text in ("int", "int | None", "tuple[int, ...]", "tuple[int, ...] | None")


def test_every_count_has_an_upper_bound():
    missing = []
    for cls in _config_classes():
        for f in attrs.fields(cls):
            if not _is_count(f.type) or {"le", "lt"} & set(f.metadata) or not {"ge", "gt"} & set(f.metadata):
                continue
            missing.append(f"{cls.__module__}.{cls.__qualname__}.{f.name}")
    assert not missing, missing


@pytest.mark.parametrize(("override", "bound"), [
    ("stages.collect.episodes=1.0e+12", "<= 100000"),
    ("stages.collect.max_steps=1000001", "<= 100000"),
    ("stages.gait.population=100000", "<= 10000"),
    ("stages.gait.generations=1.0e+9", "<= 10000"),
    ("stages.adapt.fine_tune.epochs=1.0e+12", "<= 10000"),
    ("executor.workers=100000", "<= 256"),
])
def test_huge_counts_are_refused(override, bound):
    with pytest.raises(ConfigError) as info:
        load_scenario(SMOKE, [override])
    assert any(bound in line and override.split("=")[0] in line for line in info.value.problems), info.value.problems


def test_every_shipped_scenario_stays_valid():
    for path in sorted((REPO / "scenarios").glob("*.yaml")):
        load_scenario(path)


# ---------------------------------------------------------------- 11. pictures
def _png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def _png_claiming(width: int, height: int, rows: int = 16, cols: int = 16) -> bytes:
    """A PNG whose (valid-CRC) header says width × height but whose data is rows × cols."""
    raw = b"".join(b"\0" + bytes(3 * cols) for _ in range(rows))
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + _png_chunk(b"IHDR", ihdr) + _png_chunk(b"IDAT", zlib.compress(raw)) + _png_chunk(b"IEND", b"")


def _picture(tmp_path: Path, name: str, shape=(40, 60)) -> Path:
    rng = np.random.default_rng(0)
    path = tmp_path / name
    cv2.imwrite(str(path), rng.integers(0, 256, (*shape, 3), dtype=np.uint8))
    return path


def _picture_cases(tmp_path: Path) -> dict[str, tuple[Path, str]]:
    png = _picture(tmp_path, "good.png").read_bytes()
    jpg = _picture(tmp_path, "good.jpg").read_bytes()
    cases = {
        "not_an_image": ("notes.png", b"this is not a picture", "not an image"),
        "empty": ("empty.png", b"", "is empty"),
        "truncated_png": ("cut.png", png[: len(png) // 2], "truncated"),
        "truncated_jpeg": ("cut.jpg", jpg[: len(jpg) // 2], "truncated"),
        "fake_size": ("fake.png", _png_claiming(4000, 4000), "the 4000×4000 header says"),
        "huge": ("huge.png", _png_claiming(30000, 30000), "30000×30000 px; each side must be between 16 and 8192"),
        "tiny": ("tiny.png", _png_claiming(1, 1, 1, 1), "1×1 px; each side must be between 16 and 8192"),
    }
    out = {}
    for case, (name, data, expected) in cases.items():
        (tmp_path / name).write_bytes(data)
        out[case] = (tmp_path / name, expected)
    fifo = tmp_path / "pipe.png"
    os.mkfifo(fifo)
    out["fifo"] = (fifo, "is a FIFO, not a picture file")
    out["device"] = (Path("/dev/zero"), "is a device or special file")
    out["missing"] = (tmp_path / "nope.png", "file not found")
    return out


def _image_scenario(tmp_path: Path, picture: Path) -> Path:
    return _write(tmp_path, f"extends: {SMOKE}\nname: x\ntextures:\n  - {{plugin: image, path: '{picture}'}}\n", "pic.yaml")


def test_bad_pictures_are_refused_at_validation(tmp_path):
    for case, (picture, expected) in _picture_cases(tmp_path).items():
        t0 = time.perf_counter()
        line = _refused(_image_scenario(tmp_path, picture), "pic.yaml:4", "textures.0.path", expected)
        assert str(picture) in line, (case, line)
        assert time.perf_counter() - t0 < 2, case


def test_good_pictures_validate_and_load(tmp_path):
    reg = Registry.from_entry_points(autoload=False)
    for name in ("a.png", "a.jpg", "a.bmp", "a.tiff", "a.webp"):
        picture = _picture(tmp_path, name)
        scn = load_scenario(_image_scenario(tmp_path, picture))
        img = reg.build("texture", "image", scn.textures[0].config).generate(0)
        assert img.pixels.shape[:2] == (40, 60), name


def test_building_from_a_bad_picture_raises_config_error_not_a_hang(tmp_path):
    reg = Registry.from_entry_points(autoload=False)
    cases = _picture_cases(tmp_path)

    def unblock():  # should a reader block on the FIFO, a writer frees it (and the test fails on time)
        try:
            os.close(os.open(cases["fifo"][0], os.O_WRONLY | os.O_NONBLOCK))
        except OSError:
            pass

    timer = threading.Timer(5, unblock)
    timer.start()
    try:
        for case, (picture, expected) in cases.items():
            t0 = time.perf_counter()
            with pytest.raises(ConfigError, match="texture 'image'") as info:
                reg.build("texture", "image", {"path": str(picture)}).generate(0)
            assert expected in str(info.value) and "\n" not in str(info.value), (case, str(info.value))
            assert time.perf_counter() - t0 < 2, case
    finally:
        timer.cancel()


# ---------------------------------------------------------------- 12. fuzzing
_GARBAGE = [".nan", ".inf", "-.inf", "-1", "0", "1.0e+12", "99999999999999999999999", "[]", "{}", "null", "~", "true", "''",
            "&a [1, 2]", "*a", "*nope", "!!binary AAAA", "!!python/object/apply:os.system ['true']", "!!set {a, b}",
            "2020-02-30", "0x" + "f" * 40, "9" * 5000, "{{", "]]", "[" * 60, "'unterminated", '"\\x00"', "é" * 200,
            "<<: *a", "? [1]\n  : 2", "- a\n- b", "|\n  text", "a: b: c", "\t", "%YAML 1.1", "---", "...", "@", "`"]
_KEYS = ["name", "seed", "simulator", "textures", "models", "stages", "study", "extends", "executor", "plugin", "episodes",
         "path", "cache_dir", "<<", "x" * 300, "1", "null", "true"]


def _mutate(text: str, rng: np.random.Generator) -> str | bytes:
    pick = lambda seq: seq[int(rng.integers(len(seq)))]  # noqa: E731
    if not text.strip():
        return text + pick(_GARBAGE)
    lines = text.splitlines()
    kind = rng.integers(8)
    i = int(rng.integers(len(lines)))
    if kind == 0:  # a value replaced
        head = lines[i].split(":", 1)[0] if ":" in lines[i] else lines[i]
        lines[i] = f"{head}: {pick(_GARBAGE)}"
    elif kind == 1:  # a key and value inserted at some indentation
        lines.insert(i, " " * int(rng.integers(0, 8)) + f"{pick(_KEYS)}: {pick(_GARBAGE)}")
    elif kind == 2:  # lines dropped or duplicated
        del lines[i: i + int(rng.integers(1, 4))]
        if rng.random() < 0.5:
            lines.insert(i, pick(lines) if lines else "")
    elif kind == 3:  # truncated
        return text[: int(rng.integers(len(text)))]
    elif kind == 4:  # bytes flipped (not UTF-8 included)
        raw = bytearray(text.encode())
        for _ in range(int(rng.integers(1, 6))):
            raw[int(rng.integers(len(raw)))] = int(rng.integers(256))
        return bytes(raw)
    elif kind == 5:  # indentation changed
        lines[i] = " " * int(rng.integers(0, 6)) + lines[i].lstrip()
    elif kind == 6:  # a scalar's type changed
        lines[i] = lines[i].replace(": ", ": [", 1) + "]" if ": " in lines[i] else lines[i] + ": {}"
    else:  # several mutations at once
        out = text
        for _ in range(3):
            out = _mutate(out, rng) if isinstance(out, str) else out
        return out
    return "\n".join(lines) + "\n"


def test_fuzzed_scenarios_load_or_raise_config_error(tmp_path):
    base = yaml.safe_dump(load_scenario(SMOKE).raw, sort_keys=False)
    load_scenario(_write(tmp_path, base, "base.yaml"))  # the unmutated text is valid on its own
    rng = np.random.default_rng(20240613)
    t0 = time.perf_counter()
    outcomes = {"ok": 0, "refused": 0}
    for n in range(200):
        mutated = _mutate(base, rng)
        path = tmp_path / f"fuzz{n}.yaml"
        path.write_bytes(mutated if isinstance(mutated, bytes) else mutated.encode("utf-8", "surrogatepass"))
        try:
            result = load_scenario(path)
        except ConfigError as exc:
            assert str(exc) and "Traceback" not in str(exc)
            outcomes["refused"] += 1
        except BaseException as exc:  # noqa: BLE001 - the point of the test
            pytest.fail(f"mutation {n} raised {type(exc).__name__}: {exc}\n--- file ---\n{path.read_bytes()[:3000]!r}")
        else:
            assert isinstance(result, Scenario)
            outcomes["ok"] += 1
    assert outcomes["refused"] > 50 and outcomes["ok"] > 5, outcomes  # the mutations hit both sides
    assert time.perf_counter() - t0 < 30


def test_structure_survives_fuzzed_values():
    """Config structuring alone, on random values for every field of every config class."""
    rng = np.random.default_rng(7)
    values = [None, True, -1, 0, 2**70, 1e308, float("nan"), float("inf"), "x", "", [], [1, "a"], {}, {"a": 1}, 1.5]
    for cls in _config_classes():
        names = [f.name for f in attrs.fields(cls)]
        for _ in range(20):
            data = {names[int(rng.integers(len(names)))]: values[int(rng.integers(len(values)))] for _ in range(3)} if names else {}
            structure(data, cls)  # returns problems; never raises


@pytest.mark.parametrize("override, pieces", [
    ("stages=[]", ("stages", "expected a mapping", "a list")),
    ("stages=0", ("stages", "expected a mapping", "int 0")),
    ("study=[]", ("study", "expected a mapping")),
    ("stages.control.controllers=open_loop", ("stages.control.controllers", "expected a list", "[open_loop]")),
    ("stages.train.models=cnn", ("stages.train.models", "expected a list", "[cnn]")),
    ("stages.gait.gaits=forward", ("stages.gait.gaits", "expected a mapping", "'forward'")),
    ("stages.gait.gaits=[forward]", ("stages.gait.gaits", "expected a mapping", "a list")),
    ("stages.collect.gait_mix=forward", ("stages.collect.gait_mix", "expected a mapping")),
    ("stages.control.controllers=[open_loop, mpc+cnn, open_loop]", ("stages.control.controllers.2", "listed twice")),
])
def test_a_section_of_the_wrong_shape_is_refused_not_replaced(override, pieces):
    """A list, number or string where a mapping or a list belongs is named, never replaced by the
    defaults or split into letters; a controller named twice is found at validation."""
    _refused(SMOKE, *pieces, overrides=(override,))


def test_controllers_and_the_adapt_model_must_be_trained():
    line = _refused(SMOKE, "stages.control.controllers.1", "'mpc+cnn'", "not trained",
                    overrides=("stages.train.models=[action_only]", "stages.control.controllers=[open_loop, mpc+cnn]"))
    assert "stages.train.models" in line
    _refused(SMOKE, "stages.adapt.model", "not trained",
             overrides=("stages.train.models=[action_only]", "stages.control.controllers=[open_loop]",
                        "stages.adapt.enabled=true", "stages.adapt.model=cnn"))
    load_scenario(SMOKE, ["stages.train.models=[action_only]"])  # the default controllers are those of the trained models
    # a base is trained with the model that builds on it (smoke's cnn builds on action_only)
    load_scenario(SMOKE, ["stages.train.models=[cnn]", "stages.control.controllers=[open_loop, mpc+action_only, mpc+cnn]"])


def test_the_default_controllers_are_those_of_the_trained_models(tmp_path):
    from types import SimpleNamespace

    from egoframe.stage_artifacts import CHECKPOINT
    from egoframe.stages.control import controller_names
    from egoframe.training_plan import trained_keys

    for models in ("[action_only, cnn]", "[cnn]"):  # cnn builds on action_only: both are trained either way
        scn = load_scenario(SMOKE, [f"stages.train.models={models}"])  # the default controllers: valid
        assert trained_keys(scn) == ["action_only", "cnn"]
    train = tmp_path / "train"
    for k in trained_keys(scn):  # what the train stage leaves: one checkpoint per trained model
        (train / "models" / k).mkdir(parents=True)
        (train / "models" / k / CHECKPOINT).write_bytes(b"")
    assert controller_names(SimpleNamespace(scenario=scn, inputs={"train": train})) == ("open_loop", "mpc+action_only", "mpc+cnn")


def test_an_override_is_blamed_for_the_keys_it_brings_and_a_list_wants_an_index():
    line = _refused(SMOKE, "stages.contrl", "did you mean 'control'", overrides=("stages.contrl.episodes=2",))
    assert line.startswith("--set:"), line
    with pytest.raises(ConfigError, match=r"'textures' is a list of \d+ items: give an index, e\.g\. textures\.0"):
        load_scenario(SMOKE, ["textures.x.size=3"])
    with pytest.raises(ConfigError, match=r"index 9 is out of range \('textures' has \d+ items\)"):
        load_scenario(SMOKE, ["textures.9.size=3"])


def test_a_yaml_1_1_exponent_says_how_to_write_it():
    line = _refused(SMOKE, "stages.collect.sigma", "YAML reads 1e-1 as text: write 1.0e-1", overrides=("stages.collect.sigma=1e-1",))
    assert load_scenario(SMOKE, ["stages.collect.sigma=1.0e-1"]).stages.collect.sigma == pytest.approx(0.1), line
    _refused(SMOKE, "write 1.25e+3", overrides=("stages.collect.sigma=1.25e3",))  # the user's own digits, not rounded
    assert load_scenario(SMOKE, ["stages.collect.sigma=1.25e+3"]).stages.collect.sigma == 1250.0
    quoted = _refused(SMOKE, "stages.collect.sigma", "got str '10'", overrides=('stages.collect.sigma="10"',))
    assert "YAML reads" not in quoted  # quotes, not the exponent rule: no advice about exponents
    _refused(SMOKE, "got str '1.0e-1'", "it is quoted", overrides=('stages.collect.sigma="1.0e-1"',))


@attrs.frozen
class _Nested:
    pairs: tuple[tuple[float, float], ...] = ()
    by_name: dict[str, tuple[float, ...]] = attrs.field(factory=dict)


def test_a_string_in_a_nested_collection_is_named_not_split():
    """A third party's config with collections in collections gets the same guard at every level."""
    assert structure({"pairs": [[1, 2], "ab"]}, _Nested)[1] == [(("pairs", 1), "expected a list, got str 'ab' (a list of one is written [ab])")]
    assert structure({"by_name": {"a": "xyz"}}, _Nested)[1][0][0] == ("by_name", "a")
    assert structure({"by_name": {"a": [1, "q"]}}, _Nested)[1] == [(("by_name", "a", 1), "expected a number, got str 'q'")]
    assert structure({"pairs": [[1, 2]], "by_name": {"a": [3]}}, _Nested) == (_Nested(((1.0, 2.0),), {"a": (3.0,)}), [])


@pytest.mark.parametrize(("scenario", "override", "pieces"), [
    ("smoke.yaml", "tasks.0.a=-5", ("tasks.0.a", "must be > 0")),
    ("smoke.yaml", "tasks.0.a=0", ("tasks.0.a", "must be > 0")),
    ("smoke.yaml", "tasks.0.b=-1", ("tasks.0.b", "must be >= 0")),
    ("goto_grass.yaml", "tasks.0.goal=[1000, 0]", ("tasks.0.goal", "1000 m away", "at most 100 m")),
    ("goto_grass.yaml", "tasks.0.distance=101", ("tasks.0.distance", "<= 100")),
])
def test_task_weights_keep_their_sign_and_a_goal_its_reach(scenario, override, pieces):
    """A negative score weight would reward the opposite motion, and a goal given as [ahead, left]
    meets the same 100 m cap as one given by its distance."""
    _refused(REPO / "scenarios" / scenario, *pieces, overrides=(override,))


def test_the_farthest_goal_is_fine():
    load_scenario(REPO / "scenarios" / "goto_grass.yaml", ["tasks.0.goal=[60, -80]"])
