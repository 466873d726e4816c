"""The online damage detector, the protective reflex and the frames-only odometry, at tiny scale."""

from __future__ import annotations

import numpy as np
import pytest

from egoframe.control import Controller
from egoframe.odometry import Calibration, Odometry, OnlineDetector, first_alarm
from egoframe.records import quat_to_matrix
from egoframe.stages.adapt.reflex import ReflexCalibration, ReflexController, precursor, step_tilt

SCALE = np.array([0.01, 0.02, 0.01, 0.05, 0.05, 0.03])


def _errors(rng, T, bias=0.0, start=0):
    e = rng.normal(0, 1, (T, 6)) * SCALE
    e[start:, 1] += bias
    return e


@pytest.mark.parametrize("kind", ["cusum", "energy", "mean"])
def test_online_detector_equals_the_offline_statistic_up_to_its_first_alarm(kind):
    rng = np.random.default_rng(3)
    calib = Calibration.from_episodes([_errors(rng, 80) for _ in range(10)], window=6, quantile=1.0, margin=1.2, kind=kind)
    damaged = _errors(rng, 60, bias=0.05, start=20)
    offline = calib.statistic(damaged)
    det = OnlineDetector(calib)
    values = []
    for e in damaged:
        alarm = det.update(e)
        values.append(det.value)
        if alarm:
            break
    n = len(values)
    assert np.allclose(np.nan_to_num(values, nan=-1), np.nan_to_num(offline[:n], nan=-1))
    first = first_alarm(offline, calib.threshold)
    assert first is not None and det.first_alarm == first + 1  # steps executed at the alarm
    assert first >= 20  # not before the damage


def test_online_detector_restarts_after_an_alarm_and_counts_every_alarm():
    rng = np.random.default_rng(4)
    calib = Calibration.from_episodes([_errors(rng, 80) for _ in range(10)], window=6, quantile=1.0, margin=1.2)
    det = OnlineDetector(calib)
    errors = _errors(rng, 200, bias=0.08)  # a lasting mismatch: alarm after alarm
    for e in errors:
        det.update(e)
    # each alarm is the offline statistic's first alarm on the errors after the previous one (restarted from zero;
    # without the restart it would alarm at every step after the first)
    expected, start = [], 0
    while (a := first_alarm(calib.statistic(errors[start:]), calib.threshold)) is not None:
        start += a + 1
        expected.append(start)
    assert len(expected) >= 3 and det.alarms == expected and len(expected) < len(errors) - expected[0]
    quiet = OnlineDetector(calib)
    for e in _errors(np.random.default_rng(5), 200):
        quiet.update(e)
    assert len(quiet.alarms) <= 1


def _imu(R, rate=(0.0, 0.0), samples=8):
    """IMU samples of a body at rest with rotation R (specific force Rᵀ(0, 0, g)) and gyro ``rate``."""
    f = R.T @ np.array([0.0, 0.0, 9.81])
    return np.tile(np.r_[rate, 0.0, f], (samples, 1))


def _rot(axis, angle):
    h = angle / 2
    q = np.r_[np.cos(h), np.sin(h) * np.eye(3)[axis]]
    return quat_to_matrix(q)


def test_step_tilt_reads_pitch_and_roll_with_the_gyro_signs():
    for axis in (0, 1):
        for angle in (-0.3, 0.2):
            tilt, rate = step_tilt(_imu(_rot(axis, angle), rate=np.eye(2)[axis] * 0.7))
            assert tilt[axis] == pytest.approx(angle, abs=1e-9) and tilt[1 - axis] == pytest.approx(0, abs=1e-9)
            assert rate[axis] == pytest.approx(0.7)
    # the lead extrapolates the tilt along its rate: leaning and tipping further reads more than leaning alone
    lean = _rot(0, 0.1)
    assert precursor(_imu(lean, (0.5, 0)), (0, 0), 0.2) == pytest.approx(0.2)
    assert precursor(_imu(lean, (-0.5, 0)), (0, 0), 0.2) == pytest.approx(0.0, abs=1e-9)


def test_reflex_calibration_is_the_largest_intact_precursor_times_the_margin():
    rng = np.random.default_rng(0)
    eps = [[_imu(_rot(0, 0.05 + 0.02 * rng.normal()), (0.1 * rng.normal(), 0)) for _ in range(30)] for _ in range(4)]
    cal = ReflexCalibration.from_imu(eps, lead=0.1, quantile=1.0, margin=1.5)
    values = [precursor(s, cal.mu, 0.1) for ep in eps for s in ep]
    assert cal.mu[0] == pytest.approx(np.mean([step_tilt(s)[0][0] for ep in eps for s in ep]))
    assert cal.quantile_value == pytest.approx(max(values)) and cal.threshold == pytest.approx(1.5 * max(values))
    with pytest.raises(ValueError, match="at least two steps"):
        ReflexCalibration.from_imu([[eps[0][0]]], lead=0.1)
    # an episode's first steps get the same rule on the intact values at that step, never above the global one
    calm_start = [[_imu(_rot(0, 0.01 * (k + 1) * (1 + 0.1 * j))) for k in range(3)] + list(ep[3:]) for j, ep in enumerate(eps)]
    early = ReflexCalibration.from_imu(calm_start, lead=0.0, quantile=1.0, margin=1.5, early_steps=2)
    first = [precursor(ep[0], early.mu, 0.0) for ep in calm_start]
    assert early.threshold_at(0) == pytest.approx(1.5 * max(first)) and early.threshold_at(0) < early.threshold
    assert early.threshold_at(5) == early.threshold
    with pytest.raises(ValueError, match="early_steps 40"):
        ReflexCalibration.from_imu(calm_start, lead=0.0, early_steps=40)


class _Walker(Controller):
    name, horizon = "walker", 1

    def __init__(self):
        self.acted = 0

    def observe(self, obs, action):
        pass

    def act(self, t, nominal, rng):
        self.acted += 1
        return np.ones(np.shape(nominal)[-1])


class _Obs:
    def __init__(self, imu):
        self.imu = imu


def test_reflex_holds_the_stance_from_the_step_after_the_precursor_crosses():
    cal = ReflexCalibration((0.0, 0.0), 0.1, 1.0, 1.2, 0.1, 0.12, 100, early=(0.04,))
    walker = _Walker()
    ctrl = ReflexController(walker, cal)
    ctrl.start_episode()
    ctrl.observe(_Obs(_imu(np.eye(3))), np.zeros(12))  # the reset: no signal
    nominal = np.zeros((1, 12))
    tilts = [0.0, 0.05, 0.3, 0.0]
    actions = []
    for t, tilt in enumerate(tilts):
        actions.append(ctrl.act(t, nominal, None))
        ctrl.observe(_Obs(_imu(_rot(1, tilt))), actions[-1])
    actions.append(ctrl.act(len(tilts), nominal, None))
    assert ctrl.tripped_at == 3  # the third observed step crossed 0.12 rad (the first stayed below its own 0.04)
    assert [float(a.sum()) for a in actions] == [12, 12, 12, 0, 0]  # stance from the next step on, for good
    assert walker.acted == 3
    ctrl.start_episode()
    assert ctrl.tripped_at is None and ctrl.signals == []
    # the first step has a threshold of its own: 0.05 rad there trips (later it would not)
    ctrl.observe(_Obs(_imu(np.eye(3))), np.zeros(12))
    ctrl.act(0, nominal, None)
    ctrl.observe(_Obs(_imu(_rot(1, 0.05))), np.zeros(12))
    assert ctrl.tripped_at == 1 and float(ctrl.act(1, nominal, None).sum()) == 0


def test_frames_only_odometry_reads_a_full_feature_row():
    rng = np.random.default_rng(2)
    X = rng.normal(size=(500, 8))
    Y = X[:, :3] @ rng.normal(size=(3, 6))
    frames_only = Odometry.fit_features(X[:400, :3], Y[:400], X[400:, :3], Y[400:], n_frames=2, control_dt=0.1)
    with pytest.raises(ValueError, match="width 8, the model reads 3"):  # not declared frames-only: a mismatch
        frames_only.estimate_features(X[400:])
    frames_only.info["inputs"] = "frames"  # as fit_frames_only declares it
    assert np.allclose(frames_only.estimate_features(X[400:]), frames_only.estimate_features(X[400:, :3]))
    with pytest.raises(ValueError, match="width 2"):
        frames_only.estimate_features(X[400:, :2])


class _Model:
    """Predicts a bias that grows with every call: an error paired with the wrong step shows."""

    def __init__(self, bias):
        self.bias, self.calls = bias, 0

    def predict(self, actions):
        self.calls += 1
        return np.tile(self.bias * self.calls, (len(actions), 1))


class _Inner(Controller):
    name, horizon = "inner", 1

    def __init__(self, model):
        self.model = model

    def observe(self, obs, action):
        pass

    def act(self, t, nominal, rng):
        return np.zeros(12)


class _Sensed:
    def __init__(self, rng):
        self.frames = rng.integers(0, 255, (2, 32, 32)).astype(np.uint8)
        self.imu = rng.normal(0, 1, (8, 6)).astype(np.float32)


def test_monitored_controller_runs_the_detector_online_as_the_recorded_errors_replay():
    from egoframe.odometry import n_frame_features, n_imu_features, step_features
    from egoframe.stages.adapt.monitor import MonitoredController

    rng = np.random.default_rng(7)
    d = n_frame_features(2) + n_imu_features()
    odo = Odometry.fit_features(rng.normal(size=(200, d)), rng.normal(size=(200, 6)) * SCALE, None, None, n_frames=2, control_dt=0.1)
    calib = Calibration.from_episodes([_errors(rng, 60) for _ in range(5)], window=5, quantile=1.0, margin=1.2)
    ctrl = MonitoredController(_Inner(_Model(np.array([0.0, 0.02, 0, 0, 0, 0]))), odo, OnlineDetector(calib))  # a drifting model
    ctrl.start_episode()
    prev = _Sensed(rng)
    ctrl.observe(prev, np.zeros(12))
    for t in range(30):
        a = ctrl.act(t, np.zeros((1, 12)), rng)
        obs = _Sensed(rng)
        ctrl.observe(obs, a)
        assert np.allclose(ctrl.odometry[-1], odo.estimate_features(step_features(obs.frames, obs.imu, prev.frames[-1], 0.1))[0])
        prev = obs
    errors = np.asarray(ctrl.predictions) - np.asarray(ctrl.odometry)
    assert np.allclose(np.asarray(ctrl.predictions)[:, 1], 0.02 * np.arange(1, 31))  # step t's prediction, in order
    replay = OnlineDetector(calib)
    for e in errors:
        replay.update(e)
    assert ctrl.detector.alarms and ctrl.detector.alarms == replay.alarms
    assert len(ctrl.imu) == len(ctrl.features) == 30
    ctrl.start_episode()  # a fresh detector per episode
    assert ctrl.detector.alarms == [] and ctrl.detector.steps == 0


def test_false_alarms_per_hour_counts_every_alarm_of_the_online_detector_per_hour_walked():
    from egoframe.stages.adapt.monitor import MonitoredEpisode
    from egoframe.stages.adapt.report import _alarms_per_hour

    rng = np.random.default_rng(8)
    calib = Calibration.from_episodes([_errors(rng, 80) for _ in range(10)], window=6, quantile=1.0, margin=1.2)
    zeros = np.zeros((1, 6))

    def episode(errors):
        return MonitoredEpisode(0, 0.0, len(errors), False, errors, np.zeros_like(errors), np.zeros_like(errors), 0.0, 0.0, 0.0)

    eps = [episode(_errors(rng, 100, bias=0.08)), episode(_errors(rng, 100))]
    expected = 0
    for e in eps:
        det = OnlineDetector(calib)
        for err in e.errors:
            det.update(err)
        expected += len(det.alarms)
    assert expected >= 3
    assert _alarms_per_hour(calib, eps, 0.25) == pytest.approx(expected / (200 * 0.25 / 3600))
    assert np.isnan(_alarms_per_hour(calib, [episode(zeros[:0])], 0.25))
