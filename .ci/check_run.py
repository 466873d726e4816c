"""Check that a finished run folder holds every artifact and finite metrics in the documented layout."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

CONTROLLERS = ("open_loop", "mpc+action_only", "mpc+imu_ekf", "mpc+cnn", "mpc+cnn_imu")
MODELS = ("cnn", "action_only", "imu_ekf", "cnn_imu")
OUTPUTS = ("dx", "dy", "dz", "droll", "dpitch", "dyaw")


def main(run_dir: Path) -> int:
    problems = []
    for name in ("scenario.yaml", "run.log", "stages.json", "report.md", "metrics.json", "gait", "collect", "train", "evaluate", "control"):
        if not (run_dir / name).exists():
            problems.append(f"missing {name}")
    metrics = json.loads((run_dir / "metrics.json").read_text()) if (run_dir / "metrics.json").exists() else {}
    for key, value in metrics.items():
        if isinstance(value, float) and not math.isfinite(value):
            problems.append(f"metric {key} is not finite: {value}")
    scenario = (run_dir / "scenario.yaml").read_text() if (run_dir / "scenario.yaml").exists() else ""
    tasks = [line.split(":", 1)[1].strip() for line in scenario.splitlines() if line.strip().startswith("- plugin:") and "forward" in line]
    for model in MODELS:
        for out in OUTPUTS:
            if not any(k.startswith("prediction.") and k.endswith(f".{model}.r2.{out}") for k in metrics):
                problems.append(f"no prediction.<terrain>.{model}.r2.{out}")
    for ctrl in CONTROLLERS:
        for suffix in ("score_mean", "score_std", "episodes"):
            if f"control.forward.{ctrl}.{suffix}" not in metrics:
                problems.append(f"no control.forward.{ctrl}.{suffix}")
    if metrics.get("budget_limited") is not False:
        problems.append("budget_limited is not false: a shipped scenario must train on epoch budgets")
    for pair in ("action_only_vs_cnn", "imu_ekf_vs_cnn_imu"):  # A: the model listed first in `models:`
        for field in ("diff", "lo", "hi", "verdict"):
            if f"compare.prediction.all.{pair}.r2.dy.{field}" not in metrics:
                problems.append(f"no compare.prediction.all.{pair}.r2.dy.{field}")
    if not any(k.startswith("compare.control.forward.") and k.endswith(".verdict") for k in metrics):
        problems.append("no compare.control.forward.*.verdict")
    for stage in ("gait", "collect", "train", "evaluate", "control"):
        if f"timings_s.{stage}" not in metrics:
            problems.append(f"no timings_s.{stage}")
    pngs = list((run_dir / "plots").glob("*.png")) if (run_dir / "plots").exists() else []
    if not pngs:
        problems.append("no plots")
    if problems:
        print("run check FAILED:\n  " + "\n  ".join(problems))
        return 1
    print(f"run check ok: {len(metrics)} finite metrics, {len(pngs)} plots, tasks {tasks or ['forward']}")
    return 0


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1])))
