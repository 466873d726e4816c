"""URDF robots: the robot description (neutral stance, signed joint scales, forward axis,
camera mount, effort limits, height fall test, mesh paths), the two world bugs, and the
pybullet_data presets when the robots extra is installed."""

import logging

import numpy as np
import pytest

pytest.importorskip("dartpy")

from egoframe.errors import ConfigError  # noqa: E402
from egoframe.records import heading_of, motion_target, quat_to_matrix  # noqa: E402
from egoframe.sensors.ground_camera import checker  # noqa: E402
from egoframe_dart.config import CameraConfig, DartConfig  # noqa: E402
from egoframe_dart.simulator import DartSimulator, forward_rotation  # noqa: E402

from tests.urdf_quad import JOINTS, write_package_robot, write_urdf  # noqa: E402

CAM = CameraConfig(width=48, height=48)


def _sim(urdf, texture=True, **kw):
    kw.setdefault("camera", CAM)
    sim = DartSimulator(DartConfig(urdf=str(urdf), joint_map=JOINTS, **kw))
    if texture:
        sim.set_texture(checker(512, 16, 0.01))
    return sim


def test_camera_link_is_where_frames_are_taken(tmp_path):
    """Bug: frames used the base link's pose whatever camera_link said. A camera on a link
    offset by (0.05, 0.2, 0.15) m and yawed 0.5 rad must see what a camera mounted on the base
    at that offset and yaw sees, and not what the base camera sees."""
    urdf = tmp_path / "q.urdf"
    write_urdf(urdf, camera_offset=(0.05, 0.2, 0.15), camera_yaw=0.5)
    on_link = _sim(urdf, camera_link="cam", camera=CameraConfig(width=48, height=48, position=(0, 0, 0)))
    on_base = _sim(urdf, camera=CameraConfig(width=48, height=48, position=(0.05, 0.2, 0.15), yaw_deg=float(np.degrees(0.5))))
    plain = _sim(urdf, camera=CameraConfig(width=48, height=48, position=(0, 0, 0)))
    a, b, c = (s.reset(3).frames.astype(float) for s in (on_link, on_base, plain))
    assert np.abs(a - b).mean() < 1.0
    assert np.abs(a - c).mean() > 10 * max(np.abs(a - b).mean(), 0.1)
    a, b = (s.step(np.full(12, 0.3)).frames.astype(float) for s in (on_link, on_base))
    assert np.abs(a - b).mean() < 1.0


def test_reset_pose_is_the_settled_pose(tmp_path):
    """Bug: reset's base_pose was the spawn pose from before the settle sub-steps, so the first
    step's motion computed from consecutive poses included the settle."""
    for sim in (DartSimulator(DartConfig(camera=CameraConfig(enabled=False))),
                _sim(write_urdf(tmp_path / "q.urdf") and tmp_path / "q.urdf", texture=False)):
        o0 = sim.reset(0)
        np.testing.assert_allclose(o0.base_pose, sim._base_pose())
        o1 = sim.step(np.zeros(12))
        np.testing.assert_allclose(motion_target(o0.base_pose, o1.base_pose), o1.motion, atol=1e-9)
        assert abs(o1.motion[2]) < 2e-4  # standing still: no settle drop in the first step


def test_forward_axis_turns_pose_imu_and_camera(tmp_path):
    """The same robot written facing +x (forward_axis +x) reports the motions, IMU and frames
    of the robot written facing +y."""
    y, x = tmp_path / "y.urdf", tmp_path / "x.urdf"
    write_urdf(y)
    write_urdf(x, facing_x=True)
    sy, sx = _sim(y), _sim(x, forward_axis="+x")
    sx.knobs.texture_rotation = -np.pi / 2  # the ground turned with the robot: the cameras see the same
    oy, ox = sy.reset(1), sx.reset(1)
    # the +x robot spawns facing world +x, the other world +y: a quarter turn apart, both upright
    assert heading_of(quat_to_matrix(ox.base_pose[3:])) - heading_of(quat_to_matrix(oy.base_pose[3:])) == pytest.approx(-np.pi / 2, abs=1e-3)
    np.testing.assert_allclose(quat_to_matrix(ox.base_pose[3:])[:, 2], quat_to_matrix(oy.base_pose[3:])[:, 2], atol=1e-3)
    # gentle actions: DART's friction directions are world-aligned, so the two worlds' contacts
    # differ slightly, and a violent gait would amplify that
    actions = np.random.default_rng(0).uniform(-0.3, 0.3, (3, 12))
    for a in actions:
        oy, ox = sy.step(a), sx.step(a)
        np.testing.assert_allclose(ox.motion, oy.motion, atol=3e-3)
        gx, gy = ox.imu.mean(0), oy.imu.mean(0)  # gyro (its x/y would swap if unturned), accelerometer
        assert np.all(np.abs(gx[:3] - gy[:3]) <= 0.02 + 0.05 * np.abs(gy[:3])), (gx, gy)
        assert np.all(np.abs(gx[3:] - gy[3:]) <= 0.25), (gx, gy)  # contact impulses differ most
        assert np.abs(ox.frames.astype(float) - oy.frames.astype(float)).mean() < 3.0
    unturned = _sim(x)  # the +x robot without forward_axis: its "forward" motion is sideways
    unturned.reset(1)
    for a in actions:
        o = unturned.step(a)
    assert not np.allclose(o.motion[:2], oy.motion[:2], atol=3e-3)


def test_forward_rotation_is_right_handed():
    for axis in ("+x", "-x", "-y"):
        R = forward_rotation(axis)
        assert np.allclose(R @ R.T, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)
    assert forward_rotation("+y") is None
    np.testing.assert_allclose(forward_rotation("+x")[:, 1], [1, 0, 0])


def test_neutral_stance_and_signed_scale(tmp_path):
    urdf = tmp_path / "q.urdf"
    write_urdf(urdf)
    neutral = (0.1, 0.2, -0.1) * 4
    scale = (0.2, -0.4, 0.1) * 4
    sim = _sim(urdf, texture=False, joint_neutral=neutral, joint_scale=scale, camera=CameraConfig(enabled=False))
    o = sim.reset(0)
    np.testing.assert_allclose(o.joint_positions, neutral, atol=0.03)  # settles at the neutral stance
    for _ in range(3):
        o = sim.step(np.full(12, 0.5))
    np.testing.assert_allclose(o.joint_positions, np.array(neutral) + 0.5 * np.array(scale), atol=0.04)
    with pytest.raises(ConfigError, match="joint_scale"):
        DartConfig(urdf=str(urdf), joint_map=JOINTS, joint_scale=(0.1,) * 11)
    with pytest.raises(ConfigError, match="joint_neutral"):
        DartConfig(joint_neutral=(0.0,) * 12)
    bad = DartConfig(urdf=str(urdf), joint_map=JOINTS, joint_neutral=(0.0, 0.0, 0.9) * 4)
    assert any(k == ("joint_neutral", 2) and "limits" in m for k, m in bad.scenario_checks())


def test_effort_limits_from_the_urdf(tmp_path):
    urdf = tmp_path / "q.urdf"
    write_urdf(urdf, effort=3.5)
    sim = _sim(urdf, texture=False)
    sim.reset(0)
    np.testing.assert_allclose(sim.nominal_torque_limits(), 3.5)
    np.testing.assert_allclose(sim._robot.skeleton.getForceUpperLimits()[sim._robot.dof_indices], 3.5)
    off = _sim(urdf, texture=False, effort_limits=False)
    off.reset(0)
    np.testing.assert_allclose(off.nominal_torque_limits(), 1.8)
    mine = _sim(urdf, texture=False, torque_limits=(1.0,) * 12)
    mine.reset(0)
    np.testing.assert_allclose(mine.nominal_torque_limits(), 1.0)


def test_a_collapse_is_a_fall(tmp_path):
    """A robot whose motors cannot hold it sinks flat without tipping: the height test (half
    the spawn height by default for a URDF robot) calls that a fall; the tilt test alone does not."""
    urdf = tmp_path / "q.urdf"
    write_urdf(urdf, effort=0.01)
    weak = _sim(urdf, texture=False, camera=CameraConfig(enabled=False), settle_substeps=0)
    o = weak.reset(0)
    for _ in range(4):
        o = weak.step(np.zeros(12))
    assert o.fallen and o.info["tilt_max"] < np.radians(30)
    tilt_only = _sim(urdf, texture=False, camera=CameraConfig(enabled=False), settle_substeps=0, fall_height_fraction=None)
    assert tilt_only.config.fall_height == 0.5  # None means the URDF default
    strong = _sim(write_urdf(tmp_path / "s.urdf") and tmp_path / "s.urdf", texture=False, camera=CameraConfig(enabled=False))
    o = strong.reset(0)
    for _ in range(4):
        o = strong.step(np.zeros(12))
    assert not o.fallen


def test_package_mesh_paths_resolve_and_missing_ones_are_named(tmp_path, caplog):
    urdf = write_package_robot(tmp_path)
    pkg = tmp_path / "quadpkg"
    cfg = DartConfig(urdf=str(urdf), joint_map=JOINTS, camera=CameraConfig(enabled=False), collision_detector="fcl")
    assert cfg.scenario_checks() == []
    o = DartSimulator(cfg).reset(0)
    assert o.base_pose[2] > 0.05 and not o.fallen
    with caplog.at_level(logging.WARNING, logger="egoframe"):
        DartSimulator(DartConfig(urdf=str(urdf), joint_map=JOINTS, camera=CameraConfig(enabled=False))).reset(0)
    assert "collision_detector: fcl" in caplog.text
    (pkg / "meshes" / "foot.obj").unlink()
    problems = cfg.scenario_checks()
    assert len(problems) == 1 and "foot.obj" in problems[0][1] and str(pkg / "meshes" / "foot.obj") in problems[0][1]
    with pytest.raises(ConfigError, match="foot.obj"):
        DartSimulator(cfg).reset(0)


def test_validate_names_wrong_joints_and_links(tmp_path):
    urdf = tmp_path / "q.urdf"
    write_urdf(urdf)
    cfg = DartConfig(urdf=str(urdf), joint_map=JOINTS[:-1] + ("nope",), camera_link="lens")
    problems = dict(cfg.scenario_checks())
    assert "lh_knee" in problems[("joint_map", 11)] and "lens" in problems[("camera_link",)]
    assert "not found" in dict(DartConfig(urdf=str(tmp_path / "none.urdf"), joint_map=JOINTS).scenario_checks())[("urdf",)]
    assert "not installed" in dict(DartConfig(urdf="python://no_such_pkg_xyz/q.urdf", joint_map=JOINTS).scenario_checks())[("urdf",)]
    (tmp_path / "junk.urdf").write_text("<robot><link")
    assert "XML" in dict(DartConfig(urdf=str(tmp_path / "junk.urdf"), joint_map=JOINTS).scenario_checks())[("urdf",)]


# ---------------------------------------------------------------- presets (robots extra)

PRESETS = ("a1", "laikago", "mini_cheetah")


@pytest.mark.parametrize("name", PRESETS)
def test_preset_stands_facing_forward(name):
    pytest.importorskip("pybullet_data")
    from egoframe.registry import default_registry

    sim = default_registry().build("simulator", name, {"camera": {"width": 32, "height": 32}, "settle_substeps": 60})
    assert sim.config.scenario_checks() == []
    o = sim.reset(0)
    assert not o.fallen and o.base_pose[2] > 0.2
    for _ in range(2):
        o = sim.step(np.zeros(12))
    assert not o.fallen and abs(o.motion[2]) < 0.05
    limits = sim.nominal_torque_limits()
    assert limits.min() >= 15  # the robot's own motors, not the built-in robot's 1.8 N·m


def test_preset_contract_suite():
    pytest.importorskip("pybullet_data")
    from egoframe.testing.simulator import check_simulator

    check_simulator(("simulator", "a1", {"settle_substeps": 30, "camera": {"width": 32, "height": 32}}), steps=2)


def test_the_gyro_heading_of_a_urdf_robot_facing_x_is_its_true_heading_change(tmp_path):
    """With forward_axis +x the IMU is turned into the robot's frame, so the controllers' gyro heading
    (egoframe.control.gyro_heading_change, z rate about the torso's up axis) still matches the step's
    true heading change (egoframe.records.motion_target's dyaw)."""
    from egoframe.control import gyro_heading_change
    from egoframe_dart.config import ImuConfig

    x = tmp_path / "x.urdf"
    write_urdf(x, facing_x=True)
    sim = _sim(x, texture=False, forward_axis="+x", camera=CameraConfig(enabled=False), imu=ImuConfig(preset="ideal"))
    obs, turned = sim.reset(1), 0.0
    # gentle actions: the gyro heading neglects the torso's tilt, whose error grows with how far a step
    # tips it (a few mrad for steps that tip it by 0.2-0.4 rad)
    for a in np.random.default_rng(2).uniform(-0.3, 0.3, (6, 12)):
        nxt = sim.step(a)
        true = motion_target(obs.base_pose, nxt.base_pose)[5]
        assert gyro_heading_change(nxt.imu, sim.control_dt) == pytest.approx(true, abs=0.005)
        turned += abs(true)
        obs = nxt
    assert turned > 0.1  # the steps did turn the robot
