"""Safe self-model checkpoints: ``torch.save`` of a dict of tensors plus JSON text.

Layout of the saved dict::

    {"format": "egoframe-self-model", "format_version": 1,
     "meta": "<JSON: plugin, config, normalisation, anything JSON-able>",
     "tensors": {name: tensor, ...}}

:func:`load_checkpoint` reads with ``torch.load(weights_only=True)``, which refuses any pickled
object that is not a tensor or a plain container, so loading never executes arbitrary code.
Every failure raises :class:`egoframe.errors.ArtifactError` naming the file and the fix
(``rerun with --force train``, which writes the checkpoint again):

* a file whose pickle holds code or objects other than tensors and plain containers is
  *refused* as such ("contains code or unsupported objects (<what>)"). The message never
  repeats torch's advice to load it with ``weights_only=False`` — that would execute
  whatever the file holds; egoframe's own checkpoints never need it;
* a corrupt, truncated or foreign file, or another format version, says so.
"""

from __future__ import annotations

import json
import os
import re
import warnings
from pathlib import Path
from typing import Any

from ..errors import ArtifactError

FORMAT = "egoframe-self-model"
FORMAT_VERSION = 1
FIX = "rerun with --force train"


def _torch_detail(exc: BaseException) -> str:
    """The specific reason inside torch's message for a refused or unreadable file (the
    global it refused, or the first sentence of its error), without its advice
    (``weights_only=False``, ``add_safe_globals``, documentation links)."""
    text = re.sub(r"\x1b\[[0-9;]*m", "", str(exc))
    refused = re.search(r"Unsupported global: GLOBAL\s+(\S+)", text)
    if refused:
        return f"the pickle references {refused.group(1)}"
    marker = "WeightsUnpickler error:"
    if marker in text:
        text = text.split(marker, 1)[1]
    for part in re.split(r"(?<=[.!?])\s+|\n+", text):
        part = part.strip()
        if part and not re.search(r"weights_only|safe_globals|allowlist|torch\.load|documentation|file an issue|trusted source", part, re.I):
            return part[:200]
    return type(exc).__name__


def _is_refusal(exc: BaseException) -> bool:
    """torch's weights-only unpickler refused a global (a class, a function: code)."""
    text = str(exc)
    return "Unsupported global" in text or "not an allowed global" in text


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
        with warnings.catch_warnings():  # torch's notes on pickle protocols are noise here
            warnings.simplefilter("ignore")
            blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unpickling failure is a bad artifact
        # torch's text is stripped (``from None``): it advises weights_only=False, i.e. running the file's code
        if _is_refusal(exc):
            raise ArtifactError(
                f"{path}: checkpoint refused: it contains code or unsupported objects ({_torch_detail(exc)}), "
                f"which egoframe never loads (its checkpoints hold only tensors and JSON text); {FIX}"
            ) from None
        raise ArtifactError(
            f"{path}: not a readable egoframe self-model checkpoint (corrupt, truncated or another format: "
            f"{_torch_detail(exc)}); {FIX}"
        ) from None
    if not isinstance(blob, dict) or blob.get("format") != FORMAT:
        raise ArtifactError(f"{path}: not an egoframe self-model checkpoint; {FIX}")
    if blob.get("format_version") != FORMAT_VERSION:
        raise ArtifactError(
            f"{path}: checkpoint format version {blob.get('format_version')} is not supported "
            f"(this egoframe reads version {FORMAT_VERSION}); train the model again: {FIX}"
        )
    try:
        meta = json.loads(blob["meta"])
        tensors = dict(blob["tensors"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ArtifactError(f"{path}: checkpoint is incomplete ({exc}); {FIX}") from exc
    return meta, tensors
