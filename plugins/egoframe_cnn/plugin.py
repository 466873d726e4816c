"""Registers the visual self-models (no torch import here)."""

import egoframe


@egoframe.hookimpl
def egoframe_register(registrar):
    registrar.add(
        "self_model",
        "cnn",
        "egoframe_cnn.model:CnnModel",
        config="egoframe_cnn.config:CnnConfig",
        description="egocentric visual self-model: shared frame-pair encoder + temporal fusion + action branch (d3_pair_aux)",
    )
    registrar.add(
        "self_model",
        "cnn_imu",
        "egoframe_cnn.model:CnnImuModel",
        config="egoframe_cnn.config:CnnImuConfig",
        description="vision + IMU: zero-initialised visual correction on a trained, frozen base model (e.g. imu_ekf)",
    )
