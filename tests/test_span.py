"""Span targets (egoframe/learn/span.py) and MPC's span objective (egoframe/control.py)."""

from __future__ import annotations

import types

import numpy as np
import pytest

from egoframe.control import MPCController, make_score_fn
from egoframe.interfaces import TaskState
from egoframe.learn.span import compose_planar, span_targets
from egoframe.records import motion_target


def _yaw_quat(yaw: float) -> np.ndarray:  # (w, x, y, z) about z
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def test_planar_composition_equals_the_motion_between_the_end_poses():
    rng = np.random.default_rng(0)
    yaw = np.cumsum(rng.normal(0, 0.2, 6))
    xy = np.cumsum(rng.normal(0, 0.05, (6, 2)), axis=0)
    z = 0.2 + rng.normal(0, 0.003, 6)
    poses = np.array([[*xy[i], z[i], *_yaw_quat(yaw[i])] for i in range(6)])
    steps = np.array([motion_target(poses[i], poses[i + 1]) for i in range(5)])
    for k in (1, 2, 5):
        np.testing.assert_allclose(compose_planar(steps[:k]), motion_target(poses[0], poses[k]), atol=1e-9)


def _rows(episodes: list[int]):
    """A fake dataset: rows of consecutive steps, one list entry per episode length."""
    ep = np.concatenate([np.full(n, i) for i, n in enumerate(episodes)])
    step = np.concatenate([np.arange(n) for n in episodes])
    motion = np.zeros((len(ep), 6), np.float32)
    motion[:, 1] = 1.0  # 1 m forward every step, no turning
    motion[:, 2] = np.arange(len(ep))  # tags the row
    return types.SimpleNamespace(episode=ep, step=step, motion=motion)


def test_span_targets_compose_consecutive_rows_and_mask_episode_ends():
    ds = _rows([4, 3])
    target, valid = span_targets(ds, np.arange(7), 3)
    np.testing.assert_array_equal(valid, [True, True, False, False, True, False, False])
    np.testing.assert_allclose(target[:, 1], [3, 3, 2, 1, 3, 2, 1])  # partial spans never cross episodes
    np.testing.assert_allclose(target[0, 2], 0 + 1 + 2)
    np.testing.assert_allclose(target[4, 2], 4 + 5 + 6)
    one, ok = span_targets(ds, np.arange(7), 1)
    assert ok.all()
    np.testing.assert_allclose(one, ds.motion)


class _SpanModel:
    """Next step: dy = a[0]; span: dy = −a[0] (the delayed effect reverses the first)."""

    name = "fake"
    span = 3

    def predict(self, cands):
        out = np.zeros((len(cands), 6))
        out[:, 1] = cands[:, 0]
        return out

    def predict_span(self, cands):
        out = np.zeros((len(cands), 6))
        out[:, 1] = -cands[:, 0]
        return out


class _Forward:
    name = "forward"

    def reward(self, motion, state):
        return motion[:, 1]


def test_score_on_picks_the_prediction():
    seqs = np.array([[[0.5] + [0.0] * 11], [[-0.5] + [0.0] * 11]])
    step = make_score_fn(_SpanModel(), _Forward(), TaskState(), score_on="step")(seqs)
    span = make_score_fn(_SpanModel(), _Forward(), TaskState(), score_on="span")(seqs)
    np.testing.assert_allclose(step, [0.5, -0.5])
    np.testing.assert_allclose(span, [-0.5, 0.5])
    with pytest.raises(ValueError, match="score_on"):
        make_score_fn(_SpanModel(), _Forward(), TaskState(), score_on="far")
    with pytest.raises(ValueError, match="score_on"):
        MPCController(_SpanModel(), None, _Forward(), score_on="far")


def test_visual_models_learn_the_span_half_too(tmp_path):
    """The auxiliary previous-motion loss of a visual model must not replace the span loss."""
    torch = pytest.importorskip("torch")
    from egoframe.dataset import split_by_episode
    from egoframe.testing.selfmodel import make_synthetic_dataset
    from egoframe_cnn.config import CnnConfig
    from egoframe_cnn.model import CnnModel

    ds = make_synthetic_dataset(tmp_path / "data", episodes=8, steps=12)
    split = split_by_episode(ds, val_fraction=0.25, test_fraction=0.0, seed=0)
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        m = CnnModel(CnnConfig(input_size=32, channels=(4, 8, 8, 16), pair_dim=32, emb_dim=32, max_seconds=None, max_epochs=1, base=None))
        start = m._build_net
        m._build_net = lambda: _zero_span_rows(start())
        m.fit(ds, split.train, split.val, seed=0)
    finally:
        torch.set_num_threads(n)
    assert m.config.aux_weight > 0 and m.span == 3
    assert float(m.net.head[-1].weight[6:].abs().max()) > 0, "the span outputs never trained"


def _zero_span_rows(net):
    import torch

    with torch.no_grad():
        net.head[-1].weight[6:] = 0.0
        net.head[-1].bias[6:] = 0.0
    return net
