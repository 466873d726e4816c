"""Registers the built-in tasks (kind ``task``)."""

from __future__ import annotations

import egoframe

_CFG = "egoframe_tasks.config:TaskConfig"


@egoframe.hookimpl
def egoframe_register(registrar):
    registrar.add("task", "forward", "egoframe_tasks.tasks:Forward", config=_CFG,
                  description="walk forward: reward 2dy - |dx| (eq. 4), score a*y - b*|yaw| (eq. 8)")
    registrar.add("task", "backward", "egoframe_tasks.tasks:Backward", config=_CFG,
                  description="walk backward: reward -2dy - |dx| (eq. 7), score -a*y - b*|yaw| (eq. 11)")
    registrar.add("task", "turn_left", "egoframe_tasks.tasks:TurnLeft", config=_CFG,
                  description="turn left: reward dyaw (eq. 5), score a + b*yaw (eq. 9)")
    registrar.add("task", "turn_right", "egoframe_tasks.tasks:TurnRight", config=_CFG,
                  description="turn right: reward -dyaw (eq. 6), score a - b*yaw (eq. 10)")
    registrar.add("task", "sidestep_left", "egoframe_tasks.tasks:SidestepLeft", config=_CFG,
                  description="walk sideways left: reward -2dx - |dy|, score -a*x - b*|yaw|")
    registrar.add("task", "sidestep_right", "egoframe_tasks.tasks:SidestepRight", config=_CFG,
                  description="walk sideways right: reward 2dx - |dy|, score a*x - b*|yaw|")
    registrar.add("task", "goto", "egoframe_tasks.tasks:Goto", config="egoframe_tasks.config:GotoConfig",
                  description="reach a goal in the start frame by the robot's own odometry: reward the progress toward it, "
                              "score a*(d_start - d_end), success within a radius")
