"""The damage detector of the adapt stage: monitored episodes, the calibrated threshold, alarms.

Per executed step the monitor records ``prediction of the monitored model for the executed
action − odometry estimate of the motion then observed`` (:class:`MonitoredController`, which
reads only what the robot senses); the running statistic of those errors and its threshold,
calibrated on intact episodes, are :class:`egoframe.odometry.Calibration`'s
(``stages.adapt.detect``). The monitoring episodes run under the MPC or, with ``detect.monitor:
open_loop``, under the gait's nominal action (:class:`GaitPlanner`).
"""

from __future__ import annotations

import attrs
import numpy as np

from ...control import Controller, MPCController, run_control_episode
from ...odometry import Calibration, Odometry, OnlineDetector, first_alarm, step_features
from ...records import step_motions


class MonitoredController(Controller):
    """Wraps an MPC controller; records per executed step the model's prediction for the
    executed action (in the context it was chosen in), the odometry features and estimate of the
    motion then observed, and the step's IMU samples. Reads only sensed data (the loop hands it
    SensedObservations). With a ``detector`` (:class:`~egoframe.odometry.OnlineDetector`) the
    discrepancy statistic runs online: every observed step's error updates it as it arrives."""

    def __init__(self, inner: MPCController, odometry: Odometry, detector: OnlineDetector | None = None):
        self.inner = inner
        self.name = inner.name
        self.horizon = inner.horizon
        self.odometry_model = odometry
        self.detector = detector
        self.predictions: list[np.ndarray] = []
        self.odometry: list[np.ndarray] = []
        self.features: list[np.ndarray] = []
        self.imu: list[np.ndarray] = []
        self._prev: np.ndarray | None = None

    @property
    def estimate(self):
        return self.inner.estimate

    def start_episode(self) -> None:
        self.inner.start_episode()
        self.predictions, self.odometry, self.features, self.imu = [], [], [], []
        self._prev = None
        if self.detector is not None:
            self.detector = OnlineDetector(self.detector.calibration)

    def observe(self, obs, action) -> None:
        if self._prev is not None:  # (the reset's observation holds no motion)
            odo = self.odometry_model
            f = step_features(obs.frames, obs.imu, self._prev, odo.control_dt)
            est = np.asarray(odo.estimate_features(f)[0], np.float64)
            self.features.append(f)
            self.odometry.append(est)
            self.imu.append(np.asarray(obs.imu, np.float64))
            n = len(self.odometry)
            if self.detector is not None and len(self.predictions) >= n:
                self.detector.update(self.predictions[n - 1] - est)
        self._prev = np.array(obs.frames[-1])
        self.inner.observe(obs, action)

    def act(self, t, nominal, rng):
        a = self.inner.act(t, nominal, rng)
        self.last_plan_seconds = self.inner.last_plan_seconds
        self.predictions.append(np.asarray(self.inner.model.predict(np.asarray(a, np.float64)[None]), np.float64)[0])
        return a


@attrs.frozen(eq=False)
class MonitoredEpisode:
    seed: int
    score: float
    steps: int
    fell: bool
    predictions: np.ndarray  # (n, 6) model prediction per observed step
    odometry: np.ndarray  # (n, 6) odometry estimate
    truth: np.ndarray  # (n, 6) PRIVILEGED true motion (evaluation only)
    y: float
    x: float
    yaw: float

    @property
    def errors(self) -> np.ndarray:
        return self.predictions - self.odometry


class GaitPlanner:
    """A planner that executes the gait's nominal action: monitoring under the open-loop gait
    (the model still predicts every executed action; it does not choose them)."""

    name = "gait"
    horizon = 1

    def reset(self) -> None:
        pass

    def plan(self, score, nominal, rng):
        return np.asarray(nominal, np.float64)[0]


def run_monitored(world, texture, model, planner, task, gait, odometry, seeds, steps, bar=None, score_on="step") -> list[MonitoredEpisode]:
    """One monitored episode per seed (``score_on``: what the MPC scores a candidate on,
    ``stages.control.score_on``)."""
    out = []
    # never standing on arrival: the monitor's errors compare predictions of walking with what was sensed
    ctrl = MonitoredController(MPCController(model, planner, task, name="mpc", score_on=score_on, stop_on_arrival=False), odometry)
    for k, seed in enumerate(seeds):
        res = run_control_episode(world.sim, world.schedule, ctrl, gait, seed=int(seed), steps=steps, task=task, texture=texture,
                                  episode=k, on_step=(lambda _t: bar.update(1)) if bar is not None else None)
        if bar is not None:
            bar.update(steps - res.steps)
        n = len(ctrl.odometry)
        preds = np.asarray(ctrl.predictions[:n], np.float64).reshape(-1, 6)
        odo = np.asarray(ctrl.odometry, np.float64).reshape(-1, 6)
        truth = step_motions(res.poses, n)
        out.append(MonitoredEpisode(int(seed), float(res.score), int(res.steps), bool(res.fell or res.unstable), preds, odo, truth,
                                    float(res.y), float(res.x), float(res.yaw)))
    return out


def calibrate(cal: list[MonitoredEpisode], detect, log) -> Calibration:
    """The intact calibration (``detect``: ``stages.adapt.detect``); when no calibration episode lasted
    ``detect.window`` steps (the intact robot fell early) there is no statistic to calibrate on: the
    threshold is then infinite (no detection is claimed) and ``log`` says so."""
    try:
        return Calibration.from_episodes([e.errors for e in cal], window=detect.window, quantile=detect.calibration_quantile,
                                         margin=detect.threshold_margin, kind=detect.statistic, drift=detect.cusum_drift)
    except ValueError as exc:
        log.warning("adapt: calibration impossible (%s); detection disabled (threshold = inf)", exc)
        errs = [e.errors for e in cal if len(e.errors)]
        allv = np.concatenate(errs) if errs else np.zeros((0, 6))
        mu = allv.mean(axis=0) if len(allv) else np.zeros(6)
        sd = allv.std(axis=0) if len(allv) > 1 else np.ones(6)
        sd = np.where(sd > 1e-9, sd, 1e-9)
        return Calibration(tuple(map(float, mu)), tuple(map(float, sd)), int(detect.window), float(detect.calibration_quantile),
                           float(detect.threshold_margin), float("inf"), float("inf"), int(len(allv)), detect.statistic,
                           float(detect.cusum_drift), float("inf"))


def alarms(calib: Calibration, episodes: list[MonitoredEpisode]) -> tuple[list[np.ndarray], list[int | None]]:
    """The running statistic of every episode and the step index of its first alarm (None: no alarm)."""
    stats = [calib.statistic(e.errors) for e in episodes]
    return stats, [first_alarm(s, calib.threshold) for s in stats]


__all__ = ["GaitPlanner", "MonitoredController", "MonitoredEpisode", "alarms", "calibrate", "run_monitored"]
