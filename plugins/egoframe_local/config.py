"""Configuration of the ``local`` executor."""

from __future__ import annotations

import attrs

from egoframe.config import field


@attrs.frozen
class LocalConfig:
    workers: int | None = field(None, "worker processes (None: os.cpu_count())", ge=1, le=256)
    retries: int = field(2, "extra attempts for a job whose worker died or that hit an infrastructure error (deterministic errors are never retried)", ge=0, le=100)
    inline: bool | None = field(
        None, "run jobs in this process instead of a pool (None: only when workers is 1)"
    )
    max_tasks_per_child: int | None = field(
        None, "replace a worker process after this many jobs (None: never)", ge=1, le=1_000_000
    )
