"""A process-pool executor (``concurrent.futures`` with the *spawn* start method).

* Results come back in job order.
* A job that raises is retried up to ``retries`` times; after that a ``RuntimeError``
  names the job's key and carries the last error as its cause.
* A worker that dies (segfault, ``os._exit``, OOM kill) breaks the pool: the pool is
  rebuilt and every job that was in flight is retried (each such job is charged one
  attempt — at most ``workers`` jobs are ever in flight, so an innocent job is charged
  only for crashes that happened while it ran).
* ``workers == 1`` runs the jobs inline in this process (same results, no pickling
  round-trip) unless ``inline: false``.

The pool is kept between ``map`` calls (a gait optimisation calls ``map`` once per
generation; workers keep their per-process caches, e.g. built worlds) and released by
``close``.
"""

from __future__ import annotations

import multiprocessing
import os
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from egoframe.interfaces import Executor, Job

from .config import LocalConfig


def _call(fn, args):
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

    def _drop_pool(self) -> None:
        if self._pool is not None:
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

    # ------------------------------------------------------------------ map
    def _fail(self, job: Job, index: int, attempts: int, exc: BaseException):
        key = job.key or f"#{index}"
        detail = "".join(traceback.format_exception_only(type(exc), exc)).strip()
        raise RuntimeError(f"job {key} failed after {attempts} attempt(s): {detail}") from exc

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
                    except Exception as exc:  # noqa: BLE001
                        if self.last_attempts[i] > self.retries:
                            self._fail(job, i, self.last_attempts[i], exc)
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
                    inflight[pool.submit(_call, jobs[i].fn, jobs[i].args)] = i
                except BrokenProcessPool:
                    self.last_attempts[i] -= 1
                    pending.insert(0, i)
                    broken = True
                    break
            if not broken:
                finished, _ = wait(list(inflight), return_when=FIRST_COMPLETED)
                for fut in finished:
                    i = inflight.pop(fut)
                    try:
                        results[i] = fut.result()
                    except BrokenProcessPool as exc:
                        broken = True
                        if self.last_attempts[i] > self.retries:
                            self._drop_pool()
                            self._fail(jobs[i], i, self.last_attempts[i], exc)
                        pending.insert(0, i)
                        continue
                    except Exception as exc:  # noqa: BLE001 - the job raised
                        if self.last_attempts[i] > self.retries:
                            self._fail(jobs[i], i, self.last_attempts[i], exc)
                        pending.insert(0, i)
                        continue
                    done += 1
                    if progress is not None:
                        progress(done, n)
            if broken:
                # every job still in flight died with the pool: charge and resubmit it
                for fut, i in list(inflight.items()):
                    try:
                        results[i] = fut.result(timeout=0)
                        done += 1
                        if progress is not None:
                            progress(done, n)
                    except Exception as exc:  # noqa: BLE001
                        if self.last_attempts[i] > self.retries:
                            self._drop_pool()
                            self._fail(jobs[i], i, self.last_attempts[i], exc)
                        pending.append(i)
                inflight.clear()
                pending.sort()
                self._drop_pool()
        return results
