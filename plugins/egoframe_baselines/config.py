"""Configuration of the baseline self-models (same training protocol as the visual ones)."""

from __future__ import annotations

from typing import ClassVar

import attrs

from egoframe.config import field
from egoframe.learn.config import TrainFields


@attrs.frozen
class ActionOnlyConfig(TrainFields):
    max_epochs: float = field(40.0, "epoch budget (what 30 s bought on the idle 2-core machine, now counted)", gt=0, le=10_000)
    patience: int = field(10, "stop after this many validations without improvement", ge=1, le=100_000)


@attrs.frozen
class ImuEkfConfig(ActionOnlyConfig):
    ekf_q_att: float = field(0.02, "EKF attitude process noise std per propagation (rad)", gt=0)
    ekf_q_v: float = field(0.05, "EKF velocity process noise std per propagation (m/s)", gt=0)
    ekf_r_acc: float = field(1.5, "std of the accelerometer-as-gravity measurement (m/s²)", gt=0)
    ekf_r_zv: float = field(0.15, "std of the zero-velocity pseudo-measurement (m/s)", gt=0)
    ekf_block: int = field(10, "IMU samples averaged per EKF propagation (10 at 240 Hz = 24 Hz)", ge=1, le=10_000)
    # (no control period here: it is the one the dataset records — its IMU samples are evenly spaced over it)


@attrs.frozen
class ProprioConfig(ActionOnlyConfig):
    """The proprioceptive baseline: joint encoder readings (and their change) + actions."""


@attrs.frozen
class FrictionOracleConfig(ActionOnlyConfig):
    """``friction_oracle``: action_only's settings; the model reads the PRIVILEGED ground."""

    #: an offline bound for prediction accuracy: never a controller (egoframe validate refuses
    #: ``mpc+<it>``, and the default controllers leave it out)
    offline_only: ClassVar[bool] = True


@attrs.frozen
class FrictionOracleImuConfig(ImuEkfConfig):
    """``friction_oracle_imu``: imu_ekf's settings; the model reads the PRIVILEGED ground."""

    offline_only: ClassVar[bool] = True
