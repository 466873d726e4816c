"""Stage ``collect``: gather episodes of the noisy gaits across textures and randomizers.

Gaits. The gait stage makes one gait per task; the data mixes them, so every self-model is
trained on the motions it will be asked to predict. Each episode walks one gait (with the σ
noise of eq. 3), in the proportions of ``stages.collect.gait_mix`` (default: equal shares of
every gait). The assignment is a function of the plan only: per set (training, held-out) the
episodes, ordered texture by texture, take the gaits of a smooth weighted round robin (so every
texture gets its share), then each texture's labels are shuffled with a seed of their own (so a
gait is not tied to a texture seed). With a single gait every episode walks it and the data are
exactly those of a one-gait collection. Each episode's gait is recorded in the dataset's episode
records (``meta.json``: ``episodes[k]["gait"]``) and the parameters of every gait in its provenance.

Plan. Training episodes ``0 … episodes-1`` cycle through the scenario's textures and, per
texture, through ``texture_seeds`` texture variants; ``holdout_episodes`` more episodes use
``holdout_texture_seeds`` further variants that training never sees. Every episode's seed
(physics reset, randomizer draws, action noise) is derived from the scenario seed and the
*episode index* only, so the data does not depend on how episodes are grouped into shards
or on how many workers run them: the same scenario gives byte-identical arrays with any
executor and worker count.

Sharding. Episodes are split into contiguous shards (``collect.shards``, default 2 per
worker); each shard is one executor job that streams its episodes into a
:class:`~egoframe.dataset.DatasetWriter` folder (written under a temporary name, renamed
when complete). A shard whose worker dies is retried by the executor; only shards whose
job returned are merged, in shard order, so a partial shard is never counted.

Artifacts: ``dataset/`` (the merged dataset), ``split.npz`` (train/val/test/heldout_texture
row indices) and ``summary.json``.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from collections import Counter
from pathlib import Path
from typing import Any

import attrs
import numpy as np

from .. import __version__
from ..collection import (  # noqa: F401 - EpisodePlan, collect_shard, sensor_provenance, merged_sensor: re-exported
    EpisodePlan,
    collect_shard,
    collect_shards,
    default_shards,
    merge_shards,
    merged_sensor,
    sensor_provenance,
)
from ..dataset import split_by_episode
from ..errors import ConfigError
from ..interfaces import Job
from ..seeding import derive_seed, rng_for
from ..world import WorldSpec, texture_labels
from ..stage_artifacts import gait_files, gait_index, load_gaits


def texture_seed_values(root: int, texture: str, k: int) -> int:
    return derive_seed(root, "texture", texture, k) % (2**31)


def round_robin(n: int, weights: dict[str, float]) -> list[str]:
    """``n`` labels in smooth weighted round robin: after every prefix each label's count is within one
    of its share (``weights`` normalised; zero weights never chosen)."""
    names = [k for k, w in weights.items() if w > 0]
    total = float(sum(weights[k] for k in names))
    current = dict.fromkeys(names, 0.0)
    out = []
    for _ in range(n):
        for k in names:
            current[k] += weights[k] / total
        pick = max(names, key=lambda k: current[k])  # ties: the first
        current[pick] -= 1.0
        out.append(pick)
    return out


def assign_gaits(root: int, plans: list[EpisodePlan], weights: dict[str, float]) -> list[EpisodePlan]:
    """``plans`` with their gaits (module docstring: round robin texture by texture, then shuffled within
    each texture with ``derive_seed(root, "collect", "gaits", set, texture)``)."""
    names = [k for k, w in weights.items() if w > 0]
    if len(names) == 1:
        return [attrs.evolve(p, gait=names[0]) for p in plans]
    out = list(plans)
    for held in (False, True):
        members = [i for i, p in enumerate(plans) if p.heldout == held]
        rank = {t: r for r, t in enumerate(dict.fromkeys(plans[i].texture for i in members))}
        idx = sorted(members, key=lambda i: (rank[plans[i].texture], i))  # texture by texture, in plan order
        labels = round_robin(len(idx), weights)
        by_texture: dict[str, list[int]] = {}
        for pos, i in enumerate(idx):
            by_texture.setdefault(plans[i].texture, []).append(pos)
        for tex, positions in by_texture.items():
            mine = [labels[q] for q in positions]
            rng = rng_for(root, "collect", "gaits", "heldout" if held else "train", tex)
            for q, lab in zip(positions, (mine[j] for j in rng.permutation(len(mine))), strict=True):
                i = idx[q]
                out[i] = attrs.evolve(plans[i], gait=lab)
    return out


def plan_episodes(root: int, textures: list[str], cfg, gaits: dict[str, float] | None = None) -> list[EpisodePlan]:
    """Every episode's texture, texture seed, seed (a function of the episode index) and gait
    (``gaits``: name → weight; None: one unnamed gait)."""
    plans = _plan_textures(root, textures, cfg)
    return assign_gaits(root, plans, gaits) if gaits else plans


def _plan_textures(root: int, textures: list[str], cfg) -> list[EpisodePlan]:
    if not textures:
        textures = [""]
    plans = []
    n_t = len(textures)
    for i in range(cfg.episodes):
        tex = textures[i % n_t]
        k = (i // n_t) % cfg.texture_seeds
        ts = texture_seed_values(root, tex, k) if tex else 0
        plans.append(EpisodePlan(i, tex, ts, derive_seed(root, "collect", "episode", i)))
    if cfg.holdout_texture_seeds > 0:
        for j in range(cfg.holdout_episodes):
            i = cfg.episodes + j
            tex = textures[j % n_t]
            k = cfg.texture_seeds + (j // n_t) % cfg.holdout_texture_seeds
            ts = texture_seed_values(root, tex, k) if tex else 0
            plans.append(EpisodePlan(i, tex, ts, derive_seed(root, "collect", "episode", i), heldout=True))
    return plans


def heldout_seeds(root: int, textures: list[str], cfg) -> list[int]:
    return [
        texture_seed_values(root, t, cfg.texture_seeds + k)
        for t in (textures or [])
        for k in range(cfg.holdout_texture_seeds)
    ]


def generate_texture(world_spec: WorldSpec, name: str, seed: int) -> None:
    """Job: generate one texture tile in this worker (kept in its world's cache and written
    to the spec's on-disk tile cache, where the other workers find it)."""
    world_spec.world(randomize=True).texture_image(name, seed)


def pregenerate_textures(ex, world_spec: WorldSpec, plans: list[EpisodePlan], folder: Path) -> WorldSpec:
    """With several workers, generate each (texture, seed) of the plan once, spread over
    the workers, into a run-local tile cache ``folder`` (unless a cache folder is already
    configured); returns the spec whose textures use it. Without this every worker
    generated every tile of its shards itself (a 2048² procedural tile takes 0.02–0.9 s;
    a shard cycles through textures × texture seeds of them). A tile read from the cache
    has the generated pixels, so the data do not change."""
    pairs = sorted({(p.texture, p.texture_seed) for p in plans if p.texture})
    workers = int(getattr(ex, "workers", 1) or 1)
    if len(pairs) < 2 or workers < 2 or getattr(ex, "inline", False):
        return world_spec
    spec = world_spec.with_texture_cache(str(folder))
    ex.map([Job(generate_texture, (spec, name, seed), key=f"texture-{name}-{seed}") for name, seed in pairs])
    return spec


def gait_weights(names: list[str], mix: dict, aliases: dict[str, str] | None = None) -> dict[str, float]:
    """The weight of every gait: ``stages.collect.gait_mix`` (a gait it leaves out gets 0), or equal.
    ``aliases``: task name → the name of its gait (tasks that share a gait add their weights)."""
    if not mix:
        return dict.fromkeys(names, 1.0)
    aliases = {**(aliases or {}), **{n: n for n in names}}
    unknown = sorted(set(mix) - set(aliases))
    if unknown:
        raise ConfigError(f"stages.collect.gait_mix: {', '.join(map(repr, unknown))} name no gait of the gait stage "
                          f"(gaits: {', '.join(names)}; one per task, or the one shared gait of stages.gait.objective)")
    weights = dict.fromkeys(names, 0.0)
    for k, w in mix.items():
        weights[aliases[k]] += float(w)
    if not any(w > 0 for w in weights.values()):
        raise ConfigError("stages.collect.gait_mix: gives no gait a positive weight")
    return weights


def gait_aliases(folder) -> dict[str, str]:
    """Task name → the name of its gait, from a gait stage folder's index."""
    names = {file: name for name, file in gait_files(folder).items()}
    return {task: names[file] for task, file in gait_index(folder).items() if file in names}


def run(ctx) -> dict[str, Any]:
    sc = ctx.scenario
    cfg = sc.stages.collect
    gaits = load_gaits(ctx)  # every task's gait (one per distinct gait), in the gait stage's order
    weights = gait_weights(list(gaits), cfg.gait_mix, gait_aliases(ctx.inputs["gait"]))
    gaits = {k: g for k, g in gaits.items() if weights[k] > 0}
    world_spec = WorldSpec.from_scenario(sc, ctx.registry)
    textures = texture_labels(sc.textures)
    plans = plan_episodes(ctx.seed, textures, cfg, weights)
    ex = ctx.executor()
    # the scenario's name is not recorded: scenarios that agree on what collect reads share
    # this artifact (the stage key, which covers exactly that, identifies it)
    provenance = {
        "stage_key": ctx.key,
        "egoframe_version": __version__,
        "seed": int(ctx.seed),
        "gait_plugin": sc.gait.plugin,
        "gait_params": [float(v) for v in next(iter(gaits.values())).params],  # the first gait's
        "gaits": {k: [float(v) for v in g.params] for k, g in gaits.items()},
        "gait_mix": {k: w / sum(weights.values()) for k, w in weights.items() if w > 0},
        "sigma": float(cfg.sigma),
        "max_steps": int(cfg.max_steps),
    }
    ctx.out.mkdir(parents=True, exist_ok=True)
    shard_root = ctx.out / "_shards"
    if shard_root.exists():
        shutil.rmtree(shard_root)
    shard_root.mkdir()
    t0 = time.perf_counter()
    world_spec = pregenerate_textures(ex, world_spec, plans, shard_root / "_textures")
    n_shards = min(default_shards(cfg, ex), len(plans))
    bar = ctx.progress(n_shards, "collect: shards", unit="shard")
    last = [0]

    def progress(done, total):
        bar.update(done - last[0])
        last[0] = done

    try:
        results = collect_shards(ex, world_spec, gaits, plans, n_shards, shard_root, sigma=cfg.sigma, max_steps=cfg.max_steps,
                                 textures=textures, provenance=provenance, key="collect-shard", progress=progress)
    finally:
        bar.close()
    seconds = time.perf_counter() - t0
    # only shards whose job returned count; each must be a complete dataset folder, with the
    # sensor timing recorded by the simulator that collected the data
    ds = merge_shards(results, ctx.out / "dataset", provenance)
    shutil.rmtree(shard_root, ignore_errors=True)

    split = split_by_episode(
        ds, val_fraction=cfg.val_fraction, test_fraction=cfg.test_fraction,
        seed=derive_seed(ctx.seed, "split"), holdout_texture_seeds=heldout_seeds(ctx.seed, textures, cfg),
    )
    tmp = ctx.out / "split.tmp.npz"
    np.savez(tmp, train=split.train, val=split.val, test=split.test, heldout_texture=split.heldout_texture)
    os.replace(tmp, ctx.out / "split.npz")

    rows = int(sum(r["rows"] for r in results))
    episodes = int(sum(r["episodes"] for r in results))
    per_tex: Counter = Counter()
    per_gait: Counter = Counter()
    for r in results:
        per_tex.update(r["per_texture"])
        per_gait.update(r["per_gait"])
    summary = {
        "episodes": episodes,
        "heldout_episodes": int(sum(p.heldout for p in plans)),
        "rows": rows,
        "observations": int(ds.meta["n_obs"]),
        "falls": int(sum(r["falls"] for r in results)),
        "fall_rate": float(sum(r["falls"] for r in results) / max(episodes, 1)),
        "mean_forward_mm_per_step": float(1000 * sum(r["forward_m"] for r in results) / max(rows, 1)),
        "per_texture_episodes": dict(per_tex),
        "per_gait_episodes": {k: int(per_gait.get(k, 0)) for k in gaits},
        "shards": n_shards,
        "workers": int(getattr(ex, "workers", 1)),
        "executor": getattr(ex, "name", "") or type(ex).__name__,
        "seconds": seconds,
        "samples_per_s": rows / seconds if seconds > 0 else None,
        "split": {k: len(getattr(split, k)) for k in ("train", "val", "test", "heldout_texture")},
        "provenance": provenance,
    }
    tmp = ctx.out / "summary.json.tmp"
    tmp.write_text(json.dumps(summary, indent=1))
    tmp.replace(ctx.out / "summary.json")
    ctx.log.info("collect: %d episodes, %d rows in %.1f s (%.0f samples/s), %d falls",
                 episodes, rows, seconds, summary["samples_per_s"] or 0, summary["falls"])
    return summary

