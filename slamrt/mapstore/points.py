"""Local-map point files, shared between checkpoints so a checkpoint writes only what changed.

The points of each local map are stored as ``points/<key>.npy`` where ``key`` is a hash of the
array's dtype, shape and bytes. A checkpoint reuses every file the previous manifest already
lists under the same name (a local map whose points did not change), and writes the others;
files that no manifest references any more are deleted after the new manifest is in place.
Long runs therefore write each closed local map once, not once per checkpoint.
"""

from __future__ import annotations

import hashlib
import io
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from slamrt.errors import MapStoreError
from slamrt.mapstore.files import TEMP_PREFIX, fsync_dir, inside, read_checked, write_atomic

POINTS_DIR = "points"


def npy_bytes(array: np.ndarray) -> bytes:
    """``array`` in the .npy format (no pickles)."""
    buffer = io.BytesIO()
    np.save(buffer, np.ascontiguousarray(array), allow_pickle=False)
    return buffer.getvalue()


def load_npy(data: bytes, *, label: str, path: Path) -> np.ndarray:
    """The numeric array stored in ``data`` (.npy bytes), after checking that the shape its
    header declares fits the bytes there are (nothing is allocated from the header alone).

    Raises:
        MapStoreError: not a .npy file, a non-numeric dtype, or a shape the data cannot hold.
    """
    stream = io.BytesIO(data)
    try:
        version = np.lib.format.read_magic(stream)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(stream)
        elif version == (2, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(stream)
        else:
            raise ValueError(f"unsupported .npy version {version}")
    except (ValueError, OSError, EOFError, SyntaxError, TypeError) as exc:
        raise MapStoreError(f"{label} is not a numeric .npy array: {exc}", path=path) from exc
    if dtype.kind not in "biuf" or dtype.hasobject or dtype.names is not None:
        raise MapStoreError(f"{label} is not a numeric .npy array: dtype {dtype}", path=path)
    count = 1
    for n in shape:
        count *= int(n)
    body = len(data) - stream.tell()
    if count * dtype.itemsize != body:
        raise MapStoreError(
            f"{label} declares shape {tuple(shape)} of {dtype} ({count * dtype.itemsize} B) but "
            f"holds {body} B of data",
            path=path,
        )
    try:
        return np.load(io.BytesIO(data), allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise MapStoreError(f"{label} is not a numeric .npy array: {exc}", path=path) from exc


def content_key(array: np.ndarray) -> str:
    """A name for ``array``'s content: sha256 of its dtype, shape and bytes (32 hex digits)."""
    arr = np.ascontiguousarray(array)
    digest = hashlib.sha256(f"{arr.dtype.str}{arr.shape}".encode())
    digest.update(arr.reshape(-1).view(np.uint8).data if arr.size else b"")
    return digest.hexdigest()[:32]


def write_points(
    folder: Path,
    points: Sequence[np.ndarray],
    previous: Iterable[Mapping[str, Any]],
    *,
    fsync: bool = True,
) -> list[dict[str, Any]]:
    """Store each local map's points, reusing the files of the previous checkpoint.

    Args:
        folder: the store folder.
        points: each local map's (N, 3) points, in ``maps_id`` order.
        previous: the ``points`` entries of the previous manifest (may be empty).
        fsync: flush new files and the folder to disk.

    Returns:
        One manifest entry (``path``, ``sha256``, ``bytes``) per local map.
    """
    (folder / POINTS_DIR).mkdir(exist_ok=True)
    known = {e["path"]: dict(e) for e in previous if isinstance(e, Mapping) and "path" in e}
    entries = []
    for array in points:
        rel = f"{POINTS_DIR}/{content_key(array)}.npy"
        if rel not in known or not (folder / rel).is_file():
            data = npy_bytes(array)
            digest = write_atomic(folder / rel, data, fsync=fsync)
            known[rel] = {"path": rel, "sha256": digest, "bytes": len(data)}
        entries.append(known[rel])
    if fsync:
        fsync_dir(folder / POINTS_DIR)
    return entries


def read_points(folder: Path, entries: Any, manifest_path: Path) -> list[np.ndarray]:
    """Load and check the points files the manifest lists (same file, same array).

    Raises:
        MapStoreError: the list is malformed, a file is missing, altered or not (n, 3) floats.
    """
    if not isinstance(entries, list) or not all(
        isinstance(e, Mapping) and isinstance(e.get("path"), str) for e in entries
    ):
        raise MapStoreError("manifest.json has no valid 'points' list", path=manifest_path)
    cache: dict[str, np.ndarray] = {}
    out = []
    for entry in entries:
        rel = entry["path"]
        if rel not in cache:
            path = inside(folder, rel)
            data = read_checked(path, str(entry.get("sha256")), label=rel)
            array = load_npy(data, label=rel, path=path)
            if array.ndim != 2 or array.shape[1] != 3 or array.dtype.kind != "f":
                raise MapStoreError(
                    f"{rel} holds a {array.dtype} array of shape {array.shape}; "
                    "expected (n, 3) floats",
                    path=path,
                )
            cache[rel] = array
        out.append(cache[rel])
    return out


def remove_unreferenced(folder: Path, entries: Iterable[Mapping[str, Any]]) -> None:
    """Delete point files (and temp files) that the current manifest does not list."""
    directory = folder / POINTS_DIR
    if not directory.is_dir():
        return
    keep = {Path(e["path"]).name for e in entries}
    for path in directory.iterdir():
        if path.name not in keep or path.name.startswith(TEMP_PREFIX):
            path.unlink(missing_ok=True)
