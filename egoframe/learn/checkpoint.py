"""Safe self-model checkpoints: ``torch.save`` of a dict of tensors plus JSON text.

Layout of the saved dict::

    {"format": "egoframe-self-model", "format_version": 1,
     "meta": "<JSON: plugin, config, normalisation, anything JSON-able>",
     "tensors": {name: tensor, ...}}

:func:`load_checkpoint` reads with ``torch.load(weights_only=True)``, which refuses any pickled
object that is not a tensor or a plain container, so loading never executes arbitrary code.
A corrupt or truncated file, a foreign file, or another format version raises
:class:`egoframe.errors.ArtifactError` naming the file.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from ..errors import ArtifactError

FORMAT = "egoframe-self-model"
FORMAT_VERSION = 1


def save_checkpoint(path: Path, meta: dict[str, Any], tensors: dict[str, Any]) -> None:
    import torch

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    blob = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "meta": json.dumps(meta, sort_keys=True),
        "tensors": {k: v.detach().to("cpu").contiguous() for k, v in tensors.items()},
    }
    tmp = path.with_name(path.name + f".tmp-{os.getpid()}")
    torch.save(blob, tmp)
    os.replace(tmp, path)


def load_checkpoint(path: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """Returns (meta, tensors)."""
    import torch

    path = Path(path)
    if not path.is_file():
        raise ArtifactError(f"{path}: self-model checkpoint not found")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unpickling failure is a bad artifact
        raise ArtifactError(f"{path}: not a readable egoframe self-model checkpoint ({type(exc).__name__}: {exc})") from exc
    if not isinstance(blob, dict) or blob.get("format") != FORMAT:
        raise ArtifactError(f"{path}: not an egoframe self-model checkpoint")
    if blob.get("format_version") != FORMAT_VERSION:
        raise ArtifactError(
            f"{path}: checkpoint format version {blob.get('format_version')} is not supported "
            f"(this egoframe reads version {FORMAT_VERSION}); train the model again"
        )
    try:
        meta = json.loads(blob["meta"])
        tensors = dict(blob["tensors"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ArtifactError(f"{path}: checkpoint is incomplete ({exc})") from exc
    return meta, tensors
