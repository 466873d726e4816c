"""A process-pool executor (``concurrent.futures`` with the *spawn* start method).

* Results come back in job order.
* A job that raises a deterministic error (an ``EgoframeError``, ``ValueError``,
  ``TypeError``, any error that is not an infrastructure failure) is **not** retried: ``map``
  stops the other jobs of the call (their workers are ended, the pool rebuilt on the next
  call) and re-raises the same exception type, its message prefixed with the job's key and
  the component it ran, e.g. ``collect-shard-3 (simulator 'dart'): ...`` (see
  :mod:`egoframe.interfaces.executor`).
* A job that fails with an infrastructure error (``OSError``, ``MemoryError``, …) is retried
  up to ``retries`` times, each retry logged as a warning on ``egoframe.executor``; after
  that a ``RuntimeError`` names the job's key and carries the last error as its cause.
* A worker that dies (segfault, ``os._exit``, OOM kill) breaks the pool: the pool is
  rebuilt and every job that was in flight is retried (each such job is charged one
  attempt — at most ``workers`` jobs are ever in flight, so an innocent job is charged
  only for crashes that happened while it ran).
* Exceptions travel home in a picklable carrier (:class:`egoframe.interfaces.executor.JobFailure`),
  so an exception that cannot be pickled or unpickled never breaks the pool.
* ``workers == 1`` runs the jobs inline in this process (same results and the same failure
  rules, no pickling round-trip) unless ``inline: false``.

The pool is kept between ``map`` calls (a gait optimisation calls ``map`` once per
generation; workers keep their per-process caches, e.g. built worlds) and released by
``close``.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from egoframe.interfaces import Executor, Job
from egoframe.interfaces.executor import JobFailure, call_job, describe_failure, is_retryable, job_error, job_label, job_plugin, log

from .config import LocalConfig


def _call(fn, args):
    """The task function of egoframe before the failure contract (kept: a parent process
    started with that version may still ship it to workers that import this one)."""
    return fn(*args)


def _exit_with_parent(parent_pid: int) -> None:
    """Worker initializer: end this worker when the parent process is gone (killed with
    SIGKILL, say), instead of finishing a long job for nobody."""
    import threading
    import time

    def watch():
        while True:
            if os.getppid() != parent_pid:
                os._exit(1)
            time.sleep(1.0)

    threading.Thread(target=watch, name="egoframe-parent-watch", daemon=True).start()


class LocalExecutor(Executor):
    def __init__(self, config: LocalConfig | None = None):
        self.config = config or LocalConfig()
        self.workers = int(self.config.workers or os.cpu_count() or 1)
        self.retries = int(self.config.retries)
        self.inline = self.workers == 1 if self.config.inline is None else bool(self.config.inline)
        self._pool: ProcessPoolExecutor | None = None
        #: attempts made per job in the last ``map`` (diagnostics, used by tests)
        self.last_attempts: list[int] = []

    # ------------------------------------------------------------------ pool
    def _get_pool(self) -> ProcessPoolExecutor:
        if self._pool is None:
            kw: dict[str, Any] = {}
            if self.config.max_tasks_per_child is not None:
                kw["max_tasks_per_child"] = self.config.max_tasks_per_child
            self._pool = ProcessPoolExecutor(
                max_workers=self.workers,
                mp_context=multiprocessing.get_context("spawn"),
                initializer=_exit_with_parent,
                initargs=(os.getpid(),),
                **kw,
            )
        return self._pool

    def _drop_pool(self, *, kill: bool = False) -> None:
        """Release the pool; ``kill`` ends its workers first (jobs still running are abandoned:
        jobs are idempotent, and a failed ``map`` must not wait for them)."""
        if self._pool is not None:
            if kill:
                for proc in list((getattr(self._pool, "_processes", None) or {}).values()):
                    try:
                        proc.terminate()
                    except Exception:  # noqa: BLE001 - already gone
                        pass
            try:
                self._pool.shutdown(wait=True, cancel_futures=True)
            except Exception:  # noqa: BLE001 - a broken pool may complain; it is gone anyway
                pass
            self._pool = None

    def close(self) -> None:
        self._drop_pool()

    def __getstate__(self):  # an executor travels without its pool
        return {"config": self.config}

    def __setstate__(self, state):
        self.__init__(state["config"])

    # ------------------------------------------------------------------ failures
    def _retry_or_raise(self, jobs: Sequence[Job], i: int, exc: BaseException, busy: bool = True) -> None:
        """Return when job ``i`` gets another attempt (logged); raise when it must not.

        Deterministic errors raise at once with their own type (:func:`job_error`); an
        infrastructure failure (``exc`` a worker death or :func:`is_retryable`) raises
        ``RuntimeError`` once ``1 + retries`` attempts are spent. Before raising, the workers
        are ended when other jobs are still running (``busy``): a failed ``map`` does not
        wait for them."""
        job, attempts = jobs[i], self.last_attempts[i]
        worker_died = isinstance(exc, BrokenProcessPool)
        if not worker_died and not is_retryable(exc):
            if busy:
                self._drop_pool(kill=True)
            raise job_error(job, i, exc)
        plugin = job.plugin or (exc.plugin if isinstance(exc, JobFailure) else "" if worker_died else job_plugin(exc, job))
        label = job_label(job, i, plugin)
        detail = "its worker process died" if worker_died else describe_failure(exc)
        if attempts > self.retries:
            if busy or worker_died:
                self._drop_pool(kill=True)
            cause = exc.rebuild() if isinstance(exc, JobFailure) else exc
            raise RuntimeError(f"job {label} failed after {attempts} attempt(s): {detail}") from cause
        log.warning("job %s: attempt %d of %d failed (%s); retrying", label, attempts, self.retries + 1, detail)

    # ------------------------------------------------------------------ map
    def map(self, jobs: Sequence[Job], progress: Callable[[int, int], None] | None = None) -> list[Any]:
        jobs = list(jobs)
        n = len(jobs)
        self.last_attempts = [0] * n
        results: list[Any] = [None] * n
        if n == 0:
            return results
        if self.inline:
            for i, job in enumerate(jobs):
                while True:
                    self.last_attempts[i] += 1
                    try:
                        results[i] = job.fn(*job.args)
                        break
                    except Exception as exc:  # noqa: BLE001 - classified: retried or raised
                        self._retry_or_raise(jobs, i, exc, busy=False)
                if progress is not None:
                    progress(i + 1, n)
            return results

        pending = list(range(n))  # not yet submitted (in order)
        inflight: dict[Any, int] = {}
        done = 0
        while pending or inflight:
            pool = self._get_pool()
            broken = False
            while pending and len(inflight) < self.workers:
                i = pending.pop(0)
                self.last_attempts[i] += 1
                try:
                    inflight[pool.submit(call_job, jobs[i])] = i
                except BrokenProcessPool:
                    self.last_attempts[i] -= 1
                    pending.insert(0, i)
                    broken = True
                    break
            if not broken:
                finished, _ = wait(list(inflight), return_when=FIRST_COMPLETED)
                for fut in sorted(finished, key=lambda f: inflight[f]):
                    i = inflight.pop(fut)
                    try:
                        results[i] = fut.result()
                    except BrokenProcessPool as exc:
                        broken = True
                        self._retry_or_raise(jobs, i, exc)
                        pending.insert(0, i)
                        continue
                    except Exception as exc:  # noqa: BLE001 - the job raised (a JobFailure), or its pickling failed
                        self._retry_or_raise(jobs, i, exc, busy=bool(inflight))
                        pending.insert(0, i)
                        continue
                    done += 1
                    if progress is not None:
                        progress(done, n)
            if broken:
                # every job still in flight died with the pool: charge and resubmit it
                for fut, i in sorted(inflight.items(), key=lambda kv: kv[1]):
                    try:
                        results[i] = fut.result(timeout=0)
                        done += 1
                        if progress is not None:
                            progress(done, n)
                    except BrokenProcessPool as exc:
                        self._retry_or_raise(jobs, i, exc)
                        pending.append(i)
                    except Exception as exc:  # noqa: BLE001 - it finished with its own failure
                        self._retry_or_raise(jobs, i, exc)
                        pending.append(i)
                inflight.clear()
                pending.sort()
                self._drop_pool()
        return results
