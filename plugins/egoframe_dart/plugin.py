"""Registers the ``dart`` simulator (dartpy is imported only when it is built)."""

import egoframe


@egoframe.hookimpl
def egoframe_register(registrar):
    registrar.add(
        "simulator",
        "dart",
        "egoframe_dart.simulator:DartSimulator",
        config="egoframe_dart.config:DartConfig",
        description="dartpy quadruped (or URDF robot) with SERVO position control, ground camera and IMU",
    )
