"""Sharded collection of noisy-gait episodes into a dataset: what the collect stage and the adapt
stage (its damaged robot's new data) share.

An :class:`EpisodePlan` fixes one episode: its index, texture and texture seed, its seed (physics
reset, randomizer draws, action noise) and, with several gaits, the name of the one it walks.
:func:`collect_shards` splits the plans into contiguous shards, runs each as one executor job
(:func:`collect_shard`: the episodes streamed into a
:class:`~egoframe.dataset.DatasetWriter` folder, renamed when complete) and returns the jobs'
results in shard order; :func:`merge_shards` merges the shard folders into one dataset whose
provenance records the simulator's sensor timing (:func:`merged_sensor`). Every episode's seed
comes from its plan alone, so the data do not depend on how the plans are grouped into shards
or on how many workers run them.
"""

from __future__ import annotations

import itertools
import json
import os
import time
from collections import Counter
from pathlib import Path
from typing import Any

import attrs
import numpy as np

from .dataset import Dataset, DatasetWriter, merge
from .interfaces import GaitGenerator, Job
from .rollout import run_episode
from .seeding import rng_for
from .world import WorldSpec


@attrs.frozen
class EpisodePlan:
    index: int
    texture: str
    texture_seed: int
    seed: int
    heldout: bool = False
    gait: str = ""  # the name of the gait the episode walks ('' : the one gait)


def collect_shard(
    world_spec: WorldSpec,
    gait: GaitGenerator | dict[str, GaitGenerator],
    plans: list[EpisodePlan],
    sigma: float,
    max_steps: int,
    out_dir: str,
    textures: list[str],
    provenance: dict[str, Any],
) -> dict[str, Any]:
    """Job: run ``plans`` and write them as one dataset folder ``out_dir`` (atomically). ``gait``: the
    one gait of every episode, or ``{name: gait}`` (each plan walks ``gaits[plan.gait]``)."""
    gaits = gait if isinstance(gait, dict) else None
    t0 = time.perf_counter()
    world = world_spec.world(randomize=True)
    timing = sensor_provenance(world.sim)
    writer = DatasetWriter(Path(out_dir), textures=textures, provenance={**provenance, **timing})
    falls = 0
    forward = 0.0
    per_texture: Counter = Counter()
    per_gait: Counter = Counter()
    try:
        for p in plans:
            world.use_texture(p.texture or None, p.texture_seed)
            rng = rng_for(p.seed, "actions")
            g = gaits[p.gait] if gaits is not None else gait
            obs, acts, rec = run_episode(
                world.sim,
                world.schedule,
                lambda t, _o, rng=rng, g=g: g.sample(t, rng, sigma),
                seed=p.seed,
                max_steps=max_steps,
                texture_name=p.texture,
                texture_seed=p.texture_seed,
                episode_index=p.index,
            )
            # the stored action is exactly the executed one (run_episode clips; sample is clipped)
            writer.add_episode(obs, acts, rec, gait=p.gait or None)
            falls += int(rec.fell or rec.unstable)
            forward += float(sum(o.motion[1] for o in obs[1:]))
            per_texture[p.texture] += 1
            per_gait[p.gait] += 1
        writer.close()
    except BaseException:
        writer.abort()
        raise
    return {
        "path": out_dir,
        "episodes": len(plans),
        "rows": writer.n_rows,
        "falls": falls,
        "forward_m": forward,
        "per_texture": dict(per_texture),
        "per_gait": dict(per_gait),
        "seconds": time.perf_counter() - t0,
        "pid": os.getpid(),
        "sensor": timing,
    }


def sensor_provenance(sim) -> dict[str, Any]:
    """The dataset provenance entries of a simulator's sensor timing: ``control_dt`` and
    ``sensor_timing`` (:meth:`~egoframe.interfaces.Simulator.sensor_timing`, checked)."""
    timing = json.loads(json.dumps(sim.sensor_timing()))
    dt = timing.get("control_dt")
    if isinstance(dt, bool) or not isinstance(dt, int | float) or not dt > 0 or dt == float("inf"):
        raise ValueError(f"simulator {getattr(sim, 'name', '') or type(sim).__name__}: sensor_timing() gives control_dt {dt!r}, "
                         "not a positive number of seconds")
    return {"control_dt": float(dt), "sensor_timing": timing}


def merged_sensor(results: list[dict[str, Any]]) -> dict[str, Any]:
    """The one sensor timing of every shard (they ran the same simulator configuration)."""
    timings = [r["sensor"] for r in results]
    for t in timings[1:]:
        if t != timings[0]:  # pragma: no cover - defensive: one spec for every shard
            raise RuntimeError(f"collect shards report different sensor timings: {timings[0]} vs {t}")
    return timings[0] if timings else {}


def default_shards(cfg, executor) -> int:
    """``stages.collect.shards``, or 2 per worker of ``executor``."""
    return int(cfg.shards) if cfg.shards is not None else max(1, 2 * int(getattr(executor, "workers", 1) or 1))


def collect_shards(ex, world_spec: WorldSpec, gait, plans: list[EpisodePlan], n_shards: int, shard_root: Path, *, sigma: float,
                   max_steps: int, textures: list[str], provenance: dict[str, Any], key: str, progress=None) -> list[dict[str, Any]]:
    """Run ``plans`` as (at most) ``n_shards`` contiguous shards, one executor job each
    (:func:`collect_shard`, into ``shard_root/shard-<k>``; job keys ``<key>-<k>``); the jobs'
    results in shard order (only jobs that returned). ``progress(done, total)``: the executor's."""
    n_shards = max(1, min(int(n_shards), len(plans)))
    bounds = np.linspace(0, len(plans), n_shards + 1).round().astype(int)
    jobs = [
        Job(collect_shard, (world_spec, gait, plans[lo:hi], float(sigma), int(max_steps), str(Path(shard_root) / f"shard-{k:04d}"),
                            textures, provenance), key=f"{key}-{k}")
        for k, (lo, hi) in enumerate(itertools.pairwise(bounds))
        if hi > lo
    ]
    return ex.map(jobs, progress=progress) if progress is not None else ex.map(jobs)


def merge_shards(results: list[dict[str, Any]], out: Path, provenance: dict[str, Any]) -> Dataset:
    """The shard folders of ``results`` merged (in order) into the dataset ``out``; each must be a
    complete dataset folder with the rows its job reported. ``provenance`` gains the sensor
    timing the shards' simulator recorded (:func:`merged_sensor`)."""
    paths = [Path(r["path"]) for r in results]
    for r, p in zip(results, paths, strict=True):
        if int(Dataset(p).meta["n_rows"]) != r["rows"]:  # pragma: no cover - defensive
            raise RuntimeError(f"shard {p} has {Dataset(p).meta['n_rows']} rows, its job reported {r['rows']}")
    provenance.update(merged_sensor(results))
    return merge(paths, out, provenance=provenance)


__all__ = ["EpisodePlan", "collect_shard", "collect_shards", "default_shards", "merge_shards", "merged_sensor", "sensor_provenance"]
