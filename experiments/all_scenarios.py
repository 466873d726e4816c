"""Run the 16 terrain × task scenarios and tabulate their control scores.

  python experiments/all_scenarios.py --out runs --jobs 2

They share gait, data and models through the artifact cache (only their control stages
differ), so after the first scenario each costs one control stage. Writes
``<out>/scenarios_table.md`` with mean ± std of every controller's episode score.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

TERRAINS = ("rug", "grids", "color_dots", "grass")
TASKS = ("forward", "backward", "turn_left", "turn_right")
CONTROLLERS = ("open_loop", "mpc+action_only", "mpc+imu_ekf", "mpc+cnn", "mpc+cnn_imu")


def run_one(name: str, out: Path, run_id: str) -> Path:
    scenario = Path(__file__).resolve().parent.parent / "scenarios" / f"{name}.yaml"
    subprocess.run([sys.executable, "-m", "egoframe.cli", "run", str(scenario), "--out", str(out), "--run-id", run_id], check=True)
    return out / name / run_id


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("runs"))
    ap.add_argument("--run-id", default="table")
    ap.add_argument("--jobs", type=int, default=1, help="scenarios run at once (after the first, which builds the shared artifacts)")
    args = ap.parse_args()
    names = [f"{task}_{terrain}" for terrain in TERRAINS for task in TASKS]
    first = "forward_grass"
    run_one(first, args.out, args.run_id)
    rest = [n for n in names if n != first]
    with ThreadPoolExecutor(args.jobs) as pool:
        list(pool.map(lambda n: run_one(n, args.out, args.run_id), rest))
    lines = ["| terrain | task | " + " | ".join(CONTROLLERS) + " | best |", "|---|---|" + "---|" * (len(CONTROLLERS) + 1)]
    for terrain in TERRAINS:
        for task in TASKS:
            m = json.loads((args.out / f"{task}_{terrain}" / args.run_id / "metrics.json").read_text())
            cells, best, best_v = [], "", -float("inf")
            for c in CONTROLLERS:
                mean, std = m.get(f"control.{task}.{c}.score_mean"), m.get(f"control.{task}.{c}.score_std")
                cells.append("–" if mean is None else f"{mean:.2f} ± {std:.2f}")
                if mean is not None and mean > best_v:
                    best, best_v = c, mean
            lines.append(f"| {terrain} | {task} | " + " | ".join(cells) + f" | {best} |")
    table = "\n".join(lines) + "\n"
    (args.out / "scenarios_table.md").write_text(table)
    print(table)


if __name__ == "__main__":
    main()
