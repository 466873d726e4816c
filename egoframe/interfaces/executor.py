"""Executor: runs independent jobs (rollouts, collection shards), possibly in parallel."""

from __future__ import annotations

import abc
from collections.abc import Callable, Sequence
from typing import Any

import attrs


@attrs.frozen
class Job:
    """A picklable unit of work: ``fn(*args)``. ``fn`` must be importable at module level."""

    fn: Callable[..., Any]
    args: tuple = ()
    key: str = ""  # a label used in progress and error messages


class Executor(abc.ABC):
    """Construct with the plugin's config: ``Executor(config)``.

    ``map`` returns results in job order. A job whose worker dies (or raises) is retried up
    to ``retries`` times; results of a failed attempt are never used. Jobs must therefore be
    idempotent (collection shards write to a temporary folder and rename it at the end).
    """

    name: str = ""
    workers: int = 1
    retries: int = 2

    @abc.abstractmethod
    def map(
        self, jobs: Sequence[Job], progress: Callable[[int, int], None] | None = None
    ) -> list[Any]:
        """Run every job; ``progress(done, total)`` after each completes."""

    def close(self) -> None:  # noqa: B027 - optional
        """Release workers."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
