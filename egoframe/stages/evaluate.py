"""Evaluate stage: prediction accuracy of every trained self-model, per terrain (and per gait).

Inputs: ``collect`` (dataset + split) and ``train`` (checkpoints). For each model and each
terrain (texture name) of the test split, for the held-out texture rows and for the whole
test split: RMSE in physical units and R² (1 − SSE/SST about that subset's own mean) per
output. Writes into ``ctx.out``:

* ``prediction.json`` — flat keys ``prediction.<terrain>.<model>.rmse.<output>`` and
  ``prediction.<terrain>.<model>.r2.<output>``, ``<terrain>`` being a texture name,
  ``heldout_texture`` or ``all`` and, when the data mixes several gaits, ``gait_<name>`` (the test
  episodes of that gait, every terrain), and on a ground of materials ``ground_<material>`` (rows
  whose context has most feet on that material) and ``ground_crossing`` (rows right after a foot
  crossed onto another patch); outputs ``dx dy dz droll dpitch dyaw``;
* ``predictions.npz`` — ``rows`` (test and held-out-texture rows, sorted), ``motion`` (their
  targets), ``texture_id``, ``heldout`` (bool: held-out texture row), with several gaits ``gait``
  (each row's gait name) and ``gaits``, and ``pred/<model>`` (each
  model's prediction): what paired comparisons between models, replicates and runs resample;
* ``table.md`` — the same as markdown tables (RMSE in mm and degrees, R² in brackets);
* ``fig2.png`` — supplement Fig. 2: predicted vs ground-truth lateral velocity, forward
  velocity and yaw rate (motion / control period) along a test trajectory, one row per
  quantity, one column per terrain, a line per model plus the ground truth.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..dataset import control_dt_of
from ..errors import PluginError
from ..records import MOTION_NAMES
from ..stage_artifacts import CHECKPOINT, load_model, load_split

#: prefix of the per-gait subsets (``prediction.gait_<task>.<model>…``; only with more than one gait)
GAIT_PREFIX = "gait_"
#: on a ground of materials: the test rows whose context has most feet on one material
#: (``prediction.ground_<material>.…``), and the rows right after a foot crossed onto another patch
GROUND_PREFIX = "ground_"
CROSSING = "ground_crossing"

_UNIT = {"dx": (1000, "mm"), "dy": (1000, "mm"), "dz": (1000, "mm"), "droll": (180 / np.pi, "deg"), "dpitch": (180 / np.pi, "deg"), "dyaw": (180 / np.pi, "deg")}


def metrics(pred: np.ndarray, y: np.ndarray) -> dict[str, dict[str, float]]:
    """RMSE and R² per output (:mod:`egoframe.accuracy`; R² NaN for an output whose targets do not vary)."""
    from ..accuracy import r2_per_output, rmse_per_output

    rmse, r2 = rmse_per_output(y, pred), r2_per_output(y, pred, min_sst=None)
    return {"rmse": dict(zip(MOTION_NAMES, map(float, rmse))), "r2": dict(zip(MOTION_NAMES, map(float, r2)))}


def _subsets(ds, split) -> dict[str, np.ndarray]:
    tid = np.asarray(ds.texture_id)
    names = ds.textures
    out: dict[str, np.ndarray] = {}
    test = np.asarray(split.test, np.int64)
    for i, name in enumerate(names):
        rows = test[tid[test] == i]
        if len(rows):
            out[name] = rows
    gaits = ds.gaits if hasattr(ds, "gaits") else []
    if len(gaits) > 1:  # data of several gaits: the accuracy on each gait's test episodes too
        of_row = ds.gait_of_rows()
        for g in gaits:
            rows = test[of_row[test] == g]
            if len(rows):
                out[f"{GAIT_PREFIX}{g}"] = rows
    if getattr(ds, "has_ground", False):  # a ground of materials: per material, and just after a foot crossed a boundary
        material, crossed = ds.ground_of_rows()
        for name in sorted({m for m in material[test] if m}):
            rows = test[material[test] == name]
            out[f"{GROUND_PREFIX}{name}"] = rows
        if crossed[test].any():
            out[CROSSING] = test[crossed[test]]
    if len(split.heldout_texture):
        out["heldout_texture"] = np.asarray(split.heldout_texture, np.int64)
    out["all"] = test
    return out


def _trajectory(ds, rows: np.ndarray, n: int) -> np.ndarray:
    ep = np.asarray(ds.episode)[rows]
    eps, counts = np.unique(ep, return_counts=True)
    long = eps[counts >= n]
    e = long[0] if len(long) else eps[np.argmax(counts)]
    r = rows[ep == e]
    return np.sort(r)[:n]


def checked_predictions(pred, key: str, plugin: str, n: int) -> np.ndarray:
    """``pred`` as an (n, 6) float array, or a PluginError naming the model when its shape is
    another or a value is NaN or infinite (every metric and figure after it would be meaningless)."""
    try:
        out = np.asarray(pred, np.float64)
    except (TypeError, ValueError) as exc:
        raise PluginError(f"self-model {key!r} (plugin {plugin!r}): predict_rows returned no numeric array ({exc})") from None
    if out.shape != (n, len(MOTION_NAMES)):
        raise PluginError(f"self-model {key!r} (plugin {plugin!r}): predict_rows gave shape {out.shape} for {n} rows, "
                          f"want {(n, len(MOTION_NAMES))} (one {'/'.join(MOTION_NAMES)} row per row asked)")
    bad = ~np.isfinite(out)
    if bad.any():
        raise PluginError(f"self-model {key!r} (plugin {plugin!r}): predict_rows gave {int(bad.any(axis=1).sum())} of {n} rows "
                          "with NaN or infinite values; predictions must be finite (egoframe.testing.check_self_model probes "
                          "for this)")
    return out


def run(ctx) -> None:
    ds, split = load_split(ctx.inputs["collect"])
    train_dir = Path(ctx.inputs["train"])
    keys = [k for k in ctx.scenario.models if (train_dir / "models" / k / CHECKPOINT).is_file()]
    subsets = _subsets(ds, split)
    all_rows = np.unique(np.concatenate(list(subsets.values())))
    y_all = np.asarray(ds.motion[all_rows], np.float64)
    preds: dict[str, np.ndarray] = {}
    for key in keys:
        model = load_model(ctx.registry, ctx.scenario, train_dir, key)
        ctx.log.info("evaluating %s on %d rows", key, len(all_rows))
        preds[key] = checked_predictions(model.predict_rows(ds, all_rows), key, ctx.scenario.models[key].plugin, len(all_rows))
    flat: dict[str, float] = {}
    for terrain, rows in subsets.items():
        pos = np.searchsorted(all_rows, rows)
        for key in keys:
            m = metrics(preds[key][pos], y_all[pos])
            for kind in ("rmse", "r2"):
                for o in MOTION_NAMES:
                    flat[f"prediction.{terrain}.{key}.{kind}.{o}"] = m[kind][o]
    out = Path(ctx.out)
    out.mkdir(parents=True, exist_ok=True)
    heldout = np.isin(all_rows, np.asarray(split.heldout_texture, np.int64))
    extra = {}
    if any(t.startswith(GAIT_PREFIX) for t in subsets):
        extra = {"gait": np.asarray(ds.gait_of_rows()[all_rows], dtype=str), "gaits": np.asarray(ds.gaits, dtype=str)}
    np.savez(
        out / "predictions.npz", rows=all_rows, motion=y_all, texture_id=np.asarray(ds.texture_id)[all_rows], heldout=heldout,
        textures=np.asarray(list(ds.textures)), **extra, **{f"pred/{k}": v for k, v in preds.items()},
    )
    (out / "prediction.json").write_text(json.dumps(flat, indent=1, sort_keys=True))
    (out / "table.md").write_text(_table(flat, subsets, keys, y_all, all_rows))
    dt = control_dt_of(ds)  # recorded at collection (an ArtifactError for a dataset without it)
    terrains = [t for t in subsets if t not in ("all", "heldout_texture") and not t.startswith((GAIT_PREFIX, GROUND_PREFIX))] or ["all"]
    _fig2(out / "fig2.png", ds, subsets, terrains, keys, preds, all_rows, ctx.scenario.stages.evaluate.trajectory_steps, dt)


def _table(flat, subsets, keys, y_all, all_rows) -> str:
    lines = ["# Prediction accuracy (held-out test episodes)", "", "Cells: RMSE (R²). Lengths in mm, angles in degrees, per control step.", ""]
    for terrain, rows in subsets.items():
        lines += [f"## {terrain} ({len(rows)} rows)", "", "| model | " + " | ".join(f"{o} {_UNIT[o][1]}" for o in MOTION_NAMES) + " |", "|---" * 7 + "|"]
        for key in keys:
            cells = []
            for o in MOTION_NAMES:
                s = _UNIT[o][0]
                cells.append(f"{flat[f'prediction.{terrain}.{key}.rmse.{o}'] * s:.2f} ({flat[f'prediction.{terrain}.{key}.r2.{o}']:.3f})")
            lines.append(f"| {key} | " + " | ".join(cells) + " |")
        pos = np.searchsorted(all_rows, rows)
        std = y_all[pos].std(axis=0)
        lines.append("| target std | " + " | ".join(f"{std[i] * _UNIT[o][0]:.2f}" for i, o in enumerate(MOTION_NAMES)) + " |")
        lines.append("")
    return "\n".join(lines) + "\n"


def _fig2(path, ds, subsets, terrains, keys, preds, all_rows, n_steps, dt) -> None:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from ..palette import TRUTH, model_colour

    quantities = [("dx", "lateral velocity (m/s)", 1.0), ("dy", "forward velocity (m/s)", 1.0), ("dyaw", "yaw rate (deg/s)", 180 / np.pi)]
    fig, axes = plt.subplots(3, len(terrains), figsize=(4.2 * len(terrains), 7.5), squeeze=False, sharex="col")
    for j, terrain in enumerate(terrains):
        rows = _trajectory(ds, subsets[terrain], n_steps)
        pos = np.searchsorted(all_rows, rows)
        t = np.arange(len(rows)) * dt
        y = np.asarray(ds.motion[rows], np.float64)
        for i, (name, label, scale) in enumerate(quantities):
            k = MOTION_NAMES.index(name)
            ax = axes[i, j]
            ax.plot(t, y[:, k] / dt * scale, color=TRUTH, lw=2, label="ground truth")
            for key in keys:
                ax.plot(t, preds[key][pos, k] / dt * scale, lw=1, label=key, color=model_colour(key))
            if j == 0:
                ax.set_ylabel(label)
            if i == 0:
                ax.set_title(terrain)
            if i == 2:
                ax.set_xlabel("time (s)")
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
