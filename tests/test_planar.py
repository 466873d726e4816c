"""egoframe.planar: the one planar-motion module. Its convention, a round trip, and byte-for-byte
agreement with the implementations it replaced (kept here, verbatim, as references) on random
inputs and on simulated rollouts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from egoframe import planar
from egoframe.interfaces import TaskState
from egoframe.records import heading_of, motion_target, quat_to_matrix, step_motions
from tests.control_fakes import FakeGait, FakeSim, yaw_quat


# ------------------------------------------------------------------ the implementations planar.py replaced
def ref_integrate_states(state, motions, x=None, y=None, yaw=None):  # egoframe.control.integrate_states
    n = motions.shape[0]
    x = np.full(n, state.x) if x is None else x
    y = np.full(n, state.y) if y is None else y
    yaw = np.full(n, state.yaw) if yaw is None else yaw
    c, s = np.cos(yaw), np.sin(yaw)
    dx, dy = motions[:, 0], motions[:, 1]
    return x + c * dx - s * dy, y + s * dx + c * dy, yaw + motions[:, 5]


def ref_goto_reward(task, m, state):  # egoframe_tasks.tasks.Goto.reward
    c, s = math.cos(state.yaw), math.sin(state.yaw)
    x1 = state.x + c * m[:, 0] - s * m[:, 1]
    y1 = state.y + s * m[:, 0] + c * m[:, 1]
    before = float(task._distance(state.x, state.y))
    return task.config.progress_weight * (before - task._distance(x1, y1))


def ref_compose_planar(motions):  # egoframe.learn.span.compose_planar
    m = np.asarray(motions, np.float64)
    yaw_before = np.cumsum(m[..., 5], axis=-1) - m[..., 5]
    c, s = np.cos(yaw_before), np.sin(yaw_before)
    out = m.sum(axis=-2)
    out[..., 0] = np.sum(c * m[..., 0] - s * m[..., 1], axis=-1)
    out[..., 1] = np.sum(s * m[..., 0] + c * m[..., 1], axis=-1)
    return out


def ref_objective_of_motions(motions, task, scale=50.0):  # egoframe.stages.adapt.regait.objective_of_motions
    from egoframe.gait_objective import task_step_reward

    m = np.asarray(motions, np.float64).reshape(-1, 6)
    yaw_before = np.cumsum(m[:, 5]) - m[:, 5]
    c, s = np.cos(yaw_before), np.sin(yaw_before)
    dx, dy = c * m[:, 0] - s * m[:, 1], s * m[:, 0] + c * m[:, 1]
    x, y = np.cumsum(dx) - dx, np.cumsum(dy) - dy
    return float(sum(task_step_reward(task, [dx[k], dy[k], m[k, 2], m[k, 3], m[k, 4], m[k, 5]], x[k], y[k], scale)
                     for k in range(len(m))))


def ref_true_path(poses):  # egoframe.control.true_path
    poses = np.asarray(poses, dtype=np.float64)
    heads = np.array([heading_of(quat_to_matrix(p[3:7])) for p in poses])
    yaw = np.concatenate([[0.0], np.cumsum(np.angle(np.exp(1j * np.diff(heads))))])
    c, s = np.cos(heads[0]), np.sin(heads[0])
    d = poses[:, :2] - poses[0, :2]
    return np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], yaw], axis=1)


def ref_net_motion(poses):  # egoframe.control.net_motion
    poses = np.asarray(poses, dtype=np.float64)
    d = motion_target(poses[0], poses[-1])
    heads = np.array([heading_of(quat_to_matrix(p[3:7])) for p in poses])
    steps = np.angle(np.exp(1j * np.diff(heads)))
    return float(d[0]), float(d[1]), float(np.sum(steps))


def ref_start_frame_path(poses):  # egoframe.stages.control.start_frame_path
    psi = heading_of(quat_to_matrix(poses[0, 3:7]))
    c, s = np.cos(psi), np.sin(psi)
    d = poses[:, :2] - poses[0, :2]
    return np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], axis=1)


def ref_start_to_world(pose0, xy):  # egoframe.render.start_to_world
    psi = heading_of(quat_to_matrix(pose0[3:7]))
    c, s = np.cos(psi), np.sin(psi)
    xy = np.asarray(xy, np.float64)
    return pose0[:2] + np.stack([c * xy[:, 0] - s * xy[:, 1], s * xy[:, 0] + c * xy[:, 1]], axis=1)


class RefTracker:  # egoframe.stages.gait._Tracker
    def __init__(self, pose0, task, scale=1.0):
        self.task, self.scale = task, float(scale)
        psi = heading_of(quat_to_matrix(pose0[3:7]))
        c, s = math.cos(psi), math.sin(psi)
        self.H = np.array([[c, s], [-s, c]])
        self.p0 = np.asarray(pose0[:2], np.float64)
        self.last = self.p0.copy()
        self.reward = 0.0
        self.yaw = 0.0

    def step(self, obs):
        from egoframe.gait_objective import task_step_reward

        p = np.asarray(obs.base_pose[:2], np.float64)
        x, y = self.H @ (self.last - self.p0)
        dx, dy = self.H @ (p - self.last)
        self.last = p
        m = np.asarray(obs.motion, np.float64)
        dyaw = float(m[5])
        self.yaw += dyaw
        if self.task is not None:
            self.reward += task_step_reward(self.task, [dx, dy, m[2], m[3], m[4], dyaw], x, y, self.scale)

    @property
    def displacement(self):
        return self.H @ (self.last - self.p0)


# ------------------------------------------------------------------ inputs
def random_motions(rng, shape, big=False):
    m = rng.normal(0.0, 1.0, size=(*shape, 6)) * (np.array([0.5, 0.5, 0.1, 0.3, 0.3, 2.0]) if big else
                                                  np.array([0.01, 0.03, 0.003, 0.02, 0.02, 0.1]))
    return m


def random_poses(rng, n, tilt=0.3):
    """(n, 7) world poses: a random walk with turns and some roll/pitch."""
    out = []
    x = y = yaw = 0.0
    x, y, yaw = rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-np.pi, np.pi)
    for _ in range(n):
        yaw += rng.normal(0, 0.4)
        x += rng.normal(0, 0.05)
        y += rng.normal(0, 0.05)
        axis = np.array([rng.normal(0, tilt), rng.normal(0, tilt), 1.0])
        axis /= np.linalg.norm(axis)
        q = np.concatenate([[np.cos(yaw / 2)], np.sin(yaw / 2) * axis])
        out.append(np.concatenate([[x, y, 0.2 + rng.normal(0, 0.01)], q]))
    return np.array(out)


def fake_rollout(seed, steps=40):
    """Observations of a turning gait on the kinematic fake world (poses and true motions)."""
    sim, gait = FakeSim(), FakeGait()
    gait.params = np.array([0.2, 0.3])
    obs = [sim.reset(seed)]
    rng = np.random.default_rng(seed)
    for t in range(steps):
        obs.append(sim.step(np.clip(gait.action(t) + rng.normal(0, 0.3, 12), -1, 1)))
    return obs


SEEDS = range(8)


# ------------------------------------------------------------------ the convention
def test_the_convention_y_forward_x_right_yaw_to_the_left():
    # a body turned 90° counter-clockwise (to the left) has heading +π/2 and faces world −x
    q = yaw_quat(np.pi / 2)
    assert heading_of(quat_to_matrix(q)) == pytest.approx(np.pi / 2)
    assert planar.heading(np.concatenate([[0, 0, 0], q])) == pytest.approx(np.pi / 2)
    assert planar.to_outer(0.0, 1.0, np.pi / 2) == pytest.approx((-1.0, 0.0))  # forward → world −x
    assert planar.to_outer(1.0, 0.0, np.pi / 2) == pytest.approx((0.0, 1.0))  # right → world +y
    # one step forward, then a quarter turn left, then one step forward: ends ahead and to the left
    path = planar.integrate(np.array([[0, 1, 0, 0, 0, np.pi / 2], [0, 1, 0, 0, 0, 0.0]]))
    np.testing.assert_allclose(path, [[0, 0, 0], [0, 1, np.pi / 2], [-1, 1, np.pi / 2]], atol=1e-12)
    # the same path, measured from world poses by motion_target, gives the same steps
    poses = np.array([[0, 0, 0, *yaw_quat(0)], [0, 1, 0, *yaw_quat(np.pi / 2)], [-1, 1, 0, *yaw_quat(np.pi / 2)]], float)
    np.testing.assert_allclose(step_motions(poses)[:, [0, 1, 5]], [[0, 1, np.pi / 2], [0, 1, 0]], atol=1e-12)
    np.testing.assert_allclose(planar.start_frame_path(poses), path, atol=1e-12)
    assert planar.advance(0.0, 0.0, np.pi / 2, 0.0, 1.0, 0.1) == pytest.approx((-1.0, 0.0, np.pi / 2 + 0.1))


def test_numpy_and_math_trigonometry_agree_bit_for_bit():
    """planar uses np.cos/np.sin where goto's reward and the gait objective used math.cos/math.sin."""
    a = np.random.default_rng(0).uniform(-8, 8, 20000)
    assert np.array_equal(np.cos(a), [math.cos(v) for v in a]) and np.array_equal(np.sin(a), [math.sin(v) for v in a])
    assert all(np.cos(float(v)) == math.cos(float(v)) and np.sin(float(v)) == math.sin(float(v)) for v in a[:2000])


# ------------------------------------------------------------------ round trips and consistency
@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("big", [False, True])
def test_integrate_then_relative_gives_back_the_steps(seed, big):
    m = random_motions(np.random.default_rng(seed), (int(5 + 7 * seed),), big=big)
    path = planar.integrate(m)
    assert path.shape == (len(m) + 1, 3) and np.array_equal(path[0], [0, 0, 0])
    np.testing.assert_allclose(planar.relative(path), m[:, [0, 1, 5]], atol=1e-9)
    np.testing.assert_allclose(planar.compose(m)[[0, 1, 5]], path[-1], atol=1e-9)  # k steps as one motion
    # integrating one step at a time with advance walks the same path
    pose = (0.0, 0.0, 0.0)
    for k in range(len(m)):
        pose = planar.advance(*pose, m[k, 0], m[k, 1], m[k, 5])
        np.testing.assert_allclose(pose, path[k + 1], atol=1e-9)


@pytest.mark.parametrize("seed", SEEDS)
def test_world_poses_round_trip_through_the_start_frame(seed):
    poses = random_poses(np.random.default_rng(seed), 30)
    path = planar.start_frame_path(poses)
    np.testing.assert_allclose(planar.from_start_frame(poses[0], path[:, :2]), poses[:, :2], atol=1e-12)
    # the start-frame path of level poses and the composition of their step motions agree
    level = np.array([np.concatenate([p[:3], yaw_quat(planar.heading(p))]) for p in poses])
    np.testing.assert_allclose(planar.integrate(step_motions(level))[:, :2], planar.start_frame_path(level)[:, :2], atol=1e-9)


def test_empty_and_single_step_inputs():
    assert np.array_equal(planar.integrate(np.zeros((0, 6))), np.zeros((1, 3)))
    assert planar.relative(np.zeros((1, 3))).shape == (0, 3)
    m = np.array([[0.1, 0.2, 0.0, 0.0, 0.0, 0.3]])
    np.testing.assert_array_equal(planar.compose(m), m[0])
    assert planar.start_frame_path(random_poses(np.random.default_rng(0), 1)).tolist() == [[0.0, 0.0, 0.0]]


# ------------------------------------------------------------------ byte-for-byte agreement with the old code
@pytest.mark.parametrize("seed", SEEDS)
def test_advance_is_task_state_advance_and_the_planners_integration(seed):
    from egoframe.control import make_score_fn

    rng = np.random.default_rng(seed)
    m = random_motions(rng, (64,), big=bool(seed % 2))
    st = TaskState(*rng.normal(0, 1, 2), float(rng.uniform(-4, 4)))
    x, y, yaw = planar.advance(np.full(64, st.x), np.full(64, st.y), np.full(64, st.yaw), m[:, 0], m[:, 1], m[:, 5])
    rx, ry, ryaw = ref_integrate_states(st, m)
    assert np.array_equal(x, rx) and np.array_equal(y, ry) and np.array_equal(yaw, ryaw)
    x2, y2, yaw2 = planar.advance(x, y, yaw, m[::-1, 0], m[::-1, 1], m[::-1, 5])
    assert all(np.array_equal(a, b) for a, b in zip((x2, y2, yaw2), ref_integrate_states(st, m[::-1], rx, ry, ryaw), strict=True))
    for k in range(8):  # TaskState.advance (scalars)
        a = st.advance(m[k])
        b = planar.advance(st.x, st.y, st.yaw, float(m[k, 0]), float(m[k, 1]), float(m[k, 5]))
        assert (a.x, a.y, a.yaw) == b

    # the planner's multi-step score integrates with advance: the same as with the old integration
    from egoframe_tasks.tasks import Goto

    class Model:
        def predict(self, a):
            return np.asarray(a, np.float64)[:, :6] * [0.05, 0.05, 0, 0, 0, 0.3]

    task = Goto()
    seqs = rng.uniform(-1, 1, size=(16, 4, 12))
    got = make_score_fn(Model(), task, st)(seqs)
    total, xs = np.zeros(16), (None, None, None)
    for h in range(4):
        mo = Model().predict(seqs[:, h])
        r = task.reward(mo, st) if h == 0 else np.concatenate([task.reward(mo[i:i + 1], TaskState(xs[0][i], xs[1][i], xs[2][i]))
                                                              for i in range(16)])
        total += r
        xs = ref_integrate_states(st, mo, *xs)
    assert np.array_equal(got, total)


@pytest.mark.parametrize("seed", SEEDS)
def test_goto_reward_agrees_with_its_old_integration(seed):
    from egoframe_tasks.config import GotoConfig
    from egoframe_tasks.tasks import Goto

    rng = np.random.default_rng(seed)
    task = Goto(GotoConfig(distance=float(rng.uniform(0.5, 3)), bearing=float(rng.uniform(-180, 180))))
    m = random_motions(rng, (50,), big=bool(seed % 2))
    for state in (TaskState(), TaskState(*rng.normal(0, 1, 2), float(rng.uniform(-4, 4))),
                  TaskState(np.float64(rng.normal()), np.float64(rng.normal()), np.float64(rng.uniform(-9, 9)))):
        assert np.array_equal(task.reward(m, state), ref_goto_reward(task, m, state))


@pytest.mark.parametrize("seed", SEEDS)
def test_compose_is_the_old_span_composition(seed):
    from egoframe.learn.span import compose_planar

    rng = np.random.default_rng(seed)
    for shape in [(3,), (40, 3), (25, 1), (10, 8), (7, 9), (5, 17), (2, 3, 5)]:
        m = random_motions(rng, shape, big=bool(seed % 2))
        assert np.array_equal(planar.compose(m), ref_compose_planar(m))
        assert np.array_equal(compose_planar(m), ref_compose_planar(m))


@pytest.mark.parametrize("seed", SEEDS)
def test_the_regait_objective_is_unchanged(seed):
    from egoframe_tasks.config import GotoConfig, TaskConfig
    from egoframe_tasks.tasks import Forward, Goto, SidestepLeft, TurnLeft

    from egoframe.stages.adapt.regait import objective_of_motions

    rng = np.random.default_rng(seed)
    tasks = [Forward(), Forward(TaskConfig(heading_weight=0.5)), TurnLeft(), SidestepLeft(), Goto(GotoConfig(distance=1.0, bearing=30.0))]
    for T in (0, 1, 7, 60):
        m = random_motions(rng, (T,), big=bool(seed % 2))
        for task in tasks:
            assert objective_of_motions(m, task) == ref_objective_of_motions(m, task)
    obs = fake_rollout(seed)
    truth = step_motions(np.stack([o.base_pose for o in obs]))
    for task in tasks:
        assert objective_of_motions(truth, task, 1.0) == ref_objective_of_motions(truth, task, 1.0)


@pytest.mark.parametrize("seed", SEEDS)
def test_paths_from_world_poses_are_unchanged(seed):
    from egoframe.control import net_motion, true_path
    from egoframe.render import start_to_world
    from egoframe.stages.control import start_frame_path

    rng = np.random.default_rng(seed)
    for poses in (random_poses(rng, 40), random_poses(rng, 2, tilt=0.0), np.stack([o.base_pose for o in fake_rollout(seed)])):
        assert np.array_equal(true_path(poses), ref_true_path(poses))
        assert np.array_equal(planar.start_frame_path(poses), ref_true_path(poses))
        assert net_motion(poses) == ref_net_motion(poses)
        assert np.array_equal(start_frame_path(poses), ref_start_frame_path(poses))
        xy = rng.normal(0, 2, size=(30, 2))
        assert np.array_equal(start_to_world(poses[0], xy), ref_start_to_world(poses[0], xy))
        assert np.array_equal(planar.from_start_frame(poses[0], xy), ref_start_to_world(poses[0], xy))


@pytest.mark.parametrize("seed", SEEDS)
def test_the_gait_objective_tracker_is_unchanged(seed):
    from egoframe_tasks.config import GotoConfig
    from egoframe_tasks.tasks import Forward, Goto, TurnRight

    from egoframe.stages.gait import _Tracker

    obs = fake_rollout(seed)
    for task in (None, Forward(), TurnRight(), Goto(GotoConfig(distance=0.7, bearing=-60.0))):
        new, ref = _Tracker(np.asarray(obs[0].base_pose), task, 50.0), RefTracker(np.asarray(obs[0].base_pose), task, 50.0)
        assert np.array_equal(new.H, ref.H)
        for o in obs[1:]:
            new.step(o)
            ref.step(o)
            assert new.reward == ref.reward and new.yaw == ref.yaw
        assert np.array_equal(new.displacement, ref.displacement)
