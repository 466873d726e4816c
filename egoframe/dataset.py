"""The dataset format: compact, memory-mappable arrays of observations and transitions.

A dataset is a folder::

    meta.json           format version, shapes, textures, episode records (each with the
                        ``gait`` it walked, when recorded), provenance
    frames.npy          (n_obs, F, H, W) uint8   camera frames captured during each step
    imu.npy             (n_obs, S, 6)   float32  IMU samples taken during each step
    joints.npy          (n_obs, J)      float32  joint positions at each step's end
    pose.npy            (n_obs, 7)      float64  PRIVILEGED torso pose at each step's end
    obs_episode.npy     (n_obs,)        int32    episode of each observation
    row_obs.npy         (n_rows,)       int64    context observation of each transition
    action.npy          (n_rows, J)     float32  action executed (normalised)
    prev_action.npy     (n_rows, J)     float32  action that produced the context (zeros after reset)
    motion.npy          (n_rows, 6)     float32  PRIVILEGED motion target of the step (label)
    prev_motion.npy     (n_rows, 6)     float32  PRIVILEGED motion of the context step (aux label)
    prev_valid.npy      (n_rows,)       bool     False when the context is a reset observation
    episode.npy         (n_rows,)       int32    episode index
    step.npy            (n_rows,)       int32    step index within the episode
    texture_id.npy      (n_rows,)       int16    index into meta["textures"]

and, only when the simulator reported what the feet stand on (a ground of materials, e.g. the
``patches`` texture; :data:`GROUND_ARRAYS`)::

    foot_material.npy   (n_obs, n_feet) int16    PRIVILEGED material under each foot at each step's
                                                 end: an index into the ``materials`` of the row's
                                                 texture (-1: a ground without materials)
    foot_friction.npy   (n_obs, n_feet) float32  PRIVILEGED friction under each foot (NaN: unknown)

(an episode record's ``materials`` names the indices, when its reset observation said them).

Transition ``r`` goes from observation ``row_obs[r]`` (its frames and IMU are the model's
context) with ``action[r]`` to observation ``row_obs[r] + 1``. Every episode stores its
reset observation first, so ``row_obs`` of an episode's first transition is that reset.

Sensor timing. ``meta["provenance"]`` records the timing of the sensors the data was taken
with, from the simulator that collected it (:meth:`egoframe.interfaces.Simulator.sensor_timing`):
``control_dt`` (s, the control period) and ``sensor_timing`` (``control_dt``,
``frames_per_step``, ``imu_samples_per_step`` and, when the simulator knows them, ``substeps``,
``physics_dt``, ``frame_times`` and ``imu_times``: seconds after the start of the step at
which each frame / IMU sample is taken). Every reader takes the period from there
(:func:`control_dt_of`); a dataset without it (collected before egoframe recorded it) is an
:class:`~egoframe.errors.ArtifactError` asking to collect it again — never an assumed period.

Writers stream episodes to disk (:class:`DatasetWriter`); :func:`merge` concatenates shard
folders into one dataset in bounded memory. Folders are written under a temporary name and
renamed when complete, so a crash never leaves a dataset that looks complete.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import attrs
import numpy as np

from .errors import ArtifactError
from .records import EpisodeRecord, Observation

FORMAT_VERSION = 1

OBS_ARRAYS = ("frames", "imu", "joints", "pose", "obs_episode")
ROW_ARRAYS = ("row_obs", "action", "prev_action", "motion", "prev_motion", "prev_valid", "episode", "step", "texture_id")
#: per-observation arrays present only when the observations carry them (module docstring)
GROUND_ARRAYS = ("foot_material", "foot_friction")
_GROUND_FILL = {"foot_material": (-1, np.int16), "foot_friction": (np.nan, np.float32)}


def control_dt_of(dataset: Any) -> float:
    """The control period (s) the dataset was collected with (module docstring, "Sensor
    timing"); an :class:`ArtifactError` when it does not record one."""
    meta = getattr(dataset, "meta", None) or {}
    prov = meta.get("provenance") or {}
    dt = prov.get("control_dt")
    if isinstance(dt, bool) or not isinstance(dt, int | float) or not np.isfinite(dt) or dt <= 0:
        where = getattr(dataset, "path", "the dataset")
        raise ArtifactError(
            f"{where}: the dataset does not record the control period it was collected with (provenance.control_dt"
            f"{'' if dt is None else f' = {dt!r}'}; datasets collected before egoframe recorded the sensor timing); "
            "collect it again: rerun with --force collect"
        )
    return float(dt)


def sensor_timing_of(dataset: Any) -> dict[str, Any]:
    """The sensor timing the dataset was collected with (``control_dt`` checked as in
    :func:`control_dt_of`; the other entries as far as the simulator reported them)."""
    dt = control_dt_of(dataset)
    prov = (getattr(dataset, "meta", None) or {}).get("provenance") or {}
    return {**dict(prov.get("sensor_timing") or {}), "control_dt": dt}


def episode_record_to_json(rec: EpisodeRecord) -> dict[str, Any]:
    return attrs.asdict(rec, recurse=True)


class DatasetWriter:
    """Streams episodes into a dataset folder (grown chunk by chunk, never all in memory)."""

    def __init__(self, path: Path, *, textures: Sequence[str], provenance: dict[str, Any] | None = None, chunk: int = 256):
        self.final = Path(path)
        self.tmp = self.final.with_name(self.final.name + f".tmp-{os.getpid()}")
        if self.tmp.exists():
            shutil.rmtree(self.tmp)
        self.tmp.mkdir(parents=True)
        self.textures = list(textures)
        self.provenance = dict(provenance or {})
        self.episodes: list[dict[str, Any]] = []
        self._files: dict[str, Any] = {}
        self._chunk = chunk
        self.n_obs = 0
        self.n_rows = 0
        self._shapes: dict[str, tuple] = {}

    def _append(self, name: str, arr: np.ndarray) -> None:
        f = self._files.get(name)
        if f is None:
            f = open(self.tmp / f"{name}.raw", "wb")  # noqa: SIM115 - closed in close()
            self._files[name] = f
            self._shapes[name] = (arr.shape[1:], arr.dtype)
        elif arr.shape[1:] != self._shapes[name][0]:
            raise ValueError(f"{name}: shape {arr.shape[1:]} differs from earlier {self._shapes[name][0]}")
        f.write(np.ascontiguousarray(arr, dtype=self._shapes[name][1]).tobytes())

    def add_episode(self, observations: Sequence[Observation], actions: Sequence[np.ndarray], record: EpisodeRecord,
                    *, gait: str | None = None) -> None:
        """``observations[0]`` is the reset; ``actions[k]`` produced ``observations[k+1]``; ``gait`` (the
        name of the gait the episode walked) is recorded in its episode record when given."""
        n = len(actions)
        if len(observations) != n + 1:
            raise ValueError("an episode needs one more observation than actions")
        if n == 0:
            return
        base = self.n_obs
        self._append("frames", np.stack([o.frames for o in observations]))
        self._append("imu", np.stack([o.imu for o in observations]).astype(np.float32))
        self._append("joints", np.stack([o.joint_positions for o in observations]).astype(np.float32))
        self._append("pose", np.stack([o.base_pose for o in observations]).astype(np.float64))
        self._append("obs_episode", np.full(n + 1, record.episode, np.int32))
        acts = np.stack(actions).astype(np.float32)
        prev = np.vstack([np.zeros((1, acts.shape[1]), np.float32), acts[:-1]])
        motion = np.stack([o.motion for o in observations[1:]]).astype(np.float32)
        prev_motion = np.vstack([np.zeros((1, 6), np.float32), motion[:-1]])
        tex = self.textures.index(record.texture) if record.texture in self.textures else -1
        self._append("row_obs", base + np.arange(n, dtype=np.int64))
        self._append("action", acts)
        self._append("prev_action", prev)
        self._append("motion", motion)
        self._append("prev_motion", prev_motion)
        self._append("prev_valid", np.arange(n) > 0)
        self._append("episode", np.full(n, record.episode, np.int32))
        self._append("step", np.arange(n, dtype=np.int32))
        self._append("texture_id", np.full(n, tex, np.int16))
        self._add_ground(observations)
        self.n_obs += n + 1
        self.n_rows += n
        entry = episode_record_to_json(record)
        if gait is not None:
            entry["gait"] = str(gait)
        if observations[0].info.get("materials") is not None:  # the names behind foot_material's indices
            entry["materials"] = [str(m) for m in observations[0].info["materials"]]
        self.episodes.append(entry)

    def _add_ground(self, observations: Sequence[Observation]) -> None:
        """The optional :data:`GROUND_ARRAYS` (before ``n_obs`` counts this episode)."""
        have = [o.info.get("foot_material") is not None for o in observations]
        started = "foot_material" in self._shapes
        if not any(have) and not started:
            return
        n_feet = self._shapes["foot_material"][0][0] if started else len(next(o for o in observations if o.info.get("foot_material") is not None).info["foot_material"])
        for name, (fill, dtype) in _GROUND_FILL.items():
            if not started and self.n_obs:  # earlier episodes walked a ground without materials
                self._append(name, np.full((self.n_obs, n_feet), fill, dtype))
            rows = [np.asarray(o.info[name], dtype) if o.info.get(name) is not None and len(o.info[name]) == n_feet
                    else np.full(n_feet, fill, dtype) for o in observations]
            self._append(name, np.stack(rows))

    def close(self) -> Path:
        """Finish: convert raw streams to .npy (header prepended), write meta, rename."""
        for f in self._files.values():
            f.close()
        if "foot_material" in self._shapes:  # the last episodes walked a ground without materials
            for name in GROUND_ARRAYS:
                written = (self.tmp / f"{name}.raw").stat().st_size // np.dtype(self._shapes[name][1]).itemsize // self._shapes[name][0][0]
                if written < self.n_obs:
                    fill, dtype = _GROUND_FILL[name]
                    with open(self.tmp / f"{name}.raw", "ab") as f:
                        f.write(np.full((self.n_obs - written, self._shapes[name][0][0]), fill, dtype).tobytes())
        names = OBS_ARRAYS + ROW_ARRAYS + tuple(g for g in GROUND_ARRAYS if g in self._shapes)
        counts = {name: (self.n_obs if name in OBS_ARRAYS + GROUND_ARRAYS else self.n_rows) for name in names}
        for name in names:
            raw = self.tmp / f"{name}.raw"
            shape_tail, dtype = self._shapes.get(name, ((), np.float32))
            _raw_to_npy(raw, self.tmp / f"{name}.npy", (counts[name], *shape_tail), dtype)
        meta = {
            "format_version": FORMAT_VERSION,
            "n_obs": self.n_obs,
            "n_rows": self.n_rows,
            "textures": self.textures,
            "episodes": self.episodes,
            "provenance": self.provenance,
        }
        (self.tmp / "meta.json").write_text(json.dumps(meta, indent=1, default=_json_default))
        if self.final.exists():
            shutil.rmtree(self.final)
        os.replace(self.tmp, self.final)
        return self.final

    def abort(self) -> None:
        for f in self._files.values():
            f.close()
        shutil.rmtree(self.tmp, ignore_errors=True)


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def _raw_to_npy(raw: Path, out: Path, shape: tuple, dtype: Any) -> None:
    """Write a .npy header followed by the raw bytes, streaming (no full copy in memory)."""
    header_arr = np.lib.format.open_memmap(out, mode="w+", dtype=dtype, shape=shape)
    offset = header_arr.offset
    del header_arr
    if raw.exists():
        with open(out, "r+b") as dst, open(raw, "rb") as src:
            dst.seek(offset)
            shutil.copyfileobj(src, dst, length=16 << 20)
        raw.unlink()


class Dataset:
    """A dataset folder opened read-only with memory-mapped arrays."""

    def __init__(self, path: Path):
        self.path = Path(path)
        meta_path = self.path / "meta.json"
        if not meta_path.is_file():
            raise ArtifactError(f"{self.path} is not an egoframe dataset (no meta.json)")
        try:
            self.meta = json.loads(meta_path.read_text())
        except (OSError, ValueError) as exc:
            raise ArtifactError(f"{meta_path}: unreadable dataset metadata ({exc})") from exc
        if self.meta.get("format_version") != FORMAT_VERSION:
            raise ArtifactError(
                f"{self.path}: dataset format {self.meta.get('format_version')} is not supported "
                f"(this egoframe reads format {FORMAT_VERSION}); collect the data again"
            )
        self._arrays: dict[str, np.ndarray] = {}

    @property
    def has_ground(self) -> bool:
        """Whether the data records what the feet stood on (:data:`GROUND_ARRAYS`)."""
        return (self.path / "foot_material.npy").is_file()

    def __getattr__(self, name: str) -> np.ndarray:
        if name in GROUND_ARRAYS and not (self.path / f"{name}.npy").is_file():
            raise ArtifactError(f"{self.path}: no '{name}': the data was collected on a ground without materials "
                                "(use a texture with labels, e.g. 'patches')")
        if name in OBS_ARRAYS or name in ROW_ARRAYS or name in GROUND_ARRAYS:
            arr = self._arrays.get(name)
            if arr is None:
                try:
                    arr = np.load(self.path / f"{name}.npy", mmap_mode="r")
                except (OSError, ValueError) as exc:
                    raise ArtifactError(f"{self.path}: array '{name}' is missing or corrupt ({exc})") from exc
                expected = self.meta.get("n_rows" if name in ROW_ARRAYS else "n_obs")
                if expected is not None and (arr.ndim == 0 or len(arr) != int(expected)):
                    raise ArtifactError(
                        f"{self.path}: array '{name}' has {len(arr) if arr.ndim else 0} entries, meta.json says {expected} (truncated or mixed files?)"
                    )
                self._arrays[name] = arr
            return arr
        raise AttributeError(name)

    def __len__(self) -> int:
        return int(self.meta["n_rows"])

    @property
    def textures(self) -> list[str]:
        return list(self.meta["textures"])

    @property
    def control_dt(self) -> float:
        """The control period the data was collected with (:func:`control_dt_of`)."""
        return control_dt_of(self)

    @property
    def sensor_timing(self) -> dict[str, Any]:
        return sensor_timing_of(self)

    @property
    def episodes(self) -> list[dict[str, Any]]:
        return list(self.meta["episodes"])

    @property
    def gaits(self) -> list[str]:
        """The names of the gaits the episodes walked, in order of first appearance ([] when unrecorded)."""
        return list(dict.fromkeys(e["gait"] for e in self.meta["episodes"] if e.get("gait")))

    def gait_of_rows(self) -> np.ndarray:
        """(n_rows,) the name of the gait of every row's episode ('' where unrecorded)."""
        by_episode = {int(e["episode"]): str(e.get("gait") or "") for e in self.meta["episodes"]}
        ep = np.asarray(self.episode)
        names = np.array(sorted(set(by_episode.values())) or [""], dtype=object)
        lookup = {n: i for i, n in enumerate(names)}
        uniq, inv = np.unique(ep, return_inverse=True)
        return names[np.array([lookup[by_episode.get(int(u), "")] for u in uniq], dtype=np.int64)[inv]] if len(ep) else np.zeros(0, object)

    def ground_of_rows(self) -> tuple[np.ndarray, np.ndarray]:
        """Per row, from the PRIVILEGED ground arrays: the name of the material most feet stand on
        at the context observation ('' where unknown), and whether a foot changed material during
        the context step (it just crossed onto another patch)."""
        mat = np.asarray(self.foot_material)
        obs = np.asarray(self.row_obs, np.int64)
        ep = np.asarray(self.obs_episode)
        names_of = {int(e["episode"]): list(e.get("materials") or []) for e in self.meta["episodes"]}
        cur = mat[obs]
        prev = mat[np.maximum(obs - 1, 0)]
        same_ep = (obs > 0) & (ep[np.maximum(obs - 1, 0)] == ep[obs])
        crossed = same_ep & (cur != prev).any(axis=1) & (cur >= 0).all(axis=1) & (prev >= 0).all(axis=1)
        majority = np.array([np.bincount(r[r >= 0]).argmax() if (r >= 0).any() else -1 for r in cur], np.int64)
        row_ep = np.asarray(self.episode)
        names = np.array([names_of.get(int(e), [])[k] if 0 <= k < len(names_of.get(int(e), [])) else ("" if k < 0 else str(k))
                          for e, k in zip(row_ep, majority, strict=True)], dtype=object)
        return names, crossed

    def context_frames(self, rows: np.ndarray) -> np.ndarray:
        """Frames (n, F, H, W) uint8 that precede each row's action (the model's visual input)."""
        idx = np.asarray(self.row_obs[np.asarray(rows)])
        order = np.argsort(idx)
        out = np.empty((len(idx), *self.frames.shape[1:]), np.uint8)
        out[order] = self.frames[idx[order]]
        return out

    def context_imu(self, rows: np.ndarray) -> np.ndarray:
        """IMU samples (n, S, 6) of the step that precedes each row's action."""
        return np.asarray(self.imu[np.asarray(self.row_obs[np.asarray(rows)])])

    def rows_of_episodes(self, episodes: Sequence[int]) -> np.ndarray:
        return np.flatnonzero(np.isin(np.asarray(self.episode), np.asarray(list(episodes))))


def merge(shards: Sequence[Path], out: Path, *, provenance: dict[str, Any] | None = None) -> Dataset:
    """Concatenate shard datasets (in the given order) into ``out``, streaming from disk."""
    shards = [Dataset(p) for p in shards]
    textures: list[str] = []
    for s in shards:
        for t in s.textures:
            if t not in textures:
                textures.append(t)
    out = Path(out)
    tmp = out.with_name(out.name + f".tmp-{os.getpid()}")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    n_obs = sum(int(s.meta["n_obs"]) for s in shards)
    n_rows = sum(len(s) for s in shards)
    ground = [s for s in shards if s.has_ground]
    names = OBS_ARRAYS + ROW_ARRAYS + (GROUND_ARRAYS if ground else ())
    for name in names:
        first = getattr(ground[0] if name in GROUND_ARRAYS else shards[0], name)
        total = n_rows if name in ROW_ARRAYS else n_obs
        dst_path = tmp / f"{name}.npy"
        header = np.lib.format.open_memmap(dst_path, mode="w+", dtype=first.dtype, shape=(total, *first.shape[1:]))
        offset = header.offset
        del header
        obs_base = 0
        # plain file I/O, not memory maps: mapped pages would count as this process's memory
        with open(dst_path, "r+b") as dst:
            dst.seek(offset)
            for s in shards:
                src_path = s.path / f"{name}.npy"
                if name == "row_obs":
                    dst.write((np.asarray(np.load(src_path)) + obs_base).astype(first.dtype).tobytes())
                elif name in GROUND_ARRAYS and not s.has_ground:  # a shard on a ground without materials
                    fill, dtype = _GROUND_FILL[name]
                    dst.write(np.full((int(s.meta["n_obs"]), *first.shape[1:]), fill, dtype).tobytes())
                elif name == "texture_id":
                    block = np.asarray(np.load(src_path))
                    remap = np.array([textures.index(t) for t in s.textures] or [0], np.int16)
                    dst.write(np.where(block >= 0, remap[np.maximum(block, 0)], -1).astype(np.int16).tobytes())
                else:
                    with open(src_path, "rb") as src:
                        major, _ = np.lib.format.read_magic(src)
                        (np.lib.format.read_array_header_1_0 if major == 1 else np.lib.format.read_array_header_2_0)(src)
                        shutil.copyfileobj(src, dst, length=16 << 20)
                obs_base += int(s.meta["n_obs"])
    episodes = [e for s in shards for e in s.episodes]
    meta = {
        "format_version": FORMAT_VERSION,
        "n_obs": n_obs,
        "n_rows": n_rows,
        "textures": textures,
        "episodes": episodes,
        "provenance": dict(provenance or {}),
    }
    (tmp / "meta.json").write_text(json.dumps(meta, indent=1, default=_json_default))
    if out.exists():
        shutil.rmtree(out)
    os.replace(tmp, out)
    return Dataset(out)


@attrs.frozen
class Split:
    """Row indices of the train, validation and test parts, split by episode."""

    train: np.ndarray
    val: np.ndarray
    test: np.ndarray
    #: rows whose texture seed was held out of training entirely (may be empty)
    heldout_texture: np.ndarray = attrs.field(factory=lambda: np.zeros(0, np.int64))


def split_by_episode(
    ds: Dataset, *, val_fraction: float, test_fraction: float, seed: int, holdout_texture_seeds: Sequence[int] = ()
) -> Split:
    """Split whole episodes into train/val/test with a seeded permutation.

    Episodes whose ``texture_seed`` is in ``holdout_texture_seeds`` go to ``heldout_texture``
    only, never to train/val/test.
    """
    eps = ds.episodes
    held = {int(s) for s in holdout_texture_seeds}
    held_eps = [e["episode"] for e in eps if int(e["texture_seed"]) in held]
    rest = np.array([e["episode"] for e in eps if int(e["texture_seed"]) not in held], np.int64)
    rng = np.random.default_rng(seed)
    rest = rest[rng.permutation(len(rest))]
    n_test = int(round(test_fraction * len(rest)))
    n_val = int(round(val_fraction * len(rest)))
    if len(rest) >= 3:
        n_test, n_val = max(n_test, 1), max(n_val, 1)
    test_eps, val_eps, train_eps = rest[:n_test], rest[n_test : n_test + n_val], rest[n_test + n_val :]
    return Split(
        train=ds.rows_of_episodes(train_eps),
        val=ds.rows_of_episodes(val_eps),
        test=ds.rows_of_episodes(test_eps),
        heldout_texture=ds.rows_of_episodes(held_eps),
    )
