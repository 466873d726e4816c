"""Accuracy of the adapt stage's odometry (egoframe.odometry) on real simulator data.

Collects noisy-gait episodes (σ = 0.2) with a scenario's world on the intact robot and on its
damaged variant (``stages.adapt.damage``), fits the ridge odometry on the intact training
episodes and prints R² and RMSE per output on held-out intact episodes and on the damaged ones,
for all features, frame features only and IMU features only.

    python experiments/odometry_accuracy.py scenarios/damage_shank50_forward.yaml \
        --intact 64 --damaged 12 --steps 80 --out /tmp/odo_bench [--gait runs/.cache/gait-*/gait.json]

Without ``--gait`` the gait plugin's built-in parameters are used. Datasets already in
``--out`` are reused.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from egoframe.collection import EpisodePlan, collect_shard
from egoframe.dataset import Dataset, split_by_episode
from egoframe.odometry import Odometry, dataset_features, n_frame_features, r2_per_output, rmse_per_output
from egoframe.records import MOTION_NAMES
from egoframe.registry import default_registry
from egoframe.scenario import damaged_simulator, load_scenario
from egoframe.seeding import derive_seed
from egoframe.world import WorldSpec, texture_labels


def collect(scn, reg, gait, damaged: bool, n: int, steps: int, out: Path) -> Dataset:
    if (out / "meta.json").is_file():
        return Dataset(out)
    spec = damaged_simulator(scn, reg, scn.stages.adapt.damage) if damaged else None
    ws = WorldSpec.from_scenario(scn, reg, simulator=spec)
    texs = texture_labels(scn.textures)
    tag = "damaged" if damaged else "intact"
    plans = [EpisodePlan(i, texs[i % len(texs)], derive_seed(1, "bench-texture", i % 3), derive_seed(7, tag, i)) for i in range(n)]
    collect_shard(ws, gait, plans, 0.2, steps, str(out), texs, {})  # the simulator records its own timing
    return Dataset(out)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("scenario")
    ap.add_argument("--intact", type=int, default=64)
    ap.add_argument("--damaged", type=int, default=12)
    ap.add_argument("--steps", type=int, default=80)
    ap.add_argument("--out", default="/tmp/odo_bench")
    ap.add_argument("--gait", default=None)
    a = ap.parse_args()
    reg = default_registry()
    scn = load_scenario(a.scenario, registry=reg)
    gait = scn.gait.build(reg)
    if a.gait:
        gait.with_params(np.asarray(json.loads(Path(a.gait).read_text())["params"], np.float64))
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    ds = collect(scn, reg, gait, False, a.intact, a.steps, out / "intact")
    dd = collect(scn, reg, gait, True, a.damaged, a.steps, out / "damaged")
    t1 = time.perf_counter()
    sp = split_by_episode(ds, val_fraction=0.15, test_fraction=0.25, seed=0)
    X = {k: dataset_features(ds, getattr(sp, k)) for k in ("train", "val", "test")}
    rd = np.arange(len(dd))
    Xd = dataset_features(dd, rd)
    t2 = time.perf_counter()
    Y = {k: np.asarray(ds.motion[getattr(sp, k)], np.float64) for k in ("train", "val", "test")}
    yd = np.asarray(dd.motion[rd], np.float64)
    nf = n_frame_features(int(ds.frames.shape[1]))
    print(f"intact rows train/val/test {len(Y['train'])}/{len(Y['val'])}/{len(Y['test'])}, damaged rows {len(yd)}; "
          f"collect {t1 - t0:.0f} s, features {1e3 * (t2 - t1) / (sum(map(len, Y.values())) + len(yd)):.1f} ms/row")
    print("| features | split | " + " | ".join(f"R² {n}" for n in MOTION_NAMES) + " |")
    print("|---|---|" + "---|" * 6)
    for name, cols in (("all", slice(None)), ("frames only", slice(0, nf)), ("IMU only", slice(nf, None))):
        odo = Odometry.fit_features(X["train"][:, cols], Y["train"], X["val"][:, cols], Y["val"], n_frames=5, control_dt=ds.control_dt)
        for split, Xs, ys in (("intact test", X["test"][:, cols], Y["test"]), ("damaged", Xd[:, cols], yd)):
            r2 = r2_per_output(ys, odo.estimate_features(Xs))
            print(f"| {name} | {split} | " + " | ".join(f"{v:.3f}" for v in r2) + " |")
        if name == "all":
            rm = rmse_per_output(Y["test"], odo.estimate_features(X["test"]))
            rmd = rmse_per_output(yd, odo.estimate_features(Xd))
            print("RMSE intact test:", " ".join(f"{n} {v:.4f}" for n, v in zip(MOTION_NAMES, rm, strict=True)))
            print("RMSE damaged:    ", " ".join(f"{n} {v:.4f}" for n, v in zip(MOTION_NAMES, rmd, strict=True)))


if __name__ == "__main__":
    main()
