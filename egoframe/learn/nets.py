"""The shared network pieces (torch): action branch, head, and the composed self-model net.

::

    frames (B,F,H,W) ──encoder (optional, once per context)──▶ emb (B,E)
    [prev action, candidate] (B,N,24) ⊕ context vector (B,V) ⊕ extra (B,N,K)
        ──action branch 24+V+K → 128 → 128──▶ (B,N,128)
    [branch ⊕ emb] ──head → 256 → 6·(1+S)──▶ (B,N,6·(1+S))   (normalised next-step motion,
                                                           then the span motion when S = 1)
    [emb ⊕ prev action] ──aux head → 128 → 6──▶ previous step's motion (visual models)

Scoring N candidates for one context costs one encoder pass and N branch+head passes.
"""

from __future__ import annotations

import torch
from torch import nn


class SelfModelNet(nn.Module):
    def __init__(
        self,
        *,
        encoder: nn.Module | None = None,
        emb_dim: int = 0,
        vec_dim: int = 0,
        extra_dim: int = 0,
        n_joints: int = 12,
        branch: int = 128,
        head: int = 256,
        aux: bool = False,
        zero_init_output: bool = False,
        out_dim: int = 6,
    ):
        super().__init__()
        self.encoder = encoder
        self.emb_dim = emb_dim if encoder is not None else 0
        self.branch = nn.Sequential(
            nn.Linear(2 * n_joints + vec_dim + extra_dim, branch), nn.ReLU(), nn.Linear(branch, branch), nn.ReLU()
        )
        self.head = nn.Sequential(nn.Linear(branch + self.emb_dim, head), nn.ReLU(), nn.Linear(head, out_dim))
        if zero_init_output:
            nn.init.zeros_(self.head[-1].weight)
            nn.init.zeros_(self.head[-1].bias)
        self.aux_head = (
            nn.Sequential(nn.Linear(self.emb_dim + n_joints, 128), nn.ReLU(), nn.Linear(128, 6))
            if aux and encoder is not None
            else None
        )

    def encode(self, frames: torch.Tensor | None) -> torch.Tensor | None:
        if self.encoder is None or frames is None:
            return None
        return self.encoder(frames)

    def heads(
        self,
        emb: torch.Tensor | None,
        vec: torch.Tensor | None,
        act: torch.Tensor,
        extra: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """act (B,N,24), vec (B,V), emb (B,E), extra (B,N,K) → (B,N,out_dim)."""
        B, N = act.shape[:2]
        parts = [act]
        if vec is not None and vec.shape[-1]:
            parts.append(vec[:, None, :].expand(B, N, vec.shape[-1]))
        if extra is not None:
            parts.append(extra)
        h = self.branch(torch.cat(parts, dim=-1))
        if emb is None:
            return self.head(h)
        if N == 1:  # a batch of contexts, one candidate each (training): the layer as written
            return self.head(torch.cat([h, emb[:, None, :]], dim=-1))
        # many candidates per context (planning): the embedding's share of the first head layer is
        # the same for every candidate, so compute it once per context instead of N times
        first = self.head[0]
        nb = h.shape[-1]
        ctx = emb @ first.weight[:, nb:].T + first.bias  # (B, head)
        return self.head[1:](h @ first.weight[:, :nb].T + ctx[:, None, :])

    def aux(self, emb: torch.Tensor | None, prev_act: torch.Tensor) -> torch.Tensor | None:
        if self.aux_head is None or emb is None:
            return None
        return self.aux_head(torch.cat([emb, prev_act], dim=-1))
