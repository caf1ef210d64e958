"""Crash-safe file writing and checked reading for the map store.

Every file is written to a temporary file in its final folder and then renamed over its final
name with ``os.replace``, so a reader sees either the old file or the new one, never half of
one, even when the writing process is killed at any moment (the kernel keeps what was written).
With ``fsync`` the file is also flushed to disk before the rename, and :func:`fsync_dir` makes
the new names durable, so they survive a power loss or an operating-system crash too (the store
chooses per save: see :class:`slamrt.mapstore.settings.StoreDurability`). Reads take regular
files only (no FIFO or device) of at most ``MAX_FILE_BYTES`` and return bytes whose sha256 has
been checked.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from collections.abc import Iterable
from pathlib import Path

from slamrt.errors import MapStoreError
from slamrt.io.limits import regular_size

#: Prefix of temporary files; anything with it is debris of an interrupted write.
TEMP_PREFIX = ".tmp-"
_CHUNK = 1 << 20
#: Largest file of a store that is read (a run's largest array is far smaller).
MAX_FILE_BYTES = 8 << 30


def sha256_bytes(data: bytes) -> str:
    """The hex sha256 of ``data``."""
    return hashlib.sha256(data).hexdigest()


def fsync_dir(folder: Path) -> None:
    """Make the entries of ``folder`` (new names, renames) durable; a no-op where unsupported."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def fsync_file(path: Path) -> None:
    """Flush ``path``'s data to disk (a file an unflushed save wrote and a flushed one reuses).

    Raises:
        MapStoreError: the file cannot be opened or flushed.
    """
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError as exc:
        raise MapStoreError(f"cannot flush {path.name}: {exc}", path=path) from exc
    try:
        os.fsync(fd)
    except OSError as exc:
        raise MapStoreError(f"cannot flush {path.name}: {exc}", path=path) from exc
    finally:
        os.close(fd)


def write_atomic(path: Path, chunks: bytes | Iterable[bytes], *, fsync: bool = True) -> str:
    """Write ``chunks`` to ``path`` atomically and return the sha256 of what was written.

    Args:
        path: the final file name; its folder must exist.
        chunks: the content, as one ``bytes`` or an iterable of pieces (to stream large files).
        fsync: flush the file to disk before the rename (on by default); without it the
            rename still makes the write atomic for readers and survives a killed process, not
            a power loss.

    Raises:
        MapStoreError: the file could not be written (disk full, permissions, ...).
    """
    digest = hashlib.sha256()
    pieces = [chunks] if isinstance(chunks, bytes | bytearray) else chunks
    try:
        fd, tmp = tempfile.mkstemp(prefix=TEMP_PREFIX, dir=path.parent)
    except OSError as exc:
        raise MapStoreError(f"cannot write in {path.parent}: {exc}", path=path) from exc
    try:
        with os.fdopen(fd, "wb") as handle:
            for piece in pieces:
                digest.update(piece)
                handle.write(piece)
            handle.flush()
            if fsync:
                os.fsync(handle.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        raise MapStoreError(f"cannot write {path.name}: {exc}", path=path) from exc
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return digest.hexdigest()


def iter_file(path: Path) -> Iterable[bytes]:
    """The content of ``path`` in 1 MiB pieces (for copying large trace files)."""
    try:
        with open(path, "rb") as handle:
            while piece := handle.read(_CHUNK):
                yield piece
    except OSError as exc:
        raise MapStoreError(f"cannot read {path}: {exc}", path=path) from exc


def read_checked(path: Path, expected_sha256: str, *, label: str) -> bytes:
    """Read ``path`` and check it against the sha256 the manifest recorded for it.

    Args:
        path: the file.
        expected_sha256: hex digest from the manifest.
        label: how messages name the file (its path relative to the store).

    Raises:
        MapStoreError: the file is missing, unreadable, or its content does not match.
    """
    if not path.exists() and not path.is_symlink():
        raise MapStoreError(
            f"{label} is listed in manifest.json but missing: the store is incomplete", path=path
        )
    regular_size(path, error=MapStoreError, what=label, limit=MAX_FILE_BYTES)
    try:
        data = path.read_bytes()
    except FileNotFoundError as exc:
        raise MapStoreError(
            f"{label} is listed in manifest.json but missing: the store is incomplete", path=path
        ) from exc
    except OSError as exc:
        raise MapStoreError(f"cannot read {label}: {exc}", path=path) from exc
    actual = sha256_bytes(data)
    if actual != expected_sha256:
        raise MapStoreError(
            f"{label} does not match its sha256 in manifest.json (truncated or modified: "
            f"expected {expected_sha256[:12]}..., found {actual[:12]}...)",
            path=path,
        )
    return data


def inside(folder: Path, relative: str) -> Path:
    """``folder / relative``, refusing names that would leave ``folder`` (a tampered manifest)."""
    candidate = (folder / relative).resolve()
    if Path(relative).is_absolute() or not candidate.is_relative_to(folder.resolve()):
        raise MapStoreError(
            f"manifest.json names a file outside the store: {relative!r}",
            path=folder / "manifest.json",
        )
    return folder / relative
