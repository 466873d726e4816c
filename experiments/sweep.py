"""Experiments over pipeline variants: the IMU-quality sweep and the data-scale curve.

  python experiments/sweep.py imu   scenarios/forward_grass.yaml --out runs-sweep
  python experiments/sweep.py scale scenarios/forward_grass.yaml --out runs-sweep --episodes 100 200 400

Each variant is an ordinary pipeline run (cached like any other, up to the evaluate stage)
of the scenario with some ``--set`` overrides. ``imu`` re-collects the data with each IMU
preset of :mod:`egoframe.sensors.imu` (the physics, the frames and the labels do not depend
on the IMU's noise stream: the script checks that the labels are identical) and trains the
IMU and action-only models on each, so the visual model of the base run is compared on the
same test episodes. ``scale`` varies the number of collected episodes and trains every model.
Writes ``<out>/<kind>_sweep.md`` (table of held-out R² on dx, dy, dyaw) and ``<kind>_sweep.png``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from egoframe.pipeline import Pipeline
from egoframe.scenario import load_scenario

IMU_PRESETS = ("ideal", "bmi088", "mpu6050", "mpu6050_practice", "hobby")  # increasing error
OUTPUTS = ("dx", "dy", "dyaw")


def _run(scenario: str, overrides: list[str], out: Path, run_id: str) -> tuple[dict, Path]:
    scn = load_scenario(scenario, overrides)
    pipe = Pipeline(scn, runs_root=out, run_id=run_id, until="evaluate", echo=lambda m: print(f"  [{run_id}] {m}", flush=True))
    pipe.run()
    metrics = json.loads((pipe.paths["evaluate"] / "prediction.json").read_text())
    return metrics, pipe.paths["collect"]


def _r2(metrics: dict, terrain: str, model: str) -> list[float]:
    return [metrics.get(f"prediction.{terrain}.{model}.r2.{o}", float("nan")) for o in OUTPUTS]


def imu_sweep(args) -> None:
    base, base_collect = _run(args.scenario, list(args.set), args.out, "base")
    base_motion = np.load(base_collect / "dataset" / "motion.npy", mmap_mode="r")
    rows = []
    for preset in args.presets:
        over = [*args.set, f"simulator.imu.preset={preset}", "stages.train.models=[action_only, imu_ekf]"]
        m, collect = _run(args.scenario, over, args.out, f"imu-{preset}")
        motion = np.load(collect / "dataset" / "motion.npy", mmap_mode="r")
        same = motion.shape == base_motion.shape and np.array_equal(motion, base_motion)
        rows.append((preset, _r2(m, "all", "imu_ekf"), _r2(m, "all", "action_only"), same))
        print(f"{preset}: imu_ekf R² {rows[-1][1]}, labels identical to base: {same}", flush=True)
    cnn = _r2(base, "all", "cnn")
    lines = [
        "| IMU preset | imu_ekf dx | dy | dyaw | action_only dx | dy | dyaw | labels identical to the base run |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for preset, imu, act, same in rows:
        lines.append(f"| {preset} | " + " | ".join(f"{v:.3f}" for v in imu) + " | " + " | ".join(f"{v:.3f}" for v in act) + f" | {same} |")
    lines.append("| **cnn (base run, no IMU)** | " + " | ".join(f"{v:.3f}" for v in cnn) + " | | | | |")
    (args.out / "imu_sweep.md").write_text("\n".join(lines) + "\n")
    _plot(args.out / "imu_sweep.png", [r[0] for r in rows], {"imu_ekf": [r[1] for r in rows], "action_only": [r[2] for r in rows]}, {"cnn": cnn}, "IMU preset (increasing error)")
    print("\n".join(lines))


def scale_sweep(args) -> None:
    rows = []
    models = ("action_only", "imu_ekf", "cnn", "cnn_imu")
    for n in args.episodes:
        m, collect = _run(args.scenario, [*args.set, f"stages.collect.episodes={n}"], args.out, f"scale-{n}")
        n_rows = int(json.loads((collect / "summary.json").read_text())["rows"])
        rows.append((n, n_rows, {k: _r2(m, "all", k) for k in models}))
    lines = ["| episodes | steps | " + " | ".join(f"{k} dx | dy | dyaw" for k in models) + " |", "|---|---|" + "---|" * (3 * len(models))]
    for n, n_rows, r in rows:
        lines.append(f"| {n} | {n_rows} | " + " | ".join(" | ".join(f"{v:.3f}" for v in r[k]) for k in models) + " |")
    (args.out / "scale_sweep.md").write_text("\n".join(lines) + "\n")
    _plot(args.out / "scale_sweep.png", [str(r[1]) for r in rows], {k: [r[2][k] for r in rows] for k in models}, {}, "dataset size (steps)")
    print("\n".join(lines))


def _plot(path: Path, xs: list[str], series: dict[str, list[list[float]]], flat: dict[str, list[float]], xlabel: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from egoframe.palette import model_colour

    fig, axes = plt.subplots(1, len(OUTPUTS), figsize=(4.5 * len(OUTPUTS), 3.6), sharey=True)
    for j, out in enumerate(OUTPUTS):
        ax = axes[j]
        for name, vals in series.items():
            ax.plot(range(len(xs)), [v[j] for v in vals], marker="o", label=name, color=model_colour(name))
        for name, vals in flat.items():
            ax.axhline(vals[j], ls="--", color=model_colour(name), label=name)
        ax.set_xticks(range(len(xs)), xs, rotation=30)
        ax.set_title(f"held-out R², {out}")
        ax.set_xlabel(xlabel)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("R²")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("kind", choices=("imu", "scale"))
    ap.add_argument("scenario")
    ap.add_argument("--out", type=Path, default=Path("runs-sweep"))
    ap.add_argument("--set", action="append", default=[], metavar="KEY.PATH=VALUE")
    ap.add_argument("--episodes", type=int, nargs="+", default=[100, 200, 400])
    ap.add_argument("--presets", nargs="+", default=list(IMU_PRESETS), choices=IMU_PRESETS, help="IMU presets (imu sweep)")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    (imu_sweep if args.kind == "imu" else scale_sweep)(args)


if __name__ == "__main__":
    sys.exit(main())
