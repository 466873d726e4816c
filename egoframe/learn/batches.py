"""Batch order that reads straight from memory-mapped dataset arrays.

An epoch visits the training rows in *chunks* of ``chunk_rows`` consecutive rows (in row
order, hence in on-disk order of their context frames); the chunk order and the order inside
each chunk are shuffled with the epoch's generator, and each batch's indices are sorted
before reading, so a batch touches at most ``chunk_rows`` consecutive observations of the
memmap and memory stays bounded (no per-image files, no full copy in RAM).
"""

from __future__ import annotations

import os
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


class FrameReader:
    """Reads context frames of sorted rows from ``frames.npy`` with ``preadv`` into a fresh
    array: the bytes pass through the kernel's page cache (reclaimable) instead of being
    mapped into the process, so resident memory stays at the batch size however much of the
    dataset an epoch touches. Falls back to ``dataset.context_frames`` when the frames are
    not a plain memory-mapped .npy file."""

    def __init__(self, dataset):
        self.dataset = dataset
        arr = dataset.frames
        self.fd = None
        self.shape = tuple(arr.shape[1:])
        self.item = int(np.prod(self.shape)) * arr.dtype.itemsize
        path = getattr(dataset, "path", None)
        if isinstance(arr, np.memmap) and arr.dtype == np.uint8 and arr.flags.c_contiguous and path is not None and hasattr(os, "preadv"):
            self.offset = int(arr.offset)
            self.fd = os.open(os.path.join(str(path), "frames.npy"), os.O_RDONLY)

    def __call__(self, rows: np.ndarray) -> np.ndarray:
        rows = np.asarray(rows, np.int64)
        if self.fd is None:
            return self.dataset.context_frames(rows)
        obs = np.asarray(self.dataset.row_obs[rows], np.int64)
        order = np.argsort(obs, kind="stable")
        so = obs[order]
        buf = np.empty((len(so), *self.shape), np.uint8)
        flat = buf.reshape(len(so), -1)
        i = 0
        while i < len(so):  # merge runs of consecutive observations into one read
            j = i + 1
            while j < len(so) and so[j] == so[j - 1] + 1:
                j += 1
            want = (j - i) * self.item
            got = os.preadv(self.fd, [memoryview(flat[i:j]).cast("B")], self.offset + int(so[i]) * self.item)
            if got != want:
                raise OSError(f"short read of frames.npy ({got} of {want} bytes)")
            i = j
        out = np.empty_like(buf)
        out[order] = buf
        return out

    def close(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None

    def __del__(self):
        try:
            self.close()
        except Exception:  # noqa: BLE001
            pass
