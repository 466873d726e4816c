"""Batch order that reads straight from memory-mapped dataset arrays.

An epoch visits the training rows in *chunks* of ``chunk_rows`` consecutive rows (in row
order, hence in on-disk order of their context frames); the chunk order and the order inside
each chunk are shuffled with the epoch's generator, and each batch's indices are sorted
before reading, so a batch touches at most ``chunk_rows`` consecutive observations of the
memmap and memory stays bounded (no per-image files, no full copy in RAM).
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np


def epoch_batches(rows: np.ndarray, batch_size: int, chunk_rows: int, rng: np.random.Generator) -> Iterator[np.ndarray]:
    rows = np.sort(np.asarray(rows, np.int64))
    chunks = [rows[i : i + chunk_rows] for i in range(0, len(rows), chunk_rows)]
    for ci in rng.permutation(len(chunks)):
        chunk = chunks[ci][rng.permutation(len(chunks[ci]))]
        for lo in range(0, len(chunk), batch_size):
            yield np.sort(chunk[lo : lo + batch_size])


def read_frames(dataset, rows: np.ndarray) -> np.ndarray:
    """Context frames of sorted rows (n, F, H, W) uint8, one sorted fancy read of the memmap."""
    return dataset.context_frames(np.asarray(rows))


def evenly_spaced(rows: np.ndarray, n: int) -> np.ndarray:
    rows = np.asarray(rows, np.int64)
    if len(rows) <= n:
        return rows
    return rows[np.linspace(0, len(rows) - 1, n).round().astype(np.int64)]
