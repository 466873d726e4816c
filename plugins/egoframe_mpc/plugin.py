"""Registers the ``mpc`` planner (kind ``planner``)."""

from __future__ import annotations

import egoframe


@egoframe.hookimpl
def egoframe_register(registrar):
    registrar.add(
        "planner",
        "mpc",
        "egoframe_mpc.planner:SamplingMPC",
        config="egoframe_mpc.config:MPCConfig",
        description="sampling MPC: greedy 1-step (the reference: 50 candidates, sigma 0.2), CEM or MPPI with horizon",
    )
