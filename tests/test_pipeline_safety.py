"""Hardening of the pipeline: paths stay inside the runs root, cached artifacts are verified by
checksum, non-finite values are refused at stage boundaries, cache keys hash the content of
input files, concurrent runs share one cache safely, a full disk gets a clear message, and the
Ray executor keeps its scratch files under the cache. Stage bodies are stand-ins
(tests/pipeline_fake_stages.py) unless a test says otherwise."""

from __future__ import annotations

import errno
import json
import os
import sys
import threading
from pathlib import Path

import attrs
import numpy as np
import pytest

import egoframe
from egoframe import artifacts
from egoframe.config import field
from egoframe.errors import ArtifactError, ConfigError, EgoframeError
from egoframe.pipeline import Pipeline, check_run_id
from egoframe.scenario import apply_overrides, build_scenario
from tests import fake_components


# ------------------------------------------------------------------ helpers
@attrs.frozen
class FileTextureConfig:
    path: str = field(help="picture file")


@attrs.frozen
class UrdfSimConfig:
    urdf: str | None = field(None, "URDF file")


@egoframe.hookimpl
def egoframe_register(registrar):
    registrar.add("texture", "filetex", fake_components.Fake, config=FileTextureConfig)
    registrar.add("simulator", "urdfsim", fake_components.Fake, config=UrdfSimConfig)


def _registry():
    reg = fake_components.registry()
    reg.register_module(sys.modules[__name__], "safety", "tests", "0")
    return reg


def _pipe(root, *overrides, data=None, run_id="r1", **kw) -> Pipeline:
    reg = _registry()
    data = apply_overrides(data or fake_components.SCENARIO, list(overrides), {})
    return Pipeline(build_scenario(data, registry=reg), runs_root=root, run_id=run_id, registry=reg, **kw)


def _run(root, *overrides, **kw) -> Path:
    return _pipe(root, *overrides, **kw).run()


def _stage_module(name):
    return sys.modules["tests.pipeline_fake_stages_" + name]


def _wrap(monkeypatch, name, after=None, before=None):
    """Make fake stage ``name`` call ``before(ctx)``, its own body, then ``after(ctx)``."""
    mod = _stage_module(name)
    inner = mod.run

    def run(ctx, **kw):
        if before is not None:
            before(ctx)
        inner(ctx, **kw)
        if after is not None:
            after(ctx)

    monkeypatch.setattr(mod, "run", run)


def _flip(path: Path, offset: int = -1, keep_mtime: bool = False) -> None:
    st = path.stat()
    raw = bytearray(path.read_bytes())
    raw[offset] ^= 0x01
    path.write_bytes(bytes(raw))
    if keep_mtime:
        os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))


def _cache_dir(root, stage) -> Path:
    (d,) = [p for p in (root / ".cache").iterdir() if p.name.startswith(stage + "-") and p.is_dir() and ".tmp-" not in p.name]
    return d


def _leftovers(root) -> list[str]:
    return sorted(p.name for p in (root / ".cache").iterdir() if ".tmp-" in p.name or p.name.endswith(".lock"))


# ------------------------------------------------------------------ 1. paths
@pytest.mark.parametrize("bad", ["../..", "..", "a/b", ".hidden", "", "a b", "x" * 101, "r\n1", "/abs"])
def test_unsafe_run_ids_are_refused(bad):
    with pytest.raises(ConfigError, match="run id"):
        check_run_id(bad)


def test_safe_run_ids_pass():
    for ok in ("r1", "2024-01-01_12.30", "a" * 100, "-x", "_y"):
        assert check_run_id(ok) == ok


def test_run_id_dot_dot_cannot_delete_the_users_folders(tmp_path, fake_stages):
    precious = tmp_path / "gait"
    precious.mkdir()
    (precious / "thesis.tex").write_text("years of work")
    (tmp_path / "collect").write_text("a file")
    with pytest.raises(ConfigError, match="run id"):
        _run(tmp_path / "runs", run_id="../..")
    assert (precious / "thesis.tex").read_text() == "years of work"
    assert (tmp_path / "collect").read_text() == "a file"
    assert fake_stages.CALLS == []


def test_cli_checks_the_run_id_before_loading_anything(tmp_path, capsys):
    from egoframe.cli import main

    assert main(["run", str(tmp_path / "missing.yaml"), "--run-id", "../..", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "run id" in err and "Traceback" not in err
    (tmp_path / "afile").write_text("x")
    assert main(["run", str(tmp_path / "missing.yaml"), "--out", str(tmp_path / "afile")]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err


def test_stage_links_never_replace_a_real_folder_or_file(tmp_path, fake_stages):
    run_dir = _run(tmp_path)
    assert (run_dir / "gait").is_symlink()
    (run_dir / "gait").unlink()
    (run_dir / "gait").mkdir()
    (run_dir / "gait" / "notes.txt").write_text("mine")
    with pytest.raises(EgoframeError, match=r"gait is a real folder.*never deletes it"):
        _run(tmp_path)
    assert (run_dir / "gait" / "notes.txt").read_text() == "mine"
    (run_dir / "gait" / "notes.txt").unlink()
    (run_dir / "gait").rmdir()
    (run_dir / "collect").unlink()
    (run_dir / "collect").write_text("mine too")
    with pytest.raises(EgoframeError, match=r"collect is a real file"):
        _run(tmp_path)
    assert (run_dir / "collect").read_text() == "mine too"
    (run_dir / "collect").unlink()
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (run_dir / "collect").symlink_to(elsewhere)
    with pytest.raises(EgoframeError, match="not a stage link egoframe made"):
        _run(tmp_path)
    assert elsewhere.is_dir()
    (run_dir / "collect").unlink()
    _run(tmp_path)  # its own links are replaced as before
    assert (run_dir / "collect").resolve() == _cache_dir(tmp_path, "collect").resolve()


def test_a_symlink_on_the_way_out_of_the_runs_root_is_refused(tmp_path, fake_stages):
    outside = tmp_path / "outside"
    outside.mkdir()
    root = tmp_path / "runs"
    root.mkdir()
    (root / "fakes").symlink_to(outside)  # the scenario's folder points out of the runs root
    with pytest.raises(EgoframeError, match="outside the runs root"):
        _run(root)
    assert list(outside.iterdir()) == []


# ------------------------------------------------------------------ 2. checksums
def _write_artifacts(monkeypatch):
    def collect(ctx):
        (ctx.out / "dataset").mkdir()
        np.save(ctx.out / "dataset" / "frames.npy", np.arange(4096, dtype=np.uint8).reshape(16, 256))
        np.save(ctx.out / "dataset" / "motion.npy", np.linspace(0, 1, 60, dtype=np.float32).reshape(10, 6))

    def train(ctx):
        (ctx.out / "models" / "m").mkdir(parents=True)
        (ctx.out / "models" / "m" / "model.pt").write_bytes(bytes(range(256)) * 8)

    _wrap(monkeypatch, "collect", after=collect)
    _wrap(monkeypatch, "train", after=train)


def test_stage_records_a_checksum_of_every_file(tmp_path, fake_stages, monkeypatch):
    _write_artifacts(monkeypatch)
    _run(tmp_path)
    info = json.loads((_cache_dir(tmp_path, "collect") / "_stage.json").read_text())
    assert set(info["files"]) == {"partial.txt", "out.json", "dataset/frames.npy", "dataset/motion.npy"}
    rec = info["files"]["dataset/frames.npy"]
    assert rec["sha256"] == artifacts.sha256_file(_cache_dir(tmp_path, "collect") / "dataset" / "frames.npy")
    assert rec["size"] > 4096
    assert _leftovers(tmp_path) == []  # no lock or temporary file stays behind
    assert not (tmp_path / "fakes" / "r1" / ".run.lock").exists()


def test_a_flipped_byte_in_a_checkpoint_is_found_on_the_next_run(tmp_path, fake_stages, monkeypatch):
    _write_artifacts(monkeypatch)
    _run(tmp_path)
    ckpt = _cache_dir(tmp_path, "train") / "models" / "m" / "model.pt"
    _flip(ckpt, 100, keep_mtime=True)  # even with its mtime restored: small files are re-hashed
    fake_stages.CALLS.clear()
    with pytest.raises(ArtifactError, match=r"models/m/model.pt: content changed.*rerun with --force train"):
        _run(tmp_path, run_id="r2")
    assert fake_stages.CALLS == []  # nothing ran on the corrupt checkpoint
    _run(tmp_path, run_id="r3", force=["train"])
    assert fake_stages.CALLS == ["train", "evaluate", "control"]
    _run(tmp_path, run_id="r4")  # the recomputed folder verifies


def test_a_flipped_or_nan_byte_in_a_dataset_array_is_found_on_the_next_run(tmp_path, fake_stages, monkeypatch):
    _write_artifacts(monkeypatch)
    _run(tmp_path)
    motion = _cache_dir(tmp_path, "collect") / "dataset" / "motion.npy"
    arr = np.load(motion, mmap_mode="r+")
    arr[3, 2] = np.nan
    arr.flush()
    del arr
    with pytest.raises(ArtifactError, match=r"dataset/motion.npy: content changed.*--force collect"):
        _run(tmp_path, run_id="r2")
    _run(tmp_path, run_id="r3", force=["collect"])
    # big files (here: every file, with the threshold at 0) are checked by size and mtime, and
    # re-hashed when the mtime changed
    monkeypatch.setattr(artifacts, "FULL_HASH_MAX_BYTES", 0)
    frames = _cache_dir(tmp_path, "collect") / "dataset" / "frames.npy"
    _flip(frames, 500)
    with pytest.raises(ArtifactError, match=r"dataset/frames.npy: content changed"):
        _run(tmp_path, run_id="r4")
    _flip(frames, 500)  # flipped back (content as recorded, mtime not): verified and the mtime refreshed
    _run(tmp_path, run_id="r5")
    info = json.loads((_cache_dir(tmp_path, "collect") / "_stage.json").read_text())
    assert info["files"]["dataset/frames.npy"]["mtime_ns"] == frames.stat().st_mtime_ns
    # the documented blind spot of the fast tier, and its remedy
    _flip(frames, 600, keep_mtime=True)
    _run(tmp_path, run_id="r6")
    monkeypatch.setenv("EGOFRAME_VERIFY", "full")
    with pytest.raises(ArtifactError, match=r"dataset/frames.npy: content changed"):
        _run(tmp_path, run_id="r7")


def test_a_deleted_or_truncated_file_is_found_and_the_report_never_runs_without_it(tmp_path, fake_stages, monkeypatch):
    _write_artifacts(monkeypatch)
    _run(tmp_path)
    (_cache_dir(tmp_path, "control") / "out.json").unlink()
    with pytest.raises(ArtifactError, match=r"out.json: missing.*--force control"):
        _run(tmp_path, run_id="r2")
    assert not (tmp_path / "fakes" / "r2" / "metrics.json").exists()
    _run(tmp_path, run_id="r3", force=["control"])
    frames = _cache_dir(tmp_path, "collect") / "dataset" / "frames.npy"
    with open(frames, "r+b") as f:
        f.truncate(100)
    with pytest.raises(ArtifactError, match=r"frames.npy: size 100 bytes"):
        _run(tmp_path, run_id="r4")


def test_a_cached_folder_from_before_checksums_is_adopted(tmp_path, fake_stages):
    _run(tmp_path)
    marker = _cache_dir(tmp_path, "gait") / "_stage.json"
    info = json.loads(marker.read_text())
    del info["files"]
    marker.write_text(json.dumps(info))
    fake_stages.CALLS.clear()
    _run(tmp_path, run_id="r2")
    assert fake_stages.CALLS == []
    assert "out.json" in json.loads(marker.read_text())["files"]
    marker.write_text("{not json")
    with pytest.raises(ArtifactError, match="unreadable stage record.*--force gait"):
        _run(tmp_path, run_id="r3")


# ------------------------------------------------------------------ 3. non-finite values
def _small_collect(tmp_path):
    from egoframe.dataset import split_by_episode
    from egoframe.testing.selfmodel import make_synthetic_dataset

    collect = tmp_path / "collect"
    ds = make_synthetic_dataset(collect / "dataset", episodes=6, steps=6, size=8, n_frames=2, imu_samples=3)
    split = split_by_episode(ds, val_fraction=0.2, test_fraction=0.2, seed=0)
    np.savez(collect / "split.npz", train=split.train, val=split.val, test=split.test, heldout_texture=split.heldout_texture)
    return collect


def test_non_finite_labels_are_refused_when_a_stage_reads_the_dataset(tmp_path):
    from egoframe.stages.train import load_split

    collect = _small_collect(tmp_path)
    ds, split = load_split(collect)
    assert len(split.train) > 0
    motion = np.load(collect / "dataset" / "motion.npy", mmap_mode="r+")
    motion[5, 1] = np.inf
    motion.flush()
    del motion, ds
    with pytest.raises(ArtifactError, match=r"array 'motion': 1 non-finite value.*row 5.*--force collect"):
        load_split(collect)


def test_a_dataset_array_that_disagrees_with_its_metadata_is_refused(tmp_path):
    from egoframe.dataset import Dataset

    collect = _small_collect(tmp_path)
    np.save(collect / "dataset" / "action.npy", np.zeros((3, 12), np.float32))
    with pytest.raises(ArtifactError, match="'action' has 3 entries, meta.json says"):
        Dataset(collect / "dataset").action  # noqa: B018


def test_nan_gait_parameters_are_refused(tmp_path):
    from egoframe.stages.gait import load_gait

    reg = _registry()
    scn = build_scenario(fake_components.SCENARIO, registry=reg)
    (tmp_path / "gait.json").write_text(json.dumps({"plugin": "fake", "params": [0.1, float("nan"), 0.3]}))
    with pytest.raises(ArtifactError, match=r"gait parameters are not finite.*--force gait"):
        load_gait(tmp_path, reg, scn.gait)


def test_a_non_finite_training_loss_stops_training(tmp_path):
    pytest.importorskip("torch")
    from egoframe_baselines.config import ActionOnlyConfig
    from egoframe_baselines.model import ActionOnlyModel

    from egoframe.stages.train import load_split

    ds, split = load_split(_small_collect(tmp_path))
    # a learning rate that overflows the weights: the loss turns inf/NaN within a few steps
    model = ActionOnlyModel(ActionOnlyConfig(max_epochs=5.0, batch_size=8, device="cpu", lr=1e30, lr_schedule="constant"))
    with pytest.raises(ValueError, match="non-finite training loss at epoch"):
        model.fit(ds, split.train, split.val, seed=0)


# ------------------------------------------------------------------ 4. input files in keys
def _with_image(path):
    data = dict(fake_components.SCENARIO)
    data["textures"] = [{"plugin": "filetex", "path": str(path)}]
    return data


def test_editing_an_image_texture_reruns_collect_and_what_follows(tmp_path, fake_stages):
    img = tmp_path / "tex.png"
    img.write_bytes(b"picture one")
    _run(tmp_path / "runs", data=_with_image(img))
    assert fake_stages.CALLS == ["gait", "collect", "train", "evaluate", "control"]
    fake_stages.CALLS.clear()
    img.write_bytes(b"picture two")  # same path, same size, new content
    _run(tmp_path / "runs", data=_with_image(img), run_id="r2")
    assert fake_stages.CALLS == ["collect", "train", "evaluate", "control"]  # gait reads no textures
    fake_stages.CALLS.clear()
    os.utime(img, ns=(1, 1))  # a touch without a change: content, not mtime, is the key
    _run(tmp_path / "runs", data=_with_image(img), run_id="r3")
    assert fake_stages.CALLS == []


def test_a_scenario_without_input_files_keeps_its_keys(tmp_path, fake_stages, monkeypatch):
    import egoframe.pipeline as pl

    pipe = _pipe(tmp_path)
    keys = {s.name: pipe.stage_key(s) for s in pipe.stages}
    monkeypatch.setattr(pl, "_file_fields", lambda node, where, out: None)  # the key as it was before
    assert keys == {s.name: pipe.stage_key(s) for s in pipe.stages}


def test_editing_a_urdf_changes_the_key_of_every_stage_that_reads_the_simulator(tmp_path, fake_stages):
    urdf = tmp_path / "robot.urdf"
    urdf.write_text("<robot name='a'/>")
    data = dict(fake_components.SCENARIO, simulator={"plugin": "urdfsim", "urdf": str(urdf)})
    keys1 = {n: (p := _pipe(tmp_path, data=data)).stage_key(p.stage(n)) for n in ("gait", "collect", "train")}
    urdf.write_text("<robot name='b'/>")
    keys2 = {n: (p := _pipe(tmp_path, data=data)).stage_key(p.stage(n)) for n in ("gait", "collect", "train")}
    assert keys1["gait"] != keys2["gait"] and keys1["collect"] != keys2["collect"]
    assert keys1["train"] == keys2["train"]  # train reads no simulator (its inputs' keys are not set here)


# ------------------------------------------------------------------ 5. concurrency
def test_two_runs_on_one_cache_compute_each_stage_once(tmp_path, fake_stages, monkeypatch):
    in_collect = threading.Event()
    waiting = threading.Event()
    monkeypatch.setenv("EGOFRAME_CACHE_DIR", "unchanged")

    def hold(ctx):  # run A's collect stays busy until run B waits for it
        in_collect.set()
        waiting.wait(timeout=20)

    _wrap(monkeypatch, "collect", before=hold)
    errors: list[BaseException] = []
    echoes: list[str] = []

    def run_a():
        try:
            _run(tmp_path, run_id="a")
        except BaseException as exc:  # noqa: BLE001
            errors.append(exc)

    def echo_b(msg):
        echoes.append(msg)
        if "waiting for egoframe process" in msg:
            waiting.set()

    a = threading.Thread(target=run_a)
    a.start()
    assert in_collect.wait(20)
    _run(tmp_path, run_id="b", echo=echo_b)  # waits at collect, then reuses A's result
    a.join(20)
    assert not errors and not a.is_alive()
    assert sorted(fake_stages.CALLS) == sorted(["gait", "collect", "train", "evaluate", "control"])
    assert any("waiting for egoframe process" in m and "collect-" in m for m in echoes)
    stages_b = json.loads((tmp_path / "fakes" / "b" / "stages.json").read_text())
    assert stages_b["gait"]["cached"] is True and stages_b["collect"]["cached"] is True
    assert _leftovers(tmp_path) == []
    assert os.environ["EGOFRAME_CACHE_DIR"] == "unchanged"  # the runs put the variable back


def test_the_same_run_id_twice_at_once_is_refused(tmp_path, fake_stages, monkeypatch):
    release = threading.Event()
    busy = threading.Event()

    def hold(ctx):
        busy.set()
        release.wait(timeout=20)

    _wrap(monkeypatch, "gait", before=hold)
    a = threading.Thread(target=lambda: _run(tmp_path, run_id="same"))
    a.start()
    assert busy.wait(20)
    try:
        with pytest.raises(ConfigError, match="in use by another egoframe process"):
            _run(tmp_path, run_id="same")
    finally:
        release.set()
        a.join(20)
    _run(tmp_path, run_id="same")  # free again once the first is done


def test_recomputing_a_cached_stage_swaps_the_folder_atomically(tmp_path, fake_stages, monkeypatch):
    _run(tmp_path)
    final = _cache_dir(tmp_path, "control")
    reader = open(final / "out.json")  # noqa: SIM115 - a reader of the old folder
    calls = []
    import egoframe.pipeline as pl

    real_rename = os.rename

    def rename(src, dst):
        calls.append((Path(src).name, Path(dst).name))
        return real_rename(src, dst)

    monkeypatch.setattr(pl.os, "rename", rename)
    _run(tmp_path, run_id="r2", force=["control"])
    mine = [c for c in calls if final.name in c[0] or final.name in c[1]]
    assert len(mine) == 2
    assert mine[0][0] == final.name and mine[0][1].startswith(final.name + ".old.tmp-")  # old aside first
    assert mine[1][0].startswith(final.name + ".tmp-") and mine[1][1] == final.name  # then the new one in
    assert json.loads(reader.read())["stage"] == "control"  # the old folder's files stay readable
    reader.close()
    assert _leftovers(tmp_path) == []
    assert json.loads((final / "_stage.json").read_text())["files"]


def test_file_lock_excludes_a_second_holder_and_cleans_up(tmp_path):
    path = tmp_path / "x.lock"
    a, b = artifacts.FileLock(path), artifacts.FileLock(path)
    assert a.acquire(wait=False)
    assert not b.acquire(wait=False)
    assert b.holder() == str(os.getpid())
    a.release()
    assert not path.exists()
    assert b.acquire(wait=False)
    b.release()


# ------------------------------------------------------------------ 6. faults
def test_disk_full_is_one_clear_message_and_leaves_no_temporary_folder(tmp_path, fake_stages, monkeypatch):
    def fill(ctx):
        (ctx.out / "big.bin").write_bytes(b"\0" * 3_000_000)
        raise OSError(errno.ENOSPC, "No space left on device", str(ctx.out / "big.bin"))

    _wrap(monkeypatch, "collect", before=fill)
    with pytest.raises(artifacts.DiskFullError, match=r"disk full at collect \(needs ≈ 3 MB.*free \d+ MB") as info:
        _run(tmp_path)
    assert isinstance(info.value, EgoframeError)
    assert _leftovers(tmp_path) == []
    assert not any(p.name.startswith("collect-") for p in (tmp_path / ".cache").iterdir())


def test_disk_full_inside_a_worker_is_recognised(tmp_path, fake_stages, monkeypatch):
    def fail(ctx):
        try:
            raise OSError(errno.ENOSPC, "No space left on device")
        except OSError as exc:
            raise RuntimeError("job collect-shard-3 failed after 1 attempt(s): OSError: [Errno 28] No space left on device") from exc

    _wrap(monkeypatch, "collect", before=fail)
    with pytest.raises(artifacts.DiskFullError, match="disk full at collect"):
        _run(tmp_path)
    assert _leftovers(tmp_path) == []


class _LateWorkerExecutor:
    """An executor whose in-flight job writes into the stage folder while the executor closes
    (as a pool's shutdown waits for its running jobs)."""

    def __init__(self, out):
        self.out = out

    def close(self):
        shard = self.out / "_shards" / "shard-0000.tmp-1"
        shard.mkdir(parents=True, exist_ok=True)
        (shard / "frames.raw").write_bytes(b"late")


def test_a_failed_stage_closes_its_workers_before_removing_its_folder(tmp_path, fake_stages, monkeypatch):
    def fail(ctx):
        ctx._executor = _LateWorkerExecutor(ctx.out)
        raise RuntimeError("job collect-shard-1 failed")

    _wrap(monkeypatch, "collect", before=fail)
    with pytest.raises(RuntimeError, match="collect-shard-1"):
        _run(tmp_path)
    assert _leftovers(tmp_path) == []


def test_the_run_sets_the_cache_variable_for_executors(tmp_path, fake_stages, monkeypatch):
    monkeypatch.delenv("EGOFRAME_CACHE_DIR", raising=False)
    seen = []
    _wrap(monkeypatch, "gait", before=lambda ctx: seen.append(os.environ.get("EGOFRAME_CACHE_DIR")))
    _run(tmp_path)
    assert seen == [str((tmp_path / ".cache").resolve())]
    assert "EGOFRAME_CACHE_DIR" not in os.environ


# ------------------------------------------------------------------ 7. ray's temp folder
def _fake_ray(monkeypatch):
    ray = pytest.importorskip("ray")
    calls = []
    monkeypatch.setattr(ray, "is_initialized", lambda: False)
    monkeypatch.setattr(ray, "init", lambda **kw: calls.append(kw))
    monkeypatch.setattr(ray, "cluster_resources", lambda: {"CPU": 2})
    monkeypatch.setattr(ray, "remote", lambda **kw: (lambda fn: fn))
    return calls


def test_ray_gets_a_temp_dir_under_the_cache(tmp_path, monkeypatch):
    import tempfile

    from egoframe_ray.config import RayConfig
    from egoframe_ray.executor import MAX_TEMP_DIR, RayExecutor

    calls = _fake_ray(monkeypatch)
    short = Path(tempfile.mkdtemp(prefix="efc", dir="/tmp"))
    try:
        monkeypatch.setenv("EGOFRAME_CACHE_DIR", str(short))
        RayExecutor(RayConfig(num_cpus=1))._ensure()
        assert calls[-1]["_temp_dir"] == str(short / "ray-tmp") and (short / "ray-tmp").is_dir()
    finally:
        import shutil

        shutil.rmtree(short, ignore_errors=True)

    deep = tmp_path / ("deep" * 10) / ".cache"  # too long for Ray's socket paths
    monkeypatch.setenv("EGOFRAME_CACHE_DIR", str(deep))
    RayExecutor(RayConfig(num_cpus=1))._ensure()
    link = Path(calls[-1]["_temp_dir"])
    try:
        assert len(str(link)) <= MAX_TEMP_DIR and link.is_symlink()
        assert link.resolve() == (deep / "ray-tmp").resolve()  # the files land under the cache
        RayExecutor(RayConfig(num_cpus=1))._ensure()
        assert calls[-1]["_temp_dir"] == str(link)
    finally:
        link.unlink(missing_ok=True)

    monkeypatch.delenv("EGOFRAME_CACHE_DIR")
    RayExecutor(RayConfig(num_cpus=1))._ensure()
    assert "_temp_dir" not in calls[-1]  # outside a pipeline run: Ray's default


def test_a_temporary_file_is_new_every_time_so_nothing_planted_is_written_through(tmp_path):
    from egoframe.pipeline import fresh_tmp, write_atomic

    target = tmp_path / "metrics.json"
    a, b = fresh_tmp(target), fresh_tmp(target, ".png")
    assert a != b and a.parent == b.parent == tmp_path and b.name.endswith(".png")
    assert a.is_file() and not a.is_symlink() and a.stat().st_size == 0
    a.unlink()
    b.unlink()
    outside = tmp_path / "outside"
    outside.write_text("keep")
    (tmp_path / f"metrics.json.tmp-{os.getpid()}").symlink_to(outside)  # where the old fixed name would have been
    write_atomic(target, "{}")
    assert target.read_text() == "{}" and outside.read_text() == "keep"


def test_files_written_through_a_temporary_name_get_the_usual_mode(tmp_path):
    from egoframe.pipeline import write_atomic

    plain = tmp_path / "plain.txt"
    plain.write_text("x")
    written = tmp_path / "written.txt"
    write_atomic(written, "x")
    assert (written.stat().st_mode & 0o777) == (plain.stat().st_mode & 0o777)
