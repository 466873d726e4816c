"""Deterministic seeds: one scenario seed, split per component, episode and worker.

``derive_seed(root, "collect", "shard", 3)`` always gives the same 63-bit integer for the same
arguments, via :class:`numpy.random.SeedSequence` keyed by the (hashed) labels. No global RNG
is ever used.
"""

from __future__ import annotations

import hashlib

import numpy as np


#: the disjoint seed spaces of :func:`stage_seed`
SEED_SPACES = ("confirmation", "tuning")


def _label_words(label: object) -> list[int]:
    digest = hashlib.blake2b(repr(label).encode(), digest_size=8).digest()
    return [int.from_bytes(digest[:4], "little"), int.from_bytes(digest[4:], "little")]


def seed_sequence(root: int, *labels: object) -> np.random.SeedSequence:
    entropy = [int(root) & 0xFFFFFFFF, (int(root) >> 32) & 0xFFFFFFFF]
    for label in labels:
        entropy.extend(_label_words(label))
    return np.random.SeedSequence(entropy)


def derive_seed(root: int, *labels: object) -> int:
    """A child seed (0 ≤ seed < 2**63) for the component named by ``labels``."""
    return int(seed_sequence(root, *labels).generate_state(2, np.uint32).view(np.uint64)[0] >> np.uint64(1))


def stage_seed(root: int, stage: str, *, space: str = "confirmation", replicate: int = 0) -> int:
    """The seed a pipeline stage splits all its own seeds from.

    ``space`` names one of two disjoint seed spaces, each a derivation with its own label:
    ``tuning`` for choosing settings (grids, sweeps, calibration) and ``confirmation`` for the
    figures a report states. The confirmation space was introduced after every setting shipped
    so far had been chosen, so none of them has seen its episodes. Replicate 0 is the plain run;
    replicate ``r > 0`` gets seeds of its own.
    """
    if space not in SEED_SPACES:
        raise ValueError(f"unknown seed space {space!r}; seed spaces: {', '.join(SEED_SPACES)}")
    labels: tuple[object, ...] = (space, "stage", stage)
    if replicate:
        labels = labels + ("replicate", int(replicate))
    return derive_seed(root, *labels)


def tuning_seeds(root: int, label: str, n: int) -> list[int]:
    """``n`` episode seeds of the tuning space for a script that chooses settings (``label``
    names the script): never the seeds of a confirmation-space stage."""
    base = derive_seed(root, "tuning", "script", label)
    return [derive_seed(base, "episode", k) for k in range(n)]


def rng_for(root: int, *labels: object) -> np.random.Generator:
    return np.random.default_rng(seed_sequence(root, *labels))
