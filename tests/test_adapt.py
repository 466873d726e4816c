"""Damage detection and adaptation (stage ``adapt``) at tiny scale on the fake point robot.

* the running discrepancy statistic flags a clearly mismatched model and not a matching one
  (synthetic errors, so the check can fail either way);
* the damage mapping is validated against the simulator's config class;
* odometry: fits a known linear sensor model and round-trips through its npz file;
* the whole stage on the fake robot: gait → collect → train (action_only) → odometry → adapt with
  a damage that scales the linear robot's motion down; the artifact has every key, the damaged
  robot is detected, the intact one raises no alarm;
* the nested settings: an old flat key is refused with the key it moved to.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import math

import attrs
import numpy as np
import pytest

import egoframe
from egoframe.config import field
from egoframe.interfaces import Simulator, WorldKnobs
from egoframe.records import Observation, motion_target

from egoframe.errors import ConfigError
from egoframe.odometry import Calibration, Odometry, discrepancy_statistic, first_alarm, r2_per_output
from egoframe.registry import Registry
from egoframe.scenario_schema import ComponentSpec, Scenario
from egoframe.stages.configs import (
    AdaptDetectConfig,
    AdaptFineTuneConfig,
    AdaptRegaitConfig,
    AdaptStageConfig,
    CollectStageConfig,
    ControlStageConfig,
    GaitStageConfig,
    StagesConfig,
)
from tests import fakes


# ------------------------------------------------------------------ detection logic
def _episodes(rng, n, T, bias=None, start=0):
    out = []
    for _ in range(n):
        e = rng.normal(0, 1, (T, 6)) * [0.01, 0.02, 0.01, 0.05, 0.05, 0.03]
        if bias is not None:
            e[start:] += bias
        out.append(e)
    return out


@pytest.mark.parametrize("kind", ["cusum", "energy", "mean"])
def test_statistic_flags_mismatch_not_match(kind):
    rng = np.random.default_rng(0)
    cal = Calibration.from_episodes(_episodes(rng, 10, 56), window=5, quantile=0.999, margin=1.5, kind=kind)
    assert cal.kind == kind
    assert cal.threshold > cal.quantile_value > 0
    matching = _episodes(rng, 10, 56)
    assert all(first_alarm(cal.statistic(e), cal.threshold) is None for e in matching)
    # the model over-predicts forward motion by 4 std of the intact error from step 0
    mismatched = _episodes(rng, 10, 56, bias=np.array([0, 0.08, 0, 0, 0, 0]))
    alarms = [first_alarm(cal.statistic(e), cal.threshold) for e in mismatched]
    assert all(a is not None and a < 15 for a in alarms), alarms
    # before the window is full there is no statistic (no alarm at step 0 on a tiny sample)
    s = cal.statistic(mismatched[0])
    if kind == "cusum":  # defined from the first step
        assert np.all(np.isfinite(s)) and np.all(s >= 0)
    else:
        assert np.all(np.isnan(s[:4])) and np.all(np.isfinite(s[4:]))


def test_statistic_is_a_windowed_mean():
    e = np.zeros((10, 6))
    e[:, 1] = 1.0
    s = discrepancy_statistic(e, np.zeros(6), np.ones(6), 4, "mean")
    assert np.allclose(s[3:], 4.0)  # W · mean(z)² = 4 · 1
    e[6:, 1] = -1.0  # a sign flip averages out inside the window
    s = discrepancy_statistic(e, np.zeros(6), np.ones(6), 4, "mean")
    assert s[7] == pytest.approx(0.0)


def test_energy_statistic_is_the_windowed_mean_square():
    e = np.zeros((10, 6))
    e[:, 1] = 1.0
    e[6:, 1] = -1.0  # a sign flip does not cancel in the energy
    e[:, 4] = 2.0
    s = discrepancy_statistic(e, np.zeros(6), np.ones(6), 4, "energy")
    assert np.all(np.isnan(s[:3]))
    assert np.allclose(s[3:], 1.0 + 4.0)
    for kind in ("energy", "mean"):  # an episode shorter than the window (a fall at step 2) has no statistic
        assert np.all(np.isnan(discrepancy_statistic(e[:2], np.zeros(6), np.ones(6), 4, kind)))
        assert discrepancy_statistic(e[:0], np.zeros(6), np.ones(6), 4, kind).shape == (0,)
    with pytest.raises(ValueError, match="cusum, energy, mean"):
        discrepancy_statistic(e, np.zeros(6), np.ones(6), 4, "page")


def test_cusum_accumulates_the_excess_energy_and_forgets():
    e = np.zeros((8, 6))
    e[:3, 0] = 2.0  # energy 4 on three steps, then 0
    s = discrepancy_statistic(e, np.zeros(6), np.ones(6), 4, "cusum", cusum_k=1.0)
    assert np.allclose(s, [3, 6, 9, 8, 7, 6, 5, 4])  # S_t = max(0, S_t-1 + q_t − k); defined from step 1
    s = discrepancy_statistic(e, np.zeros(6), np.ones(6), 4, "cusum", cusum_k=5.0)
    assert np.allclose(s, 0.0)
    with pytest.raises(ValueError, match="cusum_k"):
        discrepancy_statistic(e, np.zeros(6), np.ones(6), 4, "cusum")
    # the calibrated reference is drift × the mean intact energy
    rng = np.random.default_rng(4)
    cal = Calibration.from_episodes(_episodes(rng, 4, 30), window=4, quantile=1.0, margin=1.5, kind="cusum", drift=2.0)
    assert cal.cusum_k == pytest.approx(2.0 * 6.0) and cal.drift == 2.0


def test_energy_flags_a_wider_spread_that_the_mean_test_misses():
    """A damaged robot that rocks at the gait period (8 steps): its pitch error oscillates with
    4× the intact spread and averages to zero over a gait period, as on the 50 %-shank robot."""
    rng = np.random.default_rng(3)
    cal_eps = _episodes(rng, 10, 56)
    rocking = []
    for e in _episodes(rng, 10, 56):
        e[:, 4] += 4 * 0.05 * np.sqrt(2) * np.sin(2 * np.pi * np.arange(56) / 8)
        rocking.append(e)
    found = {}
    for kind in ("cusum", "energy", "mean"):
        cal = Calibration.from_episodes(cal_eps, window=8, quantile=1.0, margin=1.5, kind=kind)
        found[kind] = [first_alarm(cal.statistic(e), cal.threshold) for e in rocking]
    assert all(a is not None and a < 16 for a in found["energy"]), found
    assert all(a is not None and a < 16 for a in found["cusum"]), found
    assert all(a is None for a in found["mean"]), found


# ------------------------------------------------------------------ odometry
def test_odometry_ridge_fits_and_round_trips(tmp_path):
    rng = np.random.default_rng(1)
    X = rng.normal(size=(600, 10))
    A = rng.normal(size=(10, 6))
    Y = X @ A + 0.01 * rng.normal(size=(600, 6))
    odo = Odometry.fit_features(X[:400], Y[:400], X[400:500], Y[400:500], n_frames=2, control_dt=0.25)
    r2 = r2_per_output(Y[500:], odo.estimate_features(X[500:]))
    assert np.all(r2 > 0.99)
    odo.save(tmp_path / "odo.npz")
    back = Odometry.load(tmp_path / "odo.npz")
    assert np.allclose(back.estimate_features(X[500:]), odo.estimate_features(X[500:]))
    # a constant feature must not break standardisation; a useless model scores R² ≈ 0
    bad = Odometry.fit_features(np.ones((50, 3)), Y[:50], None, None, n_frames=2, control_dt=0.25)
    assert np.all(np.isfinite(bad.estimate_features(np.ones((5, 3)))))


# ------------------------------------------------------------------ the stage
@attrs.frozen
class LinearSimConfig:
    gain: float = field(1.0, "scale of the body motion (< 1: the damaged robot's shorter stride)", gt=0)
    noise: float = field(0.002, "motion noise std, m or rad", ge=0)
    imu_noise: float = field(0.02, "IMU noise std", ge=0)


class LinearSim(Simulator):
    """A point robot whose step motion is a known linear map of the action (times ``gain``):
    forward = gain · (0.02 + 0.02 · mean(a[:6])), yaw = gain · 0.05 · mean(a[6:]). Its IMU
    carries the motion (accelerometer x/y ∝ lateral/forward, gyro z ∝ yaw) with noise; frames
    are noise (the odometry must rely on the IMU here)."""

    control_dt = 0.25
    frames_per_step = 2
    imu_samples_per_step = 8
    frame_shape = (8, 8)

    def __init__(self, config: LinearSimConfig | None = None):
        self.config = config or LinearSimConfig()
        self.knobs = WorldKnobs()
        self._rng = np.random.default_rng(0)

    def set_texture(self, texture):
        pass

    def _obs(self, motion):
        c = self.config
        imu = np.zeros((self.imu_samples_per_step, 6))
        imu[:, 2] = motion[5] / self.control_dt
        imu[:, 3] = motion[0] * 20
        imu[:, 4] = motion[1] * 20
        imu[:, 5] = 9.81
        imu += self._rng.normal(0, c.imu_noise, imu.shape)
        pose = np.array([self._x, self._y, 0.2, math.cos(self._yaw / 2), 0, 0, math.sin(self._yaw / 2)])
        return Observation(frames=self._rng.integers(0, 255, (2, 8, 8), dtype=np.uint8), imu=imu,
                           joint_positions=np.zeros(12), base_pose=pose, motion=motion)

    def reset(self, seed):
        self._rng = np.random.default_rng([int(seed), 11])
        self._x = self._y = 0.0
        self._yaw = float(self._rng.uniform(-1, 1))
        return self._obs(np.zeros(6))

    def step(self, action):
        if self.step_hook is not None:
            self.step_hook(0)
        a = np.asarray(action, np.float64)
        g, n = self.config.gain, self.config.noise
        fwd = g * (0.02 + 0.02 * a[:6].mean()) + self._rng.normal(0, n)
        lat = g * 0.01 * (a[0] - a[3]) + self._rng.normal(0, n)
        dyaw = g * 0.05 * a[6:].mean() + self._rng.normal(0, n)
        p0 = np.array([self._x, self._y, 0.2, math.cos(self._yaw / 2), 0, 0, math.sin(self._yaw / 2)])
        c, s = math.cos(self._yaw), math.sin(self._yaw)
        self._x += c * lat - s * fwd
        self._y += s * lat + c * fwd
        self._yaw += dyaw
        p1 = np.array([self._x, self._y, 0.2, math.cos(self._yaw / 2), 0, 0, math.sin(self._yaw / 2)])
        return self._obs(motion_target(p0, p1))


@egoframe.hookimpl
def egoframe_register(registrar):
    registrar.add("simulator", "linear", "tests.test_adapt:LinearSim", config="tests.test_adapt:LinearSimConfig", description="test")


def _registry() -> Registry:
    import sys

    import egoframe_baselines.plugin
    import egoframe_cpg.plugin
    import egoframe_local.plugin
    import egoframe_mpc.plugin
    import egoframe_tasks.plugin

    reg = Registry()
    reg.register_module(fakes, "fakes")
    reg.register_module(sys.modules[__name__], "test_adapt")
    for mod, name in ((egoframe_cpg.plugin, "cpg"), (egoframe_local.plugin, "local"), (egoframe_mpc.plugin, "mpc"),
                      (egoframe_tasks.plugin, "tasks"), (egoframe_baselines.plugin, "baselines")):
        reg.register_module(mod, name)
    return reg


def _scenario(reg, damage: dict, monitor: str = "open_loop", regait: int = 0) -> Scenario:
    from egoframe.config import structure_or_raise

    # the point robot's step motion depends on that step's action only: nothing for span targets to learn
    model_cfg = structure_or_raise({"max_seconds": None, "max_epochs": 30.0, "span": 1}, reg.get("self_model", "action_only").config_class())
    stages = StagesConfig(
        # (no intact hill climbing: its population is re-gait's, which takes the gait stage's)
        gait=GaitStageConfig(generations=0, population=3, rollout_steps=5, verify_episodes=1, verify_steps=5),
        collect=CollectStageConfig(episodes=24, max_steps=20, shards=2, texture_seeds=2, holdout_texture_seeds=0, holdout_episodes=0),
        control=ControlStageConfig(episodes=2, steps=10),
        adapt=AdaptStageConfig(enabled=True, damage=damage, model="m", episodes=3, steps=24,
                               detect=AdaptDetectConfig(monitor=monitor, window=4, calibration_quantile=1.0),
                               fine_tune=AdaptFineTuneConfig(episodes=6, heldout_episodes=2, seconds=300.0, epochs=20),
                               regait=AdaptRegaitConfig(generations=regait, steps=12)),
    )
    return Scenario(
        name="fake_adapt",
        seed=5,
        simulator=ComponentSpec("simulator", "linear", LinearSimConfig()),
        textures=(ComponentSpec("texture", "fake_noise", fakes.FakeTextureConfig()),),
        randomizers=(),
        gait=ComponentSpec("gait", "cpg", reg.get("gait", "cpg").config_class()()),
        models={"m": ComponentSpec("self_model", "action_only", model_cfg)},
        planner=ComponentSpec("planner", "mpc", reg.get("planner", "mpc").config_class()(candidates=16)),
        tasks=(ComponentSpec("task", "forward", reg.get("task", "forward").config_class()()),),
        executor=ComponentSpec("executor", "local", reg.get("executor", "local").config_class()(workers=1)),
        stages=stages,
        raw={"name": "fake_adapt"},
    )


def _ctx(sc, reg, out, inputs, name):
    from egoframe.pipeline_context import StageContext
    from egoframe.seeding import derive_seed

    Path(out).mkdir(parents=True, exist_ok=True)
    return StageContext(scenario=sc, registry=reg, out=Path(out), inputs=dict(inputs), seed=derive_seed(sc.seed, "stage", name),
                        log=logging.getLogger("test_adapt"))


def _run(module, sc, reg, out, inputs, name):
    ctx = _ctx(sc, reg, out, inputs, name)
    try:
        return module.run(ctx)
    finally:
        ctx.close()


def test_damage_key_errors_name_the_key():
    from egoframe.stages.adapt import damaged_simulator

    reg = _registry()
    sc = _scenario(reg, {"gain": 0.3})
    spec = damaged_simulator(sc, reg, {"gain": 0.3})
    assert spec.config.gain == 0.3 and sc.simulator.config.gain == 1.0
    with pytest.raises(ConfigError, match=r"stages\.adapt\.damage\.gian.*did you mean 'gain'"):
        damaged_simulator(sc, reg, {"gian": 0.3})
    with pytest.raises(ConfigError, match=r"stages\.adapt\.damage\.gain"):
        damaged_simulator(sc, reg, {"gain": -1.0})
    with pytest.raises(ConfigError, match="empty"):
        damaged_simulator(sc, reg, {})
    with pytest.raises(ConfigError, match="unchanged"):
        damaged_simulator(sc, reg, {"gain": 1.0})


@pytest.fixture(scope="module", params=[("open_loop", 0), ("mpc", 2)], ids=["open_loop", "mpc-regait"])
def adapt_run(tmp_path_factory, request):
    from egoframe.stages import adapt, collect, gait, train
    from egoframe.stages.adapt import odometry

    reg = _registry()
    monitor, regait = request.param
    sc = _scenario(reg, {"gain": 0.3}, monitor=monitor, regait=regait)  # the damaged robot moves 30 % as far per step
    root = tmp_path_factory.mktemp("adapt")
    _run(gait, sc, reg, root / "gait", {}, "gait")
    _run(collect, sc, reg, root / "collect", {"gait": root / "gait"}, "collect")
    _run(train, sc, reg, root / "train", {"collect": root / "collect"}, "train")
    _run(odometry, sc, reg, root / "odometry", {"collect": root / "collect"}, "odometry")
    inputs = {"gait": root / "gait", "train": root / "train", "odometry": root / "odometry"}
    (root / "cache").mkdir()
    metrics = _run(adapt, sc, reg, root / "cache" / "adapt-x", inputs, "adapt")
    return root / "cache" / "adapt-x", metrics


def test_adapt_stage_artifacts(adapt_run):
    out, metrics = adapt_run
    for f in ("adapt.json", "adapt.md", "discrepancy.png", "calibration.json", "episodes.npz", "adapted_model/model.pt"):
        assert (out / f).is_file(), f
    odo_dir = out.parent.parent / "odometry"  # the odometry stage's folder: the model and its test figures
    assert (odo_dir / "odometry.npz").is_file() and not (out / "odometry.npz").exists()
    from egoframe.stage_artifacts import load_odometry

    test = json.loads((odo_dir / "odometry.json").read_text())["test"]
    assert load_odometry(odo_dir).info["test"] == test
    assert metrics["adaptation.odometry_r2_intact.dy"] == test["r2.dy"]  # adapt reads the stage's model
    data = json.loads((out / "adapt.json").read_text())
    need = ["adaptation.score.intact", "adaptation.score.damaged", "adaptation.score.adapted", "adaptation.score.intact_std",
            "adaptation.score.damaged_std", "adaptation.score.adapted_std", "adaptation.recovered_fraction",
            "adaptation.detection_delay_steps", "adaptation.detected_fraction", "adaptation.false_alarm_rate",
            "adaptation.data_steps", "adaptation.wall_time_s"]
    need += [f"adaptation.prediction_rmse_{w}.{n}" for w in ("before", "after") for n in ("dx", "dy", "dz", "droll", "dpitch", "dyaw")]
    for k in need:
        assert k in data, k
    assert data["adaptation.data_steps"] > 0
    assert data["adaptation.finetune_method"].startswith("torch")
    md = (out / "adapt.md").read_text()
    assert "| intact |" in md and "Recovered fraction" in md
    groups = {k.split("/")[0] for k in np.load(out / "episodes.npz").files}
    assert {"calibration", "intact", "damaged", "adapted"} <= groups
    if data["adaptation.monitor"] == "open_loop":
        assert {"monitor_intact", "monitor_damaged", "monitor_adapted"} <= groups


def test_adapt_detects_damage_without_false_alarm(adapt_run):
    _, m = adapt_run
    # the fake robot's IMU carries its motion, so the odometry is good
    assert m["adaptation.odometry_r2_intact.dy"] > 0.8
    assert m["adaptation.false_alarm_rate"] == 0.0
    assert m["adaptation.detected_fraction"] == 1.0
    assert 1 <= m["adaptation.detection_delay_steps"] <= 24
    assert m["adaptation.false_alarms_per_hour"] == 0.0  # the online detector's count on the intact episodes
    # the adaptation's effect as a paired interval over the seeds, and the recovered fraction's
    lo, hi = m["adaptation.compare.adapted_vs_damaged.lo"], m["adaptation.compare.adapted_vs_damaged.hi"]
    assert lo <= m["adaptation.compare.adapted_vs_damaged.diff"] <= hi
    assert m["adaptation.compare.adapted_vs_damaged.diff"] == pytest.approx(m["adaptation.score.adapted"] - m["adaptation.score.damaged"])
    assert m["adaptation.recovered_fraction_lo"] <= m["adaptation.recovered_fraction_hi"]
    # the fake robot's control period: the delay in simulated seconds
    assert m["adaptation.detection_delay_seconds"] == pytest.approx(m["adaptation.detection_delay_steps"] * LinearSim.control_dt)
    # the damage is real (it costs forward motion) and fine-tuning lowers the forward error
    assert m["adaptation.y.damaged"] < m["adaptation.y.intact"]
    assert m["adaptation.prediction_rmse_after.dy"] < m["adaptation.prediction_rmse_before.dy"]


def test_adapt_regait_reoptimises_the_gait_on_the_damaged_robot(adapt_run):
    out, m = adapt_run
    if not m["adaptation.regait"]:
        assert not (out / "adapted_gait.json").exists()
        return
    from egoframe.stages.gait import load_gait

    reg = _registry()
    gait = load_gait(out / "adapted_gait.json", reg, _scenario(reg, {"gain": 0.3}).gait)
    assert np.allclose(gait.params, json.loads((out / "adapted_gait.json").read_text())["params"])
    assert m["adaptation.regait.fitness"] == "odometry" and m["adaptation.regait.generations"] == 2
    # the start point, then population − 1 per generation (the population: stages.gait.population, 3)
    assert m["adaptation.regait.evaluations"] == 1 + 2 * 2
    # elitist: the optimised (self-sensed) fitness never drops; the truth is recorded beside it
    assert m["adaptation.regait.odometry_after"] >= m["adaptation.regait.odometry_before"]
    for k in ("privileged_before", "privileged_after", "forward_mm_per_step_after", "fitness_rank_correlation"):
        assert f"adaptation.regait.{k}" in m
    assert np.isfinite(m["adaptation.score.regait_only"]) and m["adaptation.regait_time_s"] > 0
    # robot time: every rollout of every candidate, plus the new data; at most their full lengths
    rcfg = _scenario(reg, {"gain": 0.3}, monitor="mpc", regait=2).stages.adapt.regait
    assert m["adaptation.trials"] == m["adaptation.regait.evaluations"] * rcfg.episodes
    dt = LinearSim.control_dt
    assert m["adaptation.data_steps"] * dt < m["adaptation.robot_time_s"] <= (m["adaptation.trials"] * rcfg.steps + m["adaptation.data_steps"]) * dt
    assert "adaptation.compare.adapted_vs_regait_only.diff" in json.loads((out / "adapt.json").read_text())
    assert "regait_only" in {k.split("/")[0] for k in np.load(out / "episodes.npz").files}
    assert "new gait, adapted model" in (out / "adapt.md").read_text()


def test_objective_of_motions_matches_the_gait_objective():
    from egoframe.stages.adapt.regait import objective_of_motions

    # two steps forward 1 cm, a quarter turn left, then 1 cm "forward" = 1 cm to the start frame's left
    m = np.zeros((3, 6))
    m[0, 1] = m[2, 1] = 0.01
    m[1, 5] = np.pi / 2
    from egoframe_tasks.tasks import Forward, Goto, TurnLeft

    # the gait objective is the task's own step reward × stages.gait.reward_scale (50: forward's is eq. 2)
    assert objective_of_motions(m, Forward()) == pytest.approx(100 * 0.01 - 50 * 0.01)
    assert objective_of_motions(m, TurnLeft()) == pytest.approx(50 * np.pi / 2)
    assert objective_of_motions(m, TurnLeft(), scale=1.0) == pytest.approx(np.pi / 2)
    # goto: the progress toward the goal telescopes to the distance gained (the last step is in the start frame's −x)
    g = Goto()
    assert objective_of_motions(m, g) == pytest.approx(50 * 2 * (1.5 - np.hypot(-0.01, 1.5 - 0.01)))
    with pytest.raises(TypeError, match="not its name"):
        objective_of_motions(m, "forward")


# ------------------------------------------------------------------ the settings
def test_old_flat_adapt_keys_name_where_they_moved():
    from egoframe.scenario import apply_overrides, build_scenario

    reg = _registry()
    base = {"name": "x", "simulator": {"plugin": "linear"}, "textures": [{"plugin": "fake_noise"}], "gait": {"plugin": "cpg"}, "planner": {"plugin": "mpc"},
            "tasks": [{"plugin": "forward"}], "models": {"m": {"plugin": "action_only"}}}
    old = {"cusum_drift": "detect.cusum_drift", "detect_window": "detect.window", "finetune": "fine_tune.mode",
           "adapt_episodes": "fine_tune.episodes", "regait_population": "regait.population"}
    data = apply_overrides(base, [f"stages.adapt.{k}=3" for k in old] + ["stages.control.objective=step"], {})
    with pytest.raises(ConfigError) as info:
        build_scenario(data, registry=reg)
    text = str(info.value)
    for k, new in old.items():
        assert f"stages.adapt.{k}: unknown key '{k}': moved to stages.adapt.{new}" in text, text
    assert "stages.control.objective: unknown key 'objective': renamed to stages.control.score_on" in text
    # the new keys load; re-gait's population is the gait stage's unless given
    sc = build_scenario(apply_overrides(base, ["stages.adapt.detect.window=8", "stages.adapt.fine_tune.mode=head",
                                               "stages.control.score_on=step"], {}), registry=reg)
    assert sc.stages.adapt.detect.window == 8 and sc.stages.adapt.fine_tune.mode == "head" and sc.stages.control.score_on == "step"
    assert sc.stages.adapt.regait.population is None
