"""The table of docs/performance.md: each figure of issue 15 against the reference system, the
figure before the work and the physics limit, from the outputs that measured them.

    egoframe bench --json bench.json                                   # the one-core suite
    python benchmarks/bench_collect.py --steps 2000 > collect.jsonl     # 1 and 2 workers
    python benchmarks/bench_planning.py --threads 1 --warmup 40 > plan.txt # and with the old code: plan_old.txt
    egoframe run scenarios/forward_grass.yaml --out runs --run-id main  # the main job, empty cache
    python benchmarks/perf_table.py --bench bench.json --collect collect.jsonl --planning plan.txt \
        --planning-before plan_old.txt --main runs/forward_grass/main

Every figure printed comes from those files; "before" is the figure issue 15 quotes for the
code before the work (same machine kind), "reference" the reference system's (its code on
PyBullet, measured on the same machine kind: :data:`egoframe.bench.REFERENCE`). A missing
input leaves its rows out.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from egoframe.bench import REFERENCE

#: the figures of the code before issue 15's work, as the issue states them (2-core machine, idle)
BEFORE = {
    "full control steps": "132–147 steps/CPU-s",
    "camera frames": "7,000–7,500 frames/CPU-s",
    "collection, 1 worker": "126 samples/CPU-s",
    "collection, 2 workers": "109–111 samples/CPU-s",
    "training cnn (main job)": "484 samples/s",
    "training cnn_imu (main job)": "399 samples/s",
    "MPC plan (cnn)": "3 ms (50 one-step candidates)",
    "main job, empty cache": "17 min 42 s",
}


def _fmt(v: float) -> str:
    return f"{v:,.0f}" if abs(v) >= 100 else f"{v:,.1f}"


def bench_rows(path: Path) -> tuple[list[tuple[str, ...]], dict]:
    report = json.loads(path.read_text())
    results = {r["name"]: r for r in report["results"]}
    limit = results.get("physics limit")
    rows = []
    for name, r in results.items():
        value = f"{_fmt(r['value'])} {r['unit']}"
        share = ""
        if limit and name in ("full control steps", "collection samples"):
            share = f"{r['value'] / limit['value']:.0%} of it"
        rows.append((name, value, BEFORE.get(name, "–"), REFERENCE.get(name, "–"), share))
    return rows, report


def collect_rows(path: Path) -> list[tuple[str, ...]]:
    rows, rates = [], {}
    for line in path.read_text().splitlines():
        d = json.loads(line)
        if d.get("measure") == "collect":
            w = int(d["workers"])
            rates[w] = d["samples_per_s"]
            per = d["samples_per_cpu_s"]
            rows.append((f"collection, {w} worker{'s' if w > 1 else ''}",
                         f"{_fmt(d['samples_per_s'])} samples/s wall ({_fmt(per)} per CPU-s; load {d['load_before'][0]:.2f})",
                         BEFORE.get(f"collection, {w} worker{'s' if w > 1 else ''}", "–"), REFERENCE["collection samples"] if w == 1 else "–", ""))
    if 1 in rates and 2 in rates:
        rows.append(("collection, 2 workers ÷ 1 (wall)", f"{rates[2] / rates[1]:.2f}×", "–", "–", "goal ≥ 1.8×"))
    return rows


def planning_rows(path: Path, before: Path | None) -> list[tuple[str, ...]]:
    """The cnn lines of benchmarks/bench_planning.py's output (the default residual cnn, one thread)."""
    def read(f: Path) -> dict[str, str]:
        got = {}
        for line in f.read_text().splitlines():
            if line.startswith("cnn ") and "CPU" in line:
                label = line[3:].split("plan+exec-predict")[0].strip()
                got[label] = line.rsplit("CPU", 1)[1].strip()
        return got

    now, old = read(path), read(before) if before else {}
    return [(f"MPC plan, residual cnn: {label}", v, old.get(label, "–"), "–", "") for label, v in now.items()]


def main_rows(run: Path) -> list[tuple[str, ...]]:
    rows = []
    train = json.loads((run / "train" / "train.json").read_text())
    for key in ("cnn", "cnn_imu"):
        if key in train:
            t = train[key]
            rows.append((f"training {key} (main job)", f"{_fmt(t['samples_per_s'])} samples/s ({t['epochs']:.1f} epochs, "
                         f"{t['train_seconds']:.0f} s)", BEFORE[f"training {key} (main job)"],
                         REFERENCE["training samples: cnn"] if key == "cnn" else "–", "goal ≥ 3× before"))
    metrics = json.loads((run / "metrics.json").read_text())
    stages = {k[len("timings_s."):]: v for k, v in metrics.items() if k.startswith("timings_s.") and isinstance(v, int | float)}
    total = sum(v for k, v in stages.items() if k != "total") if "total" not in stages else stages["total"]
    order = ("gait", "collect", "train", "evaluate", "control")
    detail = ", ".join(f"{k} {stages[k]:.0f} s" for k in sorted((k for k in stages if k != "total"),
                                                                key=lambda k: order.index(k) if k in order else len(order)))
    rows.append(("main job, empty cache", f"{int(total // 60)} min {total % 60:.0f} s ({detail})", BEFORE["main job, empty cache"], "–", "goal ≤ 15 min"))
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bench", type=Path, help="egoframe bench --json output")
    ap.add_argument("--collect", type=Path, help="benchmarks/bench_collect.py output (JSON lines)")
    ap.add_argument("--planning", type=Path, help="benchmarks/bench_planning.py output")
    ap.add_argument("--planning-before", type=Path, help="the same with the code before (its 'before' column)")
    ap.add_argument("--main", type=Path, help="the main job's run folder (runs/forward_grass/<run-id>)")
    args = ap.parse_args()
    rows, machine = [], None
    if args.bench:
        got, report = bench_rows(args.bench)
        rows += got
        machine = report["machine"]
    if args.collect:
        rows += collect_rows(args.collect)
    if args.planning:
        rows += planning_rows(args.planning, args.planning_before)
    if args.main:
        rows += main_rows(args.main)
    if not rows:
        print("nothing to tabulate: give --bench, --collect and/or --main", file=sys.stderr)
        return 2
    cmd = "python benchmarks/perf_table.py" + "".join(f" --{k.replace('_', '-')} {v}" for k, v in vars(args).items() if v is not None)
    print(f"<!-- generated by `{cmd}` -->\n")
    if machine:
        v = machine.get("versions", {})
        print(f"Machine: {machine.get('cpu')}, {machine.get('cores')} cores, load {machine.get('load', ['?'])[0]} at the bench's start; "
              + ", ".join(f"{k} {x}" for k, x in v.items()) + "\n")
    print("| figure | egoframe now | before (issue 15) | reference system | share of the physics limit; goal |")
    print("|---|---|---|---|---|")
    for r in rows:
        print("| " + " | ".join(r) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
