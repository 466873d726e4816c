"""Gait and collect stages on the fake world: artifacts, determinism across executors and
worker counts, and a worker killed mid-collection."""

from __future__ import annotations

import json

import attrs
import numpy as np
import pytest

from egoframe.dataset import OBS_ARRAYS, ROW_ARRAYS, Dataset
from egoframe.errors import ArtifactError
from egoframe.scenario_schema import ComponentSpec
from egoframe.stages import collect, gait
from tests import stage_helpers as h

ARRAYS = OBS_ARRAYS + ROW_ARRAYS


@pytest.fixture(scope="module")
def reg():
    return h.registry()


@pytest.fixture(scope="module")
def gait_dir(reg, tmp_path_factory):
    out = tmp_path_factory.mktemp("gait")
    h.run_stage(gait, h.scenario(), reg, out)
    return out


@pytest.fixture(scope="module")
def reference(reg, gait_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("collect_ref")
    summary = h.run_stage(collect, h.scenario(), reg, out, {"gait": gait_dir})
    return out, summary


def assert_same_dataset(a, b):
    for name in ARRAYS:
        fa, fb = a / "dataset" / f"{name}.npy", b / "dataset" / f"{name}.npy"
        assert fa.read_bytes() == fb.read_bytes(), f"{name}.npy differs"
    ma, mb = (json.loads((p / "dataset" / "meta.json").read_text()) for p in (a, b))
    assert ma["episodes"] == mb["episodes"]
    sa, sb = np.load(a / "split.npz"), np.load(b / "split.npz")
    for k in ("train", "val", "test", "heldout_texture"):
        assert np.array_equal(sa[k], sb[k]), k


def test_gait_artifact(gait_dir):
    doc = json.loads((gait_dir / "gait.json").read_text())
    assert doc["plugin"] == "cpg" and len(doc["params"]) == 16
    assert len(doc["history"]) == 3 and doc["evaluations"] == 1 + 3 * 5
    assert all(b >= a for a, b in zip(doc["history"], doc["history"][1:]))
    v = doc["verify"]
    assert v["episodes"] == 3 and v["steps"] == 20
    for key in ("forward_speed_mps", "lateral_drift_m", "yaw_drift_rad", "fall_rate"):
        assert np.isfinite(v[key]) and np.isfinite(v["with_noise"][key])
    assert v["with_noise"]["sigma"] == 0.2 and "with_noise_randomized" in v
    assert (gait_dir / "gait_history.png").stat().st_size > 1000


def test_load_gait(reg, gait_dir):
    sc = h.scenario()
    g = gait.load_gait(gait_dir, reg, sc.gait)
    assert np.allclose(g.params, json.loads((gait_dir / "gait.json").read_text())["params"])
    with pytest.raises(ArtifactError, match="layout"):
        gait.load_gait(gait_dir, reg, ComponentSpec("gait", "cpg", {"layout": "trot"}))
    with pytest.raises(ArtifactError, match="not a readable"):
        gait.load_gait(gait_dir / "missing.json", reg, sc.gait)


def test_dataset_contents(reference, gait_dir):
    out, summary = reference
    ds = Dataset(out / "dataset")
    sc = h.scenario()
    cfg = sc.stages.collect
    assert summary["episodes"] == cfg.episodes + cfg.holdout_episodes == len(ds.episodes)
    assert summary["rows"] == len(ds) and summary["shards"] == 4
    assert [e["episode"] for e in ds.episodes] == list(range(summary["episodes"]))
    assert set(summary["per_texture_episodes"]) == {"fake_noise", "fake_noise#2"}
    prov = ds.meta["provenance"]
    assert prov["seed"] == 7 and "scenario" not in prov  # shared by every scenario with these inputs: no name
    # the simulator's own sensor timing, recorded at collection (FakeSimulator: 0.25 s, 2 frames, 4 IMU samples)
    assert prov["control_dt"] == 0.25 == ds.control_dt
    assert prov["sensor_timing"] == {"control_dt": 0.25, "frames_per_step": 2, "imu_samples_per_step": 4}
    # actions: exactly the executed, clipped, noisy gait actions
    acts = np.asarray(ds.action)
    assert acts.min() >= -1 and acts.max() <= 1 and acts.dtype == np.float32
    g = gait.load_gait(gait_dir, h.registry(), sc.gait)
    base = np.stack([g.action(int(t)) for t in np.asarray(ds.step)])
    resid = (acts - base)[np.abs(base) < 0.5]
    assert 0.15 < resid.std() < 0.25
    # every randomizer draw is recorded
    assert all(any(d["randomizer"] == "fake_friction" for d in e["draws"]) for e in ds.episodes)
    # split: held-out texture seeds never in train/val/test
    sp = np.load(out / "split.npz")
    held = set(np.asarray(ds.episode)[sp["heldout_texture"]])
    assert held == set(range(cfg.episodes, cfg.episodes + cfg.holdout_episodes))
    used = np.concatenate([sp["train"], sp["val"], sp["test"]])
    assert not held & set(np.asarray(ds.episode)[used])
    assert len(used) + len(sp["heldout_texture"]) == len(ds)


def test_same_data_two_workers_and_other_shard_count(reg, gait_dir, reference, tmp_path):
    out = tmp_path / "c2"
    sc = h.scenario(executor=ComponentSpec("executor", "local", {"workers": 2}))
    h.run_stage(collect, sc, reg, out, {"gait": gait_dir})
    assert_same_dataset(reference[0], out)
    out3 = tmp_path / "c3"
    h.run_stage(collect, h.scenario(collect={"shards": 3}), reg, out3, {"gait": gait_dir})
    assert_same_dataset(reference[0], out3)


def test_different_seed_changes_data(reg, gait_dir, reference, tmp_path):
    h.run_stage(collect, h.scenario(seed=8), reg, tmp_path, {"gait": gait_dir})
    a = (reference[0] / "dataset" / "action.npy").read_bytes()
    assert a != (tmp_path / "dataset" / "action.npy").read_bytes()


def test_worker_killed_mid_collection(reg, gait_dir, reference, tmp_path):
    marker = tmp_path / "crashed"
    sc = h.scenario(executor=ComponentSpec("executor", "local", {"workers": 2, "retries": 2}),
                    sim={"crash_marker": str(marker), "crash_at_step": 20})
    out = tmp_path / "out"
    summary = h.run_stage(collect, sc, reg, out, {"gait": gait_dir})
    assert marker.exists(), "the planned crash did not happen"
    assert summary["episodes"] == reference[1]["episodes"] and summary["rows"] == reference[1]["rows"]
    assert_same_dataset(reference[0], out)
    assert not (out / "_shards").exists(), "shard folders (and any partial one) are removed"


@pytest.mark.ray
def test_same_data_with_ray(reg, gait_dir, reference, tmp_path):
    pytest.importorskip("ray")
    sc = h.scenario(executor=ComponentSpec("executor", "ray", {"num_cpus": 2}))
    h.run_stage(collect, sc, reg, tmp_path, {"gait": gait_dir})
    assert_same_dataset(reference[0], tmp_path)


def test_run_episode_ends_on_fall():
    from egoframe.rollout import run_episode
    from tests import fakes

    sim = fakes.FakeSimulator(fakes.FakeSimConfig())
    obs, acts, rec = run_episode(sim, None, lambda t, o: np.full(12, 0.95 if t >= 3 else 0.0), seed=1, max_steps=50,
                                 texture_name="x", texture_seed=2, episode_index=4)
    assert rec.fell and rec.steps == 4 == len(acts) and len(obs) == 5
    assert (rec.episode, rec.texture, rec.texture_seed, rec.seed) == (4, "x", 2, 1)


def test_textures_pregenerated_once_into_a_shared_tile_cache(tmp_path, monkeypatch):
    """With several workers the collect stage generates each (texture, seed) once into a
    run-local tile cache; a tile read back is the generated one, pixel for pixel."""
    from egoframe_textures.base import clear_memory_cache

    from egoframe.interfaces import Job
    from egoframe.registry import default_registry
    from egoframe.world import WorldSpec, resolve_spec

    monkeypatch.delenv("EGOFRAME_TEXTURE_CACHE", raising=False)
    reg = default_registry()
    sc = h.scenario(executor=None)
    spec = WorldSpec.from_scenario(sc, h.registry())
    rug = ComponentSpec("texture", "rug", {"size": 64})
    spec = attrs.evolve(spec, textures=(resolve_spec(rug, reg),))
    plain = spec.build().texture_image("rug", 5).pixels.copy()
    clear_memory_cache()

    class TwoWorkers:  # runs jobs inline but looks like a pool of two
        workers, inline = 2, False

        def map(self, jobs: list[Job], progress=None):
            return [j.fn(*j.args) for j in jobs]

    plans = [collect.EpisodePlan(i, "rug", s, i) for i, s in enumerate([5, 6, 5])]
    shared = collect.pregenerate_textures(TwoWorkers(), spec, plans, tmp_path / "tiles")
    assert shared.textures[0].config.cache_dir == str(tmp_path / "tiles")
    assert len(list((tmp_path / "tiles").glob("*.npy"))) == 2
    clear_memory_cache()
    assert np.array_equal(shared.build().texture_image("rug", 5).pixels, plain)

    # one worker (or inline): nothing to share, the spec is unchanged
    class One(TwoWorkers):
        workers = 1

    assert collect.pregenerate_textures(One(), spec, plans, tmp_path / "none") is spec
