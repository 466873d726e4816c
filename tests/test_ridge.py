"""The closed-form ``ridge`` self-model: the SelfModel contract, its alpha selection and loss
definition, determinism, its linear floor above the train mean, and that it reads no
privileged array."""

from __future__ import annotations

import json
import subprocess
import sys
import zipfile

import numpy as np
import pytest

from egoframe.dataset import split_by_episode
from egoframe.errors import ArtifactError
from egoframe.learn.span import span_targets
from egoframe.testing import check_plugin_config
from egoframe.testing.selfmodel import check_self_model, make_synthetic_dataset
from egoframe_baselines.ridge import RidgeConfig, RidgeModel


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    return make_synthetic_dataset(tmp_path_factory.mktemp("synth") / "data", episodes=16, steps=20)


@pytest.fixture(scope="module")
def split(ds):
    return split_by_episode(ds, val_fraction=0.2, test_fraction=0.2, seed=0)


@pytest.fixture(scope="module")
def fitted(ds, split):
    m = RidgeModel(RidgeConfig())
    return m, m.fit(ds, split.train, split.val, seed=0)


class Guard:
    """A dataset that refuses to hand out some arrays (and can replace others)."""

    def __init__(self, ds, forbidden=(), replace=None):
        self._ds, self._forbidden, self._replace = ds, set(forbidden), dict(replace or {})

    def __getattr__(self, name):
        if name in self._forbidden:
            raise AssertionError(f"the model read the privileged array '{name}'")
        if name in self._replace:
            return self._replace[name]
        return getattr(self._ds, name)

    def __len__(self):
        return len(self._ds)


def validation_loss(model, ds, rows):
    """The torch models' validation loss: normalised next-step MSE + span MSE on full spans."""
    loss = np.mean((model.y_norm.apply(model.predict_rows(ds, rows)) - model.y_norm.apply(ds.motion[rows])) ** 2)
    if model.span > 1:
        target, valid = span_targets(ds, rows, model.span)
        loss += np.mean(((model.s_norm.apply(model.predict_span_rows(ds, rows)) - model.s_norm.apply(target)) ** 2)[valid])
    return float(loss)


@pytest.mark.parametrize(
    "config", [RidgeConfig(), RidgeConfig(span=1, inputs=("actions",)), RidgeConfig(inputs=("imu", "joints"))], ids=["default", "actions_span1", "no_actions"]
)
def test_contract(ds, config):
    check_self_model(lambda: RidgeModel(config), lambda: ds)


def test_config_contract(capsys):
    from egoframe.cli import main

    assert main(["describe", "self_model", "ridge"]) == 0
    assert "alphas" in capsys.readouterr().out
    check_plugin_config("self_model", "ridge", bad={"inputs": ["actions", "vision"], "alphas": [0.0], "span": 0, "clip_sigma": -1})
    for bad in ({"inputs": []}, {"inputs": ["imu", "imu"]}, {"alphas": []}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            RidgeConfig(**bad)
    # the EKF settings are imu_ekf's (one owner): same defaults
    from egoframe_baselines.config import ImuEkfConfig

    for name in ("ekf_q_att", "ekf_q_v", "ekf_r_acc", "ekf_r_zv", "ekf_block"):
        assert getattr(RidgeConfig(), name) == getattr(ImuEkfConfig(), name)


def test_alpha_selection_and_report(ds, split, fitted):
    m, rep = fitted
    cfg = m.config
    assert rep.info["alpha"] == m.alpha and m.alpha in cfg.alphas
    assert rep.epochs == 1 and rep.samples_seen == len(split.train)
    assert len(rep.curve) == 1 + len(cfg.alphas)  # candidate 0 (the train mean), then one row per alpha
    val = [row[3] for row in rep.curve[1:]]
    assert rep.best_val_loss == pytest.approx(min(val)) == pytest.approx(val[cfg.alphas.index(m.alpha)])
    # the reported loss is the torch models' definition, measured from the predictions
    assert rep.best_val_loss == pytest.approx(validation_loss(m, ds, split.val), rel=1e-6)
    # the closed-form train loss of the kept alpha matches the predictions on the train rows
    assert rep.curve[1 + cfg.alphas.index(m.alpha)][2] == pytest.approx(validation_loss(m, ds, split.train), rel=1e-6)
    json.dumps(rep.info)  # the train stage writes it to fit.json


def test_beats_the_train_mean(ds, split):
    for inputs in (("actions",), ("actions", "imu", "joints")):
        m = RidgeModel(RidgeConfig(inputs=inputs, span=1))
        m.fit(ds, split.train, split.val, seed=0)
        y = m.y_norm.apply(ds.motion[split.val])  # the train mean is 0 in normalised units
        ridge = np.mean((m.y_norm.apply(m.predict_rows(ds, split.val)) - y) ** 2)
        assert ridge < 0.5 * np.mean(y**2), (inputs, ridge, np.mean(y**2))


def test_deterministic_and_seed_free(ds, split, fitted):
    ref = fitted[0].predict_span_rows(ds, split.test)
    for seed in (0, 7):
        m = RidgeModel(RidgeConfig())
        m.fit(ds, split.train, split.val, seed=seed)
        np.testing.assert_array_equal(m.predict_span_rows(ds, split.test), ref)


def test_reads_no_privileged_array(ds, split, fitted):
    m, _ = fitted
    rows = split.test
    # prediction: neither the labels nor the pose
    guarded = Guard(ds, forbidden=("motion", "prev_motion", "pose"))
    np.testing.assert_array_equal(m.predict_rows(guarded, rows), m.predict_rows(ds, rows))
    np.testing.assert_array_equal(m.predict_span_rows(guarded, rows), m.predict_span_rows(ds, rows))
    # fitting: the motion labels only (never the pose or the context's motion)
    m2 = RidgeModel(RidgeConfig())
    m2.fit(Guard(ds, forbidden=("prev_motion", "pose")), split.train, split.val, seed=0)
    np.testing.assert_array_equal(m2.predict_rows(ds, rows), m.predict_rows(ds, rows))


def test_non_finite_labels_refused(ds, split):
    motion = np.array(ds.motion)
    motion[split.train[3]] = np.nan
    with pytest.raises(ValueError, match="ridge: non-finite"):
        RidgeModel(RidgeConfig()).fit(Guard(ds, replace={"motion": motion}), split.train, split.val, seed=0)


def test_checkpoint_errors(tmp_path, ds, split, fitted):
    m, _ = fitted
    ck = tmp_path / "ridge.pt"
    m.save(ck)
    assert ck.is_file() and not list(tmp_path.glob("*.npz"))  # written at the given name

    class OtherRidge(RidgeModel):
        pass

    with pytest.raises(ArtifactError, match="RidgeModel"):
        OtherRidge.load(ck)
    with pytest.raises(ArtifactError, match="not found"):
        RidgeModel.load(tmp_path / "missing.pt")
    # a foreign zip (e.g. a torch checkpoint) and weights of the wrong shape
    with zipfile.ZipFile(tmp_path / "foreign.pt", "w") as z:
        z.writestr("archive/data.pkl", b"\x80\x04N.")
    with pytest.raises(ArtifactError):
        RidgeModel.load(tmp_path / "foreign.pt")
    with np.load(ck) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["w"] = arrays["w"][:-1]
    with open(tmp_path / "bad_shape.pt", "wb") as f:
        np.savez(f, **arrays)
    with pytest.raises(ArtifactError, match="'w'"):
        RidgeModel.load(tmp_path / "bad_shape.pt")


def test_imports_no_torch():
    code = "import sys, egoframe_baselines.ridge, egoframe_baselines.plugin; assert 'torch' not in sys.modules, 'torch imported'"
    subprocess.run([sys.executable, "-c", code], check=True)
