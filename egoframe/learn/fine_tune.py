"""Fine-tuning a trained torch self-model on new rows (used by damage adaptation).

Compatibility entry point: fine-tuning is the model's own public method,
:meth:`TorchSelfModel.fine_tune <egoframe.learn.torch_model.TorchSelfModel.fine_tune>` (the
``fine_tune`` ability of :class:`~egoframe.interfaces.SelfModel`), which trains with the one
trainer of :mod:`egoframe.learn.trainer`. This function keeps the older call signature.
"""

from __future__ import annotations

from typing import Any


def fine_tune(model, dataset, train_rows, val_rows, *, mode: str, seconds: float | None, epochs: float, seed: int, lr: float | None) -> dict[str, Any]:
    """``model.fine_tune(dataset, train_rows, val_rows, mode=mode, max_seconds=seconds,
    max_epochs=epochs, seed=seed, lr=lr)``: continue training ``model`` from its current
    weights (see :meth:`TorchSelfModel.fine_tune
    <egoframe.learn.torch_model.TorchSelfModel.fine_tune>` for the protocol and the summary it
    returns)."""
    return model.fine_tune(dataset, train_rows, val_rows, mode=mode, max_seconds=seconds, max_epochs=epochs, seed=seed, lr=lr)
