"""Contract suite for Simulator plugins: ``check_simulator(factory)``.

Usable by third parties from pytest::

    from egoframe.testing.simulator import check_simulator

    def test_my_sim():
        check_simulator(lambda: MySimulator(MyConfig()))

``factory()`` must return a fresh, un-reset simulator each call; a
``("simulator", name, config)`` tuple is built through the registry instead. Every check
raises ``AssertionError`` with a message naming what failed.
"""

from __future__ import annotations

import pickle
from collections.abc import Callable

import numpy as np

from ..interfaces import Simulator
from ..records import Observation, motion_target


def check_observation(sim: Simulator, obs: Observation, where: str = "") -> None:
    """Shapes, dtypes and finiteness of one observation."""
    H, W = sim.frame_shape
    assert isinstance(obs, Observation), f"{where}: expected an Observation, got {type(obs).__name__}"
    assert obs.frames.dtype == np.uint8, f"{where}: frames dtype {obs.frames.dtype}, want uint8"
    assert obs.frames.shape == (sim.frames_per_step, H, W), f"{where}: frames shape {obs.frames.shape}, want {(sim.frames_per_step, H, W)}"
    assert obs.imu.dtype == np.float32, f"{where}: imu dtype {obs.imu.dtype}, want float32"
    assert obs.imu.shape == (sim.imu_samples_per_step, 6), f"{where}: imu shape {obs.imu.shape}, want {(sim.imu_samples_per_step, 6)}"
    assert obs.joint_positions.shape == (sim.n_joints,), f"{where}: joint_positions shape {obs.joint_positions.shape}"
    assert obs.base_pose.shape == (7,), f"{where}: base_pose shape {obs.base_pose.shape}"
    assert obs.motion.shape == (6,), f"{where}: motion shape {obs.motion.shape}"
    for name in ("imu", "joint_positions", "base_pose", "motion"):
        assert np.isfinite(getattr(obs, name)).all(), f"{where}: {name} has NaN/inf (unstable={obs.unstable})"
    q = obs.base_pose[3:7]
    if not obs.unstable:
        assert abs(np.linalg.norm(q) - 1) < 1e-6, f"{where}: base_pose quaternion not unit: {q}"


def _rollout(sim: Simulator, seed: int, actions: np.ndarray) -> list[Observation]:
    out = [sim.reset(seed)]
    for a in actions:
        o = sim.step(a)
        out.append(o)
        if o.done:
            break
    return out


def _same(a: list[Observation], b: list[Observation]) -> bool:
    if len(a) != len(b):
        return False
    for x, y in zip(a, b):
        for name in ("frames", "imu", "joint_positions", "base_pose", "motion"):
            if not np.array_equal(getattr(x, name), getattr(y, name)):
                return False
    return True


def _differs(a: list[Observation], b: list[Observation]) -> bool:
    n = min(len(a), len(b))
    return any(not np.allclose(a[i].base_pose, b[i].base_pose, atol=1e-7) or
               not np.allclose(a[i].joint_positions, b[i].joint_positions, atol=1e-7) for i in range(n)) or len(a) != len(b)


def check_simulator(factory: Callable[[], Simulator] | tuple, *, steps: int = 6, seed: int = 7,
                    bad_configs: Callable[[], object] | None = None) -> None:
    """Run the Simulator contract.

    * the simulator is picklable before its first reset;
    * reset/step observations have the declared shapes and dtypes (frames uint8 F×H×W,
      IMU S×6 finite float32, joint positions n_joints) and nothing non-finite;
    * each step's ``motion`` is the move between the previous observation's ``base_pose`` and
      its own (so the reset pose is the settled pose the first step starts from);
    * actions are normalised: out-of-range and non-finite actions are accepted (clipped);
      a wrongly sized action raises;
    * determinism: the same seed and actions give identical arrays;
    * the knobs are honoured: friction, torque limit and position noise change the motion;
      ``step_hook`` is called once per step and ``frame_hook`` once per frame;
    * reset after an episode ended works;
    * ``bad_configs()``, when given, must raise (a clear configuration error).
    """
    if isinstance(factory, tuple):  # (kind, name, config) resolved through the registry
        from .config import make_factory

        factory = make_factory(*factory)
    sim = factory()
    assert isinstance(sim, Simulator), f"factory returned {type(sim).__name__}, not a Simulator"
    blob = pickle.dumps(sim)
    sim2 = pickle.loads(blob)
    assert isinstance(sim2, type(sim)), "unpickled simulator has another type"
    n = sim.n_joints
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1, 1, (steps, n)) * 0.5

    obs = sim.reset(seed)
    check_observation(sim, obs, "reset")
    assert not obs.unstable, "reset: the settled robot is flagged unstable"
    assert np.allclose(obs.motion, 0), "reset: motion must be zeros"
    run1 = [obs]
    for t, a in enumerate(actions):
        o = sim.step(a)
        check_observation(sim, o, f"step {t}")
        prev = run1[-1]
        if not (o.unstable or prev.unstable):
            # the motion label is the move between consecutive poses: the reset pose must be
            # where the robot is when the first step starts (after any settling), not its spawn pose
            between = motion_target(prev.base_pose, o.base_pose)
            assert np.allclose(between, o.motion, atol=1e-6), (
                f"step {t}: motion {np.round(o.motion, 6)} is not the move between the previous observation's base_pose "
                f"and this one's ({np.round(between, 6)}){' — is reset() reporting the pose from before settling?' if t == 0 else ''}")
        run1.append(o)
        if o.done:
            break
    # extreme actions are clipped, never crash
    o = sim.step(np.full(n, 5.0))
    check_observation(sim, o, "step with action 5.0")
    o = sim.step(np.full(n, np.nan))
    check_observation(sim, o, "step with NaN action")
    try:
        sim.step(np.zeros(n + 1))
    except (ValueError, TypeError):
        pass
    else:
        raise AssertionError("a wrongly sized action must raise ValueError")

    # determinism (same object and a fresh unpickled copy)
    run2 = _rollout(sim, seed, actions[: len(run1) - 1])
    assert _same(run1, run2), "same seed and actions on the same simulator gave different observations"
    run3 = _rollout(sim2, seed, actions[: len(run1) - 1])
    assert _same(run1, run3), "a pickled copy gave different observations for the same seed and actions"

    # knobs
    base = _rollout(sim, seed, actions)
    sim.knobs.friction = 0.05
    slippery = _rollout(sim, seed, actions)
    sim.knobs.reset()
    assert _differs(base, slippery), "knobs.friction had no effect"
    sim.knobs.torque_limit = 0.05
    weak = _rollout(sim, seed, actions)
    sim.knobs.reset()
    assert _differs(base, weak), "knobs.torque_limit had no effect"
    sim.knobs.torque_scale = 0.03
    weak = _rollout(sim, seed, actions)
    sim.knobs.reset()
    assert _differs(base, weak), "knobs.torque_scale had no effect"
    sim.knobs.position_noise_std = 0.3
    noisy = _rollout(sim, seed, actions)
    noisy2 = _rollout(sim, seed, actions)
    sim.knobs.reset()
    assert _differs(base, noisy), "knobs.position_noise_std had no effect"
    assert _same(noisy, noisy2), "position noise is not deterministic under the reset seed"

    # hooks
    calls = {"step": [], "frame": 0}

    def step_hook(i):
        calls["step"].append(i)

    def frame_hook(frame, step, index):
        calls["frame"] += 1
        return np.zeros_like(frame)

    sim.step_hook, sim.frame_hook = step_hook, frame_hook
    sim.reset(seed)
    calls["frame"] = 0
    o = sim.step(actions[0])
    sim.step_hook = sim.frame_hook = None
    assert calls["step"] == [0], f"step_hook must be called once with step index 0, got {calls['step']}"
    assert calls["frame"] == sim.frames_per_step, f"frame_hook called {calls['frame']} times, want {sim.frames_per_step}"
    assert not o.frames.any(), "frames returned by frame_hook were not used"

    # reset after done
    sim.reset(seed + 1)
    for _ in range(3):
        sim.step(rng.uniform(-1, 1, n))
    again = sim.reset(seed)
    assert np.array_equal(again.base_pose, run1[0].base_pose), "reset after an episode does not restore the start"
    sim.close()

    if bad_configs is not None:
        try:
            bad_configs()
        except Exception as exc:  # noqa: BLE001
            assert str(exc), "the configuration error has no message"
        else:
            raise AssertionError("bad_configs() did not raise")
