"""Configuration of the ``local`` executor."""

from __future__ import annotations

import attrs

from egoframe.config import field


@attrs.frozen
class LocalConfig:
    workers: int | None = field(None, "worker processes (None: os.cpu_count())", ge=1)
    retries: int = field(2, "extra attempts for a job whose worker died or that raised", ge=0)
    inline: bool | None = field(
        None, "run jobs in this process instead of a pool (None: only when workers is 1)"
    )
    max_tasks_per_child: int | None = field(
        None, "replace a worker process after this many jobs (None: never)", ge=1
    )
