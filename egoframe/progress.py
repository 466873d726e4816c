"""Progress bars for long stages (tqdm on stderr)."""

from __future__ import annotations

import os
import sys


def progress_bar(total: int | None, desc: str, unit: str = "it"):
    from tqdm.auto import tqdm

    forced = os.environ.get("EGOFRAME_PROGRESS")
    disable = (not sys.stderr.isatty()) if forced is None else forced.strip() in {"0", "false", "no"}
    return tqdm(total=total, desc=desc, unit=unit, disable=disable, leave=False, dynamic_ncols=True)
