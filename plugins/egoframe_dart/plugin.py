"""Registers the ``dart`` simulator and its robot presets (dartpy is imported only when one is built)."""

import egoframe

from .presets import PRESETS


@egoframe.hookimpl
def egoframe_register(registrar):
    registrar.add(
        "simulator",
        "dart",
        "egoframe_dart.simulator:DartSimulator",
        config="egoframe_dart.config:DartConfig",
        description="dartpy quadruped (or URDF robot) with SERVO position control, ground camera and IMU",
    )
    for name, (config, description) in PRESETS.items():
        registrar.add("simulator", name, "egoframe_dart.simulator:DartSimulator",
                      config=f"egoframe_dart.presets:{config.__name__}", description=description)
