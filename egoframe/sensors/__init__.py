"""Reusable sensor models, independent of any physics engine: the ground-plane camera
(:mod:`egoframe.sensors.ground_camera`) and the IMU error model (:mod:`egoframe.sensors.imu`)."""

from .ground_camera import GroundCamera, Placement, camera_rotation, checker, intrinsics
from .imu import PRESETS as IMU_PRESETS
from .imu import ImuModel, ImuSpec, spec_from

__all__ = ["GroundCamera", "Placement", "camera_rotation", "checker", "intrinsics", "IMU_PRESETS", "ImuModel", "ImuSpec", "spec_from"]
