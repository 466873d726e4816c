"""The ``goto`` task (and the sidestep tasks): reward, score and metrics, the Task contract for
any direction, steering by the controller's own odometry only, and the control stage's
per-task gaits and goal-reaching results (fake world from tests/control_fakes.py)."""

from __future__ import annotations

import json
import logging
import math

import attrs
import numpy as np
import pytest

from egoframe.control import (MPCController, OpenLoopController, goal_turn, gyro_heading_change, make_score_fn, run_control_episode,
                              true_path)
from egoframe.errors import ConfigError
from egoframe.interfaces import TaskState
from egoframe.registry import Registry
from egoframe.scenario_schema import ComponentSpec, Scenario
from egoframe.stages.configs import ControlStageConfig, StagesConfig
from egoframe.stages.control import build_controller
from egoframe.testing.task import check_task
from egoframe_tasks.tasks import Goto

from .control_fakes import FakeGait, FakeModel, FakeModelConfig, FakePlugin, FakeSim

BEARINGS = (0.0, 30.0, -30.0)


@pytest.fixture(scope="module")
def registry():
    import egoframe_mpc.plugin
    import egoframe_tasks.plugin

    reg = Registry()
    reg.register_module(egoframe_mpc.plugin, "mpc", "egoframe")
    reg.register_module(egoframe_tasks.plugin, "tasks", "egoframe")
    reg.register_module(FakePlugin, "fakes", "tests")
    return reg


def goto(registry, **cfg):
    return registry.build("task", "goto", cfg)


# ------------------------------------------------------------------- the task itself
def test_goal_reward_score_and_metrics(registry):
    t = goto(registry, goal=[1.5, 0.5])  # 1.5 m ahead, 0.5 m to the left
    assert t.goal == (-0.5, 1.5) and t.start_distance == pytest.approx(math.hypot(0.5, 1.5))
    b = goto(registry, distance=2.0, bearing=30.0)
    assert b.goal == pytest.approx((-1.0, math.sqrt(3.0)))
    # the reward is the progress toward the goal (weight 2) of a step taken from the state's pose
    step = np.array([[0.0, 0.1, 0, 0, 0, 0.0]])
    assert t.reward(step, TaskState())[0] == pytest.approx(2 * (t.start_distance - math.hypot(0.5, 1.4)))
    # from a state facing the goal's left (yaw +π/2), a body-forward step moves along −x: toward this goal's x
    r_turned = t.reward(step, TaskState(yaw=math.pi / 2))[0]
    assert r_turned == pytest.approx(2 * (t.start_distance - math.hypot(0.4, 1.5)))
    # past the goal, walking on is punished
    assert t.reward(step, TaskState(-0.5, 1.5, 0.0))[0] == pytest.approx(-0.2)
    assert t.score(0.0, 0.0, 1.0) == 0.0 and t.score(-0.5, 1.5, 0.0) == pytest.approx(10 * t.start_distance)
    m = t.episode_metrics(-0.4, 1.4, 0.3, path=np.array([[0, 0, 0], [-0.5, 1.5, 0], [-0.4, 1.4, 0.3]]))
    assert m == pytest.approx({"final_distance": math.hypot(0.1, 0.1), "success": 1.0, "closest_distance": 0.0, "reached": 1.0})
    far = t.episode_metrics(0.0, 0.5, 0.0, path=np.array([[0, 0, 0], [-0.5, 1.5, 0], [0.0, 0.5, 0]]))
    assert far["success"] == 0.0 and far["reached"] == 1.0 and far["final_distance"] > 0.3
    with pytest.raises(ConfigError, match="success radius"):
        goto(registry, distance=0.2)
    with pytest.raises(ConfigError, match="label"):
        goto(registry, label="goto left")


@pytest.mark.parametrize("cfg", [{}, {"bearing": 30.0}, {"bearing": -30.0}, {"goal": [1.5, 0.5]}, {"goal": [-1.0, 0.0]},
                                 {"distance": 0.4, "bearing": 120.0}])
def test_goto_passes_the_task_contract_in_any_direction(registry, cfg):
    check_task(lambda: goto(registry, **cfg))


@pytest.mark.parametrize("name", ["sidestep_left", "sidestep_right"])
def test_sidestep_contract(registry, name):
    check_task(lambda: registry.build("task", name))
    t = registry.build("task", name)
    left = np.array([[-0.1, 0.0, 0, 0, 0, 0]])
    assert (t.reward(left, TaskState())[0] > 0) == (name == "sidestep_left")


class Away(Goto):
    """A goto whose reward points away from its goal."""

    def reward(self, motion, state):
        return -super().reward(motion, state)


class Lazy(Goto):
    """A goto whose score ignores the goal."""

    def score(self, x, y, yaw):
        return 0.0


class ArrivedAtStart(Goto):
    """A goto that says it has arrived wherever the robot is."""

    def arrived(self, state):
        return True


class ArrivesAsNumber(Goto):
    """A goto whose arrival answer is a distance, not a bool."""

    def arrived(self, state):
        return float(self._distance(state.x, state.y))


class SettledAtStart(Goto):
    """A goto that settles wherever the robot is."""

    def settled(self, state, planned):
        return True


class SettlesAtRandom(Goto):
    """A goto whose settling answer is a coin flip near the goal."""

    def settled(self, state, planned):
        return bool(self._distance(state.x, state.y) < 0.5 and np.random.random() < 0.5)


class SettlesAsNumber(Goto):
    """A goto whose settling answer is a distance, not a bool."""

    def settled(self, state, planned):
        return float(self._distance(planned.x, planned.y))


def test_the_contract_catches_a_broken_arrival(registry):
    with pytest.raises(AssertionError, match="start"):
        check_task(lambda: ArrivedAtStart(goto(registry).config))
    with pytest.raises(AssertionError, match="not a bool"):
        check_task(lambda: ArrivesAsNumber(goto(registry).config))
    with pytest.raises(AssertionError, match="settled at the episode's start"):
        check_task(lambda: SettledAtStart(goto(registry).config))
    with pytest.raises(AssertionError, match="not a bool"):
        check_task(lambda: SettlesAsNumber(goto(registry).config))
    np.random.seed(0)
    with pytest.raises(AssertionError, match="settled is not deterministic"):
        check_task(lambda: SettlesAtRandom(goto(registry).config))
    check_task(lambda: goto(registry, settle_distance=0.25))


def test_settling_at_the_closest_approach(registry):
    """Within settle_distance, the task settles when the planned step leads away from the goal, not
    when it still leads closer; beyond settle_distance (or with 0) it never settles."""
    t = goto(registry, goal=[1.0, 0.0], settle_distance=0.2)
    at, closer, past = TaskState(0.0, 0.85, 0.0), TaskState(0.0, 0.95, 0.0), TaskState(0.0, 1.16, 0.0)
    assert not t.settled(at, closer) and t.settled(at, past)
    assert not t.settled(TaskState(0.0, 0.7, 0.0), TaskState(0.0, 0.6, 0.0))  # 0.3 m away: beyond settle_distance
    assert not goto(registry, goal=[1.0, 0.0]).settled(at, past)  # the default: off
    with pytest.raises(ConfigError, match="settle_distance"):
        goto(registry, distance=1.0, settle_distance=1.0)


def test_arrival_and_its_settings(registry):
    t = goto(registry, goal=[1.0, 0.0], stop_distance=0.1)
    assert not t.arrived(TaskState()) and not t.arrived(TaskState(0.0, 0.85, 0.0))
    assert t.arrived(TaskState(0.0, 0.95, 2.0)) and t.arrived(TaskState(0.05, 1.05, 0.0))
    assert not goto(registry, goal=[1.0, 0.0], stop_distance=0.0).arrived(TaskState(0.0, 0.999, 0.0))
    with pytest.raises(ConfigError, match="stop_distance"):
        goto(registry, distance=1.0, stop_distance=1.0, radius=1.2)
    with pytest.raises(ConfigError, match="outside the success radius"):
        goto(registry, stop_distance=0.3)


def test_the_contract_catches_a_wrong_direction(registry):
    """The direction check has teeth: a goto whose reward or score does not point at its goal fails it."""
    with pytest.raises(AssertionError, match="along"):
        check_task(lambda: Away(goto(registry, bearing=30.0).config))
    with pytest.raises(AssertionError, match="score"):
        check_task(lambda: Lazy(goto(registry).config))


# ------------------------------------------------------------------- in the loop
def run(registry, controller, task, seed, steps=30, sim=None, gait=(0.3, 0.0)):
    g = FakeGait().with_params(np.array(gait))
    return run_control_episode(sim or FakeSim(), None, controller, g, seed=seed, steps=steps, task=task)


def mpc(registry, task, model=None):
    return MPCController(model or FakeModel(), registry.build("planner", "mpc", {}), task, name="mpc+fake")


def test_goal_turn_is_the_turn_toward_the_goal_from_where_the_step_starts(registry):
    left, ahead = goto(registry, bearing=30.0).goal, goto(registry).goal
    turns = np.array([-0.1, 0.0, 0.1])  # heading changes; the goal 30° to the left, then straight ahead
    assert goal_turn(left, TaskState(), turns) == pytest.approx([-0.1, 0.0, 0.1])
    assert goal_turn(ahead, TaskState(), turns) == pytest.approx([-0.1, 0.0, -0.1])  # facing it: any turn costs
    assert goal_turn(ahead, TaskState(yaw=math.pi / 2), turns) == pytest.approx([0.1, 0.0, -0.1])  # facing 90° left of it
    # faded inside 0.3 m of the goal: at 0.15 m it counts half
    assert goal_turn(ahead, TaskState(0.0, 1.35, math.pi / 2), turns[:1]) == pytest.approx([0.05])
    # the error is wrapped: facing 0.1 rad short of away from the goal, a turn of 0.2 rad through "away" leaves
    # |error| at π − 0.1 (an unwrapped angle would count a loss of 0.2)
    assert goal_turn(ahead, TaskState(0.0, 0.0, math.pi - 0.1), np.array([0.2])) == pytest.approx([0.0], abs=1e-9)
    # one pose per row (multi-step planning rolls every candidate's own pose)
    poses = [(0.0, 0.0, 0.0), (-0.5, 1.0, 0.5), (0.3, 1.2, -1.0), (-0.7, 1.25, 2.0)]
    xs, ys, yaws = (np.array(v) for v in zip(*poses, strict=True))
    rows = goal_turn(left, TaskState(xs, ys, yaws), np.full(4, 0.1))
    assert rows == pytest.approx([goal_turn(left, TaskState(*pose), np.array([0.1]))[0] for pose in poses])


def test_goal_heading_adds_the_turn_to_the_score_of_a_task_with_a_goal(registry):
    task, model = goto(registry, bearing=30.0), FakeModel()
    cands = np.random.default_rng(0).normal(0.0, 0.3, (8, 1, 12))
    plain = make_score_fn(model, task, TaskState())(cands)
    turned = make_score_fn(model, task, TaskState(), goal_heading=4.0)(cands)
    dyaw = model.predict(cands[:, 0])[:, 5]
    assert turned - plain == pytest.approx(4.0 * goal_turn(task.goal, TaskState(), dyaw))
    assert np.any(turned != plain)
    # a task without a goal is unaffected
    fwd = registry.build("task", "forward")
    assert make_score_fn(model, fwd, TaskState(), goal_heading=4.0)(cands) == pytest.approx(make_score_fn(model, fwd, TaskState())(cands))
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="goal_heading"):
            make_score_fn(model, task, TaskState(), goal_heading=bad)
        with pytest.raises(ValueError, match="goal_heading"):
            MPCController(model, registry.build("planner", "mpc", {}), task, goal_heading=bad)


class PerRowGoto(Goto):
    """goto scored one candidate's pose at a time (the score function's path for tasks without vectorised states)."""

    vectorised_state = False


def test_goal_heading_over_a_multi_step_horizon_scores_each_candidates_own_pose(registry):
    task = goto(registry, bearing=-30.0)
    cands = np.random.default_rng(1).normal(0.0, 0.3, (6, 3, 12))
    vec = make_score_fn(FakeModel(), task, TaskState(0.1, 0.2, 0.3), goal_heading=4.0)(cands)
    rows = make_score_fn(FakeModel(), PerRowGoto(task.config), TaskState(0.1, 0.2, 0.3), goal_heading=4.0)(cands)
    assert vec == pytest.approx(rows)
    assert not np.allclose(vec, make_score_fn(FakeModel(), task, TaskState(0.1, 0.2, 0.3))(cands))


def test_the_control_stage_hands_goal_heading_to_its_controllers(registry):
    cfg = ControlStageConfig(goal_heading=2.5)
    ctrl = build_controller("mpc+fake", FakeModel(), registry.build("planner", "mpc", {}), goto(registry), cfg)
    assert ctrl.goal_heading == 2.5
    with pytest.raises(ValueError, match="'goal_heading' must be >= 0"):  # (the scenario loader names the file and key)
        ControlStageConfig(goal_heading=-1.0)


@pytest.mark.parametrize("bearing", BEARINGS)
def test_mpc_steers_to_the_goal_with_its_own_odometry(registry, bearing):
    task = goto(registry, distance=0.6, bearing=bearing)
    ol = [run(registry, OpenLoopController(), task, s) for s in range(2)]
    good = [run(registry, mpc(registry, task), task, s) for s in range(2)]
    assert all(e.metrics["success"] == 1.0 for e in good), [e.metrics for e in good]
    assert np.mean([e.metrics["final_distance"] for e in good]) < np.mean([e.metrics["final_distance"] for e in ol])
    assert all(e.score > o.score for e, o in zip(good, ol, strict=True)) or bearing == 30.0  # the fake gait veers left itself
    # the drift: the controller's estimate against the truth at the end — small with the perfect model
    assert all(e.drift[0] < 0.05 for e in good) and all(math.isnan(o.drift[0]) for o in ol)


def test_mpc_stands_once_its_own_estimate_has_arrived(registry):
    """The controller stops planning and holds the neutral stance (zeros) from the first step its
    own estimate is within stop_distance of the goal, to the episode's end; the open loop walks on."""
    task = goto(registry, distance=0.6, bearing=0.0, stop_distance=0.05)
    e = run(registry, mpc(registry, task), task, 1, steps=40)
    est_d = np.hypot(task.goal[0] - e.estimates[:-1, 0], task.goal[1] - e.estimates[:-1, 1])
    first = int(np.argmax(est_d <= 0.05))
    assert est_d[first] <= 0.05 and 5 < first < 35, est_d
    assert np.all(e.actions[first:] == 0.0) and np.all(np.isnan(e.plan_seconds[first:]))
    assert np.all(e.estimates[first:] == e.estimates[first])  # standing: the estimate stays where it stopped
    assert not np.any(np.all(e.actions[:first] == 0.0, axis=1)) and np.all(np.isfinite(e.plan_seconds[:first]))
    assert e.metrics["success"] == 1.0
    walking_on = goto(registry, distance=0.6, bearing=0.0, stop_distance=0.0)
    ol = run(registry, OpenLoopController(), walking_on, 1, steps=40)
    assert not np.any(np.all(ol.actions == 0.0, axis=1))
    never = MPCController(FakeModel(), registry.build("planner", "mpc", {}), task, name="mpc+fake", stop_on_arrival=False)
    assert not np.any(np.all(run(registry, never, task, 1, steps=40).actions == 0.0, axis=1))  # the damage monitor's way


def test_mpc_stops_at_its_closest_approach(registry):
    """With settle_distance, a controller whose estimate passes the goal without coming within
    stop_distance stops where the planned step would first lead away from it."""
    task = goto(registry, goal=[0.6, 0.05], stop_distance=0.0, settle_distance=0.25)
    e = run(registry, mpc(registry, task), task, 1, steps=40)
    stood = np.all(e.actions == 0.0, axis=1)
    assert stood.any() and np.all(stood[int(np.argmax(stood)):])  # once it stops, it stands to the end
    first = int(np.argmax(stood))
    est_d = np.hypot(task.goal[0] - e.estimates[:, 0], task.goal[1] - e.estimates[:, 1])
    assert est_d[first] <= 0.25 and est_d[first] == pytest.approx(est_d[: first + 1].min())
    assert e.metrics["success"] == 1.0
    plain = run(registry, mpc(registry, goto(registry, goal=[0.6, 0.05], stop_distance=0.0)), task, 1, steps=40)
    assert not np.any(np.all(plain.actions == 0.0, axis=1))


def test_mpc_plans_around_alternative_gaits(registry):
    """Given other gaits, the controller plans around each and takes the step the model scores best:
    with a gait that veers the wrong way, the alternative that veers the right way is mixed in, and the goal is reached where planning around the one wrong gait alone misses it."""
    task = goto(registry, distance=0.6, bearing=30.0, stop_distance=0.05)
    wrong, right = FakeGait().with_params(np.array([0.3, -0.9])), FakeGait().with_params(np.array([0.3, 0.9]))
    one = MPCController(FakeModel(), registry.build("planner", "mpc", {}), task, name="mpc+fake")
    two = MPCController(FakeModel(), registry.build("planner", "mpc", {}), task, name="mpc+fake", alternatives=[right])
    e1 = run_control_episode(FakeSim(), None, one, wrong, seed=2, steps=40, task=task)
    e2 = run_control_episode(FakeSim(), None, two, wrong, seed=2, steps=40, task=task)
    assert e1.gait_choices is None and e2.gait_choices is not None and len(e2.gait_choices) > 0
    assert 0.2 < np.mean(e2.gait_choices == 1) < 1.0
    assert e2.metrics["success"] == 1.0 and e1.metrics["success"] == 0.0


def test_without_alternatives_the_planner_is_called_once_per_step_with_the_loops_nominal(registry):
    calls = []

    class Spy:
        horizon = 1

        def reset(self):
            pass

        def plan(self, score, nominal, rng):
            calls.append(np.array(nominal))
            return np.asarray(nominal)[0]

    task = goto(registry, distance=0.6, bearing=0.0, stop_distance=0.0)
    gait = FakeGait().with_params(np.array([0.3, 0.0]))
    e = run_control_episode(FakeSim(), None, MPCController(FakeModel(), Spy(), task, name="mpc+fake"), gait, seed=1, steps=6, task=task)
    assert len(calls) == e.steps == 6 and e.gait_choices is None
    for t, nominal in enumerate(calls):
        np.testing.assert_array_equal(nominal, gait.action(t)[None])


def test_alternative_gaits_need_a_one_step_planner(registry, tmp_path):
    """The controller refuses alternatives with a multi-step planner; the stage says which keys to change."""
    import egoframe.stages.control as stage
    from egoframe.stages.configs import ControlStageConfig

    task = goto(registry)
    cem = registry.build("planner", "mpc", {"mode": "cem", "horizon": 3})
    with pytest.raises(ValueError, match="one-step planner"):
        MPCController(FakeModel(), cem, task, alternatives=[FakeGait()])
    MPCController(FakeModel(), cem, task)  # without alternatives a multi-step planner is fine
    with pytest.raises(ConfigError, match="planner.horizon is 3"):
        stage.check_plan_gaits(ControlStageConfig(plan_gaits="all"), cem, {"a": 1, "b": 2}, logging.getLogger("t"))
    stage.check_plan_gaits(ControlStageConfig(), cem, {}, logging.getLogger("t"))  # plan_gaits: task — anything goes


def test_each_alternative_gait_has_a_planner_of_its_own(registry):
    """A planner that keeps its plan between steps (CEM with warm start) keeps its own gait's: the
    controller's copies are separate objects, reset with every episode."""
    task = goto(registry)
    planner = registry.build("planner", "mpc", {"mode": "cem", "horizon": 1})
    ctrl = MPCController(FakeModel(), planner, task, alternatives=[FakeGait(), FakeGait()])
    planners = [ctrl.planner, *ctrl._alternative_planners]
    assert len({id(p) for p in planners}) == 3
    e = run_control_episode(FakeSim(), None, ctrl, FakeGait(), seed=1, steps=5, task=task)
    assert len(e.gait_choices) == 5


def test_a_biased_self_model_drifts(registry):
    """The drift is the controller's own estimate against the truth at the end: a model with a yaw
    bias drifts by about the integrated bias in heading, and its position estimate wanders off."""
    task = goto(registry, distance=0.6, bearing=0.0)
    biased = run(registry, mpc(registry, task, FakeModel(FakeModelConfig(yaw_bias=0.03))), task, 0)
    est = biased.estimates[-1]
    assert biased.drift == pytest.approx((math.hypot(est[0] - biased.x, est[1] - biased.y), est[2] - biased.yaw))
    assert biased.drift[0] > 0.1 and biased.drift[1] == pytest.approx(30 * 0.03, abs=0.1)


class CorruptPoseSim(FakeSim):
    """The fake world, but the privileged pose and motion it reports are garbage (its own RNG: the
    sensed frames, IMU and the dynamics are untouched)."""

    def reset(self, seed):
        self._garbage = np.random.default_rng([int(seed), 99])
        return self._corrupt(super().reset(seed))

    def step(self, action):
        return self._corrupt(super().step(action))

    def _corrupt(self, obs):
        pose = np.concatenate([self._garbage.uniform(-50, 50, 3), self._garbage.normal(size=4)])
        pose[3:] /= np.linalg.norm(pose[3:])
        return attrs.evolve(obs, base_pose=pose, motion=self._garbage.normal(size=6))


@pytest.mark.parametrize("bearing", [30.0, -30.0])
def test_goto_steering_reads_no_privileged_pose(registry, bearing):
    """With the simulator's reported pose corrupted the controller does exactly the same: same
    actions, same own estimates; only the score (taken from the reported pose afterwards) changes."""
    task = goto(registry, distance=0.6, bearing=bearing)
    a = run(registry, mpc(registry, task), task, 4, steps=20)
    b = run(registry, mpc(registry, task), task, 4, steps=20, sim=CorruptPoseSim())
    np.testing.assert_array_equal(a.actions, b.actions)
    np.testing.assert_array_equal(a.estimates, b.estimates)
    assert a.score != b.score and not np.allclose(a.poses, b.poses)


class GyroSim(FakeSim):
    """The fake world with a rate gyro: every IMU sample's z rate is the step's true heading change
    over the control period, plus a constant ``bias`` (rad/s); the other channels stay noise."""

    bias = 0.0

    def step(self, action):
        yaw0 = self._yaw
        obs = super().step(action)
        imu = np.array(obs.imu, dtype=np.float64)
        imu[:, 2] = (self._yaw - yaw0) / self.control_dt + self.bias
        return attrs.evolve(obs, imu=imu)


class CorruptGyroSim(CorruptPoseSim, GyroSim):
    """A gyro, and garbage for the privileged pose and motion."""


def gyro_mpc(registry, task, model=None):
    return MPCController(model or FakeModel(), registry.build("planner", "mpc", {}), task, name="mpc+fake", heading="gyro",
                         control_dt=FakeSim.control_dt)


def test_gyro_heading_change_integrates_the_z_rate_over_the_step():
    imu = np.zeros((6, 6))
    imu[:, 2] = [0.2, 0.4, 0.6, 0.2, 0.4, 0.6]  # mean 0.4 rad/s
    imu[:, :2] = 9.0  # the other axes do not count
    assert gyro_heading_change(imu, 0.25) == pytest.approx(0.1)
    assert gyro_heading_change(imu[:3], 0.5) == pytest.approx(0.2)
    for bad in (np.zeros((0, 6)), np.zeros((6, 3)), np.zeros(6)):
        with pytest.raises(ValueError, match="IMU samples of shape"):
            gyro_heading_change(bad, 0.25)


def test_a_gyro_heading_removes_a_biased_models_heading_drift(registry):
    """A model with a yaw bias drifts ~0.9 rad in 30 steps when its own heading is integrated; with the
    gyro's heading the estimate's heading follows the true one (the bias of a perfect gyro is 0), while
    the position is still integrated from the model's predicted steps."""
    task = goto(registry, distance=0.6, bearing=0.0, stop_distance=0.0)
    model = FakeModel(FakeModelConfig(yaw_bias=0.03))
    own = run(registry, mpc(registry, task, model), task, 0, sim=GyroSim())
    gyro = run(registry, gyro_mpc(registry, task, model), task, 0, sim=GyroSim())
    assert abs(own.drift[1]) > 0.6 and abs(gyro.drift[1]) < 0.06, (own.drift, gyro.drift)
    assert gyro.drift[0] < own.drift[0]
    # the estimate recorded after step t holds step t's predicted heading change; from the next one on, the gyro's
    true_yaw = true_path(gyro.poses)[:, 2]
    predicted = np.asarray(model.predict(gyro.actions), np.float64)
    np.testing.assert_allclose(gyro.estimates[1:, 2], true_yaw[:-1] + predicted[:, 5], atol=1e-9)
    # the position: each step is the model's predicted (dx, dy), turned by the estimate's heading before it
    x, y = 0.0, 0.0
    for t in range(gyro.steps):
        c, s_ = np.cos(true_yaw[t]), np.sin(true_yaw[t])
        x, y = x + c * predicted[t, 0] - s_ * predicted[t, 1], y + s_ * predicted[t, 0] + c * predicted[t, 1]
        assert gyro.estimates[t + 1, :2] == pytest.approx((x, y), abs=1e-9)


def test_a_gyro_bias_drifts_the_heading_by_its_integral(registry):
    task = goto(registry, distance=0.6, bearing=0.0, stop_distance=0.0)
    sim = GyroSim()
    sim.bias = 0.02  # rad/s: 30 steps × 0.25 s → 0.15 rad, less the last step's (recorded before its gyro reading)
    e = run(registry, gyro_mpc(registry, task), task, 0, sim=sim)
    assert e.drift[1] == pytest.approx(0.02 * 0.25 * 29, abs=0.02)


def test_heading_settings_are_checked_and_handed_to_the_controllers(registry):
    task = goto(registry)
    with pytest.raises(ValueError, match="heading must be one of"):
        MPCController(FakeModel(), registry.build("planner", "mpc", {}), task, heading="compass")
    for dt in (None, 0.0, float("nan")):
        with pytest.raises(ValueError, match="needs the control period"):
            MPCController(FakeModel(), registry.build("planner", "mpc", {}), task, heading="gyro", control_dt=dt)
    with pytest.raises(ValueError, match="'heading' must be one of"):
        ControlStageConfig(heading="compass")
    ctrl = build_controller("mpc+fake", FakeModel(), registry.build("planner", "mpc", {}), task, ControlStageConfig(heading="gyro"),
                            control_dt=0.25)
    assert (ctrl.heading, ctrl.control_dt) == ("gyro", 0.25)
    plain = build_controller("mpc+fake", FakeModel(), registry.build("planner", "mpc", {}), task, ControlStageConfig(), control_dt=0.25)
    assert (plain.heading, plain.control_dt) == ("model", None)


def test_a_standing_robots_gyro_estimate_stays_where_it_stopped(registry):
    """After arrival the controller stands; its last planned step's gyro heading lands in the estimate
    recorded after the first standing step, and from then on the estimate does not move (the gyro of a
    standing robot is not integrated, as the model's heading is not)."""
    task = goto(registry, distance=0.6, bearing=0.0, stop_distance=0.05)
    e = run(registry, gyro_mpc(registry, task), task, 1, steps=40, sim=GyroSim())  # standing, it still sways (noise)
    stood = np.all(e.actions == 0.0, axis=1)
    first = int(np.argmax(stood))
    assert stood.any() and np.all(stood[first:]) and first < 30
    assert np.all(e.estimates[first + 1:] == e.estimates[first + 1])
    assert e.estimates[first + 1, 2] != e.estimates[first, 2]  # the last planned step's gyro heading arrived


def test_a_gyro_heading_needs_a_simulator_with_an_imu():
    from egoframe.stages.control import check_heading

    class NoImu(FakeSim):
        imu_samples_per_step = 0

    check_heading(ControlStageConfig(heading="gyro"), FakeSim())
    check_heading(ControlStageConfig(), NoImu())  # the model's heading needs none
    with pytest.raises(ConfigError, match="stages.control.heading: 'gyro'.*use heading: model"):
        check_heading(ControlStageConfig(heading="gyro"), NoImu())


def test_gyro_steering_reads_no_privileged_pose(registry):
    task = goto(registry, distance=0.6, bearing=30.0)
    a = run(registry, gyro_mpc(registry, task), task, 4, steps=20, sim=GyroSim())
    b = run(registry, gyro_mpc(registry, task), task, 4, steps=20, sim=CorruptGyroSim())
    np.testing.assert_array_equal(a.actions, b.actions)
    np.testing.assert_array_equal(a.estimates, b.estimates)
    assert not np.allclose(a.poses, b.poses)


# ------------------------------------------------------------------- the control stage
def goto_scenario(episodes=2, steps=30):
    tasks = (ComponentSpec("task", "forward", None),
             ComponentSpec("task", "goto", {"distance": 0.6, "bearing": 30.0, "label": "goto_left30"}))
    return Scenario(
        name="t", seed=3,
        simulator=ComponentSpec("simulator", "fakesim", None),
        textures=(ComponentSpec("texture", "faketexture", None),),
        randomizers=(ComponentSpec("randomizer", "fakefriction", None),),
        gait=ComponentSpec("gait", "fakegait", None),
        models={"good": ComponentSpec("self_model", "fakemodel", None), "blind": ComponentSpec("self_model", "fakemodel", {"scale": 0.0})},
        planner=ComponentSpec("planner", "mpc", None),
        tasks=tasks,
        executor=ComponentSpec("executor", "local", None),
        stages=StagesConfig(control=ControlStageConfig(episodes=episodes, steps=steps, video=False)),
    )


def test_control_stage_walks_each_task_around_its_own_gait(registry, tmp_path, monkeypatch):
    import egoframe.stages.control as stage
    from egoframe.pipeline_context import StageContext

    monkeypatch.setattr(stage, "load_model_from", lambda ctx, key: registry.build(
        "self_model", "fakemodel", ctx.scenario.models[key].config))
    gdir = tmp_path / "gait"
    gdir.mkdir()
    fwd, gto = [0.1, 0.0], [0.3, 0.05]
    (gdir / "gait.json").write_text(json.dumps({"plugin": "fakegait", "name": "forward", "params": fwd,
                                                "gaits": {"forward": "gait.json", "goto_left30": "gait_goto_left30.json"}}))
    (gdir / "gait_goto_left30.json").write_text(json.dumps({"plugin": "fakegait", "name": "goto_left30", "params": gto}))
    out = tmp_path / "out"
    FakeSim.log.clear()
    ctx = StageContext(goto_scenario(), registry, out, {"gait": gdir, "train": tmp_path}, seed=9, log=logging.getLogger("test"))
    stage.run(ctx)
    traj = np.load(out / "trajectories.npz")
    for task, params, other in (("forward", fwd, gto), ("goto_left30", gto, fwd)):
        own, alt = FakeGait().with_params(np.array(params)), FakeGait().with_params(np.array(other))
        acts = traj[f"{task}/open_loop/0/actions"]
        np.testing.assert_array_equal(acts, np.stack([own.action(t) for t in range(len(acts))]))  # the open loop is the task's gait
        # the MPC samples around the task's own gait (the blind model cannot prefer any candidate)
        mp = traj[f"{task}/mpc+blind/0/actions"]
        d_own = np.abs(mp - np.stack([own.action(t) for t in range(len(mp))])).mean()
        d_alt = np.abs(mp - np.stack([alt.action(t) for t in range(len(mp))])).mean()
        assert d_own < d_alt, (task, d_own, d_alt)
    data = json.loads((out / "control.json").read_text())
    p = "control.goto_left30"
    for c in ("open_loop", "mpc+good", "mpc+blind"):
        assert 0 <= data[f"{p}.{c}.success_mean"] <= 1 and len(data[f"{p}.{c}.final_distance_episodes"]) == 2
        assert data[f"{p}.{c}.final_distance_min"] <= data[f"{p}.{c}.final_distance_median"] <= data[f"{p}.{c}.final_distance_max"]
    assert data[f"{p}.mpc+good.success_mean"] == 1.0
    assert data[f"{p}.mpc+good.final_distance_mean"] < data[f"{p}.open_loop.final_distance_mean"]
    assert "drift_m_mean" not in " ".join(k for k in data if ".open_loop." in k)
    # the friction randomizer slows the robot behind the models' backs: every model's odometry drifts, the blind one most
    assert 0 < data[f"{p}.mpc+good.drift_m_mean"] < data[f"{p}.mpc+blind.drift_m_mean"]
    assert len(data[f"{p}.mpc+good.drift_m_episodes"]) == 2
    assert "final_distance_mean" not in " ".join(k for k in data if k.startswith("control.forward."))
    md = (out / "scores.md").read_text()
    assert "| x (m) | y (m) | yaw (rad) | drift (m) |" in md and "Goal reaching" in md and "goto_left30 | mpc+good | 100 %" in md
    assert (out / "trajectories_goto_left30.png").stat().st_size > 1000
    # every controller and task met the same seeds and start states
    assert len({repr(e) for e in FakeSim.log}) == 2


def test_report_metrics_of_every_tasks_gait(tmp_path):
    """metrics.json: the first gait as before (gait.reward, gait.verify.…) and, with a gait per
    task, each one's result under gait.task.<name>.…"""
    from egoframe.stages.report import collect_metrics

    g = tmp_path / "gait"
    g.mkdir()
    (g / "gait.json").write_text(json.dumps({"name": "goto_ahead", "reward": 5.0, "verify": {"forward_m_mean": 1.2},
                                             "gaits": {"goto_ahead": "gait.json", "goto_left30": "gait_goto_left30.json"}}))
    (g / "gait_goto_left30.json").write_text(json.dumps({"name": "goto_left30", "reward": 4.0, "verify": {"yaw_rad_mean": 0.4}}))
    m = collect_metrics({"gait": g}, {})
    assert m["gait.reward"] == 5.0 and m["gait.verify.forward_m_mean"] == 1.2
    assert m["gait.task.goto_ahead.reward"] == 5.0 and m["gait.task.goto_left30.verify.yaw_rad_mean"] == 0.4
    (g / "gait.json").write_text(json.dumps({"name": "forward", "reward": 5.0, "gaits": {"forward": "gait.json"}}))
    assert not any(k.startswith("gait.task.") for k in collect_metrics({"gait": g}, {}))


def test_control_stage_plans_around_every_gait_when_asked(registry, tmp_path, monkeypatch):
    """plan_gaits: all — the MPC of each task plans around the other tasks' gaits too, and the stage
    reports how often the step taken came from another gait; the open loop stays the task's own."""
    import attrs

    import egoframe.stages.control as stage
    from egoframe.pipeline_context import StageContext

    monkeypatch.setattr(stage, "load_model_from", lambda ctx, key: registry.build(
        "self_model", "fakemodel", ctx.scenario.models[key].config))
    gdir = tmp_path / "gait"
    gdir.mkdir()
    fwd, gto = [0.3, -0.9], [0.3, 0.9]  # the forward gait veers right, goto_left30's left
    (gdir / "gait.json").write_text(json.dumps({"plugin": "fakegait", "name": "forward", "params": fwd,
                                                "gaits": {"forward": "gait.json", "goto_left30": "gait_goto_left30.json"}}))
    (gdir / "gait_goto_left30.json").write_text(json.dumps({"plugin": "fakegait", "name": "goto_left30", "params": gto}))
    scn = goto_scenario()
    scn = attrs.evolve(scn, stages=attrs.evolve(scn.stages, control=attrs.evolve(scn.stages.control, plan_gaits="all")))
    out = tmp_path / "out"
    stage.run(StageContext(scn, registry, out, {"gait": gdir, "train": tmp_path}, seed=9, log=logging.getLogger("test")))
    data = json.loads((out / "control.json").read_text())
    # forward's planner takes goto's left-veering gait for part of the way, to cancel its own gait's veer
    assert 0.2 < data["control.forward.mpc+good.alternative_gait_share"] < 1.0
    assert "control.forward.open_loop.alternative_gait_share" not in data
    default = tmp_path / "default"  # plan_gaits: task — no share is reported
    stage.run(StageContext(goto_scenario(), registry, default, {"gait": gdir, "train": tmp_path}, seed=9, log=logging.getLogger("test")))
    assert not any(k.endswith("alternative_gait_share") for k in json.loads((default / "control.json").read_text()))
    traj = np.load(out / "trajectories.npz")
    acts = traj["forward/open_loop/0/actions"]
    np.testing.assert_array_equal(acts, np.stack([FakeGait().with_params(np.array(fwd)).action(t) for t in range(len(acts))]))
