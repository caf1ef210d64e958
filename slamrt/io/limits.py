"""Limits on input files: only regular files are read, and their real size bounds what a header
may declare.

A FIFO, a device (``/dev/zero``, ``/dev/stdin``) or a socket can block a reader forever or feed
it without end, so every reader opens only regular files (symlinks are followed, then checked).
Counts and shapes declared in a header (PLY ``element``, PCD ``POINTS``, ``.npy`` shapes) are
compared with the bytes the file really holds before anything is allocated from them.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from slamrt.errors import SlamrtError


def regular_size(
    path: str | Path, *, error: type[SlamrtError], what: str = "file", limit: int | None = None
) -> int:
    """The size in bytes of ``path``, which must be a regular file of at most ``limit`` bytes.

    Raises:
        error: ``path`` is missing, not a regular file (FIFO, device, socket, folder), or larger
            than ``limit``.
    """
    try:
        info = os.stat(path)
    except OSError as exc:
        raise error(f"cannot read {what}: {exc.strerror}", path=path) from exc
    if not stat.S_ISREG(info.st_mode):
        raise error(
            f"{what} is not a regular file (a FIFO, device, socket or folder is not read)",
            path=path,
        )
    if limit is not None and info.st_size > limit:
        raise error(f"{what} is {info.st_size} bytes, over the limit of {limit} bytes", path=path)
    return info.st_size
