"""A run's output folder: created with a clear error, and held by one run at a time.

:func:`claim_output` makes the folder (``-o``) and takes an exclusive ``flock`` on the file
``.slamrt-run.lock`` in it, which holds the pid of the run. A second run given the same folder
is refused while the first one runs, instead of interleaving its trace, summary and atlas. The
kernel drops the lock when the process ends, however it ends (a killed run leaves the file but
no lock), so a stale lock never blocks the next run.
"""

from __future__ import annotations

import fcntl
import os
from pathlib import Path

from slamrt.errors import SlamrtError

LOCK_FILE = ".slamrt-run.lock"


class OutputLock:
    """The lock on an output folder; :meth:`release` gives it up (also safe to call twice)."""

    def __init__(self, folder: Path, fd: int) -> None:
        self.folder = folder
        self._fd: int | None = fd

    def release(self) -> None:
        """Give the folder back (close the locked file)."""
        if self._fd is not None:
            fd, self._fd = self._fd, None
            try:
                fcntl.flock(fd, fcntl.LOCK_UN)
            finally:
                os.close(fd)

    def __del__(self) -> None:
        self.release()


def make_output_dir(folder: Path) -> None:
    """Create ``folder`` (and its parents).

    Raises:
        SlamrtError: it is a file, lies under a file, or cannot be created (permissions, ...).
    """
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except FileExistsError as exc:
        raise SlamrtError(
            "cannot use as output folder: a file of that name exists", path=folder
        ) from exc
    except OSError as exc:
        raise SlamrtError(
            f"cannot create the output folder: {exc.strerror or exc}", path=folder
        ) from exc


def claim_output(folder: str | Path) -> OutputLock:
    """Create ``folder`` and lock it for this run.

    Raises:
        SlamrtError: the folder cannot be created or locked, or another running process holds
            it (its pid is named).
    """
    folder = Path(folder)
    make_output_dir(folder)
    path = folder / LOCK_FILE
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o644)
    except OSError as exc:
        raise SlamrtError(
            f"cannot create the lock file {LOCK_FILE}: {exc.strerror or exc}", path=folder
        ) from exc
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = _read_pid(fd)
        os.close(fd)
        who = f" (pid {holder})" if holder else ""
        raise SlamrtError(
            f"the output folder is in use by another run{who}; wait for it to end or "
            "choose another -o",
            path=folder,
        ) from None
    except OSError as exc:
        os.close(fd)
        raise SlamrtError(f"cannot lock the output folder: {exc.strerror}", path=folder) from exc
    os.ftruncate(fd, 0)
    os.write(fd, f"{os.getpid()}\n".encode())
    return OutputLock(folder, fd)


def _read_pid(fd: int) -> str:
    try:
        text = os.pread(fd, 32, 0).decode("ascii", errors="replace").strip()
    except OSError:
        return ""
    return text if text.isdigit() else ""
