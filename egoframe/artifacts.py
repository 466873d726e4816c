"""Artifact integrity: content checksums of stage folders, finiteness checks at stage
boundaries, content digests of input files named by a configuration, file locks and
disk-full reports. Used by :mod:`egoframe.pipeline` and the artifact readers of the stages.

Guarantees
----------

**Checksums.** When a stage completes, the pipeline records every file of its folder in the
folder's ``_stage.json`` (``"files"``: relative path → ``sha256``, ``size``, ``mtime_ns``;
:func:`record_folder`, files streamed in 1 MiB chunks). When a later run *reuses* that cached
folder, :func:`verify_folder` checks it before any stage reads it; a missing file, a file of
another size or other content is an :class:`~egoframe.errors.ArtifactError` naming the folder,
the file and the fix ("rerun with --force STAGE"). Within one run a folder that a stage has
just written is not re-verified before a downstream stage reads it.

**What a reuse costs.** sha256 runs at ≈ 1.6 GB/s on one core here. A collect folder of the
main job's study (128 episodes, 12 284 rows) is 17 files, 1.05 GB, 1.0 GB of it
``frames.npy``; at 1000 episodes ``frames.npy`` alone is ≈ 8 GB. Measured on this 2-core
machine (busy with another job): hashing the whole 1.05 GB folder takes 0.9–1.2 s, so a full
hash on *every* reuse would cost ≈ 8 s plus the disk reads at 1000 episodes. The check is
tiered:

* files of at most :data:`FULL_HASH_MAX_BYTES` (64 MiB: checkpoints, JSON, ``split.npz``,
  the label and action arrays, ``meta.json``) are re-hashed in full on every reuse — a flipped
  byte is found even if the file's mtime was restored;
* larger files (``frames.npy``, and ``imu.npy`` at scale) are checked by size always and by
  modification time (ns); only when the mtime differs from the record is the file re-hashed
  in full (a matching hash then refreshes the recorded mtime, e.g. after copying a cache).
  Any write to a file (a flipped byte, a truncation, a NaN written into an array) changes its
  mtime, so it is caught; corruption that bypasses the file system's mtime (bit rot on disk,
  a tool that restores mtimes) is not — set ``EGOFRAME_VERIFY=full`` to re-hash every file;
* measured: verifying that 1.05 GB collect folder takes 0.025 s (its 29 MB of small files are
  hashed) against 0.9 s with ``EGOFRAME_VERIFY=full``; at 1000 episodes ≈ 0.1 s. Recording the
  checksums when a stage completes costs one full hash (≈ 1.1 s per GB here), once.

A cached folder from before checksums (a ``_stage.json`` without ``"files"``) is adopted: its
files are hashed once and recorded (nothing to compare them with).

**Finite values.** :func:`check_finite` refuses NaN / ±inf in an array (streamed in blocks, so
memory-mapped datasets are not loaded whole) with an ArtifactError naming the artifact.

**Input files.** :func:`file_digest` is the sha256 of a file named by a configuration (an image
texture's ``path``, a URDF): the pipeline puts it in stage keys so an edited file reruns the
stages that read it (see ``egoframe.pipeline.FILE_FIELDS``).

**Locks.** :class:`FileLock` is an exclusive ``fcntl.flock`` on a lock file. The file is
removed when the lock is released (under the lock); a waiter that wakes up holding a removed
file notices (inode check) and retries, so two holders can never coexist.
"""

from __future__ import annotations

import errno
import fcntl
import hashlib
import json
import os
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ArtifactError, EgoframeError

#: bytes read per hashing step
CHUNK = 1 << 20
#: files up to this size are re-hashed on every reuse; larger ones only when size or mtime changed
FULL_HASH_MAX_BYTES = 64 << 20
#: the stage folder's own marker file (never part of its checksums)
MARKER = "_stage.json"


class DiskFullError(EgoframeError):
    """The disk filled up while a stage wrote its artifacts."""


# ------------------------------------------------------------------ hashing
def sha256_file(path: Path) -> str:
    """sha256 of a file's content, streamed in :data:`CHUNK` blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while True:
            block = f.read(CHUNK)
            if not block:
                break
            h.update(block)
    return h.hexdigest()


def _files(folder: Path) -> Iterable[tuple[str, Path]]:
    for dirpath, dirnames, filenames in os.walk(folder):
        dirnames.sort()
        for name in sorted(filenames):
            p = Path(dirpath) / name
            rel = p.relative_to(folder).as_posix()
            if rel != MARKER:
                yield rel, p


def record_folder(folder: Path) -> dict[str, dict[str, Any]]:
    """Relative path → {sha256, size, mtime_ns} of every file under ``folder`` (except the
    marker); symbolic links are recorded by their target text."""
    out: dict[str, dict[str, Any]] = {}
    for rel, p in _files(Path(folder)):
        if p.is_symlink():
            out[rel] = {"link": os.readlink(p)}
            continue
        st = p.stat()
        out[rel] = {"sha256": sha256_file(p), "size": st.st_size, "mtime_ns": st.st_mtime_ns}
    return out


def verify_folder(folder: Path, files: dict[str, dict[str, Any]], *, full: bool | None = None) -> tuple[list[str], bool]:
    """Check ``folder`` against its record ``files`` (module docstring: the tiers).

    Returns (problems, refreshed): one line per missing or changed file, and whether a
    recorded mtime was refreshed in ``files`` (a big file whose mtime changed but whose content
    did not). ``full`` (default: ``EGOFRAME_VERIFY=full``) re-hashes every file.
    """
    folder = Path(folder)
    if full is None:
        full = os.environ.get("EGOFRAME_VERIFY", "").strip().lower() == "full"
    problems: list[str] = []
    refreshed = False
    for rel, rec in sorted(files.items()):
        p = folder / rel
        if "link" in rec:
            if not p.is_symlink() or os.readlink(p) != rec["link"]:
                problems.append(f"{rel}: link changed or missing")
            continue
        try:
            st = p.stat()
        except FileNotFoundError:
            problems.append(f"{rel}: missing")
            continue
        except OSError as exc:
            problems.append(f"{rel}: unreadable ({exc.strerror or exc})")
            continue
        if not p.is_file():
            problems.append(f"{rel}: not a file")
            continue
        if st.st_size != rec.get("size"):
            problems.append(f"{rel}: size {st.st_size} bytes, recorded {rec.get('size')}")
            continue
        small = st.st_size <= FULL_HASH_MAX_BYTES
        if not (full or small) and st.st_mtime_ns == rec.get("mtime_ns"):
            continue  # big, unchanged size and mtime: trusted (module docstring)
        try:
            digest = sha256_file(p)
        except OSError as exc:
            problems.append(f"{rel}: unreadable ({exc.strerror or exc})")
            continue
        if digest != rec.get("sha256"):
            problems.append(f"{rel}: content changed (sha256 {digest[:12]}…, recorded {str(rec.get('sha256'))[:12]}…)")
        elif st.st_mtime_ns != rec.get("mtime_ns"):
            rec["mtime_ns"] = st.st_mtime_ns
            refreshed = True
    return problems, refreshed


def folder_size(path: Path) -> int:
    """Bytes of every file under ``path`` (0 when it does not exist)."""
    total = 0
    for dirpath, _, filenames in os.walk(path):
        for name in filenames:
            try:
                total += os.lstat(os.path.join(dirpath, name)).st_size
            except OSError:
                pass
    return total


# ------------------------------------------------------------------ input files
_DIGESTS: dict[tuple, str] = {}


def file_digest(path: str | Path) -> str:
    """``sha256:<hex>`` of a file's content (memoised per path, size, mtime and inode), or
    ``missing:<path>`` when no such file exists (the stage that reads it reports that)."""
    p = Path(os.path.expanduser(str(path)))
    try:
        st = p.stat()
    except OSError:
        return f"missing:{path}"
    if not p.is_file():
        return f"not a file:{path}"
    memo = (str(p.resolve()), st.st_size, st.st_mtime_ns, st.st_ino, st.st_dev)
    digest = _DIGESTS.get(memo)
    if digest is None:
        digest = "sha256:" + sha256_file(p)
        _DIGESTS[memo] = digest
    return digest


# ------------------------------------------------------------------ finite values
def check_finite(arr: Any, what: str, *, fix: str = "", block_bytes: int = 32 << 20) -> None:
    """Refuse NaN or ±inf anywhere in ``arr`` (checked in blocks of about ``block_bytes``)."""
    a = np.asarray(arr) if not isinstance(arr, np.ndarray) else arr
    if a.dtype.kind not in "fc" or a.size == 0:
        return
    per_row = max(1, a[:1].nbytes if a.ndim else a.nbytes)
    step = max(1, block_bytes // per_row) if a.ndim else 1
    bad = 0
    first = None
    rows = len(a) if a.ndim else 1
    for lo in range(0, rows, step):
        block = np.asarray(a[lo : lo + step] if a.ndim else a)
        ok = np.isfinite(block)
        if not ok.all():
            n = int(ok.size - np.count_nonzero(ok))
            if first is None:
                first = lo + int(np.argwhere(~ok)[0][0]) if a.ndim else 0
            bad += n
    if bad:
        raise ArtifactError(f"{what}: {bad} non-finite value(s) (NaN or inf), the first in row {first}{'; ' + fix if fix else ''}")


# ------------------------------------------------------------------ disk full
def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` exists (on this machine)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except OSError:
        return False
    return True


def is_disk_full(exc: BaseException) -> bool:
    """Whether ``exc`` or an exception it was raised from is ENOSPC (also when a worker's
    error came back as text, e.g. from Ray)."""
    seen: set[int] = set()
    e: BaseException | None = exc
    while e is not None and id(e) not in seen:
        seen.add(id(e))
        if isinstance(e, OSError) and e.errno == errno.ENOSPC:
            return True
        if "No space left on device" in str(e) or "[Errno 28]" in str(e):
            return True
        e = e.__cause__ or e.__context__
    return False


# ------------------------------------------------------------------ locks
class FileLock:
    """An exclusive ``flock`` on ``path`` (module docstring). ``acquire(wait=False)`` returns
    False when another process holds it; ``on_wait(holder)`` is called once before blocking,
    with the holder's pid text (may be empty)."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self._fd: int | None = None

    def holder(self) -> str:
        try:
            return self.path.read_text().strip()
        except OSError:
            return ""

    def acquire(self, *, wait: bool = True, on_wait: Callable[[str], None] | None = None) -> bool:
        warned = False
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except BlockingIOError:
                    if not wait:
                        os.close(fd)
                        return False
                    if on_wait is not None and not warned:
                        on_wait(self.holder())
                        warned = True
                    fcntl.flock(fd, fcntl.LOCK_EX)
                st = os.fstat(fd)
                try:
                    now = os.stat(self.path)
                except FileNotFoundError:
                    now = None
                if now is None or (now.st_ino, now.st_dev) != (st.st_ino, st.st_dev):
                    os.close(fd)  # the holder removed this file when it released: try again
                    continue
                os.ftruncate(fd, 0)
                os.write(fd, f"{os.getpid()}\n".encode())
                self._fd = fd
                return True
            except BaseException:
                if self._fd != fd:
                    try:
                        os.close(fd)
                    except OSError:
                        pass
                raise

    def release(self) -> None:
        if self._fd is None:
            return
        try:
            os.unlink(self.path)
        except OSError:
            pass
        os.close(self._fd)
        self._fd = None

    def __enter__(self) -> FileLock:
        self.acquire()
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def read_marker(marker: Path) -> dict[str, Any]:
    """A stage folder's ``_stage.json`` (an ArtifactError when unreadable)."""
    try:
        data = json.loads(marker.read_text())
        if not isinstance(data, dict):
            raise ValueError("not a JSON object")
        return data
    except (OSError, ValueError) as exc:
        raise ArtifactError(f"{marker}: unreadable stage record ({exc})") from exc


__all__ = [
    "CHUNK", "FULL_HASH_MAX_BYTES", "MARKER", "DiskFullError", "FileLock", "check_finite", "file_digest",
    "folder_size", "is_disk_full", "read_marker", "record_folder", "sha256_file", "verify_folder",
]
