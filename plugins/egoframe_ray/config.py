"""Configuration of the ``ray`` executor."""

from __future__ import annotations

import attrs

from egoframe.config import field


@attrs.frozen
class RayConfig:
    address: str | None = field(
        None, "address of a running Ray cluster ('auto', 'ray://host:10001', ...); None: start a local one"
    )
    num_cpus: int | None = field(None, "CPUs of the local cluster started when address is None (None: all)", ge=1, le=4096)
    retries: int = field(2, "extra attempts of a task whose worker died or that hit an infrastructure error (deterministic errors are never retried)", ge=0, le=100)
    cpus_per_job: float = field(1.0, "CPUs reserved by each job", gt=0)
    include_dashboard: bool = field(False, "start Ray's dashboard with a local cluster")
