"""User events: the events file, its schedule, the live reader (a FIFO, a stream) and the
session hook that sends them between measurements."""

from __future__ import annotations

import io
import os
import threading
from pathlib import Path

import numpy as np
import pytest

from slamrt.engine.user_events import (
    MAX_FILE_BYTES,
    EventSchedule,
    LiveReader,
    TimedEvent,
    UserEvents,
    accepted_events,
    read_events_file,
)
from slamrt.errors import SlamrtError
from slamrt.measurement import Measurement

ACCEPTED = accepted_events(["resume", "operator.pause"])


def _m(index: int, stamp: float) -> Measurement:
    return Measurement(index=index, timestamp=stamp, points=np.zeros((0, 3)))


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "events.txt"
    path.write_text(text, encoding="utf-8")
    return path


def test_accepted_events_are_interrupt_reset_and_the_declared():
    assert ACCEPTED == ("interrupt", "reset", "resume", "operator.pause")
    assert accepted_events(["reset"]) == ("interrupt", "reset")


def test_file_is_read_into_typed_records(tmp_path: Path):
    path = _write(
        tmp_path,
        "# the operator's events\n\nframe 120 resume\n  t 1234.5   reset  # back to Init\n"
        "t -3 operator.pause\nframe 0 interrupt\n",
    )
    events = read_events_file(path, ACCEPTED)
    assert events == [
        TimedEvent("resume", 120, None, 3),
        TimedEvent("reset", None, 1234.5, 4),
        TimedEvent("operator.pause", None, -3.0, 5),
        TimedEvent("interrupt", 0, None, 6),
    ]
    assert [e.describe() for e in events[:2]] == ["frame 120 resume", "t 1234.5 reset"]


@pytest.mark.parametrize(
    ("line", "reason"),
    [
        ("frame -1 resume", "frame '-1' is not a frame index"),
        ("frame 1.5 resume", "frame '1.5' is not a frame index"),
        ("t soon resume", "time 'soon' is not a number of seconds"),
        ("t inf resume", "time 'inf' is not a finite number"),
        ("at 3 resume", "expected 'frame N NAME' or 't SECONDS NAME'"),
        ("frame 3", "expected 'frame N NAME' or 't SECONDS NAME'"),
        ("frame 3 resume now", "expected 'frame N NAME' or 't SECONDS NAME'"),
        ("frame 3 stop", "unknown event 'stop': the chart accepts interrupt, reset, resume"),
        ("frame 3 measurement", "unknown event 'measurement'"),
        ("frame 3 re$ume", "'re$ume' is not an event name"),
    ],
)
def test_a_bad_line_is_an_error_at_its_line(tmp_path: Path, line: str, reason: str):
    path = _write(tmp_path, f"frame 1 resume\n# fine\n{line}\n")
    with pytest.raises(SlamrtError) as info:
        read_events_file(path, ACCEPTED)
    assert info.value.path == str(path) and info.value.line == 3
    assert str(info.value).startswith(f"{path}:3: {reason}")


def test_every_bad_line_is_listed(tmp_path: Path):
    path = _write(tmp_path, "".join(f"frame x{k} resume\n" for k in range(30)))
    with pytest.raises(SlamrtError) as info:
        read_events_file(path, ACCEPTED)
    text = str(info.value)
    assert text.startswith(f"{path}: 30 bad lines:\n{path}:1: frame 'x0'")
    assert f"{path}:20: frame 'x19'" in text and "(and 10 more)" in text


def test_a_chart_without_declarations_names_the_way_to_declare(tmp_path: Path):
    path = _write(tmp_path, "frame 1 resume\n")
    with pytest.raises(SlamrtError, match=r'declares no user event.*<slam:event name="resume"/>'):
        read_events_file(path, accepted_events([]))


def test_unreadable_files_are_errors(tmp_path: Path):
    with pytest.raises(SlamrtError, match="cannot read the events file") as info:
        read_events_file(tmp_path / "none.txt", ACCEPTED)
    assert info.value.path == str(tmp_path / "none.txt")
    with pytest.raises(SlamrtError, match="not a regular file"):
        read_events_file(tmp_path, ACCEPTED)
    big = tmp_path / "big.txt"
    big.write_bytes(b"#" * (MAX_FILE_BYTES + 1))
    with pytest.raises(SlamrtError, match="more than the limit"):
        read_events_file(big, ACCEPTED)
    binary = tmp_path / "bin.txt"
    binary.write_bytes(b"frame 1 resume\n\xff\xfe\n")
    with pytest.raises(SlamrtError, match="not UTF-8 text") as info:
        read_events_file(binary, ACCEPTED)
    assert info.value.line == 2


def test_schedule_hands_out_due_events_in_file_order():
    events = [
        TimedEvent("a", 3, None, 1),
        TimedEvent("b", None, 0.25, 2),
        TimedEvent("c", 3, None, 3),
        TimedEvent("d", 1, None, 4),
        TimedEvent("e", None, -1.0, 5),
        TimedEvent("f", 99, None, 6),
        TimedEvent("g", None, 50.0, 7),
    ]
    schedule = EventSchedule(events)
    got = [[e.name for e in schedule.due(_m(k, 0.1 * k))] for k in range(5)]
    assert got == [["e"], ["d"], [], ["a", "b", "c"], []]
    assert [e.name for e in schedule.pending] == ["f", "g"]  # the data ended first


def test_schedule_catches_up_over_skipped_frames():
    schedule = EventSchedule([TimedEvent("a", 5, None, 1), TimedEvent("b", 2, None, 2)])
    assert [e.name for e in schedule.due(_m(7, 0.0))] == ["a", "b"]  # file order


def _drain(reader: LiveReader, count: int) -> list[str]:
    """Event names until ``count`` arrived (the reader thread polls; no clock asserted)."""
    names: list[str] = []
    done = threading.Event()
    for _ in range(1000):
        names += [e.name for e in reader.drain()]
        if len(names) >= count:
            break
        done.wait(0.01)
    return names


def test_live_reader_on_a_fifo_survives_writers_coming_and_going(tmp_path: Path):
    fifo = tmp_path / "events.fifo"
    os.mkfifo(fifo)
    reader = LiveReader(str(fifo), ACCEPTED).start()  # opening does not wait for a writer
    try:
        assert reader.drain() == []
        with open(fifo, "w", encoding="utf-8") as writer:
            writer.write("resume\n# a comment\n\nbogus\nreset now\n")
        with open(fifo, "w", encoding="utf-8") as writer:  # a second `echo reset > FIFO`
            writer.write("reset\n")
        assert _drain(reader, 2) == ["resume", "reset"]
        warnings = reader.warnings()
        assert warnings == [
            f"{fifo}:4: unknown event 'bogus': the chart accepts interrupt, reset, resume, "
            "operator.pause; ignored",
            f"{fifo}:5: expected one event name a line, got 'reset now'; ignored",
        ]
    finally:
        assert reader.close() == []
    assert not reader._thread.is_alive()  # close() stopped the thread


def test_live_reader_refuses_what_is_no_fifo(tmp_path: Path):
    plain = tmp_path / "plain.txt"
    plain.write_text("resume\n")
    with pytest.raises(SlamrtError, match="not a FIFO") as info:
        LiveReader(str(plain), ACCEPTED)
    assert info.value.path == str(plain)
    with pytest.raises(SlamrtError, match="mkfifo"):
        LiveReader(str(tmp_path / "none"), ACCEPTED)


def test_live_reader_of_a_stream_ends_with_it():
    stream = io.StringIO("resume\n" + "x" * 300 + "\ninterrupt\n")  # no descriptor
    reader = LiveReader("-", ACCEPTED, stdin=stream).start()
    assert _drain(reader, 2) == ["resume", "interrupt"]
    assert reader.warnings() == ["stdin:2: a line of more than 200 characters; ignored"]
    reader._thread.join(timeout=5)
    assert not reader._thread.is_alive()  # the end of input ends the reading, no error


def test_hook_sends_file_events_then_live_ones():
    class Live:
        def __init__(self) -> None:
            self.batches = [["late"], []]

        def warnings(self) -> list[str]:
            return ["stdin:9: refused; ignored"]

        def drain(self) -> list:
            from slamrt.engine.user_events import LiveEvent

            return [LiveEvent(n, "stdin", 1) for n in self.batches.pop(0)]

    said: list[tuple[str, int]] = []
    warned: list[str] = []
    hook = UserEvents(
        EventSchedule([TimedEvent("resume", 0, None, 1)]),
        Live(),  # type: ignore[arg-type]
        on_live=lambda event, m: said.append((event.name, m.index)),
        on_warning=warned.append,
    )
    assert hook(_m(0, 0.0)) == ["resume", "late"]
    assert hook(_m(1, 0.1)) == []
    assert said == [("late", 0)] and warned == ["stdin:9: refused; ignored"] * 2
    assert [e.name for e in hook.delivered] == ["resume", "late"]
