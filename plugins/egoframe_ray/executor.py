"""Jobs as Ray tasks.

``address: None`` starts a local Ray (``ray.init(num_cpus=...)``) on first use and shuts it
down on ``close``; an address connects to an existing cluster (left running on close).
Each job is one task with ``max_retries = retries`` (a dead worker) and
``retry_exceptions = True`` (a raised exception), so a failed attempt never counts. A
local cluster's workers get the driver's ``sys.path`` (``PYTHONPATH``), so module-level job
functions importable here are importable there.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Sequence
from typing import Any

from egoframe.interfaces import Executor, Job

from .config import RayConfig


def _call(fn, args):
    return fn(*args)


class RayExecutor(Executor):
    def __init__(self, config: RayConfig | None = None):
        self.config = config or RayConfig()
        self.retries = int(self.config.retries)
        self.workers = int(self.config.num_cpus or os.cpu_count() or 1)
        self._started = False
        self._remote = None

    def __getstate__(self):
        return {"config": self.config}

    def __setstate__(self, state):
        self.__init__(state["config"])

    def _ensure(self):
        import ray

        if not ray.is_initialized():
            if self.config.address is None:
                path = os.pathsep.join(p for p in sys.path if p and os.path.isdir(p))
                ray.init(
                    num_cpus=self.config.num_cpus,
                    include_dashboard=self.config.include_dashboard,
                    log_to_driver=True,
                    runtime_env={"env_vars": {"PYTHONPATH": path}},
                )
                self._started = True
            else:
                ray.init(address=self.config.address)
        if self.config.address is not None or self._started:
            self.workers = int(ray.cluster_resources().get("CPU", self.workers))
        if self._remote is None:
            self._remote = ray.remote(
                num_cpus=self.config.cpus_per_job, max_retries=self.retries, retry_exceptions=True
            )(_call)
        return ray

    def map(self, jobs: Sequence[Job], progress: Callable[[int, int], None] | None = None) -> list[Any]:
        jobs = list(jobs)
        if not jobs:
            return []
        ray = self._ensure()
        refs = [self._remote.options(name=(job.key or f"job{i}")[:60]).remote(job.fn, job.args) for i, job in enumerate(jobs)]
        index = {ref: i for i, ref in enumerate(refs)}
        results: list[Any] = [None] * len(jobs)
        remaining = list(refs)
        done = 0
        while remaining:
            ready, remaining = ray.wait(remaining, num_returns=1)
            for ref in ready:
                i = index[ref]
                try:
                    results[i] = ray.get(ref)
                except Exception as exc:  # noqa: BLE001 - RayTaskError, WorkerCrashedError, ...
                    for r in remaining:
                        ray.cancel(r, force=True)
                    cause = getattr(exc, "cause", None) or exc
                    key = jobs[i].key or f"#{i}"
                    raise RuntimeError(
                        f"job {key} failed after {self.retries + 1} attempt(s): {type(cause).__name__}: {cause}"
                    ) from exc
                done += 1
                if progress is not None:
                    progress(done, len(jobs))
        return results

    def close(self) -> None:
        if self._started:
            import ray

            ray.shutdown()
            self._started = False
        self._remote = None
