"""Fine-tuning a trained torch self-model on new rows (used by damage adaptation)."""

from __future__ import annotations

import copy
import time
from typing import Any

import numpy as np


def fine_tune(model, dataset, train_rows, val_rows, *, mode: str, seconds: float | None, epochs: float, seed: int, lr: float | None) -> dict[str, Any]:
    """Continue training ``model`` (a TorchSelfModel) from its current weights.

    Adam from the current weights, the model's own normalisation kept, the model's batch
    size, the budget ``seconds`` / ``epochs`` (whichever ends first); validation before the
    first step and after every epoch, the best checkpoint kept (so it is never worse than the
    unadapted model on the validation labels). A model with span targets keeps learning both
    halves, the span labels composed from the new rows' own step labels, with the loss of
    :meth:`TorchSelfModel.fit`. ``mode="head"`` freezes the visual encoder
    (``net.encoder``, kept in eval mode); a model without an encoder then trains only its head.
    """
    import torch

    net = model.net
    c = model.config
    train_rows = np.sort(np.asarray(train_rows, np.int64))
    val_rows = np.sort(np.asarray(val_rows, np.int64))
    if len(val_rows) == 0:
        val_rows = train_rows
    has_enc = getattr(net, "encoder", None) is not None
    if mode == "head":
        trainable = [(n, p) for n, p in net.named_parameters() if (not n.startswith("encoder.")) if has_enc or n.startswith("head.")]
    else:
        trainable = list(net.named_parameters())
    names = {n for n, _ in trainable}
    for n, p in net.named_parameters():
        p.requires_grad_(n in names)
    params = [p for _, p in trainable]
    lr = float(lr if lr is not None else getattr(c, "lr", 1e-3))
    bs = int(getattr(c, "batch_size", 128))
    tr = model._row_inputs(dataset, train_rows)
    va = model._row_inputs(dataset, val_rows)
    y_tr = model.y_norm.apply(np.asarray(dataset.motion[train_rows]))
    y_va = model.y_norm.apply(np.asarray(dataset.motion[val_rows]))
    if model.span > 1:
        from .span import span_targets

        s_tr, m_tr = span_targets(dataset, train_rows, model.span)
        s_va, m_va = span_targets(dataset, val_rows, model.span)
        s_tr, s_va = model.s_norm.apply(s_tr), model.s_norm.apply(s_va)
        m_tr, m_va = m_tr.astype(np.float32), m_va.astype(np.float32)
    span_w = float(getattr(c, "span_weight", 0.0)) if model.span > 1 else 0.0
    uses_frames = bool(getattr(model, "uses_frames", False))

    def sl(d, idx):
        return {k: (None if v is None else v[idx]) for k, v in d.items()}

    def frames(rows):
        return dataset.context_frames(rows) if uses_frames else None

    @torch.no_grad()
    def val_loss() -> float:
        net.eval()
        tot = span_tot = 0.0
        for lo in range(0, len(val_rows), 512):
            idx = np.arange(lo, min(lo + 512, len(val_rows)))
            inp = sl(va, idx)
            out, _ = model._forward(frames(val_rows[idx]), inp["vec"], inp["act"], inp["extra"])
            tot += float(((out[:, :6] - torch.as_tensor(np.ascontiguousarray(y_va[idx]), device=out.device)) ** 2).mean(dim=1).sum())
            if span_w:
                span_tot += float(model._span_loss(out, s_va[idx], m_va[idx])) * float(m_va[idx].sum())
        loss = tot / max(len(val_rows), 1)
        if span_w:
            loss += span_w * span_tot / max(float(m_va.sum()), 1.0)
        return loss

    t0 = time.perf_counter()
    curve = []
    best = val_loss()
    initial = best
    best_state = copy.deepcopy(net.state_dict())
    curve.append((0, 0.0, best))
    seen = 0
    ep = 0
    rng = np.random.default_rng(np.random.SeedSequence([int(seed) % (2**32), 0x46544E]))
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(int(seed) % (2**63))
        opt = torch.optim.Adam(params, lr=lr)
        stopped = "epochs"
        while ep < epochs:
            net.train()
            if has_enc and mode == "head":
                net.encoder.eval()
            perm = rng.permutation(len(train_rows))
            for lo in range(0, len(perm), bs):
                idx = np.sort(perm[lo : lo + bs])
                inp = sl(tr, idx)
                out, _ = model._forward(frames(train_rows[idx]), inp["vec"], inp["act"], inp["extra"])
                loss = torch.mean((out[:, :6] - torch.as_tensor(np.ascontiguousarray(y_tr[idx]), device=out.device)) ** 2)
                if span_w:
                    loss = loss + span_w * model._span_loss(out, s_tr[idx], m_tr[idx])
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                seen += len(idx)
                if seconds is not None and time.perf_counter() - t0 >= seconds:
                    stopped = "wall_clock"
                    break
            ep += 1
            v = val_loss()
            curve.append((seen, time.perf_counter() - t0, v))
            if v < best:
                best, best_state = v, copy.deepcopy(net.state_dict())
            if stopped == "wall_clock":
                break
    net.load_state_dict(best_state)
    for p in net.parameters():
        p.requires_grad_(True)
    net.eval()
    model.start_episode()
    return {
        "method": f"torch ({mode})",
        "trainable_parameters": int(sum(p.numel() for p in params)),
        "lr": lr,
        "epochs": ep,
        "samples_seen": int(seen),
        "stopped_by": stopped,
        "val_loss_before": float(initial),
        "val_loss_best": float(best),
        "curve": curve,
    }
