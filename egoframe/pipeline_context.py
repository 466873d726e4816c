"""What a pipeline stage receives: :class:`StageContext`."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import attrs

from .registry import Registry
from .scenario_schema import ComponentSpec, Scenario


@attrs.define
class StageContext:
    """Everything a stage function ``run(ctx)`` may use.

    A stage writes its artifacts into ``out`` (a temporary folder renamed into the cache
    when the stage returns) and reads its upstream stages' artifacts from ``inputs``.
    """

    scenario: Scenario
    registry: Registry
    out: Path
    inputs: dict[str, Path]
    seed: int
    log: logging.Logger
    run_dir: Path | None = None
    #: which replicate of a study this stage computes (0: the plain run)
    replicate: int = 0
    #: for the report stage: every replicate's stage folders (index 0 is ``inputs``' own)
    replicates: tuple[dict[str, Path], ...] = ()
    _executor: Any = None

    def build(self, spec: ComponentSpec) -> Any:
        return spec.build(self.registry)

    def executor(self):
        """The scenario's executor (built once per stage, closed by the pipeline)."""
        if self._executor is None:
            self._executor = self.build(self.scenario.executor)
        return self._executor

    def close(self) -> None:
        if self._executor is not None:
            self._executor.close()
            self._executor = None

    def progress(self, total: int | None, desc: str, unit: str = "it"):
        """A tqdm progress bar (to stderr; silent when not a terminal unless EGOFRAME_PROGRESS=1)."""
        from .progress import progress_bar

        return progress_bar(total=total, desc=desc, unit=unit)
