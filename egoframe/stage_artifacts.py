"""Readers of stage outputs: what one stage reads of another stage's artifacts.

A stage module never imports another stage module (``egoframe/stages/*.py``): what a stage
reads of an upstream stage's folder lives here, next to the names of the files it reads, so
that a third party's stage reads built-in artifacts the same way (``ctx.inputs["gait"]`` →
:func:`load_gait`, ``ctx.inputs["collect"]`` → :func:`load_split`, ``ctx.inputs["train"]`` →
:func:`load_model`). The stage modules re-export these names (``egoframe.stages.gait.load_gait``
is this module's).

* the **gait** stage's folder: ``gait.json`` (the first task's gait, with ``gaits``: task name →
  the file of its gait) and ``gait_<task>.json`` — :func:`gait_index`, :func:`gait_files`,
  :func:`gait_name_of`, :func:`load_gait`, :func:`load_gaits`;
* the **collect** stage's folder: ``dataset/`` and ``split.npz`` — :func:`load_split`;
* the **train** stage's folder: ``models/<key>/model.pt`` — :data:`CHECKPOINT`, :func:`load_model`;
* the **odometry** stage's folder: ``odometry.npz`` (the model, its test figures in ``info["test"]``)
  — :data:`ODOMETRY_FILE`, :func:`load_odometry`.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .artifacts import check_finite
from .dataset import Dataset, Split
from .errors import ArtifactError, ConfigError
from .interfaces import GaitGenerator

# ---------------------------------------------------------------- the gait stage's folder
GAIT_FILE = "gait.json"


def gait_index(folder: Path) -> dict[str, str]:
    """``{task name: gait file}`` of a gait stage folder (empty for an artifact made before gaits per task)."""
    try:
        doc = json.loads((Path(folder) / GAIT_FILE).read_text())
    except (OSError, ValueError) as exc:
        raise ArtifactError(f"{Path(folder) / GAIT_FILE}: not a readable gait artifact ({exc})") from exc
    index = doc.get("gaits") or {}
    return {str(k): str(v) for k, v in index.items()} if isinstance(index, dict) else {}


def gait_name_of(file: Path) -> str:
    """The name recorded in a gait file (its task; '' for an old artifact)."""
    try:
        return str(json.loads(Path(file).read_text()).get("name") or "")
    except (OSError, ValueError):
        return ""


def gait_files(folder: Path) -> dict[str, str]:
    """``{gait name: file}`` of the distinct gaits of a gait stage folder, in the stage's order (one
    entry for a single gait; an old artifact's one gait is named after its objective, or 'gait')."""
    folder = Path(folder)
    out: dict[str, str] = {}
    for file in dict.fromkeys(gait_index(folder).values() or [GAIT_FILE]):
        name = gait_name_of(folder / file)
        if not name:
            try:
                name = str(json.loads((folder / file).read_text()).get("objective") or "gait")
            except (OSError, ValueError):
                name = "gait"
        out[name] = file
    return out


def load_gait(ctx_or_path, registry=None, spec=None, *, task: str | None = None) -> GaitGenerator:
    """The gait generator of a ``gait`` artifact with its optimised parameters set.

    ``load_gait(ctx)`` reads ``ctx.inputs["gait"]`` and builds ``ctx.scenario.gait``;
    ``load_gait(path, registry, spec)`` reads a folder or a ``gait.json`` file. ``task`` picks the
    gait of that task (a folder's ``gaits`` index); without it, the first task's (``gait.json``).
    """
    if hasattr(ctx_or_path, "inputs"):
        ctx = ctx_or_path
        if "gait" not in ctx.inputs:
            raise ArtifactError("this stage needs the 'gait' stage's artifact (ctx.inputs['gait'] is missing)")
        path = Path(ctx.inputs["gait"])
        registry = registry or ctx.registry
        spec = spec or ctx.scenario.gait
    else:
        path = Path(ctx_or_path)
    if registry is None or spec is None:
        raise TypeError("load_gait(path, registry, spec) needs a registry and the gait's ComponentSpec")
    file = path / GAIT_FILE if path.is_dir() else path
    if task is not None and path.is_dir():
        index = gait_index(path)
        if index and task not in index:
            raise ArtifactError(f"{path}: the gait stage made no gait for task {task!r} (gaits for: {', '.join(index)}); "
                                "rerun with --force gait")
        file = path / index.get(task, GAIT_FILE)
    try:
        doc = json.loads(file.read_text())
        params = np.asarray(doc["params"], np.float64)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ArtifactError(f"{file}: not a readable gait artifact ({exc})") from exc
    if params.ndim != 1 or not np.all(np.isfinite(params)):
        raise ArtifactError(f"{file}: gait parameters are not finite numbers ({params.tolist()}); rerun with --force gait")
    if doc.get("plugin") != spec.plugin:
        raise ArtifactError(f"{file}: gait was optimised with plugin '{doc.get('plugin')}', the scenario uses '{spec.plugin}'")
    gait = spec.build(registry)
    try:
        return gait.with_params(params)
    except ValueError as exc:
        raise ArtifactError(f"{file}: {exc} (was the gait layout changed? re-run the gait stage)") from exc


def load_gaits(ctx) -> dict[str, GaitGenerator]:
    """``{gait name: generator}`` of every distinct gait of the ``gait`` input, in the stage's order."""
    folder = Path(ctx.inputs["gait"]) if "gait" in ctx.inputs else None
    if folder is None:
        raise ArtifactError("this stage needs the 'gait' stage's artifact (ctx.inputs['gait'] is missing)")
    return {name: load_gait(folder / file, ctx.registry, ctx.scenario.gait) for name, file in gait_files(folder).items()}


# ---------------------------------------------------------------- the collect and train stages' folders
CHECKPOINT = "model.pt"

#: dataset arrays that must hold finite values when a stage reads them (labels and numeric inputs)
FINITE_ARRAYS = ("motion", "prev_motion", "action", "prev_action", "joints", "imu")


def load_split(collect_dir: Path) -> tuple[Dataset, Split]:
    collect_dir = Path(collect_dir)
    ds = Dataset(collect_dir / "dataset")
    p = collect_dir / "split.npz"
    try:
        with np.load(p) as z:
            parts = {k: np.asarray(z[k], np.int64) for k in ("train", "val", "test")}
            parts["heldout_texture"] = np.asarray(z["heldout_texture"], np.int64) if "heldout_texture" in z.files else np.zeros(0, np.int64)
    except (OSError, KeyError, ValueError) as exc:
        raise ArtifactError(f"{p}: missing or corrupt split ({exc})") from exc
    # a stage boundary: labels and numeric inputs must be finite (frames are uint8)
    for name in FINITE_ARRAYS:
        check_finite(getattr(ds, name), f"{ds.path}: array '{name}'", fix="rerun with --force collect")
    n = len(ds)
    for k, rows in parts.items():
        if len(rows) and (rows.min() < 0 or rows.max() >= n):
            raise ArtifactError(f"{p}: split '{k}' names rows outside the dataset's {n} rows; rerun with --force collect")
    return ds, Split(**parts)


def trained_in(train_dir: Path) -> set[str] | None:
    """The model keys a train-stage folder holds a checkpoint of; None when it has no models/
    folder at all (nothing to tell)."""
    models = Path(train_dir) / "models"
    if not models.is_dir():
        return None
    return {p.name for p in models.iterdir() if (p / CHECKPOINT).is_file()}


def load_model(registry, scenario, train_dir: Path, name: str):
    """Load the trained model ``name`` (a key of ``scenario.models``) from a train-stage folder."""
    if name not in scenario.models:
        raise ConfigError(f"unknown model '{name}'; models: {', '.join(scenario.models)}")
    spec = scenario.models[name]
    cls = registry.get("self_model", spec.plugin).factory_callable()
    model = cls.load(Path(train_dir) / "models" / name / CHECKPOINT)
    model.name = spec.plugin
    return model


# ---------------------------------------------------------------- the odometry stage's folder
ODOMETRY_FILE = "odometry.npz"


def load_odometry(folder: Path):
    """The odometry model (:class:`egoframe.odometry.Odometry`) of an odometry stage folder."""
    from .odometry import Odometry

    try:
        return Odometry.load(Path(folder) / ODOMETRY_FILE)
    except ArtifactError as exc:
        raise ArtifactError(f"{exc}; rerun with --force odometry") from exc


__all__ = ["CHECKPOINT", "FINITE_ARRAYS", "GAIT_FILE", "ODOMETRY_FILE", "gait_files", "gait_index", "gait_name_of", "load_gait",
           "load_gaits", "load_model", "load_odometry", "load_split"]
