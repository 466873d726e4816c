"""Baseline self-models (torch).

``action_only`` — the shared action branch ([previous action, candidate action], 24 → 128 →
128) and head (→ 256 → 6) of :mod:`egoframe.learn.nets`, no sensors.

``imu_ekf`` — the same network with 38 IMU features of the context step appended to the
branch input: 30 chunk statistics and 8 outputs of an attitude/velocity EKF run causally
through the episode (filterpy ``ExtendedKalmanFilter`` online; its vectorised twin over
episodes for datasets). Process model: Euler-rate kinematics of roll/pitch from the gyro and
``v̇ = f + g_b − ω×v`` for the body velocity; measurements: the accelerometer as gravity
(std ``ekf_r_acc``) and a weak zero-velocity pseudo-measurement (std ``ekf_r_zv``); process
noise ``ekf_q_att``/``ekf_q_v`` per propagation at 24 Hz. Full equations:
:mod:`egoframe.learn.imu_features`. Normalised features are clipped to ±``clip_sigma``.

``proprio`` — the same network with the context observation's joint encoder readings and
their change since the previous observation (2 × 12 values) appended to the branch input: a
floor for what the robot's own joints tell without a camera or an IMU.

``friction_oracle`` / ``friction_oracle_imu`` — ``action_only`` / ``imu_ekf`` with the
PRIVILEGED friction under each foot at the context observation appended (data collected on a
ground of materials, e.g. the ``patches`` texture): the upper bound of what knowing the ground
is worth to a model. Offline only — prediction accuracy, never a controller.
"""

from __future__ import annotations

from typing import ClassVar

from egoframe.learn.torch_model import TorchSelfModel

from .config import ActionOnlyConfig, FrictionOracleConfig, FrictionOracleImuConfig, ImuEkfConfig, ProprioConfig


class ActionOnlyModel(TorchSelfModel):
    name = "action_only"
    config_cls: ClassVar[type] = ActionOnlyConfig


class ImuEkfModel(TorchSelfModel):
    name = "imu_ekf"
    uses_imu: ClassVar[bool] = True
    config_cls: ClassVar[type] = ImuEkfConfig


class ProprioModel(TorchSelfModel):
    name = "proprio"
    uses_joints: ClassVar[bool] = True
    config_cls: ClassVar[type] = ProprioConfig


class FrictionOracleModel(TorchSelfModel):
    name = "friction_oracle"
    uses_ground: ClassVar[bool] = True
    config_cls: ClassVar[type] = FrictionOracleConfig


class FrictionOracleImuModel(TorchSelfModel):
    name = "friction_oracle_imu"
    uses_imu: ClassVar[bool] = True
    uses_ground: ClassVar[bool] = True
    config_cls: ClassVar[type] = FrictionOracleImuConfig
