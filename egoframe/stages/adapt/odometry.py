"""Stage ``odometry``: the robot's own motion estimate (:mod:`egoframe.odometry`), fitted once on
the intact dataset.

Input: ``collect`` (the dataset and its split). A ridge regression from each step's own camera
frames and IMU to its motion, fitted on the training rows (the ridge strength picked on the
validation rows), its R² and RMSE per output measured on the test rows (the validation rows when
the split has no test rows). The row sets are capped at :data:`ROW_CAPS` rows, taken evenly
spaced. It reads no setting of the scenario: its key is the collect stage's key (and egoframe's
version), so every damage scenario that uses one dataset shares one odometry model. Enabled with
the adapt stage (``stages.adapt.enabled``), which reads it through
:func:`egoframe.stage_artifacts.load_odometry`.

Outputs in ``ctx.out``: ``odometry.npz`` (the model, :meth:`~egoframe.odometry.Odometry.save`;
``info["test"]``: the test figures, ``info["fit_seconds"]``) and ``odometry.json`` (the test
figures, the rows used, the ridge strength and the seconds the fit took).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from ...odometry import FEATURE_VERSION, Odometry, control_dt_of, dataset_features, n_frame_features
from ...stage_artifacts import ODOMETRY_FILE, load_split

#: at most this many rows (evenly spaced) of each split are used
ROW_CAPS = {"train": 30000, "val": 5000, "test": 8000}


def cap_rows(rows, n: int) -> np.ndarray:
    """``rows``, or ``n`` of them evenly spaced when there are more."""
    rows = np.asarray(rows, np.int64)
    return rows[np.linspace(0, len(rows) - 1, n).round().astype(int)] if len(rows) > n else rows


def fit(ds, split, progress=None) -> Odometry:
    """The odometry model of a dataset and its split, with its test figures in ``info["test"]``."""
    train, val = cap_rows(split.train, ROW_CAPS["train"]), cap_rows(split.val, ROW_CAPS["val"])
    test_rows = cap_rows(split.test if len(split.test) else split.val, ROW_CAPS["test"])
    t0 = time.perf_counter()
    odo = Odometry.fit(ds, train, val, progress=progress)
    odo.info["test"] = odo.evaluate(ds, test_rows, features=dataset_features(ds, test_rows, control_dt=odo.control_dt, progress=progress))
    odo.info["fit_seconds"] = time.perf_counter() - t0
    return odo


def fit_frames_only(ds, split, *, max_train: int = ROW_CAPS["train"], progress=None) -> Odometry:
    """The paper's detector input: the same ridge on the camera's features alone (no IMU), its test
    figures in ``info["test"]``. It reads a full feature row too (:meth:`Odometry.estimate_features`)."""
    train, val = cap_rows(split.train, max_train), cap_rows(split.val, max(max_train // 6, 1))
    test_rows = cap_rows(split.test if len(split.test) else split.val, ROW_CAPS["test"])
    nf = n_frame_features(int(ds.frames.shape[1]))
    dt = control_dt_of(ds)
    X = {k: dataset_features(ds, r, control_dt=dt, progress=progress) for k, r in (("train", train), ("val", val), ("test", test_rows))}
    Y = {k: np.asarray(ds.motion[r], np.float64) for k, r in (("train", train), ("val", val), ("test", test_rows))}
    odo = Odometry.fit_features(X["train"][:, :nf], Y["train"], X["val"][:, :nf], Y["val"], n_frames=int(ds.frames.shape[1]), control_dt=dt)
    odo.info.update({"inputs": "frames", "train_rows": int(len(train)), "val_rows": int(len(val))})
    odo.info["test"] = odo.evaluate(ds, test_rows, features=X["test"])
    return odo


def run(ctx) -> dict[str, Any]:
    ds, split = load_split(ctx.inputs["collect"])
    n = sum(min(len(rows), ROW_CAPS[k]) for k, rows in (("train", split.train), ("val", split.val),
                                                          ("test", split.test if len(split.test) else split.val)))
    bar = ctx.progress(n, "odometry: features", unit="step")
    try:
        odo = fit(ds, split, progress=bar.update)
    finally:
        bar.close()
    out = Path(ctx.out)
    out.mkdir(parents=True, exist_ok=True)
    odo.save(out / ODOMETRY_FILE)
    test = odo.info["test"]
    summary = {"test": test, "train_rows": odo.info.get("train_rows"), "val_rows": odo.info.get("val_rows"), "ridge": odo.ridge,
               "feature_version": FEATURE_VERSION, "fit_seconds": odo.info["fit_seconds"]}
    (out / "odometry.json").write_text(json.dumps(summary, indent=1, sort_keys=True))
    ctx.log.info("odometry: test R² %s", {k: round(v, 3) for k, v in test.items() if k.startswith("r2.")})
    return summary
