"""Learning-rate comparison behind the default (docs/self_models.md): lr 1e-3 cosine vs Table 2's 1e-4.

    python benchmarks/bench_models.py --rows 3000 --models action_only   # builds the synthetic data once
    python experiments/learning_rate.py [--data /tmp/egoframe_bench_data/r3000_s128]
"""

import argparse
import json
from pathlib import Path

import torch

from egoframe.dataset import Dataset, split_by_episode
from egoframe.stages.evaluate import metrics
from egoframe_baselines.config import ActionOnlyConfig
from egoframe_baselines.model import ActionOnlyModel
from egoframe_cnn.config import CnnConfig
from egoframe_cnn.model import CnnModel

ap = argparse.ArgumentParser()
ap.add_argument("--data", default="/tmp/egoframe_bench_data/r3000_s128")
ap.add_argument("--cnn-seconds", type=float, default=90)
args = ap.parse_args()
torch.set_num_threads(1)
ds = Dataset(Path(args.data))
sp = split_by_episode(ds, val_fraction=0.1, test_fraction=0.2, seed=0)
cnn = {"max_seconds": args.cnn_seconds, "patience": 100, "eval_every_samples": 1024, "base": None}  # standalone cnn
for name, mk in [
    ("action_only lr1e-3 cosine", lambda: ActionOnlyModel(ActionOnlyConfig(max_seconds=20, lr=1e-3))),
    ("action_only lr1e-4 constant (Table 2)", lambda: ActionOnlyModel(ActionOnlyConfig(max_seconds=20, lr=1e-4, lr_schedule="constant"))),
    ("cnn lr1e-3 cosine", lambda: CnnModel(CnnConfig(lr=1e-3, **cnn))),
    ("cnn lr1e-4 constant (Table 2)", lambda: CnnModel(CnnConfig(lr=1e-4, lr_schedule="constant", **cnn))),
]:
    m = mk()
    rep = m.fit(ds, sp.train, sp.val, seed=0)
    mm = metrics(m.predict_rows(ds, sp.test), ds.motion[sp.test])
    print(json.dumps({"run": name, "best_val": round(rep.best_val_loss, 4), "samples": rep.samples_seen, "sps": round(rep.samples_per_s), "test_r2": {k: round(v, 3) for k, v in mm["r2"].items()}}), flush=True)
