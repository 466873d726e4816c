"""What a stage is given that would make its figures meaningless stops it with an error naming
the culprit, instead of running to the end: a task's NaN reward in the gait objective, a
self-model's offline predictions (evaluate) and online predictions (the MPC's score) of the
wrong shape or not finite, blank camera frames for a model that learns from them, a split
with an empty part."""

from __future__ import annotations

import numpy as np
import pytest

from egoframe.control import make_score_fn
from egoframe.errors import PluginError
from egoframe.interfaces import TaskState
from egoframe.stages import gait
from egoframe.stages.evaluate import checked_predictions
from egoframe.world import WorldSpec
from tests import stage_helpers as h


class NanReward:
    """Forward's reward, but NaN for a step that moves backward."""

    name = "nan_reward"

    def reward(self, motion, state):
        m = np.asarray(motion, np.float64)
        return np.where(m[:, 1] < 0, np.nan, m[:, 1])


def test_a_nan_reward_for_a_finite_motion_names_the_task():
    reg = h.registry()
    sc = h.scenario(tasks=("forward",))
    ws = WorldSpec.from_scenario(sc, reg, textures=False)
    g = reg.build("gait", sc.gait.plugin, sc.gait.config)
    params = np.asarray(g.params, np.float64)
    with pytest.raises(PluginError, match=r"task NanReward: reward nan for the finite step motion"):
        for seed in range(4):  # one of the fake world's noisy episodes steps backward
            gait.gait_episode(ws, g, params, seed, 12, NanReward(), sigma=0.5)


def test_a_non_finite_objective_is_an_error_not_a_ranking():
    assert gait.finite_objectives([1.0, 2], "forward") == [1.0, 2.0]
    with pytest.raises(PluginError, match=r"task 'forward': candidate 1 scored nan \(2 of 3"):
        gait.finite_objectives([1.0, float("nan"), float("inf")], "forward")


def test_predictions_of_the_wrong_shape_or_not_finite_name_the_model():
    good = np.zeros((4, 6))
    assert checked_predictions(good.tolist(), "m", "ridge", 4).dtype == np.float64
    with pytest.raises(PluginError, match=r"self-model 'm' \(plugin 'ridge'\): predict_rows gave shape \(4, 3\)"):
        checked_predictions(np.zeros((4, 3)), "m", "ridge", 4)
    bad = good.copy()
    bad[2, 5] = np.nan
    with pytest.raises(PluginError, match=r"gave 1 of 4 rows with NaN"):
        checked_predictions(bad, "m", "ridge", 4)
    with pytest.raises(PluginError, match="no numeric array"):
        checked_predictions([["a"] * 6] * 4, "m", "ridge", 4)


class Forward:
    def reward(self, motion, state):
        return np.asarray(motion, np.float64)[:, 1]


class NanModel:
    name = "nan_model"

    def predict(self, candidates):
        m = np.zeros((len(candidates), 6))
        m[0, 1] = np.nan
        return m


def test_the_planner_does_not_plan_blind_on_nan_predictions():
    score = make_score_fn(NanModel(), Forward(), TaskState())
    with pytest.raises(PluginError, match=r"self-model 'nan_model': predict gave NaN or infinite motion for 1 of 6"):
        score(np.zeros((3, 2, 12)))


class _Frames:
    def __init__(self, frames):
        self.frames = frames

    def context_frames(self, rows):
        return self.frames[np.asarray(rows)]


def test_blank_frames_are_told_apart_from_a_picture():
    from egoframe.stages.train import frames_seen

    blank = np.zeros((500, 5, 8, 8), np.uint8)
    assert not frames_seen(_Frames(blank), np.arange(500))
    seen = blank.copy()
    seen[::7, 0, 3, 3] = 200  # a picture shows somewhere in every few transitions
    assert frames_seen(_Frames(seen), np.arange(500))
    assert frames_seen(_Frames(blank), np.arange(0))  # no rows: nothing to tell


def test_a_split_with_an_empty_part_says_how_many_episodes_to_collect():
    from egoframe.dataset import Split
    from egoframe.errors import ConfigError
    from egoframe.stages.train import check_split

    rows = np.arange(5)
    check_split(Split(train=rows, val=rows, test=rows))
    with pytest.raises(ConfigError, match=r"stages.collect.episodes: .* leave the val and test part of the split empty; .* at least 3"):
        check_split(Split(train=rows, val=rows[:0], test=rows[:0]))


def test_a_subclass_without_its_own_config_cls_is_told_at_load(tmp_path):
    import attrs

    from egoframe.config import field
    from egoframe.errors import ArtifactError
    from egoframe.testing.selfmodel import make_synthetic_dataset
    from egoframe_baselines.ridge import RidgeConfig, RidgeModel

    @attrs.frozen
    class ModeConfig(RidgeConfig):
        mode: str = field("a", "a setting of the subclass")

    class ModeRidge(RidgeModel):  # forgets config_cls = ModeConfig
        pass

    ds = make_synthetic_dataset(tmp_path / "ds", episodes=6, steps=10, size=16)
    rows = np.arange(len(ds.motion))
    m = ModeRidge(ModeConfig())
    m.fit(ds, rows[:40], rows[40:], seed=0)
    m.save(tmp_path / "m.npz")
    with pytest.raises(ArtifactError, match=r"ModeRidge.config_cls \(RidgeConfig\).*set its config_cls to that class"):
        ModeRidge.load(tmp_path / "m.npz")
