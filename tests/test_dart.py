"""The ``dart`` simulator: contract suite, standing, robustness, damage, URDF, IMU, camera mount."""

import math

import numpy as np
import pytest

pytest.importorskip("dartpy")

from egoframe.config import structure_or_raise  # noqa: E402
from egoframe.errors import ConfigError  # noqa: E402
from egoframe.registry import Registry  # noqa: E402
from egoframe.testing.simulator import check_simulator  # noqa: E402
from egoframe_dart.config import CameraConfig, DamageConfig, DartConfig, ImuConfig, ShankScale, WeakMotor  # noqa: E402
from egoframe_dart.simulator import DartSimulator  # noqa: E402

from tests.urdf_quad import write_urdf  # noqa: E402

NOCAM = CameraConfig(enabled=False)


def test_contract_suite():
    def bad():
        structure_or_raise({"kv": -1, "colision_detector": "dart"}, DartConfig)

    check_simulator(lambda: DartSimulator(DartConfig(settle_substeps=60)), steps=4, bad_configs=bad)


def test_registered_through_entry_point():
    reg = Registry.from_entry_points()
    sim = reg.build("simulator", "dart", {"substeps": 30, "frame_substeps": [10, 20, 30], "camera": {"width": 64, "height": 48}})
    obs = sim.reset(0)
    assert obs.frames.shape == (3, 48, 64) and obs.imu.shape == (30, 6)
    assert sim.control_dt == pytest.approx(30 / 240)
    check_simulator(("simulator", "dart", {"settle_substeps": 30, "camera": {"width": 32, "height": 32}}), steps=2)
    with pytest.raises(ConfigError, match="collision_detector"):
        reg.build("simulator", "dart", {"colision_detector": "dart"})
    with pytest.raises(ConfigError, match="frame_substeps"):
        reg.build("simulator", "dart", {"substeps": 30})


def test_standing_10s_drift_and_torque_limits():
    sim = DartSimulator(DartConfig(camera=NOCAM, measure_torques=True, imu=ImuConfig(preset="ideal")))
    o0 = sim.reset(0)
    peak = 0.0
    for _ in range(40):  # 10 s
        o = sim.step(np.zeros(12))
        peak = max(peak, o.info["peak_torque_ratio"])
        assert not o.done
    drift = np.linalg.norm(o.base_pose[:3] - o0.base_pose[:3])
    assert drift < 0.01, drift
    assert 0 < peak <= 1.0 + 1e-6, peak
    # a standing robot's IMU reads gravity up and no rotation
    assert np.allclose(o.imu[:, 3:].mean(axis=0), [0, 0, 9.81], atol=0.05)
    assert np.abs(o.imu[:, :3]).max() < 1e-2
    assert np.abs(o.joint_positions).max() < 0.02  # action 0 is the neutral pose


def test_random_actions_never_give_nan():
    sim = DartSimulator(DartConfig(camera=NOCAM, settle_substeps=30))
    rng = np.random.default_rng(0)
    sim.reset(0)
    episodes, steps = 1, 0
    for _ in range(400):
        o = sim.step(rng.uniform(-1, 1, 12))
        steps += 1
        for name in ("imu", "joint_positions", "base_pose", "motion"):
            assert np.isfinite(getattr(o, name)).all()
        if o.done or steps >= 100:
            sim.reset(episodes)
            episodes += 1
            steps = 0


def test_unstable_physics_is_flagged_not_raised():
    sim = DartSimulator(DartConfig(camera=CameraConfig(width=32, height=32)))
    sim.reset(0)
    sk = sim._robot.skeleton
    v = sk.getVelocities()
    v[6] = np.nan
    sk.setVelocities(v)
    o = sim.step(np.zeros(12))
    assert o.unstable and o.done
    for name in ("imu", "joint_positions", "base_pose", "motion"):
        assert np.isfinite(getattr(o, name)).all()
    assert sim.step(np.zeros(12)).unstable  # stays flagged until reset
    assert not sim.reset(1).unstable


def test_fall_detection():
    sim = DartSimulator(DartConfig(camera=NOCAM))
    sim.reset(0)
    a = np.zeros(12)
    a[[0, 1, 2]] = [-1, 1, -1]  # left-hind leg: inward, forward, straight...
    a[[3, 4, 5]] = [-1, -1, -1]
    fell = False
    for _ in range(30):
        a = -a
        o = sim.step(np.where(np.arange(12) < 6, a, 1.0))
        if o.fallen:
            fell = True
            break
    roll_pitch = o.info["tilt_max"]
    assert fell == (roll_pitch > math.radians(30))


def test_damage_variants():
    intact = DartSimulator(DartConfig(camera=NOCAM))
    intact.reset(0)
    short = DartSimulator(DartConfig(camera=NOCAM, damage=DamageConfig(shank_scale=ShankScale(leg=3, factor=0.5))))
    short.reset(0)
    m_i = intact._robot.skeleton.getMass()
    m_s = short._robot.skeleton.getMass()
    assert m_s == pytest.approx(m_i - 0.5 * 0.07)
    shank = short._robot.skeleton.getBodyNode("right_hind_shank")
    # inertia of a 0.09 m x 0.025 m x 0.025 m box of 0.035 kg about its COM
    inertia = shank.getInertia().getMoment()
    assert inertia[0, 0] == pytest.approx(0.035 / 12 * (0.025**2 + 0.09**2))
    # the shortened right-hind foot no longer reaches the ground at the neutral pose
    short.step(np.zeros(12))

    def foot_z(sim, leg, length):
        name = ("left_hind", "left_front", "right_front", "right_hind")[leg] + "_shank"
        M = sim._robot.skeleton.getBodyNode(name).getWorldTransform().matrix()
        return (M @ np.array([0, 0, -length, 1.0]))[2]

    assert foot_z(short, 3, 0.09) > 0.05
    assert all(abs(foot_z(short, leg, 0.18) - 0.015) < 0.005 for leg in range(3))

    frozen = DartSimulator(DartConfig(camera=NOCAM, damage=DamageConfig(frozen_joint=4)))
    frozen.reset(0)
    for _ in range(3):
        o = frozen.step(np.full(12, 0.8))
    assert abs(o.joint_positions[4]) < 1e-3 and abs(o.joint_positions[1] - 0.8 * math.pi / 3) < 0.3

    def run(cfg):
        s = DartSimulator(cfg)
        s.reset(0)
        for _ in range(4):
            o = s.step(np.full(12, -0.6))  # straighten the knees: lifts the body
        return o.joint_positions, s

    weak, s = run(DartConfig(camera=NOCAM, damage=DamageConfig(weak_motor=WeakMotor(joint=2, factor=0.0))))
    assert s._robot.joints[2].getForceUpperLimit(0) == 0.0
    ok, _ = run(DartConfig(camera=NOCAM))
    assert abs(weak[2] - ok[2]) > 0.05 and np.allclose(np.delete(weak, 2)[1::3], np.delete(ok, 2)[1::3], atol=0.05)


def test_non_builtin_urdf_loads_and_steps(tmp_path):
    urdf = tmp_path / "other_quad.urdf"
    joints = write_urdf(urdf)
    cfg = DartConfig(urdf=str(urdf), joint_map=tuple(joints), camera_link="cam",
                     camera=CameraConfig(position=(0, 0, 0), width=48, height=48))
    check_simulator(lambda: DartSimulator(cfg), steps=3)
    sim = DartSimulator(cfg)
    o0 = sim.reset(0)
    assert o0.base_pose[2] > 0.1  # stands on its legs
    for _ in range(4):
        o = sim.step(np.ones(12))
    # position limits are enforced (knee limit 0.3 < the 1.047 target)
    assert np.all(o.joint_positions[2::3] <= 0.3 + 0.02)
    with pytest.raises(ConfigError, match="lh_knee"):
        DartSimulator(DartConfig(urdf=str(urdf), joint_map=tuple(joints[:-1]) + ("nope",))).reset(0)
    with pytest.raises(ConfigError, match="not found"):
        DartSimulator(DartConfig(urdf=str(tmp_path / "missing.urdf"), joint_map=tuple(joints))).reset(0)
    with pytest.raises(ConfigError, match="joint_map"):
        DartSimulator(DartConfig(urdf=str(urdf)))


def test_knobs_friction_texture_placement_and_frames():
    from egoframe.sensors.ground_camera import checker

    sim = DartSimulator(DartConfig())
    sim.set_texture(checker(512, 16, 0.005))
    a = sim.reset(0).frames
    assert a.std() > 10  # the checker is visible
    sim.knobs.texture_rotation = 0.7
    sim.knobs.texture_translation = (0.3, -0.2)
    b = sim.reset(0).frames
    sim.knobs.texture_crop = 0.5
    c = sim.reset(0).frames
    assert not np.array_equal(a, b) and not np.array_equal(b, c)
    sim.knobs.reset()
    assert np.array_equal(sim.reset(0).frames, a)
    sim.knobs.friction = 0.3
    sim.reset(0)
    assert sim._ground_shape.getDynamicsAspect().getFrictionCoeff() == pytest.approx(0.3)
    assert all(sn.getDynamicsAspect().getFrictionCoeff() == pytest.approx(0.3) for sn in sim._robot.collision_shape_nodes)


def test_camera_sees_ground_ahead():
    """Default mount: the frame shows only ground (no sky), like the reference camera."""
    sim = DartSimulator(DartConfig(camera=CameraConfig(sky_value=255)))
    from egoframe.sensors.ground_camera import checker

    sim.set_texture(checker(256, 8, 0.01))
    f = sim.reset(0).frames
    assert (f != 255).all()


class _Nondeterministic(DartSimulator):
    calls = [0]

    def reset(self, seed):
        self.calls[0] += 1
        return super().reset(seed + self.calls[0])  # ignores the seed it was given


def test_contract_suite_catches_a_nondeterministic_simulator():
    with pytest.raises(AssertionError, match="same seed"):
        check_simulator(lambda: _Nondeterministic(DartConfig(camera=CameraConfig(width=32, height=32), settle_substeps=60)), steps=2)


def test_gyro_is_body_frame_rate():
    """Integrating the gyro (body frame) reproduces the torso's rotation over a step."""
    from egoframe.records import quat_to_matrix
    from egoframe_dart.robot import axis_rotation

    sim = DartSimulator(DartConfig(camera=NOCAM, imu=ImuConfig(preset="ideal")))
    o0 = sim.reset(0)
    a = np.zeros(12)
    a[[1, 4]] = 0.8  # left hips forward: the torso rolls and yaws
    o1 = sim.step(a)
    R = quat_to_matrix(o0.base_pose[3:])
    for w in o1.imu[:, :3].astype(float):
        if np.linalg.norm(w) > 0:
            R = R @ axis_rotation(w, np.linalg.norm(w) / 240.0)
    R1 = quat_to_matrix(o1.base_pose[3:])
    ang = np.degrees(np.arccos(np.clip((np.trace(R.T @ R1) - 1) / 2, -1, 1)))
    moved = np.degrees(np.arccos(np.clip((np.trace(quat_to_matrix(o0.base_pose[3:]).T @ R1) - 1) / 2, -1, 1)))
    assert moved > 1.0 and ang < 0.05 * moved, (moved, ang)


def test_the_gyro_heading_of_a_step_is_its_true_heading_change():
    """egoframe.control.gyro_heading_change of a step's ideal-IMU samples matches the step's true dyaw
    (egoframe.records.motion_target, the yaw the controllers' TaskState integrates): same axis, same sign."""
    from egoframe.control import gyro_heading_change
    from egoframe.records import motion_target

    sim = DartSimulator(DartConfig(camera=NOCAM, imu=ImuConfig(preset="ideal")))
    obs = sim.reset(0)
    for t in range(6):
        a = np.zeros(12)
        a[[1, 4]] = 0.8 if t % 2 else -0.8  # left hips back and forth: the torso yaws by ±0.25–0.35 rad a step
        a[[7, 10]] = -0.5 if t % 2 else 0.5
        nxt = sim.step(a)
        true = motion_target(obs.base_pose, nxt.base_pose)[5]
        assert abs(true) > 0.1 and gyro_heading_change(nxt.imu, sim.control_dt) == pytest.approx(true, abs=0.005), t
        obs = nxt
