"""Jobs as Ray tasks.

``address: None`` starts a local Ray (``ray.init(num_cpus=...)``) on first use and shuts it
down on ``close``; an address connects to an existing cluster (left running on close).
Each job is one task run through :func:`egoframe.interfaces.executor.call_job`; retries are
decided here, in the driver, by the failure contract of :mod:`egoframe.interfaces.executor`:

* a deterministic error (``EgoframeError``, ``ValueError``, ``TypeError``, anything that is
  not an infrastructure failure) is not retried: the other tasks of the ``map`` are
  cancelled and the same exception type is raised here, its message prefixed with the job's
  key and component (``collect-shard-3 (simulator 'dart'): ...``);
* a dead worker (``WorkerCrashedError``, node / raylet / object-lost errors), ``OSError`` or
  an out-of-memory error is resubmitted up to ``retries`` times, each retry logged as a
  warning on ``egoframe.executor``; then ``RuntimeError`` names the job.

A local cluster's workers get the driver's ``sys.path`` (``PYTHONPATH``), so module-level job
functions importable here are importable there.

Scratch files: a local Ray writes its session (logs, object spilling, sockets) under
``_temp_dir``. When the pipeline runs (it sets ``$EGOFRAME_CACHE_DIR`` to the run's cache) that
is ``<cache>/ray-tmp`` (:func:`ray_temp_dir`), not the system's temp folder. Ray's unix socket
paths (``<temp_dir>/session_<date>_<time>_<µs>_<pid>/sockets/plasma_store.<n>``) must fit in
107 bytes, so ``_temp_dir`` may have at most :data:`MAX_TEMP_DIR` characters; when
``<cache>/ray-tmp`` is longer, Ray is given a short symbolic link
``/tmp/egoframe-ray-<hash of the folder>`` to it: the files still land under the cache, only
the link lives in ``/tmp``. Without ``$EGOFRAME_CACHE_DIR`` Ray keeps its default.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Sequence
from typing import Any

from egoframe.interfaces import Executor, Job
from egoframe.interfaces.executor import JobFailure, call_job, describe_failure, is_retryable, job_error, job_label, log

from .config import RayConfig


#: longest ``_temp_dir`` whose socket paths stay within the 107-byte AF_UNIX limit (the session
#: folder name is ≤ 42 characters, "/sockets/plasma_store.NN" 24, plus separators)
MAX_TEMP_DIR = 38


def _call(fn, args):  # kept for callers of the old task function; jobs run through call_job
    return fn(*args)


def ray_temp_dir(cache_dir: str | None = None) -> str | None:
    """The ``_temp_dir`` for a local Ray: ``<cache>/ray-tmp``, or a short link to it (module
    docstring); None when no cache is known (``$EGOFRAME_CACHE_DIR`` unset)."""
    import hashlib
    from pathlib import Path

    cache_dir = cache_dir if cache_dir is not None else os.environ.get("EGOFRAME_CACHE_DIR")
    if not cache_dir:
        return None
    target = Path(cache_dir).expanduser().absolute() / "ray-tmp"
    target.mkdir(parents=True, exist_ok=True)
    if len(str(target)) <= MAX_TEMP_DIR:
        return str(target)
    base = Path("/tmp") if Path("/tmp").is_dir() else Path(__import__("tempfile").gettempdir())
    link = base / f"egoframe-ray-{hashlib.sha256(str(target).encode()).hexdigest()[:12]}"
    if link.is_symlink() and os.readlink(link) == str(target):
        return str(link)
    if link.is_symlink():
        link.unlink()  # ours (same name: a hash of this folder), pointing at an older spelling
    elif link.exists():
        raise RuntimeError(f"ray: cannot link {link} to {target}: something else is in the way")
    tmp = link.with_name(f"{link.name}.{os.getpid()}")
    if tmp.is_symlink():
        tmp.unlink()
    os.symlink(str(target), tmp)
    os.replace(tmp, link)
    return str(link)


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
                kw = {}
                temp_dir = ray_temp_dir()
                if temp_dir is not None:
                    kw["_temp_dir"] = temp_dir
                ray.init(
                    num_cpus=self.config.num_cpus,
                    include_dashboard=self.config.include_dashboard,
                    log_to_driver=True,
                    runtime_env={"env_vars": {"PYTHONPATH": path}},
                    **kw,
                )
                self._started = True
            else:
                ray.init(address=self.config.address)
        if self.config.address is not None or self._started:
            self.workers = int(ray.cluster_resources().get("CPU", self.workers))
        if self._remote is None:
            # no retries by Ray itself: the driver classifies each failure (module docstring)
            self._remote = ray.remote(num_cpus=self.config.cpus_per_job, max_retries=0, retry_exceptions=False)(call_job)
        return ray

    def _submit(self, job: Job, i: int):
        return self._remote.options(name=(job.key or f"job{i}")[:60]).remote(job)

    @staticmethod
    def _unwrap(ray, exc: BaseException) -> BaseException:
        """What the job raised (the :class:`JobFailure` inside a ``RayTaskError``), or Ray's own
        error (a dead worker, a lost object ...)."""
        if isinstance(exc, ray.exceptions.RayTaskError):
            cause = getattr(exc, "cause", None)
            if isinstance(cause, BaseException):
                return cause
        return exc

    def map(self, jobs: Sequence[Job], progress: Callable[[int, int], None] | None = None) -> list[Any]:
        jobs = list(jobs)
        self.last_attempts = [0] * len(jobs)
        if not jobs:
            return []
        ray = self._ensure()
        index: dict[Any, int] = {}
        for i, job in enumerate(jobs):
            index[self._submit(job, i)] = i
            self.last_attempts[i] = 1
        results: list[Any] = [None] * len(jobs)
        remaining = list(index)
        done = 0
        while remaining:
            ready, remaining = ray.wait(remaining, num_returns=1)
            for ref in ready:
                i = index.pop(ref)
                try:
                    results[i] = ray.get(ref)
                except Exception as raw:  # noqa: BLE001 - RayTaskError(JobFailure), WorkerCrashedError, ...
                    exc = self._unwrap(ray, raw)
                    job = jobs[i]
                    if not is_retryable(exc) or self.last_attempts[i] > self.retries:
                        for r in remaining:
                            ray.cancel(r, force=True)
                        if not is_retryable(exc):
                            raise job_error(job, i, exc)
                        plugin = job.plugin or (exc.plugin if isinstance(exc, JobFailure) else "")
                        cause = exc.rebuild() if isinstance(exc, JobFailure) else exc
                        raise RuntimeError(
                            f"job {job_label(job, i, plugin)} failed after {self.last_attempts[i]} attempt(s): {describe_failure(exc)}"
                        ) from cause
                    plugin = job.plugin or (exc.plugin if isinstance(exc, JobFailure) else "")
                    log.warning("job %s: attempt %d of %d failed (%s); retrying", job_label(job, i, plugin),
                                self.last_attempts[i], self.retries + 1, describe_failure(exc))
                    self.last_attempts[i] += 1
                    new = self._submit(job, i)
                    index[new] = i
                    remaining.append(new)
                    continue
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
