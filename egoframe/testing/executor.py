"""Contract suite for :class:`egoframe.interfaces.Executor` implementations.

Use from pytest with a factory that builds a fresh executor::

    from egoframe.testing.executor import check_executor
    def test_my_executor(tmp_path):
        check_executor(lambda: MyExecutor(MyConfig(workers=2, retries=2)), tmp_path)

The job functions live in this module (importable by any worker process). Checks:

1. results in job order, picklable jobs and results, progress ends at ``(n, n)``;
2. a job failing with an infrastructure error (``ConnectionError``, an ``OSError``) fewer
   times than ``retries`` is retried and succeeds, and the retry is logged as a warning on
   the ``egoframe.executor`` logger naming the job;
3. deterministic errors are *not* retried and keep their type: a ``ValueError``, a
   ``ConfigError`` (its ``problems`` intact) and an exception class that cannot be
   unpickled each run exactly once and come out of ``map`` as that type, the message naming
   the job's key, the component of ``Job.plugin`` and the original message;
4. the executor still works after a failure;
5. a job whose worker dies (``os._exit`` on its first attempt, remembered with a marker
   file) is retried (logged) and the map completes with every other result intact.

The contract itself is documented in :mod:`egoframe.interfaces.executor`.
"""

from __future__ import annotations

import logging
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


def _attempt(marker_dir: str, name: str) -> int:
    """Record one attempt of job ``name`` in ``marker_dir``; the number of earlier ones."""
    d = Path(marker_dir)
    n = len(list(d.glob(f"{name}.attempt*")))
    (d / f"{name}.attempt{n}").write_text(str(os.getpid()))
    return n


def attempts_made(marker_dir: str | os.PathLike, name: str) -> int:
    """How many attempts of job ``name`` ran (see :func:`flaky_job`, :func:`fails_job`)."""
    return len(list(Path(marker_dir).glob(f"{name}.attempt*")))


def flaky_job(marker_dir: str, name: str, failures: int, value: int) -> int:
    """Fails with a transient infrastructure error (``ConnectionError``) on its first
    ``failures`` attempts (counted in files), then returns ``value``."""
    n = _attempt(marker_dir, name)
    if n < failures:
        raise ConnectionError(f"flaky job {name}: planned transient failure {n + 1} of {failures}")
    return value


def always_fails_job(message: str) -> None:
    raise ValueError(message)


class NeedsTwoArguments(ValueError):
    """An exception whose constructor takes two arguments: ``pickle`` cannot rebuild it (the
    classic way to break a process pool)."""

    def __init__(self, message: str, code: int):
        super().__init__(f"{message} (code {code})")
        self.code = code


def fails_job(marker_dir: str, name: str, error: str, message: str) -> None:
    """Records its attempt, then raises ``error``: ``"value"`` (``ValueError``), ``"type"``
    (``TypeError``), ``"config"`` (``ConfigError`` with two problems) or ``"unpicklable"``
    (:class:`NeedsTwoArguments`)."""
    from ..errors import ConfigError

    _attempt(marker_dir, name)
    if error == "value":
        raise ValueError(message)
    if error == "type":
        raise TypeError(message)
    if error == "config":
        raise ConfigError(message, problems=[message, "second problem"])
    if error == "unpicklable":
        raise NeedsTwoArguments(message, 7)
    raise AssertionError(f"unknown error kind {error!r}")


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
class _Records(logging.Handler):
    def __init__(self):
        super().__init__(logging.WARNING)
        self.messages: list[str] = []

    def emit(self, record):
        self.messages.append(record.getMessage())


def check_executor(factory: Callable[[], Executor], tmp_dir: str | os.PathLike | None = None, *, kill_workers: bool = True) -> None:
    """Run the contract checks; raise ``AssertionError`` on the first violation.

    ``kill_workers=False`` skips the dead-worker check (for executors that run jobs in the
    calling process, where ``os._exit`` would end the test itself).
    """
    from ..errors import ConfigError

    tmp = Path(tmp_dir) if tmp_dir is not None else Path(tempfile.mkdtemp(prefix="egoframe-exec-"))
    logger = logging.getLogger("egoframe.executor")
    records = _Records()
    logger.addHandler(records)
    old_level = logger.level
    if not logger.isEnabledFor(logging.WARNING):
        logger.setLevel(logging.WARNING)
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

        # 2. a transient infrastructure error (fewer times than retries) is retried, and logged
        flaky = tmp / "flaky"
        flaky.mkdir(parents=True, exist_ok=True)
        records.messages.clear()
        out = ex.map([Job(flaky_job, (str(flaky), "a", 1, 41), key="flaky-a"), Job(square_job, (3,), key="sq3")])
        assert out[0] == 41 and out[1]["y"] == 9, f"flaky job not retried correctly: {out!r}"
        assert attempts_made(flaky, "a") == 2, "a job that failed once with ConnectionError must run exactly twice"
        assert any("flaky-a" in m for m in records.messages), (
            f"a retry must be logged as a warning on the 'egoframe.executor' logger naming the job; got {records.messages!r}"
        )

        # 3. deterministic errors: not retried, same type in the parent, message names the job and component
        det = tmp / "deterministic"
        det.mkdir(parents=True, exist_ok=True)
        cases = [
            ("value", ValueError, "boom-123", ""),
            ("config", ConfigError, "bad-setting-456", "simulator 'fake'"),
            ("unpicklable", NeedsTwoArguments, "odd-789", ""),
        ]
        for error, etype, message, plugin in cases:
            name = f"doomed-{error}"
            try:
                ex.map([Job(square_job, (2,), key="fine"), Job(fails_job, (str(det), name, error, message), key=name, plugin=plugin)])
            except etype as exc:
                text = str(exc)
                assert name in text, f"the error must name the job's key {name!r}: {text!r}"
                assert message in text, f"the error must carry the job's own message {message!r}: {text!r}"
                if plugin:
                    assert f"({plugin})" in text, f"the error must name the job's component ({plugin}): {text!r}"
                if etype is ConfigError:
                    assert "second problem" in exc.problems, f"ConfigError.problems must survive the trip: {exc.problems!r}"
            except Exception as exc:  # noqa: BLE001 - the wrong type is the violation
                raise AssertionError(
                    f"a job raising {etype.__name__} must make map() raise {etype.__name__}, not {type(exc).__name__}: {exc}"
                ) from exc
            else:
                raise AssertionError(f"a job that raises {etype.__name__} must make map() raise it")
            n = attempts_made(det, name)
            assert n == 1, f"a deterministic error ({etype.__name__}) must not be retried: the job ran {n} times"

        # 4. the executor still works after a failure
        out = ex.map([Job(square_job, (4,), key="after")])
        assert out[0]["y"] == 16

        # 5. a killed worker: the job is retried (logged), every other job's result is intact
        if kill_workers:
            marker = tmp / "die-once.marker"
            if marker.exists():
                marker.unlink()
            records.messages.clear()
            jobs = [Job(square_job, (i, 0.02), key=f"k{i}") for i in range(3)]
            jobs.insert(1, Job(die_once_job, (str(marker), 99, 0.05), key="dies"))
            out = ex.map(jobs)
            assert marker.exists(), "the dying job never ran"
            assert out[1] == 99, f"a job whose worker died must be retried, got {out[1]!r}"
            assert [out[0]["x"], out[2]["x"], out[3]["x"]] == [0, 1, 2], "other results must be intact and in order"
            assert any("dies" in m for m in records.messages), (
                f"the retry of a job whose worker died must be logged on 'egoframe.executor'; got {records.messages!r}"
            )
    finally:
        ex.close()
        logger.removeHandler(records)
        logger.setLevel(old_level)
