"""Registers the baseline self-models (no torch import here)."""

import egoframe


@egoframe.hookimpl
def egoframe_register(registrar):
    registrar.add(
        "self_model",
        "action_only",
        "egoframe_baselines.model:ActionOnlyModel",
        config="egoframe_baselines.config:ActionOnlyConfig",
        description="the shared action branch and head on [previous action, candidate action]; no sensors",
    )
    registrar.add(
        "self_model",
        "imu_ekf",
        "egoframe_baselines.model:ImuEkfModel",
        config="egoframe_baselines.config:ImuEkfConfig",
        description="filterpy EKF (roll, pitch, body velocity) + IMU chunk features + actions → the shared head",
    )
    registrar.add(
        "self_model",
        "proprio",
        "egoframe_baselines.model:ProprioModel",
        config="egoframe_baselines.config:ProprioConfig",
        description="joint encoder readings and their change + actions → the shared head (a proprioceptive floor)",
    )
    registrar.add(
        "self_model",
        "ridge",
        "egoframe_baselines.ridge:RidgeModel",
        config="egoframe_baselines.ridge:RidgeConfig",
        description="closed-form ridge regression on actions, IMU features and joint readings (a linear floor)",
    )
    registrar.add(
        "self_model",
        "friction_oracle",
        "egoframe_baselines.model:FrictionOracleModel",
        config="egoframe_baselines.config:FrictionOracleConfig",
        description="PRIVILEGED, offline only: action_only plus the friction under each foot (data on a ground of materials)",
    )
    registrar.add(
        "self_model",
        "friction_oracle_imu",
        "egoframe_baselines.model:FrictionOracleImuModel",
        config="egoframe_baselines.config:FrictionOracleImuConfig",
        description="PRIVILEGED, offline only: imu_ekf plus the friction under each foot (data on a ground of materials)",
    )
