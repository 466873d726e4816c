"""Every built-in self-model passes the SelfModel contract suite on a tiny synthetic dataset."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from egoframe.dataset import split_by_episode
from egoframe.errors import ArtifactError
from egoframe.testing.selfmodel import check_self_model, make_synthetic_dataset

torch = pytest.importorskip("torch")

from egoframe_baselines.config import ActionOnlyConfig, ImuEkfConfig  # noqa: E402
from egoframe_baselines.model import ActionOnlyModel, ImuEkfModel  # noqa: E402
from egoframe_cnn.config import CnnConfig, CnnImuConfig  # noqa: E402
from egoframe_cnn.model import CnnImuModel, CnnModel  # noqa: E402

TINY_CNN = {"input_size": 32, "channels": (4, 8, 8, 16), "pair_dim": 32, "emb_dim": 32, "max_seconds": None}
STANDALONE = {**TINY_CNN, "base": None}  # cnn without its default action_only base


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    return make_synthetic_dataset(tmp_path_factory.mktemp("synth") / "data", episodes=16, steps=20)


@pytest.fixture(scope="module")
def split(ds):
    return split_by_episode(ds, val_fraction=0.2, test_fraction=0.2, seed=0)


@pytest.fixture(scope="module")
def base(ds, split):
    m = ImuEkfModel(ImuEkfConfig(max_seconds=None, max_epochs=20))
    m.fit(ds, split.train, split.val, seed=0)
    return m


def check_residual(make, base, ds, split):
    """A residual model on ``base`` passes the contract (3 epochs) and, fitted for one epoch,
    starts at the base (checkpoint candidate 0) and never ends worse on validation."""

    def factory():
        m = make(3)
        m.set_base(base)
        return m

    assert "set_base" in check_self_model(factory, lambda: ds)["abilities"]  # base frozen, carried by the checkpoint
    m = make(1)
    m.set_base(base)
    rep = m.fit(ds, split.train, split.val, seed=1)
    base_val = validation_loss(base, ds, split.val)
    assert rep.curve[0][3] == pytest.approx(base_val, rel=1e-4)  # checkpoint candidate 0 is the base itself
    assert rep.best_val_loss <= base_val + 1e-9
    return m


def validation_loss(model, ds, rows):
    """The training protocol's validation loss of a trained model: next-step MSE plus the
    weighted span MSE (normalised, over the rows with a full span)."""
    from egoframe.learn.span import span_targets

    loss = np.mean((model.y_norm.apply(model.predict_rows(ds, rows)) - model.y_norm.apply(ds.motion[rows])) ** 2)
    if model.span > 1:
        target, valid = span_targets(ds, rows, model.span)
        err = (model.s_norm.apply(model.predict_span_rows(ds, rows)) - model.s_norm.apply(target)) ** 2
        loss += model.config.span_weight * np.mean(err[valid])
    return loss


def test_action_only_contract(ds):
    out = check_self_model(lambda: ActionOnlyModel(ActionOnlyConfig(max_seconds=None, max_epochs=20)), lambda: ds)
    assert out["abilities"] == ("fine_tune", "span", "plan_precision")  # the kit fine-tuned it and checked its span


def test_imu_ekf_contract(ds):
    check_self_model(lambda: ImuEkfModel(ImuEkfConfig(max_seconds=None, max_epochs=20)), lambda: ds)


def test_friction_oracle_contract(tmp_path):
    """The offline-only friction oracle passes the kit on data over materials: its offline
    checks, fine-tuning, and observe() refusing a live episode."""
    from egoframe_baselines.model import FrictionOracleModel

    ground = make_synthetic_dataset(tmp_path / "ground", episodes=12, steps=16, size=16, ground=True)
    out = check_self_model(lambda: FrictionOracleModel(ActionOnlyConfig(max_epochs=20)), lambda: ground)
    assert out["abilities"] == ("fine_tune", "span", "offline_only")


@pytest.fixture(scope="module")
def action_base(ds, split):
    m = ActionOnlyModel(ActionOnlyConfig(max_seconds=None, max_epochs=20))
    m.fit(ds, split.train, split.val, seed=0)
    m.name = "action_only"
    return m


def test_cnn_standalone_contract(ds):
    out = check_self_model(lambda: CnnModel(CnnConfig(max_epochs=5, lr=3e-3, **STANDALONE)), lambda: ds)
    assert out["abilities"] == ("fine_tune", "span", "training_augmentation", "plan_precision")


def test_cnn_contract_pooled_input(ds):
    # 32² frames pooled to 16² in numpy before the encoder (the path of 128² data → 64² preset)
    check_self_model(lambda: CnnModel(CnnConfig(max_epochs=5, lr=3e-3, **{**STANDALONE, "input_size": 16})), lambda: ds)


def test_cnn_contract_with_frame_memory(ds):
    """Memory frames (the newest frame 2 and 5 steps back) are the same offline and online: the
    kit's online-equals-offline checks pass."""
    out = check_self_model(lambda: CnnModel(CnnConfig(max_epochs=3, lr=3e-3, memory=(2, 5), **STANDALONE)), lambda: ds)
    assert "memory" in out["abilities"]  # and check_memory ran: the memory frames matter, no older ones


def test_memory_frames_are_the_past_newest_frames(ds):
    m = CnnModel(CnnConfig(memory=(1, 3), **STANDALONE))
    rows = np.arange(len(ds))
    mem = m._memory_frames(ds, rows)
    obs = np.asarray(ds.row_obs)
    step = np.asarray(ds.step)
    for r in (0, 1, 4, 10):
        for j, k in enumerate((1, 3)):
            want = obs[r] - min(k, step[r])  # step s's context is the s-th observation after the reset
            assert np.array_equal(mem[r, j], ds.frames[want, -1]), (r, k)


def test_cnn_default_is_residual_on_action_only_and_never_worse(ds, split, action_base, tmp_path):
    assert CnnConfig().base == "action_only"

    m = check_residual(lambda epochs: CnnModel(CnnConfig(max_epochs=epochs, **TINY_CNN)), action_base, ds, split)
    assert m.residual
    # the checkpoint is self-contained: the base travels inside it
    m.save(tmp_path / "cnn.pt")
    back = CnnModel.load(tmp_path / "cnn.pt")
    assert type(back.base) is ActionOnlyModel
    np.testing.assert_allclose(back.predict_rows(ds, split.test), m.predict_rows(ds, split.test), rtol=1e-6, atol=1e-9)


def test_cnn_refuses_an_imu_base_and_standalone_takes_none(ds, split, base, action_base):
    from egoframe.errors import ConfigError

    with pytest.raises(ConfigError, match="reads the IMU"):
        CnnModel(CnnConfig(**TINY_CNN)).set_base(base)
    with pytest.raises(ConfigError, match="standalone"):
        CnnModel(CnnConfig(**STANDALONE)).set_base(action_base)
    with pytest.raises(RuntimeError, match="no base model"):
        CnnModel(CnnConfig(max_epochs=1, **TINY_CNN)).fit(ds, split.train, split.val, seed=0)  # residual, but no base given
    cnn_imu = CnnImuModel(CnnImuConfig(**TINY_CNN))
    cnn_imu.set_base(base)  # vision + IMU is cnn_imu's job
    assert cnn_imu.base is base


def test_cnn_checkpoint_without_base_option_loads_standalone(tmp_path, ds, split):
    m = CnnModel(CnnConfig(max_epochs=1, **STANDALONE))
    m.fit(ds, split.train, split.val, seed=0)
    m.save(tmp_path / "m.pt")
    blob = torch.load(tmp_path / "m.pt", weights_only=True)
    import json

    meta = json.loads(blob["meta"])
    del meta["config"]["base"]  # as written before cnn had a base option
    blob["meta"] = json.dumps(meta)
    torch.save(blob, tmp_path / "old.pt")
    old = CnnModel.load(tmp_path / "old.pt")
    assert old.config.base is None and not old.residual
    np.testing.assert_array_equal(old.predict_rows(ds, split.test), m.predict_rows(ds, split.test))


def test_cnn_imu_contract_and_never_worse_than_base(ds, split, base):
    check_residual(lambda epochs: CnnImuModel(CnnImuConfig(max_epochs=epochs, **TINY_CNN)), base, ds, split)


def test_deterministic_under_seed(ds, split):
    preds = []
    for _ in range(2):
        m = CnnModel(CnnConfig(max_epochs=1, **STANDALONE))
        m.fit(ds, split.train, split.val, seed=3)
        preds.append(m.predict_rows(ds, split.test))
    np.testing.assert_array_equal(preds[0], preds[1])
    m = CnnModel(CnnConfig(max_epochs=1, **STANDALONE))
    m.fit(ds, split.train, split.val, seed=4)
    assert not np.array_equal(m.predict_rows(ds, split.test), preds[0])


def test_incompatible_checkpoint_version(tmp_path, ds, split):
    m = ActionOnlyModel(ActionOnlyConfig(max_seconds=None, max_epochs=1))
    m.fit(ds, split.train, split.val, seed=0)
    m.save(tmp_path / "m.pt")
    blob = torch.load(tmp_path / "m.pt", weights_only=True)
    blob["format_version"] = 99
    torch.save(blob, tmp_path / "v99.pt")
    with pytest.raises(ArtifactError, match="version 99"):
        ActionOnlyModel.load(tmp_path / "v99.pt")
    with pytest.raises(ArtifactError, match="ActionOnlyModel"):
        ImuEkfModel.load(tmp_path / "m.pt")
    with pytest.raises(ArtifactError, match="not found"):
        ActionOnlyModel.load(tmp_path / "missing.pt")


def test_training_augmentation_applied_per_frame(ds, split):
    class Invert:
        name, moment, probability, training_augmentation = "invert", "frame", 1.0, True
        calls = 0

        def sample(self, rng):
            return {"k": float(rng.random())}

        def apply_frame(self, frame, values):
            Invert.calls += 1
            assert frame.ndim == 2 and frame.dtype == np.uint8
            return 255 - frame

    m = CnnModel(CnnConfig(max_epochs=1, **STANDALONE))
    m.set_training_augmentation([Invert()])
    m.fit(ds, split.train, split.val, seed=0)
    # every training sample's 5 frames, once per epoch (plus the prefetched next batch)
    assert Invert.calls >= 5 * len(split.train)


def test_plugins_register_without_torch():
    code = (
        "import sys, egoframe_cnn.plugin, egoframe_baselines.plugin, egoframe_cnn.config, egoframe_baselines.config;"
        "assert 'torch' not in sys.modules, 'torch imported at registration'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_ekf_online_matches_batched(ds):
    from egoframe.learn.imu_features import EkfParams, OnlineImuFeatures, dataset_obs_features

    p = EkfParams()
    feats = dataset_obs_features(ds, p)
    ep = int(np.asarray(ds.obs_episode)[0])
    idx = np.flatnonzero(np.asarray(ds.obs_episode) == ep)
    on = OnlineImuFeatures(p)
    online = np.stack([on.observe(ds.imu[i]) for i in idx])
    np.testing.assert_allclose(online, feats[idx], atol=1e-8)
