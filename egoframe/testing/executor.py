"""Contract suite for :class:`egoframe.interfaces.Executor` implementations.

Use from pytest with a factory that builds a fresh executor::

    from egoframe.testing.executor import check_executor
    def test_my_executor(tmp_path):
        check_executor(lambda: MyExecutor(MyConfig(workers=2, retries=2)), tmp_path)

The job functions live in this module (importable by any worker process). Checks: results
in job order; picklable jobs and results; a job that raises a few times is retried and
succeeds; a job that always raises surfaces as one clear ``RuntimeError`` naming the job;
a job whose worker dies (``os._exit`` on its first attempt, remembered with a marker file)
is retried and the map completes with every other result intact.
"""

from __future__ import annotations

import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..interfaces import Executor, Job


# ---------------------------------------------------------------- job functions (module level)
def square_job(x: int, delay: float = 0.0) -> dict:
    """Returns ``{"x": x, "y": x*x, "arr": array}`` after an optional sleep (order test)."""
    if delay:
        time.sleep(delay)
    return {"x": x, "y": x * x, "arr": np.arange(x, dtype=np.float32)}


def flaky_job(marker_dir: str, name: str, failures: int, value: int) -> int:
    """Raises on its first ``failures`` attempts (counted in files), then returns ``value``."""
    d = Path(marker_dir)
    n = len(list(d.glob(f"{name}.attempt*")))
    (d / f"{name}.attempt{n}").write_text(str(os.getpid()))
    if n < failures:
        raise ValueError(f"flaky job {name}: planned failure {n + 1} of {failures}")
    return value


def always_fails_job(message: str) -> None:
    raise ValueError(message)


def die_once_job(marker: str, value: int, delay: float = 0.0) -> int:
    """Kills its worker process (``os._exit``) on the first attempt; returns ``value`` after."""
    if delay:
        time.sleep(delay)
    m = Path(marker)
    if not m.exists():
        m.write_text(str(os.getpid()))
        os._exit(17)
    return value


# ---------------------------------------------------------------- the suite
def check_executor(factory: Callable[[], Executor], tmp_dir: str | os.PathLike | None = None, *, kill_workers: bool = True) -> None:
    """Run the contract checks; raise ``AssertionError`` on the first violation.

    ``kill_workers=False`` skips the dead-worker check (for executors that run jobs in the
    calling process, where ``os._exit`` would end the test itself).
    """
    tmp = Path(tmp_dir) if tmp_dir is not None else Path(tempfile.mkdtemp(prefix="egoframe-exec-"))
    ex = factory()
    try:
        assert isinstance(ex, Executor), f"{type(ex).__name__} does not implement egoframe.interfaces.Executor"
        assert int(ex.workers) >= 1, "workers must be >= 1"
        assert int(ex.retries) >= 1, "the contract checks need retries >= 1"

        # 1. order preserved (later jobs finish first), values intact
        jobs = [Job(square_job, (i, 0.05 * (5 - i) if i < 5 else 0.0), key=f"sq{i}") for i in range(8)]
        seen: list[tuple[int, int]] = []
        out = ex.map(jobs, progress=lambda d, t: seen.append((d, t)))
        assert [r["x"] for r in out] == list(range(8)), f"results out of job order: {[r['x'] for r in out]}"
        assert all(r["y"] == r["x"] ** 2 for r in out)
        assert all(np.array_equal(r["arr"], np.arange(r["x"], dtype=np.float32)) for r in out)
        assert seen and seen[-1] == (8, 8), f"progress must end at (8, 8), got {seen[-1:] or 'no calls'}"
        assert ex.map([]) == [], "an empty job list gives an empty result list"

        # 2. a job that raises (fewer times than retries) is retried and succeeds
        flaky = tmp / "flaky"
        flaky.mkdir(parents=True, exist_ok=True)
        out = ex.map([Job(flaky_job, (str(flaky), "a", 1, 41), key="flaky-a"), Job(square_job, (3,), key="sq3")])
        assert out[0] == 41 and out[1]["y"] == 9, f"flaky job not retried correctly: {out!r}"
        assert len(list(flaky.glob("a.attempt*"))) == 2, "a job that raised once must run exactly twice"

        # 3. a job that always raises surfaces as a clear error naming the job
        try:
            ex.map([Job(square_job, (2,), key="fine"), Job(always_fails_job, ("boom-123",), key="doomed-job")])
        except RuntimeError as exc:
            text = str(exc)
            assert "doomed-job" in text, f"the error must name the job's key: {text!r}"
            assert "boom-123" in text, f"the error must carry the job's own message: {text!r}"
        else:
            raise AssertionError("a job that always raises must raise RuntimeError from map()")

        # 4. the executor still works after a failure
        out = ex.map([Job(square_job, (4,), key="after")])
        assert out[0]["y"] == 16

        # 5. a killed worker: the job is retried, every other job's result is intact
        if kill_workers:
            marker = tmp / "die-once.marker"
            if marker.exists():
                marker.unlink()
            jobs = [Job(square_job, (i, 0.02), key=f"k{i}") for i in range(3)]
            jobs.insert(1, Job(die_once_job, (str(marker), 99, 0.05), key="dies"))
            out = ex.map(jobs)
            assert marker.exists(), "the dying job never ran"
            assert out[1] == 99, f"a job whose worker died must be retried, got {out[1]!r}"
            assert [out[0]["x"], out[2]["x"], out[3]["x"]] == [0, 1, 2], "other results must be intact and in order"
    finally:
        ex.close()
