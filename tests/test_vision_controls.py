"""The controls that isolate vision: frames shuffled across episodes, blank frames, no
training-time augmentation, and the proprioceptive baseline; and the scenario rules for them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from egoframe.dataset import split_by_episode
from egoframe.errors import ConfigError
from egoframe.testing.selfmodel import check_self_model, make_synthetic_dataset

torch = pytest.importorskip("torch")

from egoframe.learn.torch_model import joint_features, shuffled_partners  # noqa: E402
from egoframe_baselines.config import ProprioConfig  # noqa: E402
from egoframe_baselines.model import ProprioModel  # noqa: E402
from egoframe_cnn.config import CnnConfig  # noqa: E402
from egoframe_cnn.model import CnnModel  # noqa: E402

TINY = {"input_size": 32, "channels": (4, 8, 8, 16), "pair_dim": 32, "emb_dim": 32, "base": None, "max_epochs": 1}


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    return make_synthetic_dataset(tmp_path_factory.mktemp("synth") / "data", episodes=12, steps=16)


@pytest.fixture(scope="module")
def split(ds):
    return split_by_episode(ds, val_fraction=0.2, test_fraction=0.2, seed=0)


def test_shuffled_partners_come_from_another_episode_at_the_same_step_and_are_fixed(ds):
    p = shuffled_partners(ds)
    ep, step = np.asarray(ds.episode), np.asarray(ds.step)
    assert len(p) == len(ep)
    assert np.all(ep[p] != ep)
    assert np.all(step[p] <= step)
    assert np.mean(step[p] == step) > 0.9
    np.testing.assert_array_equal(p, shuffled_partners(ds))


def test_shuffled_frames_are_what_the_model_reads(ds):
    m = CnnModel(CnnConfig(frames="shuffled", **TINY))
    m.frame_shape = tuple(ds.frames.shape[1:])
    rows = np.arange(10)
    np.testing.assert_array_equal(m._read_frames(ds, rows), ds.context_frames(shuffled_partners(ds)[rows]))


def test_blank_frames_make_predictions_independent_of_the_frames(ds, split, tmp_path):
    m = CnnModel(CnnConfig(frames="blank", **TINY))
    m.fit(ds, split.train, split.val, seed=0)
    m.frame_shape = tuple(ds.frames.shape[1:])
    assert not m._read_frames(ds, np.arange(5)).any()
    rows = np.asarray(split.test)[:20]
    offline = m.predict_rows(ds, rows)
    # online: whatever the camera shows, the blank-frames model sees zeros
    from egoframe.records import Observation

    first = int(np.flatnonzero(np.asarray(ds.episode) == np.asarray(ds.episode)[rows[0]])[0])
    obs = int(ds.row_obs[first])
    m.start_episode()
    kw = dict(imu=ds.imu[obs], joint_positions=ds.joints[obs], base_pose=np.zeros(7), motion=np.zeros(6))
    m.observe(Observation(frames=ds.frames[obs], **kw), np.zeros(12))
    a = m.predict(ds.action[first : first + 1])
    m.start_episode()
    m.observe(Observation(frames=255 - np.asarray(ds.frames[obs]), **kw), np.zeros(12))
    np.testing.assert_allclose(a, m.predict(ds.action[first : first + 1]), atol=1e-6)
    assert np.all(np.isfinite(offline))


def test_shuffled_frames_model_refuses_to_observe_a_live_episode(ds, split):
    m = CnnModel(CnnConfig(frames="shuffled", **TINY))
    m.fit(ds, split.train, split.val, seed=0)
    assert np.all(np.isfinite(m.predict_rows(ds, split.test)))
    from egoframe.records import Observation

    o = int(ds.row_obs[0])
    with pytest.raises(RuntimeError, match="offline control"):
        m.observe(Observation(frames=ds.frames[o], imu=ds.imu[o], joint_positions=ds.joints[o], base_pose=np.zeros(7), motion=np.zeros(6)), np.zeros(12))


def test_augment_false_ignores_the_training_augmentation():
    class Flip:
        moment, probability, training_augmentation = "frame", 1.0, True

    on = CnnModel(CnnConfig(**TINY))
    on.set_training_augmentation([Flip()])
    off = CnnModel(CnnConfig(augment=False, **TINY))
    off.set_training_augmentation([Flip()])
    assert len(on.augmentation) == 1 and off.augmentation == []


def test_joint_features_are_readings_and_their_change_within_an_episode():
    q = np.array([[0.0, 1.0], [0.5, 1.5], [1.0, 1.0], [2.0, 2.0]], np.float32)
    f = joint_features(q, np.array([0, 0, 0, 1]))
    np.testing.assert_allclose(f[:, :2], q)
    np.testing.assert_allclose(f[:, 2:], [[0, 0], [0.5, 0.5], [0.5, -0.5], [0, 0]])


def test_proprio_contract(tmp_path):
    ds = make_synthetic_dataset(tmp_path / "data", episodes=16, steps=20)
    check_self_model(lambda: ProprioModel(ProprioConfig(max_epochs=20)), lambda: ds)


def test_scenarios_refuse_a_shuffled_frames_controller_and_leave_it_out_by_default(tmp_path):
    from egoframe.scenario import load_scenario
    from egoframe.stages.control import controller_names

    base = tmp_path / "s.yaml"
    smoke = (Path(__file__).parent.parent / "scenarios" / "smoke.yaml").resolve()
    base.write_text(f"extends: {smoke}\nname: s\nmodels:\n  shuf: {{plugin: cnn, frames: shuffled}}\n")
    scn = load_scenario(base)

    class Ctx:
        scenario = scn

    names = controller_names(Ctx())
    assert "mpc+shuf" not in names and "mpc+cnn" in names
    bad = tmp_path / "bad.yaml"
    bad.write_text(base.read_text() + "stages:\n  control: {controllers: [open_loop, mpc+shuf]}\n")
    with pytest.raises(ConfigError, match="shuffled frames"):
        load_scenario(bad)
    typo = tmp_path / "typo.yaml"
    typo.write_text(f"extends: {smoke}\nname: s\nmodels:\n  shuf: {{plugin: cnn, frames: shufled}}\n")
    with pytest.raises(ConfigError, match="did you mean 'shuffled'"):
        load_scenario(typo)
