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
``bag:topic#n``, and goes on. With ``strict=True`` it raises instead. A part of a frame that
is left out while the frame is used (a beam without a return, an ODOM line that is not finite)
goes to ``notes`` instead, and ``describe()`` says what the reader chose (clock, layout,
topics, odometry) for the run to print and record.
"""

from __future__ import annotations

import math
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
    kind: str = ""  # a short reason without numbers, for counts by reason (default: reason)

    @property
    def category(self) -> str:
        """The reason without its particulars (what counts are grouped by)."""
        return self.kind or self.reason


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
            err = e.errors()[0]
            key = ".".join(str(k) for k in err["loc"])
            valid = ", ".join(self.Params.model_fields)
            message = f"bad {self.name} reader parameters: "
            if err["type"] == "extra_forbidden":
                message += f"the {self.name} reader has no option {key!r}; its options: {valid}"
            else:
                message += f"option {key}: {err['msg']} (got {err.get('input')!r})"
            raise DataError(message, path=path) from e
        if not self.path.exists():
            raise DataError(f"no such file or folder (expected {self.name} data)", path=self.path)
        self.skipped: list[Skipped] = []
        self.notes: list[Skipped] = []
        self._last_time: float | None = None

    @classmethod
    def sniff(cls, path: Path) -> bool:
        """Whether ``path`` looks like this reader's format (cheap: suffix and a peek)."""
        return False

    def __iter__(self) -> Iterator[Measurement]:
        raise NotImplementedError

    def describe(self) -> dict[str, Any]:
        """What the reader chose for this data (reader name, clock, topics, odometry, ...)."""
        return {"reader": self.name, "path": str(self.path)}

    def ground_truth(self) -> Any:
        """Ground truth for evaluation only (never in a Measurement); None when absent."""
        return None

    def _skip(
        self,
        reason: str,
        *,
        path: str | Path | None = None,
        line: int | None = None,
        kind: str = "",
    ) -> None:
        """Record a frame left out; in strict mode raise it as a DataError instead."""
        path = self.path if path is None else path
        if self.params.strict:
            raise DataError(reason, path=path, line=line)
        where = str(path) if line is None else f"{path}:{line}"
        self.skipped.append(Skipped(where, reason, kind))

    def _note(
        self,
        reason: str,
        *,
        path: str | Path | None = None,
        line: int | None = None,
        kind: str = "",
    ) -> None:
        """Record a part of a used frame left out (a beam, a line); strict mode raises it."""
        path = self.path if path is None else path
        if self.params.strict:
            raise DataError(reason, path=path, line=line)
        where = str(path) if line is None else f"{path}:{line}"
        self.notes.append(Skipped(where, reason, kind))

    def _in_order(self, stamp: float, *, path: str | Path, line: int | None = None) -> bool:
        """False (and a skip note) when ``stamp`` repeats or precedes the last frame's time."""
        last = self._last_time
        if not math.isfinite(stamp):
            reason = f"timestamp {stamp!r} is not a number; frame left out"
            self._skip(reason, path=path, line=line, kind="timestamp not finite")
            return False
        if last is not None and stamp <= last:
            what = "repeats" if stamp == last else "precedes"
            reason = f"timestamp {stamp!r} {what} the previous frame's ({last!r}); frame left out"
            self._skip(reason, path=path, line=line, kind=f"timestamp {what} the previous frame's")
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


def count_by_kind(items: Any) -> dict[str, int]:
    """``{reason without particulars: count}`` of ``skipped`` or ``notes``, busiest first."""
    counts: dict[str, int] = {}
    for item in items or []:
        kind = getattr(item, "category", None) or str(getattr(item, "reason", item))
        counts[kind] = counts.get(kind, 0) + 1
    return dict(sorted(counts.items(), key=lambda kv: -kv[1]))


def source_report(source: Any) -> dict[str, Any]:
    """What a run records about its reader: ``describe()``, skipped frames and notes by reason."""
    describe = getattr(source, "describe", None)
    report: dict[str, Any] = dict(describe()) if callable(describe) else {}
    report.setdefault("reader", getattr(source, "name", type(source).__name__))
    report["skipped_by_reason"] = count_by_kind(getattr(source, "skipped", []))
    notes = list(getattr(source, "notes", []))
    report["notes_by_reason"] = count_by_kind(notes)
    report["notes"] = [[n.where, n.reason] for n in notes[:100]]
    return report


class ReaderOptionError(DataError):
    """A reader option that no reader (or not the chosen one) accepts; ``key`` is its name."""

    def __init__(self, key: tuple[str, ...], message: str) -> None:
        super().__init__(message)
        self.key = key


def reader_fields(format: str) -> list[str]:
    """The option names of the reader registered under ``format``."""
    model = getattr(load_reader(format), "Params", SourceParams)
    return list(getattr(model, "model_fields", {}))


def check_reader_options(format: str | None, options: Mapping[str, Any]) -> dict[str, Any]:
    """Validate reader options against the reader ``format``'s ``Params`` (when given) or else
    the options some installed reader has (the reader is chosen when the data is opened).

    Raises:
        ReaderOptionError: an unknown option (with the valid ones and a did-you-mean) or a bad
            value; ``key`` names the option.
    """
    from difflib import get_close_matches

    if format is not None and format not in available_formats():
        installed = available_formats()
        close = get_close_matches(format, installed, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ReaderOptionError(
            ("format",), f"unknown data format {format!r}; installed: {', '.join(installed)}{hint}"
        )
    names = [format] if format is not None else available_formats()
    valid: list[str] = []
    for name in names:
        valid += [f for f in reader_fields(name) if f not in valid]
    for key in options:
        if key not in valid:
            close = get_close_matches(key, valid, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            whose = f"the {format} reader's" if format else "the readers'"
            raise ReaderOptionError(
                (key,), f"unknown key; valid keys ({whose} options): {', '.join(valid)}{hint}"
            )
    if format is not None:
        model = getattr(load_reader(format), "Params", SourceParams)
        try:
            model.model_validate(dict(options))
        except pydantic.ValidationError as e:
            err = e.errors()[0]
            loc = tuple(str(k) for k in err["loc"]) or ("format",)
            raise ReaderOptionError(loc, f"{err['msg']} (got {err.get('input')!r})") from e
    return dict(options)
