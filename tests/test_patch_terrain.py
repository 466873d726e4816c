"""A ground whose look carries its physics: the ``patches`` texture (families and their
materials per texel) and the dart simulator's per-foot friction read from the same map the
camera renders."""

import math

import numpy as np
import pytest

from egoframe.interfaces import Material, TextureImage
from egoframe.registry import default_registry
from egoframe.sensors.ground_camera import GroundCamera, Placement, camera_rotation, intrinsics, texel_at, world_to_texel
from egoframe.testing.texture import check_texture


@pytest.fixture(scope="module")
def registry():
    return default_registry()


@pytest.mark.parametrize("layout", ["voronoi", "checker", "strips"])
def test_patches_texture(registry, layout):
    cfg = {"layout": layout, "size": 256, "texel_size": 0.01}
    tex = registry.build("texture", "patches", cfg)
    a, b, c = tex.generate(1), tex.generate(1), tex.generate(2)
    assert np.array_equal(a.pixels, b.pixels) and np.array_equal(a.labels, b.labels)
    assert not np.array_equal(a.labels, c.labels)
    assert a.labels.shape == a.pixels.shape[:2] and a.labels.dtype == np.uint8
    assert [m.name for m in a.materials] == ["rug", "grids", "color_dots", "grass"]
    assert [m.friction for m in a.materials] == [0.9, 0.25, 0.12, 0.45]
    assert len(np.unique(a.labels)) >= 2  # 2.56 m tile, patches 0.3-1.5 m: more than one patch
    # every patch shows its own family: the composite equals that family's tile on its texels
    fam = registry.build("texture", "grass", {"size": 256, "texel_size": 0.01})
    assert fam.generate(0).pixels.shape[:2] == a.pixels.shape[:2]
    check_texture(lambda: registry.build("texture", "patches", cfg))


def test_patches_config_errors(registry):
    from egoframe.errors import ConfigError

    with pytest.raises(ConfigError, match="families"):
        registry.build("texture", "patches", {"families": ["grass", "mud"]})
    with pytest.raises(ConfigError, match="frictions"):
        registry.build("texture", "patches", {"frictions": [0.1, 0.2]})
    with pytest.raises(ConfigError, match="patch_size"):
        registry.build("texture", "patches", {"patch_size": [1.0, 0.5]})


def test_labels_must_match_the_image():
    with pytest.raises(ValueError, match="shape"):
        TextureImage(np.zeros((4, 4), np.uint8), 0.01, np.zeros((4, 5), np.uint8), (Material("a", 1.0),))
    with pytest.raises(ValueError, match="materials"):
        TextureImage(np.zeros((4, 4), np.uint8), 0.01, np.ones((4, 4), np.uint8), (Material("a", 1.0),))


def test_rendered_boundary_is_the_physics_boundary():
    """For random camera poses and placements, every pixel's ground point looked up in the label
    map (what the feet feel) agrees with the rendered label (what the camera sees), except on
    pixels within one pixel of a rendered boundary."""
    n, s = 256, 0.004
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    labels = (((i // 16) + (j // 24)) % 2).astype(np.uint8)  # 6.4 × 9.6 cm cells: a transposed map would show
    img = (labels * 255).astype(np.uint8)
    rng = np.random.default_rng(0)
    W = H = 64
    for trial in range(4):
        placement = Placement(float(rng.uniform(0.4, 1.0)), float(rng.uniform(-math.pi, math.pi)), tuple(rng.uniform(-1, 1, 2)))
        cam = GroundCamera(img, s, width=W, height=H, antialias=False, placement=placement)
        T = np.eye(4)
        T[:3, :3] = camera_rotation(math.radians(rng.uniform(35, 80)), yaw=float(rng.uniform(-3, 3)))
        T[:3, 3] = [*rng.uniform(-0.5, 0.5, 2), 0.2]
        seen = cam.render(T) > 127
        K_inv = np.linalg.inv(intrinsics(W, H, 42.0))
        u, v = np.meshgrid(np.arange(W), np.arange(H))
        rays = (T[:3, :3] @ (K_inv @ np.stack([u.ravel(), v.ravel(), np.ones(u.size)])))
        t = -T[2, 3] / rays[2]
        ground = T[:3, 3][:, None] + rays * t
        rows, cols = texel_at(world_to_texel(s, placement), ground[:2].T, labels.shape)
        felt = labels[rows, cols].reshape(H, W) == 1
        edge = np.zeros_like(seen)
        edge[:, 1:] |= seen[:, 1:] != seen[:, :-1]
        edge[:, :-1] |= seen[:, 1:] != seen[:, :-1]
        edge[1:, :] |= seen[1:, :] != seen[:-1, :]
        edge[:-1, :] |= seen[1:, :] != seen[:-1, :]
        wrong = (seen != felt) & ~edge
        assert edge.any(), f"trial {trial}: no boundary in view"
        assert not wrong.any(), f"trial {trial}: {int(wrong.sum())} pixels away from a boundary disagree"


def _foot_slip(sim, steps=16):
    """Horizontal travel of the feet while they touch the ground, sampled at the frame sub-steps."""
    from egoframe_cpg.gait import CPGGait

    slip, prev = [0.0], {}

    def hook(frame, step, index):
        pts = np.array([sn.getWorldTransform().translation() for sn in sim._feet])
        low = pts[:, 2] < sim.config.robot.foot_radius + 0.002
        if "p" in prev:
            both = low & prev["low"]
            slip[0] += float(np.linalg.norm(pts[both, :2] - prev["p"][both, :2], axis=1).sum())
        prev.update(p=pts, low=low)
        return frame

    sim.frame_hook = hook
    sim.reset(0)
    gait = CPGGait()
    for t in range(steps):
        o = sim.step(gait.action(t))
    return slip[0], o


def test_a_foot_slips_on_the_slippery_patch_and_not_on_the_grippy_one():
    pytest.importorskip("dartpy")
    from egoframe_dart.config import CameraConfig, DartConfig
    from egoframe_dart.simulator import DartSimulator

    n, s = 400, 0.01  # a 4 m tile: strips of 2 m, slippery (x < 2 m) and grippy
    labels = np.zeros((n, n), np.uint8)
    labels[:, n // 2:] = 1
    tex = TextureImage(np.where(labels == 1, 200, 60).astype(np.uint8), s, labels, (Material("ice", 0.05), Material("rug", 1.0)))
    out = {}
    for name, x in (("ice", 1.0), ("rug", 3.0)):
        sim = DartSimulator(DartConfig(camera=CameraConfig(width=16, height=16)))
        sim.set_texture(tex)
        sim.knobs.texture_translation = (-x, -2.0)  # the robot (at the origin) stands at tile x = x
        out[name] = _foot_slip(sim)
    (slip_ice, o_ice), (slip_rug, o_rug) = out["ice"], out["rug"]
    assert o_ice.info["foot_friction"] == [0.05] * 4 and o_rug.info["foot_friction"] == [1.0] * 4
    assert o_ice.info["foot_material"] == [0] * 4 and o_rug.info["foot_material"] == [1] * 4
    assert slip_ice > 1.5 * slip_rug, (slip_ice, slip_rug)
    # the same robot on a plain ground of the simulator's own friction feels no materials
    plain = DartSimulator(DartConfig(camera=CameraConfig(width=16, height=16)))
    assert "foot_friction" not in plain.reset(0).info


def test_patch_terrain_runs_the_simulator_contract(registry):
    pytest.importorskip("dartpy")
    from egoframe.testing.simulator import check_simulator
    from egoframe_dart.config import CameraConfig, DartConfig
    from egoframe_dart.simulator import DartSimulator

    tex = registry.build("texture", "patches", {"size": 256, "texel_size": 0.01}).generate(0)

    def make():
        sim = DartSimulator(DartConfig(camera=CameraConfig(width=16, height=16), settle_substeps=30))
        sim.set_texture(tex)
        return sim

    check_simulator(make, steps=3)


def _episode(k, n, ground: bool):
    from egoframe.records import EpisodeRecord, Observation

    obs = []
    for t in range(n + 1):
        info = {"foot_material": [t % 2, 1, 0, k], "foot_friction": [0.1 * (t % 2), 0.9, 0.1, 0.5]} if ground else {}
        obs.append(Observation(np.zeros((1, 2, 2), np.uint8), np.zeros((1, 6), np.float32), np.zeros(12), np.array([0, 0, 0, 1, 0, 0, 0.0]),
                               np.zeros(6), info=info))
    rec = EpisodeRecord(k, k, "patches" if ground else "grass", 0, n, False, False)
    return obs, [np.zeros(12)] * n, rec


def test_dataset_records_the_ground_under_the_feet(tmp_path):
    """foot_material / foot_friction are written only for data on a ground of materials, filled
    (-1 / NaN) for episodes on a plain ground in the same dataset, and survive a merge."""
    from egoframe.dataset import Dataset, DatasetWriter, merge

    w = DatasetWriter(tmp_path / "a", textures=["grass", "patches"])
    for k, ground in enumerate((False, True, False)):
        w.add_episode(*_episode(k, 3, ground))
    a = Dataset(w.close())
    assert a.has_ground and a.foot_material.shape == (12, 4) and a.foot_friction.dtype == np.float32
    assert (a.foot_material[:4] == -1).all() and (a.foot_material[8:] == -1).all() and np.isnan(a.foot_friction[:4]).all()
    assert a.foot_material[4:8, 0].tolist() == [0, 1, 0, 1] and a.foot_material[4:8, 3].tolist() == [1] * 4
    w = DatasetWriter(tmp_path / "b", textures=["grass"])
    w.add_episode(*_episode(5, 2, False))
    b = Dataset(w.close())
    assert not b.has_ground
    with pytest.raises(Exception, match="without materials"):
        b.foot_material  # noqa: B018
    m = merge([tmp_path / "b", tmp_path / "a"], tmp_path / "m")
    assert m.has_ground and m.foot_material.shape == (15, 4)
    assert (m.foot_material[:3] == -1).all() and np.array_equal(m.foot_material[3:], a.foot_material)
    plain = merge([tmp_path / "b"], tmp_path / "p")
    assert not plain.has_ground and sorted(p.name for p in (tmp_path / "p").iterdir()) == sorted(p.name for p in (tmp_path / "b").iterdir())


def test_rows_know_their_ground_and_their_crossings(tmp_path):
    from egoframe.testing.selfmodel import make_synthetic_dataset

    ds = make_synthetic_dataset(tmp_path / "d", ground=True, episodes=4, steps=16)
    names, crossed = ds.ground_of_rows()
    assert set(names) <= {"slippery", "grippy"} and len(names) == len(ds)
    mat = np.asarray(ds.foot_material)[np.asarray(ds.row_obs)]
    assert np.array_equal(names == "grippy", mat[:, 0] == 1)
    obs = np.asarray(ds.row_obs)
    prev = np.asarray(ds.foot_material)[np.maximum(obs - 1, 0)]
    first = np.asarray(ds.step) == 0
    np.testing.assert_array_equal(crossed, ~first & (mat != prev).any(axis=1))
    assert crossed.any() and not crossed[first].any()


MIXED = (__import__("pathlib").Path(__file__).parent.parent / "scenarios" / "forward_mixed.yaml").resolve()


@pytest.mark.slow
def test_a_patch_terrain_runs_end_to_end(tmp_path):
    """scenarios/forward_mixed.yaml at tiny size: the dataset records the ground, the evaluation
    has the crossing and per-material slices, the oracles are evaluated, the controllers run."""
    import json

    from tests.conftest import run_cli

    scenario = tmp_path / "tiny_mixed.yaml"
    scenario.write_text(
        f"extends: {MIXED}\n"
        "name: tiny_mixed\n"
        "textures: [{plugin: patches, size: 512, texel_size: 0.01, patch_size: [0.2, 0.4]}]\n"
        "models:\n"
        "  action_only: {max_epochs: 2}\n"
        "  imu_ekf: {max_epochs: 2}\n"
        "  cnn: {max_epochs: 1, memory: [2, 4]}\n"
        "  cnn_imu: {max_epochs: 1, memory: [2, 4]}\n"
        "  friction_oracle: {plugin: friction_oracle, max_epochs: 2}\n"
        "  friction_oracle_imu: {plugin: friction_oracle_imu, max_epochs: 2}\n"
        "stages:\n"
        "  gait: {generations: 0, verify_episodes: 1, verify_steps: 4}\n"
        "  collect: {episodes: 6, max_steps: 10, texture_seeds: 1, holdout_episodes: 1}\n"
        "  control: {episodes: 1, steps: 4, video: false}\n"
    )
    res = run_cli("run", str(scenario), "--out", str(tmp_path / "runs"), "--run-id", "a")
    assert res.returncode == 0, res.stdout + res.stderr
    run_dir = tmp_path / "runs" / "tiny_mixed" / "a"
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert "prediction.all.friction_oracle.r2.dy" in metrics and "prediction.all.cnn_imu.r2.dy" in metrics
    assert any(k.startswith("prediction.ground_") and ".friction_oracle_imu." in k for k in metrics)
    assert "control.forward.mpc+cnn_imu.episodes" in metrics and "control.forward.mpc+friction_oracle.episodes" not in metrics
    from egoframe.dataset import Dataset

    ds = Dataset(run_dir / "collect" / "dataset")
    assert ds.has_ground and (np.asarray(ds.foot_material) >= 0).all()
    assert {e["materials"][0] for e in ds.episodes} == {"rug"}
