"""Train one extra self-model on an existing run's cached data and compare it per terrain.

  python experiments/retrain_model.py runs/forward_grass/main --key cnn_res \\
      --spec '{plugin: cnn_imu, base: action_only}' --seed-key cnn --out runs-retrain/cnn_res

Reads the run folder's ``collect`` (dataset + split) and ``train`` (checkpoints) links and
its resolved ``scenario.yaml``. The new model ``--key`` (a ``models:`` entry given as YAML,
resolved and validated like a scenario's) is trained exactly as the train stage would train
it — same rows, normalisation, training augmentation, and the seed the stage derives for
``--seed-key`` (default: ``--key``) — except that a ``base:`` is taken from the run's
*stored* checkpoint instead of being retrained, so the new model is compared against the
very base model the run evaluated. Then the new model and the run's stored models are
evaluated on the held-out test rows per terrain (the evaluate stage's metrics) and the
R² of dx, dy, dyaw is printed as a markdown table; ``<out>/prediction.json`` holds every
metric and ``<out>/models/<key>/`` the checkpoint, fit.json and curve.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import attrs
import numpy as np
import yaml

from egoframe.records import MOTION_NAMES
from egoframe.registry import default_registry
from egoframe.scenario import build_scenario
from egoframe.seeding import derive_seed
from egoframe.stages.evaluate import _subsets, metrics
from egoframe.stages.train import (
    CHECKPOINT,
    _augmenters,
    base_of,
    load_model,
    load_split,
)

OUTPUTS = ("dx", "dy", "dyaw")


class _Ctx:
    def __init__(self, scenario, registry):
        self.scenario, self.registry = scenario, registry

    def build(self, spec):
        return spec.build(self.registry)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run", type=Path, help="run folder (with collect/, train/ and scenario.yaml)")
    ap.add_argument("--key", required=True, help="models: key of the new model")
    ap.add_argument("--spec", required=True, help="YAML of the models: entry, e.g. '{plugin: cnn_imu, base: action_only}'")
    ap.add_argument("--seed-key", default=None, help="train with the seed the stage derives for this key (default --key)")
    ap.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    ap.add_argument("--compare", nargs="*", default=None, help="stored models to evaluate alongside (default: all)")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    reg = default_registry()
    data = yaml.safe_load((args.run / "scenario.yaml").read_text())
    data["models"][args.key] = yaml.safe_load(args.spec)
    scn = build_scenario(data, source=str(args.run / "scenario.yaml"), registry=reg)
    train_dir = (args.run / "train").resolve()
    ds, split = load_split((args.run / "collect").resolve())
    spec = scn.models[args.key]
    model = spec.build(reg)
    b = base_of(spec)
    if b is not None:
        model.set_base(load_model(reg, scn, train_dir, b))
    aug = _augmenters(_Ctx(scn, reg)) if scn.randomizers else []
    if aug and hasattr(model, "set_training_augmentation"):
        model.set_training_augmentation(aug)
    seed = derive_seed(derive_seed(scn.seed, "stage", "train"), "train", args.seed_key or args.key)
    out = args.out / "models" / args.key
    out.mkdir(parents=True, exist_ok=True)
    load0 = os.getloadavg()
    print(f"training {args.key} ({spec.plugin}, base {b}) on {len(split.train)} rows; load average {load0}", flush=True)
    t0 = time.perf_counter()
    report = model.fit(ds, split.train, split.val, seed=seed, log_dir=out)
    model.save(out / CHECKPOINT)
    fit = attrs.asdict(report)
    fit.update({"key": args.key, "plugin": spec.plugin, "base": b, "wall_seconds": time.perf_counter() - t0, "load_before": load0, "load_after": os.getloadavg()})
    (out / "fit.json").write_text(json.dumps(fit, indent=1, default=float))
    print(f"{args.key}: best val {report.best_val_loss:.4f}, {report.epochs:.2f} epochs, {report.samples_per_s:.0f} samples/s, stopped by {report.info['stopped_by']}; load average {os.getloadavg()}", flush=True)

    stored = [k for k in scn.models if k != args.key and (train_dir / "models" / k / CHECKPOINT).is_file()]
    if args.compare is not None:
        stored = [k for k in stored if k in args.compare]
    subsets = _subsets(ds, split)
    all_rows = np.unique(np.concatenate(list(subsets.values())))
    y_all = np.asarray(ds.motion[all_rows], np.float64)
    fresh = type(model).load(out / CHECKPOINT)  # evaluate the saved checkpoint, as the evaluate stage would
    preds = {k: np.asarray(load_model(reg, scn, train_dir, k).predict_rows(ds, all_rows)) for k in stored}
    preds[args.key] = np.asarray(fresh.predict_rows(ds, all_rows))
    flat = {}
    for terrain, rows in subsets.items():
        pos = np.searchsorted(all_rows, rows)
        for k, p in preds.items():
            m = metrics(p[pos], y_all[pos])
            for kind in ("rmse", "r2"):
                for o in MOTION_NAMES:
                    flat[f"prediction.{terrain}.{k}.{kind}.{o}"] = m[kind][o]
    (args.out / "prediction.json").write_text(json.dumps(flat, indent=1, sort_keys=True))
    lines = ["| terrain | model | R² dx | dy | dyaw |", "|---|---|---|---|---|"]
    for terrain in subsets:
        for k in preds:
            lines.append(f"| {terrain} | {k} | " + " | ".join(f"{flat[f'prediction.{terrain}.{k}.r2.{o}']:.3f}" for o in OUTPUTS) + " |")
    table = "\n".join(lines) + "\n"
    (args.out / "r2.md").write_text(table)
    print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
