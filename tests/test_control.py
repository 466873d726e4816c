"""The control loop and the control stage, with a fake world and fake models.

Checks: no controller can read privileged fields; the heading used by the rewards is the
model's own integrated prediction; every controller meets the same seeds, start states and
randomizations; MPC with a good model beats the open-loop gait; the stage writes its artifacts.
"""

from __future__ import annotations

import json
import logging

import numpy as np
import pytest

from egoframe.control import (
    MPCController,
    OpenLoopController,
    PrivilegedAccessError,
    SensedObservation,
    make_score_fn,
    net_motion,
    parse_controller,
    run_control_episode,
)
from egoframe.errors import ConfigError
from egoframe.interfaces import TaskState
from egoframe.randomization import RandomizationSchedule
from egoframe.records import Observation
from egoframe.registry import Registry
from egoframe.scenario_schema import ComponentSpec, Scenario
from egoframe.stages.configs import ControlStageConfig, StagesConfig

from .control_fakes import CheatingModel, FakeFriction, FakeGait, FakeModel, FakeModelConfig, FakePlugin, FakeSim, true_motion, yaw_quat


@pytest.fixture(scope="module")
def registry():
    import egoframe_mpc.plugin
    import egoframe_tasks.plugin

    reg = Registry()
    reg.register_module(egoframe_mpc.plugin, "mpc", "egoframe")
    reg.register_module(egoframe_tasks.plugin, "tasks", "egoframe")
    reg.register_module(FakePlugin, "fakes", "tests")
    return reg


def mpc(registry, model, task="forward", planner=None, name="mpc+fake"):
    return MPCController(model, registry.build("planner", "mpc", planner or {}), registry.build("task", task), name=name)


def episode(registry, controller, task="forward", seed=5, steps=20, sim=None, schedule=None):
    sim = sim or FakeSim()
    return run_control_episode(sim, schedule, controller, FakeGait(), seed=seed, steps=steps, task=registry.build("task", task))


# ----------------------------------------------------------------- privileged data
def test_sensed_observation_hides_privileged_fields():
    obs = Observation(np.zeros((5, 8, 8)), np.zeros((6, 6)), np.zeros(12), np.arange(7.0), np.ones(6), info={"pose": 1})
    s = SensedObservation(obs)
    assert s.frames.shape == (5, 8, 8) and s.imu.shape == (6, 6) and s.joint_positions.shape == (12,)
    assert s.info == {} and not s.done
    with pytest.raises(PrivilegedAccessError):
        _ = s.base_pose
    with pytest.raises(PrivilegedAccessError):
        _ = s.motion
    with pytest.raises(AttributeError):
        s.frames = None


@pytest.mark.parametrize("task", ["forward", "turn_left"])
def test_a_model_that_reads_the_true_pose_is_stopped(registry, task):
    with pytest.raises(PrivilegedAccessError):
        episode(registry, mpc(registry, CheatingModel(), task))


def test_models_only_ever_receive_sensed_observations(registry):
    model = FakeModel()
    res = episode(registry, mpc(registry, model), steps=6)
    assert [name for name, _ in model.seen] == ["SensedObservation"] * 7
    np.testing.assert_array_equal(model.seen[0][1], np.zeros(12))  # zeros after the reset
    np.testing.assert_array_equal(np.stack([a for _, a in model.seen[1:]]), res.actions)


def test_heading_comes_from_the_models_own_predictions(registry):
    """A model with a yaw bias: the controller's heading drifts by the bias, the truth does not."""
    model = FakeModel(FakeModelConfig(yaw_bias=0.05))
    res = episode(registry, mpc(registry, model), steps=20)
    predicted_yaw = np.sum(true_motion(res.actions)[:, 5] + 0.05)
    assert res.estimates[-1, 2] == pytest.approx(predicted_yaw)
    assert abs(res.estimates[-1, 2] - res.yaw) > 0.5  # ~ 20 × 0.05 apart: the truth was not used
    # and integrating the same predictions with TaskState.advance gives the same track
    st = TaskState()
    for a in res.actions:
        st = st.advance(model.predict(a[None])[0])
    np.testing.assert_allclose(res.estimates[-1], [st.x, st.y, st.yaw])


def test_open_loop_executes_the_gait(registry):
    res = episode(registry, OpenLoopController(), steps=8)
    np.testing.assert_array_equal(res.actions, np.stack([FakeGait().action(t) for t in range(8)]))
    assert np.all(np.isnan(res.estimates)) and np.all(np.isnan(res.plan_seconds))


# --------------------------------------------------------------------- seeds
def test_every_controller_meets_the_same_seeds_and_randomizations(registry):
    sim = FakeSim()
    schedule = RandomizationSchedule(sim, [FakeFriction()])
    FakeSim.log.clear()
    ctrls = [OpenLoopController(), mpc(registry, FakeModel()), mpc(registry, FakeModel(FakeModelConfig(scale=0.0)), name="mpc+blind")]
    firsts = []
    for c in ctrls:
        firsts.append(episode(registry, c, seed=11, steps=5, sim=sim, schedule=schedule).poses[0])
    assert len(FakeSim.log) == 3 and len({repr(e) for e in FakeSim.log}) == 1  # same seed, friction, start
    np.testing.assert_array_equal(firsts[0], firsts[1])
    # a different seed really changes them (so the check above can fail)
    episode(registry, ctrls[0], seed=12, steps=5, sim=sim, schedule=schedule)
    assert repr(FakeSim.log[-1]) != repr(FakeSim.log[0])


def test_planner_noise_depends_on_the_seed_only(registry):
    r1 = episode(registry, mpc(registry, FakeModel()), seed=3, steps=6)
    r2 = episode(registry, mpc(registry, FakeModel()), seed=3, steps=6)
    r3 = episode(registry, mpc(registry, FakeModel()), seed=4, steps=6)
    np.testing.assert_array_equal(r1.actions, r2.actions)
    assert r1.score == r2.score
    assert not np.array_equal(r1.actions, r3.actions)


# ---------------------------------------------------------------- MPC quality
@pytest.mark.parametrize("task", ["forward", "backward", "turn_left", "turn_right"])
def test_mpc_with_a_good_model_beats_the_open_loop_gait(registry, task):
    ol = [episode(registry, OpenLoopController(), task, seed=s).score for s in range(3)]
    good = [episode(registry, mpc(registry, FakeModel(), task), task, seed=s).score for s in range(3)]
    blind = [episode(registry, mpc(registry, FakeModel(FakeModelConfig(scale=0.0)), task), task, seed=s).score for s in range(3)]
    assert np.mean(good) > np.mean(ol) + 0.5
    assert np.mean(good) > np.mean(blind) + 0.5


@pytest.mark.parametrize("planner", [{"mode": "cem", "horizon": 3, "candidates": 20, "iterations": 2}, {"mode": "mppi", "horizon": 2, "candidates": 20}])
def test_multistep_mpc_runs_in_the_loop(registry, planner):
    ctrl = mpc(registry, FakeModel(), planner=planner)
    res = episode(registry, ctrl, steps=10)
    ol = episode(registry, OpenLoopController(), steps=10)
    assert res.steps == 10 and res.score > ol.score
    assert np.all(res.plan_seconds >= 0)


def test_score_fn_rolls_the_task_state_forward():
    seen = []

    class RecordingTask:
        name = "rec"

        def reward(self, motion, state):
            seen.append((motion.shape[0], state))
            return np.full(motion.shape[0], state.yaw)

    class TurnModel:
        def predict(self, candidates):
            m = np.zeros((len(candidates), 6))
            m[:, 1], m[:, 5] = 0.1, candidates[:, 0]
            return m

    seqs = np.zeros((2, 3, 12))
    seqs[:, :, 0] = [[0.5, 0.0, 0.0], [-0.25, 0.0, 0.0]]
    r = make_score_fn(TurnModel(), RecordingTask(), TaskState(yaw=0.1))(seqs)
    # step 0 from yaw 0.1; later steps from 0.1 + the candidate's predicted first-step yaw
    np.testing.assert_allclose(r, [0.1 + 0.6 + 0.6, 0.1 - 0.15 - 0.15])
    st = TaskState(yaw=0.1).advance(np.array([0, 0.1, 0, 0, 0, 0.5]))
    later = [state for n, state in seen if n == 1]  # steps 1, 2 are scored one candidate at a time
    assert (later[0].x, later[0].y, later[0].yaw) == pytest.approx((st.x, st.y, st.yaw))

    # a task that takes a state of arrays is called once per step, with every candidate's own pose
    seen.clear()
    RecordingTask.vectorised_state = True
    r_vec = make_score_fn(TurnModel(), RecordingTask(), TaskState(yaw=0.1))(seqs)
    np.testing.assert_allclose(r_vec, r)
    assert [n for n, _ in seen] == [2, 2, 2]
    assert np.asarray(seen[1][1].yaw) == pytest.approx([st.yaw, 0.1 - 0.25])


def test_multi_step_scores_predict_all_steps_in_one_batch():
    calls = []

    class CountingModel:
        def predict(self, candidates):
            calls.append(len(candidates))
            m = np.zeros((len(candidates), 6))
            m[:, 1] = candidates[:, 0]
            return m

    seqs = np.random.default_rng(0).uniform(-1, 1, (7, 4, 12))
    from egoframe_tasks.tasks import Forward

    r = make_score_fn(CountingModel(), Forward(), TaskState())(seqs)
    assert calls == [28]
    np.testing.assert_allclose(r, 2.0 * seqs[:, :, 0].sum(axis=1))


def test_tilt_cost_subtracts_the_predicted_tilt_of_every_step():
    from egoframe.control import tipping
    from egoframe_tasks.tasks import TurnLeft

    class TippingModel:  # yaw from joint 0, roll from joint 1, pitch from joint 2
        def predict(self, candidates):
            m = np.zeros((len(candidates), 6))
            m[:, 5], m[:, 3], m[:, 4] = candidates[:, 0], candidates[:, 1], candidates[:, 2]
            return m

    seqs = np.zeros((3, 2, 12))
    seqs[:, :, 0] = 0.2
    seqs[1, :, 1] = -0.05  # a candidate that rolls the torso
    seqs[2, :, 2] = 0.05  # one that pitches it
    task = TurnLeft()
    plain = make_score_fn(TippingModel(), task, TaskState())(seqs)
    np.testing.assert_allclose(plain, [0.4, 0.4, 0.4])  # the turn's reward is blind to tilt
    costly = make_score_fn(TippingModel(), task, TaskState(), tilt_cost=2.0)(seqs)
    np.testing.assert_allclose(costly, [0.4, 0.4 - 2 * 0.1, 0.4 - 2 * 0.1])
    np.testing.assert_allclose(tipping(np.array([[0, 0, 9, -0.1, 0.2, 5]])), [0.3])
    with pytest.raises(ValueError, match="tilt_cost"):
        make_score_fn(TippingModel(), task, TaskState(), tilt_cost=-1.0)
    with pytest.raises(ValueError, match="tilt_cost"):
        MPCController(TippingModel(), None, task, tilt_cost=float("nan"))


def test_a_tilt_cost_makes_mpc_choose_the_level_candidate(registry):
    """Among candidates the model predicts turn alike, the costed controller picks one that keeps
    the torso level; without the cost, the one that turns a little more even though it tips."""

    class Model:
        span = 1

        def start_episode(self):
            pass

        def observe(self, obs, action):
            pass

        def predict(self, candidates):
            m = np.zeros((len(candidates), 6))
            m[:, 5] = 0.05 + 0.01 * candidates[:, 0]  # a little more yaw for joint 0 up …
            m[:, 3] = 0.2 * np.abs(candidates[:, 0])  # … at the price of rolling the torso
            return m

    nominal = np.zeros((1, 12))
    chosen = {}
    for cost in (0.0, 1.0):
        ctrl = MPCController(Model(), registry.build("planner", "mpc", {"candidates": 64, "sigma": 0.5}),
                             registry.build("task", "turn_left"), tilt_cost=cost)
        ctrl.start_episode()
        chosen[cost] = abs(ctrl.act(0, nominal, np.random.default_rng(3))[0])
    assert chosen[0.0] > 0.5 and chosen[1.0] < 0.1


# ----------------------------------------------------------------- scoring
def test_net_motion_counts_turns_beyond_half_a_circle():
    yaws = np.arange(21) * 0.3 + 2.0
    poses = np.stack([np.concatenate([[0.0, 0.0, 0.1], yaw_quat(y)]) for y in yaws])
    x, y, yaw = net_motion(poses)
    assert yaw == pytest.approx(6.0) and abs(x) < 1e-12 and abs(y) < 1e-12
    # displacement is in the start heading frame: facing world -x (heading +π/2), moving to -x is forward
    p = np.stack([np.concatenate([[0, 0, 0.1], yaw_quat(np.pi / 2)]), np.concatenate([[-1.0, 0, 0.1], yaw_quat(np.pi / 2)])])
    x, y, yaw = net_motion(p)
    assert (x, y, yaw) == pytest.approx((0.0, 1.0, 0.0), abs=1e-12)


def test_a_fall_ends_the_episode(registry):
    from .control_fakes import FakeSimConfig

    res = episode(registry, OpenLoopController(), sim=FakeSim(FakeSimConfig(fall_at=4)), steps=20)
    assert res.fell and res.steps == 4 and res.poses.shape == (5, 7)


def test_parse_controller():
    assert parse_controller("open_loop") == ("open_loop", None)
    assert parse_controller("mpc+cnn_imu") == ("mpc", "cnn_imu")
    for bad in ("mpc", "mpc+", "greedy+cnn", "open-loop"):
        with pytest.raises(ValueError):
            parse_controller(bad)


# ----------------------------------------------------------------- the stage
def scenario(tasks=("forward", "turn_left"), controllers=None, episodes=2, steps=12, video=True, models=None):
    models = models if models is not None else {"good": {}, "blind": {"scale": 0.0}}
    return Scenario(
        name="t",
        seed=3,
        simulator=ComponentSpec("simulator", "fakesim", None),
        textures=(ComponentSpec("texture", "faketexture", None),),
        randomizers=(ComponentSpec("randomizer", "fakefriction", None),),
        gait=ComponentSpec("gait", "fakegait", None),
        models={k: ComponentSpec("self_model", "fakemodel", v) for k, v in models.items()},
        planner=ComponentSpec("planner", "mpc", None),
        tasks=tuple(ComponentSpec("task", t, None) for t in tasks),
        executor=ComponentSpec("executor", "local", None),
        stages=StagesConfig(control=ControlStageConfig(episodes=episodes, steps=steps, controllers=controllers, video=video)),
    )


@pytest.fixture
def stage_ctx(registry, tmp_path, monkeypatch):
    import egoframe.stages.control as stage
    from egoframe.pipeline_context import StageContext

    def fake_load(ctx, key):
        spec = ctx.scenario.models[key]
        return registry.build("self_model", spec.plugin, spec.config)

    monkeypatch.setattr(stage, "load_model_from", fake_load)
    gait_dir = tmp_path / "gait"
    gait_dir.mkdir()
    (gait_dir / "gait.json").write_text(json.dumps({"plugin": "fakegait", "params": [0.1, 0.0]}))

    def make(scn):
        out = tmp_path / "out"
        out.mkdir(exist_ok=True)
        return StageContext(scn, registry, out, {"gait": gait_dir, "train": tmp_path}, seed=9, log=logging.getLogger("test"))

    return make


def test_stage_writes_every_artifact(stage_ctx):
    import egoframe.stages.control as stage

    FakeSim.log.clear()
    ctx = stage_ctx(scenario())
    stage.run(ctx)
    data = json.loads((ctx.out / "control.json").read_text())
    names = ("open_loop", "mpc+good", "mpc+blind")
    for t in ("forward", "turn_left"):
        for c in names:
            p = f"control.{t}.{c}"
            assert data[f"{p}.episodes"] == 2 and len(data[f"{p}.scores"]) == 2
            assert np.isfinite(data[f"{p}.score_mean"]) and np.isfinite(data[f"{p}.score_std"])
        assert data[f"control.{t}.mpc+good.score_mean"] > data[f"control.{t}.open_loop.score_mean"]
        assert (ctx.out / f"trajectories_{t}.png").stat().st_size > 1000
        assert "plan_ms_mean" in " ".join(k for k in data if k.startswith(f"control.{t}.mpc+good"))
    assert data["control.terrain"] == "faketexture"
    md = (ctx.out / "scores.md").read_text()
    assert all(c in md for c in names) and "±" in md
    traj = np.load(ctx.out / "trajectories.npz")
    assert traj["forward/mpc+good/1/poses"].shape == (13, 7)
    videos = list(ctx.out.glob("video_forward_mpc_good.*"))
    assert len(videos) == 1 and videos[0].stat().st_size > 0
    # same seeds, start states and frictions for every controller and task: 2 distinct episodes only
    assert len(FakeSim.log) == 2 * 3 * 2 and len({repr(e) for e in FakeSim.log}) == 2


def test_stage_controller_selection_and_errors(stage_ctx):
    import egoframe.stages.control as stage

    ctx = stage_ctx(scenario(tasks=("backward",), controllers=("mpc+good",), episodes=1, steps=4, video=False))
    stage.run(ctx)
    data = json.loads((ctx.out / "control.json").read_text())
    assert {k.split(".")[2] for k in data if k.startswith("control.backward.")} == {"mpc+good"}
    assert not list(ctx.out.glob("video_*"))
    with pytest.raises(ConfigError, match="nope"):
        stage.run(stage_ctx(scenario(controllers=("open_loop", "mpc+nope"))))
    with pytest.raises(ConfigError, match="open_loop"):
        stage.run(stage_ctx(scenario(controllers=("openloop",))))
