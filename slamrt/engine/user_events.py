"""User events for a run: a file of timed events and a live reader, both delivered to the chart
between measurements (``slamrt run --events FILE``, ``slamrt run --events-from -``).

The events file holds one event per line, at a frame index or at a time of the data's clock::

    # the operator's events for intel.log   (comments and blank lines are ignored)
    frame 120 resume      # before the measurement of frame 120 (0-based) is delivered
    t 1234.5 reset        # before the first measurement whose timestamp is at least 1234.5 s

:func:`read_events_file` parses it into :class:`TimedEvent` records; a bad line is an error
naming the file and line (every bad line is listed), and so is an event the chart does not
accept (``interrupt``, ``reset`` and the user events the chart declares with
``<slam:event name="..."/>``). :class:`EventSchedule` hands out the events due before each
measurement: those at the same measurement in file order. Events whose point the data never
reaches stay in :attr:`EventSchedule.pending`, for the caller to report.

:class:`LiveReader` reads event names, one a line, from standard input or a FIFO in a thread
of its own and queues them; :meth:`LiveReader.drain` takes them between measurements, so the
frame loop never waits for a person. A FIFO is opened for reading and writing, so it never
reaches end of input and each ``echo resume > FIFO`` is read; the end of standard input ends
the reading, not the run. Lines that are no accepted event are handed back as warnings.

:class:`UserEvents` joins both into the hook a :class:`~slamrt.session.Session` calls before
each measurement (``Session.user_events``); the session delivers each name through
``Session.send``, so the trace records it as a step like any other event.
"""

from __future__ import annotations

import math
import os
import queue
import re
import select
import stat
import sys
import threading
from collections import deque
from collections.abc import Callable, Collection, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from slamrt.chart.checks import EVENT_NAME
from slamrt.errors import SlamrtError
from slamrt.measurement import Measurement

#: The events a user can send every chart: stop (refine, save) and back to Init.
ALWAYS_ACCEPTED = ("interrupt", "reset")
#: Largest events file read, in bytes.
MAX_FILE_BYTES = 1_000_000
#: Longest line of live input kept; a longer one is refused.
MAX_LINE_CHARS = 200
#: Most bad lines listed in one error.
MAX_LISTED = 20
_FRAME = re.compile(r"^\d{1,12}$")
_POLL_S = 0.1  # how often the reader thread looks whether it should stop


@dataclass(frozen=True)
class TimedEvent:
    """One line of an events file: ``name`` at ``frame`` or at ``time`` (exactly one is set).

    Attributes:
        name: the chart event.
        frame: deliver before the measurement of this 0-based frame index.
        time: deliver before the first measurement whose timestamp is at least this (seconds).
        line: the 1-based line of the file.
    """

    name: str
    frame: int | None
    time: float | None
    line: int

    def describe(self) -> str:
        """The line as written: ``frame 120 resume`` or ``t 1234.5 reset``."""
        point = f"frame {self.frame}" if self.frame is not None else f"t {self.time:g}"
        return f"{point} {self.name}"


@dataclass(frozen=True)
class LiveEvent:
    """One event name a person sent: ``line`` counts the lines read from ``source``."""

    name: str
    source: str
    line: int


def accepted_events(declared: Iterable[str]) -> tuple[str, ...]:
    """The events a user may send a chart that declares ``declared``: interrupt, reset, those."""
    return tuple(dict.fromkeys((*ALWAYS_ACCEPTED, *declared)))


def name_problem(name: str, accepted: Collection[str]) -> str | None:
    """Why ``name`` cannot be sent to the chart, or None when it can."""
    if not EVENT_NAME.match(name):
        return (
            f"'{name[:40]}' is not an event name (dot-separated tokens of letters, digits, "
            "'_' and '-')"
        )
    if name in accepted:
        return None
    declared = [n for n in accepted if n not in ALWAYS_ACCEPTED]
    known = ", ".join(accepted)
    if declared:
        return f"unknown event '{name}': the chart accepts {known}"
    return (
        f"unknown event '{name}': the chart declares no user event, so only {known} can be "
        f'sent (a chart declares one with <slam:event name="{name}"/> under <scxml>)'
    )


def _strip_comment(text: str) -> str:
    return text.split("#", 1)[0].strip()


def _parse_line(text: str, accepted: Collection[str]) -> tuple[int | None, float | None, str]:
    """``(frame, time, name)`` of one non-empty line; raises ValueError with the reason."""
    tokens = text.split()
    if len(tokens) != 3 or tokens[0] not in ("frame", "t"):
        raise ValueError(f"expected 'frame N NAME' or 't SECONDS NAME', got '{text[:60]}'")
    kind, point, name = tokens
    frame: int | None = None
    time: float | None = None
    if kind == "frame":
        if not _FRAME.match(point):
            raise ValueError(f"frame '{point[:30]}' is not a frame index (0, 1, 2, ...)")
        frame = int(point)
    else:
        try:
            time = float(point)
        except ValueError:
            raise ValueError(f"time '{point[:30]}' is not a number of seconds") from None
        if not math.isfinite(time):
            raise ValueError(f"time '{point[:30]}' is not a finite number of seconds")
    problem = name_problem(name, accepted)
    if problem is not None:
        raise ValueError(problem)
    return frame, time, name


def read_events_file(path: str | Path, accepted: Collection[str]) -> list[TimedEvent]:
    """The events of the file at ``path``, in file order.

    Args:
        path: the events file (format in the module's docstring).
        accepted: the event names the chart accepts (:func:`accepted_events`).

    Raises:
        SlamrtError: the file is missing, not a regular file, too large or not UTF-8 text,
            or some line is malformed or names an event the chart does not accept (each bad
            line is listed as ``file:line: reason``).
    """
    path = Path(path)
    try:
        info = path.stat()
    except OSError as exc:
        raise SlamrtError(f"cannot read the events file: {exc.strerror}", path=path) from exc
    if not stat.S_ISREG(info.st_mode):
        raise SlamrtError("the events file is not a regular file", path=path)
    if info.st_size > MAX_FILE_BYTES:
        raise SlamrtError(
            f"the events file has {info.st_size} bytes, more than the limit of {MAX_FILE_BYTES}",
            path=path,
        )
    try:
        data = path.read_bytes()[:MAX_FILE_BYTES]
    except OSError as exc:
        raise SlamrtError(f"cannot read the events file: {exc.strerror}", path=path) from exc
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise SlamrtError("the events file is not UTF-8 text", path=path, line=line) from exc
    events: list[TimedEvent] = []
    bad: list[tuple[int, str]] = []
    for number, raw in enumerate(text.split("\n"), start=1):  # numbered as editors number
        body = _strip_comment(raw)
        if not body:
            continue
        try:
            frame, time, name = _parse_line(body, accepted)
        except ValueError as exc:
            bad.append((number, str(exc)))
            continue
        events.append(TimedEvent(name, frame, time, number))
    if len(bad) == 1:
        raise SlamrtError(bad[0][1], path=path, line=bad[0][0])
    if bad:
        listed = "\n".join(f"{path}:{number}: {reason}" for number, reason in bad[:MAX_LISTED])
        more = f"\n(and {len(bad) - MAX_LISTED} more)" if len(bad) > MAX_LISTED else ""
        raise SlamrtError(f"{len(bad)} bad lines:\n{listed}{more}", path=path)
    return events


class EventSchedule:
    """The events of a file, handed out as the measurements reach their points."""

    def __init__(self, events: Iterable[TimedEvent]) -> None:
        events = list(events)
        self._frames = deque(sorted((e for e in events if e.frame is not None), key=_frame_key))
        self._times = deque(sorted((e for e in events if e.time is not None), key=_time_key))

    def due(self, measurement: Measurement) -> list[TimedEvent]:
        """The events due before ``measurement``, in file order (and taken off the schedule)."""
        out: list[TimedEvent] = []
        frames, times = self._frames, self._times
        while frames and (frames[0].frame or 0) <= measurement.index:
            out.append(frames.popleft())
        while times and (times[0].time or 0.0) <= measurement.timestamp:
            out.append(times.popleft())
        out.sort(key=lambda e: e.line)
        return out

    @property
    def pending(self) -> list[TimedEvent]:
        """The events not yet due (after the data's end, when the run is over), in file order."""
        return sorted([*self._frames, *self._times], key=lambda e: e.line)


def _frame_key(event: TimedEvent) -> tuple[int, int]:
    return (event.frame or 0, event.line)


def _time_key(event: TimedEvent) -> tuple[float, int]:
    return (event.time or 0.0, event.line)


class LiveReader:
    """Event names read from standard input (``-``) or a FIFO, queued by a thread.

    Args:
        source: ``-`` for standard input, else the path of a FIFO (``mkfifo PATH``).
        accepted: the event names the chart accepts (:func:`accepted_events`).
        stdin: the stream ``-`` stands for (default ``sys.stdin``).

    Raises:
        SlamrtError: ``source`` is neither ``-`` nor an existing FIFO, or cannot be opened.
    """

    def __init__(
        self, source: str, accepted: Collection[str], *, stdin: IO[str] | None = None
    ) -> None:
        self.source = "stdin" if source == "-" else source
        self.accepted = tuple(accepted)
        self._events: queue.SimpleQueue[LiveEvent] = queue.SimpleQueue()
        self._warnings: queue.SimpleQueue[str] = queue.SimpleQueue()
        self._stop = threading.Event()
        self._lines = 0
        self._fd: int | None = None
        self._own_fd = False
        self._stream: IO[str] | None = None
        if source == "-":
            self._stream = stdin if stdin is not None else sys.stdin
            self._fd = _fileno(self._stream)
        else:
            self._fd = _open_fifo(source)
            self._own_fd = True
        target = self._read_fd if self._fd is not None else self._read_stream
        self._thread = threading.Thread(target=target, name="slamrt-live-events", daemon=True)

    def start(self) -> LiveReader:
        """Start reading (returns self)."""
        self._thread.start()
        return self

    def drain(self) -> list[LiveEvent]:
        """The events read since the last call, in the order they came."""
        out: list[LiveEvent] = []
        while True:
            try:
                out.append(self._events.get_nowait())
            except queue.Empty:
                return out

    def warnings(self) -> list[str]:
        """The lines refused since the last call, each as ``source:line: reason; ignored``."""
        out: list[str] = []
        while True:
            try:
                out.append(self._warnings.get_nowait())
            except queue.Empty:
                return out

    def close(self) -> list[LiveEvent]:
        """Stop reading; returns the events read but not drained."""
        self._stop.set()
        if self._fd is not None and self._thread.is_alive():
            self._thread.join(timeout=1.0)  # it looks at the flag every _POLL_S
        if self._own_fd and self._fd is not None and not self._thread.is_alive():
            os.close(self._fd)
            self._fd = None
        return self.drain()

    # -- the reader thread ----------------------------------------------------------------------

    def _line(self, raw: str) -> None:
        self._lines += 1
        body = _strip_comment(raw)
        if not body:
            return
        where = f"{self.source}:{self._lines}"
        if len(raw) > MAX_LINE_CHARS:
            self._warnings.put(f"{where}: a line of more than {MAX_LINE_CHARS} characters; ignored")
            return
        if len(body.split()) == 1:
            problem = name_problem(body, self.accepted)
        else:
            problem = f"expected one event name a line, got '{body[:60]}'"
        if problem is not None:
            self._warnings.put(f"{where}: {problem}; ignored")
            return
        self._events.put(LiveEvent(body, self.source, self._lines))

    def _read_fd(self) -> None:
        """Poll the descriptor, so that :meth:`close` can stop the thread (where the system
        cannot poll it, blocking reads in this daemon thread)."""
        fd = self._fd
        assert fd is not None
        pending = b""
        can_poll = True
        while not self._stop.is_set():
            try:
                if can_poll:
                    ready, _, _ = select.select([fd], [], [], _POLL_S)
                    if not ready:
                        continue
            except (OSError, ValueError):
                can_poll = False  # e.g. a Windows console
            try:
                chunk = os.read(fd, 4096)
            except BlockingIOError:
                continue
            except (OSError, ValueError):
                break  # closed under us: the end of input
            if not chunk:
                break  # the end of standard input: not an error, the run goes on
            pending += chunk
            *lines, pending = pending.split(b"\n")
            for line in lines:
                self._line(line.decode("utf-8", errors="replace"))
            if len(pending) > MAX_LINE_CHARS:  # no newline in sight: refuse, start afresh
                self._line(pending.decode("utf-8", errors="replace"))
                pending = b""
        if pending.strip():
            self._line(pending.decode("utf-8", errors="replace"))

    def _read_stream(self) -> None:
        """A stream without a descriptor (a test's stand-in): blocking reads, daemon thread."""
        assert self._stream is not None
        try:
            for line in self._stream:
                if self._stop.is_set():
                    break
                self._line(line.rstrip("\r\n"))
        except (OSError, ValueError):
            pass  # a closed stream is the end of input


def _fileno(stream: IO[str]) -> int | None:
    try:
        return stream.fileno()
    except (AttributeError, OSError, ValueError):
        return None


def _open_fifo(path: str) -> int:
    """Open a FIFO for reading without waiting for a writer (and without ever seeing its end)."""
    try:
        info = os.stat(path)
    except OSError as exc:
        raise SlamrtError(
            f"cannot open the live events source: {exc.strerror} (make a FIFO with "
            "'mkfifo PATH', or give - for standard input)",
            path=path,
        ) from exc
    if not stat.S_ISFIFO(info.st_mode):
        raise SlamrtError(
            "the live events source is not a FIFO (make one with 'mkfifo PATH'; a file of "
            "timed events goes to --events)",
            path=path,
        )
    try:
        # read-write: opening does not wait for a writer, and a writer closing is no end
        return os.open(path, os.O_RDWR | os.O_NONBLOCK)
    except OSError as exc:
        raise SlamrtError(f"cannot open the live events source: {exc.strerror}", path=path) from exc


class UserEvents:
    """The hook a session calls before each measurement: the file's due events, then the live
    ones that arrived (see ``Session.user_events``).

    Args:
        schedule: the events file's schedule, or None.
        live: the live reader (started), or None.
        on_live: called with each live event and the measurement it precedes (the CLI says so).
        on_warning: called with each refused live line (the CLI prints it).
    """

    def __init__(
        self,
        schedule: EventSchedule | None = None,
        live: LiveReader | None = None,
        *,
        on_live: Callable[[LiveEvent, Measurement], None] | None = None,
        on_warning: Callable[[str], None] | None = None,
    ) -> None:
        self.schedule, self.live = schedule, live
        self.on_live, self.on_warning = on_live, on_warning
        self.delivered: list[TimedEvent | LiveEvent] = []

    def __call__(self, measurement: Measurement) -> list[str]:
        due: list[TimedEvent | LiveEvent] = []
        if self.schedule is not None:
            due.extend(self.schedule.due(measurement))
        if self.live is not None:
            for warning in self.live.warnings():
                if self.on_warning is not None:
                    self.on_warning(warning)
            for event in self.live.drain():
                if self.on_live is not None:
                    self.on_live(event, measurement)
                due.append(event)
        self.delivered.extend(due)
        return [event.name for event in due]
