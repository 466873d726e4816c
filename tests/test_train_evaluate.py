"""Train and evaluate stages on a tiny synthetic dataset (all four built-in self-models)."""

from __future__ import annotations

import json
import logging

import numpy as np
import pytest

from egoframe.dataset import split_by_episode
from egoframe.errors import ConfigError
from egoframe.pipeline_context import StageContext
from egoframe.records import MOTION_NAMES
from egoframe.registry import Registry
from egoframe.scenario_schema import ComponentSpec, Scenario
from egoframe.stages.configs import StagesConfig
from egoframe.testing.selfmodel import make_synthetic_dataset

pytest.importorskip("torch")

TINY = {"max_seconds": None, "max_epochs": 2}
TINY_CNN = {"input_size": 32, "channels": [4, 8, 8, 16], "pair_dim": 16, "emb_dim": 16, **TINY}


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _registry() -> Registry:
    import egoframe_baselines.plugin
    import egoframe_cnn.plugin

    reg = Registry()
    reg.register_module(egoframe_cnn.plugin, "cnn")
    reg.register_module(egoframe_baselines.plugin, "baselines")
    return reg


def _scenario(reg, models: dict) -> Scenario:
    specs = {}
    for key, (plugin, cfg) in models.items():
        specs[key] = ComponentSpec("self_model", plugin, reg.config_class("self_model", plugin)(**{k: tuple(v) if isinstance(v, list) else v for k, v in cfg.items()}))
    dummy = ComponentSpec("simulator", "none", None)
    return Scenario(name="t", seed=5, simulator=dummy, textures=(), randomizers=(), gait=dummy, models=specs,
                    planner=dummy, tasks=(), executor=dummy, stages=StagesConfig())


def _ctx(sc, reg, out, inputs):
    return StageContext(scenario=sc, registry=reg, out=out, inputs=inputs, seed=sc.seed, log=logging.getLogger("t"))


@pytest.fixture(scope="module")
def collect_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("collect")
    ds = make_synthetic_dataset(d / "dataset", episodes=14, steps=20, textures=("rug", "grass"))
    sp = split_by_episode(ds, val_fraction=0.2, test_fraction=0.3, seed=0, holdout_texture_seeds=[2])
    np.savez(d / "split.npz", train=sp.train, val=sp.val, test=sp.test, heldout_texture=sp.heldout_texture)
    return d


def test_train_then_evaluate(tmp_path, collect_dir):
    from egoframe.stages import evaluate, train

    reg = _registry()
    # cnn_imu listed first: the stage must train its base (imu_ekf) before it
    sc = _scenario(reg, {
        "cnn_imu": ("cnn_imu", {**TINY_CNN, "base": "imu_ekf"}),
        "cnn": ("cnn", TINY_CNN),
        "action_only": ("action_only", TINY),
        "imu_ekf": ("imu_ekf", TINY),
    })
    # ... and cnn's (action_only, its default base) before cnn
    assert train.training_order(sc.models) == ["imu_ekf", "cnn_imu", "action_only", "cnn"]
    tdir = tmp_path / "train"
    train.run(_ctx(sc, reg, tdir, {"collect": collect_dir}))
    for key in sc.models:
        d = tdir / "models" / key
        assert (d / "model.pt").is_file() and (d / "curve.csv").is_file() and (d / "curve.png").is_file()
        fit = json.loads((d / "fit.json").read_text())
        assert fit["key"] == key and np.isfinite(fit["best_val_loss"])
    m = train.load_model(reg, sc, tdir, "cnn_imu")
    assert m.base is not None
    c = train.load_model(reg, sc, tdir, "cnn")
    assert c.base is not None and c.base.name == "action_only" and not c.base.uses_imu
    edir = tmp_path / "evaluate"
    evaluate.run(_ctx(sc, reg, edir, {"collect": collect_dir, "train": tdir}))
    pred = json.loads((edir / "prediction.json").read_text())
    for terrain in ("rug", "grass", "heldout_texture", "all"):
        for key in sc.models:
            for kind in ("rmse", "r2"):
                for o in MOTION_NAMES:
                    assert np.isfinite(pred[f"prediction.{terrain}.{key}.{kind}.{o}"])
    assert all(len(k.split(".")) == 5 for k in pred)
    assert (edir / "fig2.png").stat().st_size > 1000
    assert "| cnn_imu |" in (edir / "table.md").read_text()
    # metric values are those of the loaded models on the test rows of each terrain
    from egoframe.dataset import Dataset
    from egoframe.stages.evaluate import metrics

    ds = Dataset(collect_dir / "dataset")
    with np.load(collect_dir / "split.npz") as z:
        test = z["test"]
    rows = test[np.asarray(ds.texture_id)[test] == ds.textures.index("grass")]
    a = train.load_model(reg, sc, tdir, "action_only")
    mm = metrics(a.predict_rows(ds, rows), ds.motion[rows])
    # cnn's embedded base is the action_only model the stage trained and saved
    np.testing.assert_array_equal(c.base.predict_rows(ds, rows), a.predict_rows(ds, rows))
    assert pred["prediction.grass.action_only.rmse.dy"] == pytest.approx(mm["rmse"]["dy"], rel=1e-6)


def test_missing_base_is_a_config_error():
    from egoframe.stages import train

    reg = _registry()
    sc = _scenario(reg, {"cnn_imu": ("cnn_imu", {**TINY_CNN, "base": "nope"})})
    with pytest.raises(ConfigError, match="nope"):
        train.training_order(sc.models)
