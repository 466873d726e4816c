"""The dataset carries the sensor timing of the simulator that collected it; readers use it and
refuse a dataset without it (no assumed 0.25 s control period)."""

from __future__ import annotations

import json
import logging

import numpy as np
import pytest

from egoframe.dataset import Dataset, control_dt_of
from egoframe.errors import ArtifactError
from egoframe.odometry import Odometry, dataset_features, imu_features
from egoframe.pipeline_context import StageContext
from egoframe.registry import Registry
from egoframe.scenario_schema import ComponentSpec, Scenario
from egoframe.stages import collect
from egoframe.stages.configs import CollectStageConfig, StagesConfig

SUBSTEPS = 30  # at dart's 240 Hz physics: a 0.125 s control step instead of the default 0.25 s
DT = 1 / 240


@pytest.fixture(scope="module")
def collected(tmp_path_factory):
    import egoframe_cpg.plugin
    import egoframe_dart.plugin
    import egoframe_local.plugin
    from egoframe_cpg.config import CPGConfig
    from egoframe_cpg.gait import CPGGait

    reg = Registry()
    for mod, name in ((egoframe_dart.plugin, "dart"), (egoframe_cpg.plugin, "cpg"), (egoframe_local.plugin, "local")):
        reg.register_module(mod, name, "egoframe", "0")
    from egoframe.config import structure_or_raise
    from egoframe_dart.config import DartConfig
    from egoframe_local.config import LocalConfig

    sim = {"substeps": SUBSTEPS, "frame_substeps": [10, 20, 30], "settle_substeps": 30, "camera": {"width": 16, "height": 16}}
    sc = Scenario(
        name="timing", seed=5,
        simulator=ComponentSpec("simulator", "dart", structure_or_raise(sim, DartConfig)),
        textures=(), randomizers=(), gait=ComponentSpec("gait", "cpg", CPGConfig()), models={},
        planner=ComponentSpec("planner", "none", None), tasks=(),
        executor=ComponentSpec("executor", "local", LocalConfig(workers=1)),
        stages=StagesConfig(collect=CollectStageConfig(episodes=3, max_steps=4, shards=1, texture_seeds=1, holdout_texture_seeds=0,
                                                       holdout_episodes=0, val_fraction=0.34, test_fraction=0.0)),
    )
    root = tmp_path_factory.mktemp("timing")
    (root / "gait").mkdir()
    (root / "gait" / "gait.json").write_text(json.dumps({"plugin": "cpg", "params": CPGGait(CPGConfig()).params.tolist()}))
    ctx = StageContext(sc, reg, root / "collect", {"gait": root / "gait"}, 11, logging.getLogger("t"), reads=("*",), stage="collect")
    try:
        collect.run(ctx)
    finally:
        ctx.close()
    return Dataset(root / "collect" / "dataset")


def test_the_dataset_records_the_simulators_timing(collected):
    prov = collected.meta["provenance"]
    assert prov["control_dt"] == pytest.approx(SUBSTEPS * DT) == collected.control_dt == control_dt_of(collected)
    t = prov["sensor_timing"]
    assert t["substeps"] == SUBSTEPS and t["physics_dt"] == pytest.approx(DT)
    assert t["frames_per_step"] == 3 and t["frame_times"] == pytest.approx([10 * DT, 20 * DT, 30 * DT])
    assert t["imu_samples_per_step"] == SUBSTEPS and len(t["imu_times"]) == SUBSTEPS
    assert t["imu_times"][-1] == pytest.approx(SUBSTEPS * DT)
    assert collected.imu.shape[1:] == (SUBSTEPS, 6) and collected.frames.shape[1] == 3


def test_imu_features_and_odometry_use_the_recorded_period(collected):
    rows = np.arange(len(collected))
    feats = dataset_features(collected, rows)
    imu = np.asarray(collected.imu[np.asarray(collected.row_obs[rows]) + 1], np.float64)
    n_img = feats.shape[1] - len(imu_features(imu[0], 1.0))
    at_recorded = np.stack([imu_features(x, SUBSTEPS * DT) for x in imu])
    assumed = np.stack([imu_features(x, 0.25) for x in imu])
    np.testing.assert_allclose(feats[:, n_img:], at_recorded)
    assert not np.allclose(at_recorded[:, :12], assumed[:, :12])  # the gyro integrals scale with the period
    odo = Odometry.fit(collected, rows[:8], rows[8:])
    assert odo.control_dt == pytest.approx(SUBSTEPS * DT)


def test_self_models_take_the_period_from_the_data(collected, tmp_path):
    from egoframe_baselines.ridge import RidgeConfig, RidgeModel

    rows = np.arange(len(collected))
    model = RidgeModel(RidgeConfig(inputs=("actions", "imu"), span=1))
    model.fit(collected, rows[:8], rows[8:], seed=0)
    assert model._online_dt == pytest.approx(SUBSTEPS * DT)
    assert model.ekf_params(model._control_dt(collected)).control_dt == pytest.approx(SUBSTEPS * DT)
    model.save(tmp_path / "m.npz")
    assert RidgeModel.load(tmp_path / "m.npz")._online_dt == pytest.approx(SUBSTEPS * DT)


def test_a_dataset_without_the_period_is_refused_with_the_fix(collected, tmp_path):
    import os
    import shutil

    old = tmp_path / "old"
    shutil.copytree(collected.path, old, copy_function=os.link if hasattr(os, "link") else shutil.copy2)
    meta = json.loads((old / "meta.json").read_text())
    for k in ("control_dt", "sensor_timing"):
        meta["provenance"].pop(k)
    (old / "meta.json").unlink()
    (old / "meta.json").write_text(json.dumps(meta))
    ds = Dataset(old)
    for read in (lambda: ds.control_dt, lambda: dataset_features(ds, np.arange(3)), lambda: Odometry.fit(ds, np.arange(4), np.arange(4, 8))):
        with pytest.raises(ArtifactError, match=r"does not record the control period.*--force collect"):
            read()
    from egoframe_baselines.ridge import RidgeConfig, RidgeModel

    with pytest.raises(ArtifactError, match="--force collect"):
        RidgeModel(RidgeConfig(inputs=("actions", "imu"), span=1)).fit(ds, np.arange(8), np.arange(8, 10), seed=0)
