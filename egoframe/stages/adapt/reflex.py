"""The protective reflex: a fall precursor read from the IMU switches the robot to its neutral stance.

Some damages topple the robot within a few steps, before the damage detector has gathered its
evidence. The reflex watches for the precursor of a fall, not for the damage: per control step,
from the IMU samples of that step only (what the robot senses),

* the torso's tilt about its right (x) and forward (y) axes from the step's mean specific force
  (at rest ``Rᵀ(0, 0, g)``: ``φx = atan2(f_y, f_z)``, ``φy = atan2(−f_x, f_z)``), minus the intact
  robot's mean tilt (its walking posture is not upright everywhere);
* the tilt rate: the gyro's x and y over the last quarter of the step;
* the precursor ``s_t = max over the two axes of |φ − μ + τ·ω|``: the tilt extrapolated ``τ = lead``
  seconds ahead.

When ``s_t`` exceeds the threshold the controller holds the neutral stance (the zero action,
:class:`~egoframe.interfaces.Simulator`) from the next step to the episode's end. The threshold is
the ``quantile`` of ``s_t`` on intact episodes times ``margin`` (:meth:`ReflexCalibration.from_imu`),
calibrated on tuning seeds like the detector. The first ``early_steps`` steps of an episode have
thresholds of their own, the same rule applied to the intact values at that step: a gait starting
from the stance rocks little at first, and a damage that topples the robot within a few steps
shows there (measured: ``experiments/online_damage.py``, docs/adaptation.md).
"""

from __future__ import annotations

from collections.abc import Sequence

import attrs
import numpy as np

from ...control import Controller


def step_tilt(imu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The tilt (φx, φy) in rad from one step's IMU samples (S, 6) — gyro x, y, z then specific
    force x, y, z — and the tilt rate (ωx, ωy) in rad/s over the step's last quarter."""
    imu = np.asarray(imu, np.float64).reshape(-1, 6)
    if not len(imu):
        return np.zeros(2), np.zeros(2)
    f = imu[:, 3:6].mean(axis=0)
    tilt = np.array([np.arctan2(f[1], f[2]), np.arctan2(-f[0], f[2])])
    tail = imu[-max(1, len(imu) // 4):, 0:2]
    return tilt, tail.mean(axis=0)


def precursor(imu: np.ndarray, mu: Sequence[float], lead: float) -> float:
    """``s_t`` of one step (module docstring): the larger extrapolated tilt deviation, rad."""
    tilt, rate = step_tilt(imu)
    return float(np.max(np.abs(tilt - np.asarray(mu, np.float64) + float(lead) * rate)))


@attrs.frozen
class ReflexCalibration:
    """The intact robot's mean tilt ``mu`` (φx, φy), the extrapolation ``lead`` (s) and the trip
    ``threshold`` (rad) = ``quantile`` of the intact precursor × ``margin``."""

    mu: tuple[float, float]
    lead: float
    quantile: float
    margin: float
    quantile_value: float
    threshold: float
    steps: int
    #: thresholds of an episode's first steps (step k: the same rule on the intact values at step k)
    early: tuple[float, ...] = ()

    @classmethod
    def from_imu(cls, episodes: Sequence[Sequence[np.ndarray]], *, lead: float, quantile: float = 1.0,
                 margin: float = 1.2, early_steps: int = 0) -> ReflexCalibration:
        """Calibrate on intact episodes, each a sequence of per-step IMU arrays (S, 6), from the
        step after the reset."""
        steps = [np.asarray(s, np.float64) for ep in episodes for s in ep]
        if len(steps) < 2:
            raise ValueError("the reflex calibration needs at least two steps of intact walking")
        if not (0.0 < quantile <= 1.0) or margin <= 0 or lead < 0 or early_steps < 0:
            raise ValueError(f"reflex: quantile in (0, 1], margin > 0, lead >= 0 and early_steps >= 0 "
                             f"(got {quantile}, {margin}, {lead}, {early_steps})")
        mu = np.mean([step_tilt(s)[0] for s in steps], axis=0)
        values = [[precursor(s, mu, lead) for s in ep] for ep in episodes]
        q = float(np.quantile(np.concatenate([np.asarray(v, np.float64) for v in values]), quantile))
        early = []
        for k in range(int(early_steps)):
            at_k = [v[k] for v in values if len(v) > k]
            if len(at_k) < 2:
                raise ValueError(f"reflex: early_steps {early_steps} needs at least two intact episodes of {k + 1} steps")
            early.append(min(float(np.quantile(at_k, quantile)), q) * float(margin))
        return cls((float(mu[0]), float(mu[1])), float(lead), float(quantile), float(margin), q, q * float(margin), len(steps),
                   tuple(early))

    def signal(self, imu: np.ndarray) -> float:
        return precursor(imu, self.mu, self.lead)

    def threshold_at(self, k: int) -> float:
        """The threshold of an episode's step ``k`` (0: the first step after the reset)."""
        return self.early[k] if k < len(self.early) else self.threshold


class ReflexController(Controller):
    """Wraps any controller: once the precursor of an observed step exceeds the calibration's
    threshold, every later action is the neutral stance. ``tripped_at`` is the number of steps
    executed when it tripped (None: it never did); ``signals`` the precursor of every step."""

    def __init__(self, inner: Controller, calibration: ReflexCalibration):
        self.inner, self.calibration = inner, calibration
        self.name = f"{inner.name}+reflex"
        self.horizon = getattr(inner, "horizon", 1)
        self.tripped_at: int | None = None
        self.signals: list[float] = []
        self._started = False

    @property
    def estimate(self):
        return self.inner.estimate

    def start_episode(self) -> None:
        self.inner.start_episode()
        self.tripped_at, self.signals, self._started = None, [], False

    def observe(self, obs, action) -> None:
        if self._started:
            s = self.calibration.signal(obs.imu)
            self.signals.append(s)
            if self.tripped_at is None and s > self.calibration.threshold_at(len(self.signals) - 1):
                self.tripped_at = len(self.signals)
        self._started = True
        self.inner.observe(obs, action)

    def act(self, t, nominal, rng):
        if self.tripped_at is not None:
            self.last_plan_seconds = float("nan")
            return np.zeros(np.shape(nominal)[-1])
        a = self.inner.act(t, nominal, rng)
        self.last_plan_seconds = self.inner.last_plan_seconds
        return a


__all__ = ["ReflexCalibration", "ReflexController", "precursor", "step_tilt"]
