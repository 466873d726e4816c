"""The one episode loop (egoframe.rollout.run_steps): run_episode and run_control_episode run on it and
give exactly what their own loops gave (kept here, verbatim, as references)."""

from __future__ import annotations

import numpy as np
import pytest

from egoframe.control import MPCController, OpenLoopController, SensedObservation, net_motion, run_control_episode, true_path
from egoframe.randomization import RandomizationSchedule
from egoframe.records import EpisodeRecord
from egoframe.rollout import StepController, run_episode, run_steps
from egoframe.seeding import rng_for

from .control_fakes import FakeFriction, FakeGait, FakeModel, FakeModelConfig, FakeSim, FakeSimConfig


# ------------------------------------------------------------------ the loops run_steps replaced
def ref_run_episode(sim, schedule, policy, *, seed, max_steps, texture_name="", texture_seed=0, episode_index=0, keep_observations=True):
    if schedule is not None:
        schedule.begin_episode(int(seed))
    obs = sim.reset(int(seed))
    observations = [obs]
    actions = []
    fell = unstable = False
    for t in range(int(max_steps)):
        a = np.clip(np.asarray(policy(t, obs), dtype=np.float64), -1.0, 1.0)
        obs = sim.step(a)
        actions.append(a)
        if keep_observations:
            observations.append(obs)
        if obs.done:
            fell, unstable = bool(obs.fallen), bool(obs.unstable)
            break
    if not keep_observations and actions:
        observations.append(obs)
    record = EpisodeRecord(episode=int(episode_index), seed=int(seed), texture=texture_name, texture_seed=int(texture_seed),
                           steps=len(actions), fell=fell, unstable=unstable, draws=tuple(schedule.draws) if schedule is not None else ())
    return observations, actions, record


def ref_run_control_episode(sim, schedule, controller, gait, *, seed, steps, task, texture=None, episode=0, record_frames=False,
                            on_step=None):
    if texture is not None:
        sim.set_texture(texture)
    if schedule is not None:
        schedule.begin_episode(seed)
    obs = sim.reset(seed)
    n_joints = int(getattr(sim, "n_joints", 12))
    poses = [np.array(obs.base_pose, dtype=np.float64)]
    frames = [np.array(obs.frames)] if record_frames else None
    controller.start_episode()
    controller.observe(SensedObservation(obs), np.zeros(n_joints))
    estimates = [controller.estimate]
    rng = rng_for(seed, "control", "planner")
    H = max(int(controller.horizon), 1)
    actions, plan_s = [], []
    fell = unstable = False
    for t in range(steps):
        nominal = np.stack([np.asarray(gait.action(t + h), dtype=np.float64) for h in range(H)])
        controller.last_plan_seconds = float("nan")
        action = np.asarray(controller.act(t, nominal, rng), dtype=np.float64)
        if action.shape != (n_joints,) or not np.all(np.isfinite(action)):
            raise ValueError(f"controller {controller.name} returned an invalid action of shape {action.shape}")
        action = np.clip(action, -1.0, 1.0)
        obs = sim.step(action)
        actions.append(action)
        plan_s.append(controller.last_plan_seconds)
        poses.append(np.array(obs.base_pose, dtype=np.float64))
        if record_frames:
            frames.append(np.array(obs.frames))
        estimates.append(controller.estimate)
        if on_step is not None:
            on_step(t)
        if obs.done:
            fell, unstable = bool(obs.fallen), bool(obs.unstable)
            break
        controller.observe(SensedObservation(obs), action)
    poses_a = np.stack(poses)
    scored = poses_a[:-1] if unstable and len(poses_a) > 1 else poses_a
    x, y, yaw = net_motion(scored)
    measure = getattr(task, "episode_metrics", None)
    metrics = {k: float(v) for k, v in (measure(x, y, yaw, path=true_path(scored)) if measure is not None else {}).items()}
    return dict(steps=len(actions), fell=fell, unstable=unstable, x=x, y=y, yaw=yaw, score=float(task.score(x, y, yaw)), poses=poses_a,
                actions=np.stack(actions) if actions else np.zeros((0, n_joints)), estimates=np.asarray(estimates, dtype=np.float64),
                plan_seconds=np.asarray(plan_s, dtype=np.float64), frames=np.stack(frames) if record_frames else None, metrics=metrics)


# ------------------------------------------------------------------ helpers
def same_obs(a, b):
    return all(np.array_equal(getattr(a, f), getattr(b, f)) for f in ("frames", "imu", "joint_positions", "base_pose", "motion")) \
        and (a.fallen, a.unstable) == (b.fallen, b.unstable)


def schedule_for(sim):
    return RandomizationSchedule(sim, [FakeFriction()])


class Recorder(StepController):
    def __init__(self):
        self.calls = []

    def start(self, obs):
        self.calls.append(("start",))

    def act(self, t, obs):
        self.calls.append(("act", t))
        return np.full(12, 3.0 if t % 2 else -0.5)  # out of range on odd steps: the loop clips

    def stepped(self, t, obs, action):
        self.calls.append(("stepped", t, float(action.max()), bool(obs.done)))


# ------------------------------------------------------------------ tests
def test_run_steps_calls_the_controller_in_order_clips_and_stops_on_done():
    rec = Recorder()
    done = run_steps(FakeSim(FakeSimConfig(fall_at=3)), rec, seed=1, max_steps=10)
    assert rec.calls == [("start",), ("act", 0), ("stepped", 0, -0.5, False), ("act", 1), ("stepped", 1, 1.0, False),
                         ("act", 2), ("stepped", 2, -0.5, True)]
    assert len(done.actions) == 3 and done.fell and not done.unstable and done.last.fallen
    assert all(a.dtype == np.float64 and np.abs(a).max() <= 1.0 for a in done.actions)


@pytest.mark.parametrize("keep", [True, False])
@pytest.mark.parametrize("fall_at", [-1, 4])
@pytest.mark.parametrize("randomize", [False, True])
def test_run_episode_is_unchanged(keep, fall_at, randomize):
    gait = FakeGait()
    outs = []
    for fn in (run_episode, ref_run_episode):
        sim = FakeSim(FakeSimConfig(fall_at=fall_at))
        rng = np.random.default_rng(3)
        outs.append(fn(sim, schedule_for(sim) if randomize else None, lambda t, o, rng=rng: gait.action(t) + rng.normal(0, 0.8, 12),
                       seed=np.int64(7), max_steps=9, texture_name="t", texture_seed=2, episode_index=4, keep_observations=keep))
    (o1, a1, r1), (o2, a2, r2) = outs
    assert r1 == r2 and len(o1) == len(o2) and len(a1) == len(a2)
    assert all(same_obs(x, y) for x, y in zip(o1, o2, strict=True))
    assert all(np.array_equal(x, y) for x, y in zip(a1, a2, strict=True))


def mpc_controller(yaw_bias=0.0, horizon=1, score_on="step"):
    from egoframe_mpc.config import MPCConfig
    from egoframe_mpc.planner import SamplingMPC

    return MPCController(FakeModel(FakeModelConfig(yaw_bias=yaw_bias)), SamplingMPC(MPCConfig(mode="greedy" if horizon == 1 else "cem", horizon=horizon, candidates=16)),
                         _task("goto"), name="mpc+fake", score_on=score_on)


def _task(name):
    from egoframe_tasks.tasks import Forward, Goto, TurnLeft

    return {"forward": Forward, "goto": Goto, "turn_left": TurnLeft}[name]()


@pytest.mark.parametrize("make", [lambda: OpenLoopController(), lambda: mpc_controller(), lambda: mpc_controller(0.05, horizon=3)],
                         ids=["open_loop", "mpc", "mpc-h3"])
@pytest.mark.parametrize("fall_at", [-1, 5])
@pytest.mark.parametrize("task", ["goto", "turn_left"])
def test_run_control_episode_is_unchanged(make, fall_at, task):
    results, steps_seen = [], []
    for fn in (run_control_episode, ref_run_control_episode):
        sim = FakeSim(FakeSimConfig(fall_at=fall_at))
        seen: list[int] = []
        res = fn(sim, schedule_for(sim), make(), FakeGait(), seed=11, steps=12, task=_task(task), texture="tex", episode=2,
                 record_frames=True, on_step=seen.append)
        results.append(res if isinstance(res, dict) else {k: getattr(res, k) for k in results_keys()})
        steps_seen.append(seen)
    new, ref = results
    assert steps_seen[0] == steps_seen[1]
    for k in results_keys():
        a, b = new[k], ref[k]
        if isinstance(a, np.ndarray):
            assert np.array_equal(a, b, equal_nan=True), k
        else:
            assert a == b, k


def results_keys():
    return ("steps", "fell", "unstable", "x", "y", "yaw", "score", "poses", "actions", "estimates", "frames", "metrics")


def test_an_invalid_controller_action_is_refused_as_before():
    class Bad(OpenLoopController):
        def act(self, t, nominal, rng):
            return np.full(12, np.nan)

    with pytest.raises(ValueError, match="invalid action"):
        run_control_episode(FakeSim(), None, Bad(), FakeGait(), seed=1, steps=3, task=_task("forward"))
