"""Hostile scenario files and pictures through `egoframe validate`: refused cleanly, how fast, in how much memory?

Run: python benchmarks/bench_hostile.py [--quick] [--only SUBSTRING] [--timeout 60] [--memory-gib 4]

Generates every case of the hardening issue's "hostile input" list into a temporary folder
(alias bombs, deep nesting, recursive aliases, long and cyclic `extends` chains, duplicate
keys, `--set extends`, long names, out-of-range seeds, FIFOs / devices / /proc files,
cache folders outside the project, NaN / infinity, huge counts, bad pictures) and runs
`egoframe validate` on each in its own process, limited to --memory-gib of address space
and --timeout seconds. A case is refused cleanly when the command exits with status 2 and
prints one message ("egoframe: error: …", or that header and one problem line) and no
traceback. Prints a table (wall time and peak RSS of each child, from wait4) and the worst
time and memory. --quick runs a handful of cases.
"""

from __future__ import annotations

import argparse
import os
import resource
import struct
import subprocess
import sys
import tempfile
import time
import zlib
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
SMOKE = REPO / "scenarios" / "smoke.yaml"
QUICK = ("valid_smoke", "alias_bomb", "extends_chain", "fifo_scenario", "nan_float", "picture_30000px")


def _png(width: int, height: int, rows: int = 16, cols: int = 16) -> bytes:
    """A PNG whose (valid-CRC) header says width × height but whose data is rows × cols."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    raw = b"".join(b"\0" + bytes(3 * cols) for _ in range(rows))
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b"")


def _bomb(levels: int = 9) -> str:
    lines = ["name: lol", "a0: &a0 [lol, lol, lol, lol, lol, lol, lol, lol, lol, lol]"]
    lines += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]" for i in range(1, levels + 1)]
    return "\n".join(lines) + "\n"


def make_cases(d: Path) -> dict[str, list[str]]:
    """case name → arguments of `egoframe validate`."""
    ext = f"extends: {SMOKE}\nname: x\n"
    cases: dict[str, list[str]] = {"valid_smoke": [str(SMOKE)]}

    def scenario(name: str, text: str | bytes, *extra: str) -> None:
        p = d / f"{name}.yaml"
        p.write_bytes(text if isinstance(text, bytes) else text.encode())
        cases[name] = [str(p), *extra]

    scenario("alias_bomb", _bomb())
    merge = ["name: x", "m0: &m0 {k0: 1, k1: 1, k2: 1, k3: 1, k4: 1, k5: 1, k6: 1, k7: 1, k8: 1, k9: 1}"]
    merge += [f"m{i}: &m{i} {{<<: [" + ", ".join([f"*m{i - 1}"] * 10) + "]}" for i in range(1, 9)]
    scenario("merge_key_bomb", "\n".join(merge) + "\n")
    value = "[&a0 [1, 1, 1, 1, 1, 1, 1, 1, 1, 1], " + ", ".join(f"&a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]" for i in range(1, 9)) + "]"
    cases["set_value_bomb"] = [str(SMOKE), "--set", f"description={value}"]
    scenario("recursive_alias", "name: x\nloop: &a [1, *a]\n")
    scenario("deep_flow_100k", "name: x\ndeep: " + "[" * 100_000 + "]" * 100_000 + "\n")
    scenario("deep_block_300", "name: x\n" + "".join("  " * i + f"k{i}:\n" for i in range(300)) + "  " * 300 + "end\n")
    scenario("deep_via_aliases", "name: x\na: &a " + "[" * 30 + "]" * 30 + "\nb: [" + "[" * 30 + "*a" + "]" * 30 + "]\n")
    for i in range(40):
        parent = f"chain{i + 1}.yaml" if i < 39 else str(SMOKE)
        (d / f"chain{i}.yaml").write_text(f"extends: {parent}\nname: c{i}\n")
    cases["extends_chain"] = [str(d / "chain0.yaml")]
    (d / "cyc_a.yaml").write_text("extends: cyc_b.yaml\nname: a\n")
    (d / "cyc_b.yaml").write_text("extends: cyc_a.yaml\nname: b\n")
    cases["extends_cycle"] = [str(d / "cyc_a.yaml")]
    scenario("extends_dev_zero", "extends: /dev/zero\nname: x\n")
    scenario("duplicate_key", ext + "stages:\n  collect: {episodes: 3}\n  collect: {episodes: 4}\n")
    cases["set_extends"] = [str(SMOKE), "--set", "extends=base.yaml"]
    scenario("name_300_chars", f"extends: {SMOKE}\nname: {'n' * 300}\n")
    scenario("model_key_300_chars", ext + f"models:\n  {'m' * 300}: {{plugin: action_only}}\n")
    scenario("seed_2_64", ext + f"seed: {2**64}\n")
    scenario("seed_negative", ext + "seed: -1\n")
    fifo = d / "fifo_scenario.yaml"
    os.mkfifo(fifo)
    cases["fifo_scenario"] = [str(fifo)]
    cases["dev_zero_scenario"] = ["/dev/zero"]
    if Path("/proc/self/pagemap").exists():
        cases["proc_file_size_0"] = ["/proc/self/pagemap"]
    scenario("file_2_mib", "name: x\n" + "# padding\n" * 220_000)
    scenario("cache_dir_absolute", ext + "textures:\n  - {plugin: grass, cache_dir: /tmp/tiles}\n")
    scenario("cache_dir_dotdot", ext + "textures:\n  - {plugin: grass, cache_dir: ../../tiles}\n")
    scenario("nan_float", ext + "stages:\n  gait: {initial: [0.1, .nan]}\n")
    scenario("inf_float", ext + "stages:\n  gait: {fall_penalty: .inf}\n")
    scenario("int_beyond_float", ext + "stages:\n  gait: {fall_penalty: 1" + "0" * 400 + "}\n")
    scenario("episodes_1e12", ext + "stages:\n  collect: {episodes: 1.0e+12}\n")
    scenario("workers_1e5", ext + "executor: {plugin: local, workers: 100000}\n")
    scenario("bad_date", ext + "description: 2020-02-30\n")
    scenario("nul_character", b"name: x\x00\n")

    # pictures, each as the only texture of a scenario
    good = _png(64, 64, 64, 64)
    pictures = {
        "picture_not_an_image": b"this is not a picture",
        "picture_empty": b"",
        "picture_truncated_png": good[: len(good) // 2],
        "picture_truncated_jpeg": b"\xff\xd8\xff\xe0\x00\x10JFIF\x00\x01\x01\x00\x00\x01\x00\x01\x00\x00"
                                  b"\xff\xc0\x00\x11\x08\x00\x40\x00\x40\x03\x01\x22\x00\x02\x11\x01\x03\x11\x01"
                                  b"\xff\xda\x00\x0c\x03\x01\x00\x02\x11\x03\x11\x00\x3f\x00" + b"\x12" * 100,
        "picture_fake_size": _png(4000, 4000),
        "picture_30000px": _png(30000, 30000),
        "picture_1x1": _png(1, 1, 1, 1),
    }
    for name, data in pictures.items():
        (d / f"{name}.png").write_bytes(data)
    os.mkfifo(d / "picture_fifo.png")
    pictures["picture_fifo"] = b""
    for name in (*pictures, "picture_dev_zero", "picture_missing"):
        path = {"picture_dev_zero": "/dev/zero", "picture_missing": str(d / "nope.png")}.get(name, str(d / f"{name}.png"))
        scenario(name, ext + f"textures:\n  - {{plugin: image, path: '{path}'}}\n")
    return cases


def run_case(args: list[str], timeout: float, memory: int, workdir: Path) -> dict:
    """One `egoframe validate` child: exit status, output, wall time, peak RSS (wait4)."""

    def limit():
        resource.setrlimit(resource.RLIMIT_AS, (memory, memory))

    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        t0 = time.perf_counter()
        proc = subprocess.Popen([sys.executable, "-m", "egoframe.cli", "validate", *args], stdout=out, stderr=err,
                                preexec_fn=limit, cwd=workdir)
        timed_out = False
        while True:
            pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
            if pid:
                break
            if time.perf_counter() - t0 > timeout:
                proc.kill()
                timed_out = True
                pid, status, usage = os.wait4(proc.pid, 0)
                break
            time.sleep(0.005)
        seconds = time.perf_counter() - t0
        proc.returncode = os.waitstatus_to_exitcode(status)  # reaped here, not by Popen
        err.seek(0)
        stderr = err.read().decode("utf-8", "replace")
    return {"rc": "timeout" if timed_out else proc.returncode, "stderr": stderr, "seconds": seconds, "peak_mib": usage.ru_maxrss / 1024}


def is_clean(res: dict) -> bool:
    lines = res["stderr"].strip().splitlines()
    return (res["rc"] == 2 and "Traceback" not in res["stderr"] and bool(lines) and lines[0].startswith("egoframe: error:")
            and (len(lines) == 1 or (len(lines) == 2 and "1 problem in" in lines[0])))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help=f"only {', '.join(QUICK)}")
    ap.add_argument("--only", default="", help="only the cases whose name contains this")
    ap.add_argument("--timeout", type=float, default=60.0, help="seconds per case (default 60)")
    ap.add_argument("--memory-gib", type=float, default=4.0, help="address-space limit per case (default 4 GiB)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="egoframe-hostile-") as tmp:
        d = Path(tmp)
        cases = make_cases(d)
        names = [n for n in cases if (not args.quick or n in QUICK) and args.only in n]
        from egoframe.bench import machine_line

        print(machine_line())
        print(f"{len(names)} cases; each `egoframe validate` limited to {args.memory_gib:g} GiB and {args.timeout:g} s\n")
        print(f"{'case':24s} {'exit':>7s} {'clean':>5s} {'time s':>7s} {'peak MiB':>8s}  message")
        results = {}
        for name in names:
            res = results[name] = run_case(cases[name], args.timeout, int(args.memory_gib * 2**30), d)
            lines = res["stderr"].strip().splitlines()
            message = (lines[-1] if lines else "(ok)").replace(str(d) + "/", "").strip()
            clean = "yes" if is_clean(res) else ("-" if name == "valid_smoke" and res["rc"] == 0 else "NO")
            print(f"{name:24s} {res['rc']!s:>7s} {clean:>5s} {res['seconds']:7.2f} {res['peak_mib']:8.0f}  {message[:90]}", flush=True)
    hostile = {n: r for n, r in results.items() if n != "valid_smoke"}
    if not hostile:
        return
    clean = sum(is_clean(r) for r in hostile.values())
    slow = max(hostile, key=lambda n: hostile[n]["seconds"])
    big = max(hostile, key=lambda n: hostile[n]["peak_mib"])
    print(f"\nrefused cleanly: {clean} of {len(hostile)} hostile cases")
    print(f"slowest: {slow} ({hostile[slow]['seconds']:.2f} s); most memory: {big} ({hostile[big]['peak_mib']:.0f} MiB peak RSS)")
    if "valid_smoke" in results:
        base = results["valid_smoke"]
        print(f"for comparison, validating scenarios/smoke.yaml: {base['seconds']:.2f} s, {base['peak_mib']:.0f} MiB")


if __name__ == "__main__":
    main()
