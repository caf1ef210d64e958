"""Opening a data path: what every data source shares, and how a path finds its reader.

Readers are found only through the entry-point group ``slamrt.data_source`` (name -> class).
Each reader class has a ``name``, a pydantic ``Params`` model, a ``sniff(path) -> bool``
classmethod, and yields :class:`~slamrt.measurement.Measurement` objects when iterated.
``open_source`` picks the reader named by ``format`` or else the first one (built-in readers
first: carmen, rosbag, kitti, ply, pcd; then plugins by name) whose ``sniff`` accepts the path;
an unknown or unrecognised format lists those installed.

Bad parts of the input (a malformed line, a truncated file, an unreadable frame, a frame whose
timestamp repeats or goes back) do not stop a run: the reader records them in ``skipped`` as
``(where, reason)`` pairs, where ``where`` is ``file:line``, a frame's file name or
``bag:topic#n``, and goes on. With ``strict=True`` it raises instead.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from importlib.metadata import EntryPoint, entry_points
from pathlib import Path
from typing import Any, ClassVar, NamedTuple

import pydantic

from slamrt.errors import DataError
from slamrt.measurement import Measurement

ENTRY_POINT_GROUP = "slamrt.data_source"


class Skipped(NamedTuple):
    """One part of the input a reader left out: where it is, and why."""

    where: str
    reason: str


class SourceParams(pydantic.BaseModel):
    """Options every reader accepts."""

    model_config = pydantic.ConfigDict(extra="forbid")

    strict: bool = pydantic.Field(
        False, description="Raise DataError on the first bad part instead of skipping it."
    )


class DataSourceBase:
    """Shared behaviour of the built-in readers (a reader need not inherit from it).

    Attributes:
        path: the file or folder being read.
        params: the validated reader parameters.
        skipped: ``(where, reason)`` of every part of the input left out so far.
    """

    name: ClassVar[str] = ""
    dimension: int = 3
    Params: ClassVar[type[SourceParams]] = SourceParams
    params: SourceParams

    def __init__(self, path: str | Path, params: Mapping[str, Any] | None = None) -> None:
        self.path = Path(path)
        try:
            self.params = self.Params.model_validate(dict(params or {}))
        except pydantic.ValidationError as e:
            raise DataError(f"bad {self.name} reader parameters: {e}", path=self.path) from e
        if not self.path.exists():
            raise DataError(f"no such file or folder (expected {self.name} data)", path=self.path)
        self.skipped: list[Skipped] = []
        self._last_time: float | None = None

    @classmethod
    def sniff(cls, path: Path) -> bool:
        """Whether ``path`` looks like this reader's format (cheap: suffix and a peek)."""
        return False

    def __iter__(self) -> Iterator[Measurement]:
        raise NotImplementedError

    def ground_truth(self) -> Any:
        """Ground truth for evaluation only (never in a Measurement); None when absent."""
        return None

    def _skip(
        self, reason: str, *, path: str | Path | None = None, line: int | None = None
    ) -> None:
        """Record a bad part of the input; in strict mode raise it as a DataError instead."""
        path = self.path if path is None else path
        if self.params.strict:
            raise DataError(reason, path=path, line=line)
        where = str(path) if line is None else f"{path}:{line}"
        self.skipped.append(Skipped(where, reason))

    def _in_order(self, stamp: float, *, path: str | Path, line: int | None = None) -> bool:
        """False (and a skip note) when ``stamp`` repeats or precedes the last frame's time."""
        last = self._last_time
        if last is not None and stamp <= last:
            what = "repeats" if stamp == last else "precedes"
            reason = f"timestamp {stamp!r} {what} the previous frame's ({last!r}); frame left out"
            self._skip(reason, path=path, line=line)
            return False
        self._last_time = stamp
        return True


def _entry_points() -> dict[str, EntryPoint]:
    return {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}


def available_formats() -> list[str]:
    """Names of the installed data-source readers, sorted."""
    return sorted(_entry_points())


def load_reader(format: str) -> type:
    """The reader class registered under ``format``; DataError listing the installed ones."""
    eps = _entry_points()
    if format not in eps:
        installed = ", ".join(sorted(eps)) or "none"
        raise DataError(f"unknown data format {format!r}; installed: {installed}")
    try:
        return eps[format].load()
    except Exception as e:  # a broken plugin must not look like bad data
        raise DataError(f"data format {format!r} cannot be loaded: {e}") from e


def detect_format(path: str | Path) -> str:
    """The name of the first installed reader whose ``sniff`` accepts ``path``."""
    p = Path(path)
    if not p.exists():
        raise DataError("no such file or folder", path=p)
    names = sorted(_entry_points(), key=_sniff_order)
    broken = []
    for name in names:
        try:
            reader = load_reader(name)
        except DataError as e:  # one broken plugin must not hide the others
            broken.append(str(e))
            continue
        sniff = getattr(reader, "sniff", None)
        if sniff is not None and sniff(p):
            return name
    note = "".join(f"; {b}" for b in broken)
    raise DataError(
        "cannot tell the data format (use --format); installed: " + ", ".join(sorted(names)) + note,
        path=p,
    )


def _sniff_order(name: str) -> tuple[int, str]:
    # built-in readers first, in a fixed order, so that a plugin cannot shadow them by accident
    builtin = ["carmen", "rosbag", "kitti", "ply", "pcd"]
    return (builtin.index(name), name) if name in builtin else (len(builtin), name)


def open_source(
    path: str | Path, format: str | None = None, params: Mapping[str, Any] | None = None
) -> Any:
    """Open a data path as a data source.

    Args:
        path: a log file, a bag, or a folder of scans.
        format: a reader name (``carmen``, ``kitti``, ``ply``, ``pcd``, ``rosbag``, or a
            plugin's); None sniffs it from the suffix and content.
        params: reader parameters (see each reader's ``Params``).

    Returns:
        The reader: iterate it for measurements; ``skipped`` lists what was left out.

    Raises:
        DataError: unknown format, unrecognised path, bad parameters or unreadable data.
    """
    name = format or detect_format(path)
    reader = load_reader(name)
    return reader(path, params)
