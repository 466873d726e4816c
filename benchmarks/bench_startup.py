"""Start-up time of `egoframe --help` and `egoframe plugins` (goal: under 0.5 s).

Run: python benchmarks/bench_startup.py [--repeat 10]
Prints the median and min wall time of each command, in fresh interpreter processes, and
whether torch / dartpy were imported.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time


def _time(args: list[str], repeat: int) -> list[float]:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "egoframe.cli", *args], check=True, capture_output=True)
        times.append(time.perf_counter() - t0)
    return times


def _heavy_imports(args: list[str]) -> list[str]:
    code = (
        "import sys; from egoframe.cli import main\n"
        "try:\n    main(%r)\nexcept SystemExit:\n    pass\n"
        "print('HEAVY:' + ','.join(m for m in ('torch', 'dartpy', 'ray', 'cv2', 'matplotlib') if m in sys.modules))" % (args,)
    )
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout
    line = [ln for ln in out.splitlines() if ln.startswith("HEAVY:")][-1]
    return [m for m in line[len("HEAVY:") :].split(",") if m]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeat", type=int, default=10)
    args = ap.parse_args()
    base = _time(["--version"], 3)  # warm the OS file cache
    del base
    from egoframe.bench import machine_line  # (in this process only: the timed commands run in fresh ones)

    print(f"{machine_line()}; {args.repeat} runs each")
    for cmd in (["--help"], ["plugins"]):
        times = _time(cmd, args.repeat)
        print(f"egoframe {' '.join(cmd):10s} median {statistics.median(times) * 1000:6.0f} ms  min {min(times) * 1000:6.0f} ms  heavy modules imported: {_heavy_imports(cmd) or 'none'}")


if __name__ == "__main__":
    main()
