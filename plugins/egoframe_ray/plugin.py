"""Registers the ``ray`` executor (kind ``executor``). ray is imported only when built."""

import egoframe


@egoframe.hookimpl
def egoframe_register(registrar):
    registrar.add(
        "executor",
        "ray",
        "egoframe_ray.executor:RayExecutor",
        config="egoframe_ray.config:RayConfig",
        description="Ray tasks on a cluster (address) or a local Ray started on demand; retries failed tasks",
    )
