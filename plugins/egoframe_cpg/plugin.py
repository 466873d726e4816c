"""Registers the ``cpg`` gait generator (kind ``gait``). Imports nothing heavy."""

import egoframe


@egoframe.hookimpl
def egoframe_register(registrar):
    registrar.add(
        "gait",
        "cpg",
        "egoframe_cpg.gait:CPGGait",
        config="egoframe_cpg.config:CPGConfig",
        description="sinusoidal CPG (supplement eq. 1), layouts shared/free/trot, elitist hill climbing (§3)",
    )
