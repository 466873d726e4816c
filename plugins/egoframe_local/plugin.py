"""Registers the ``local`` executor (kind ``executor``)."""

import egoframe


@egoframe.hookimpl
def egoframe_register(registrar):
    registrar.add(
        "executor",
        "local",
        "egoframe_local.executor:LocalExecutor",
        config="egoframe_local.config:LocalConfig",
        description="process pool on this machine (spawn context); retries jobs whose worker died or hit an infrastructure error",
    )
