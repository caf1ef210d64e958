"""The trace file on a full disk or cut short: a SlamrtError naming the file, a readable rest."""

from __future__ import annotations

import errno
import io

import pytest

from slamrt.engine.trace import Trace, read_trace
from slamrt.errors import SlamrtError


class FullDisk(io.StringIO):
    name = "out/trace.jsonl"

    def write(self, text: str) -> int:
        raise OSError(errno.ENOSPC, "No space left on device")


def test_a_write_error_names_the_trace_file() -> None:
    trace = Trace(FullDisk(), keep=False, flush=True)
    with pytest.raises(SlamrtError, match=r"out/trace\.jsonl: cannot write the trace: No space"):
        trace._write({"step": 0})


def test_a_last_line_cut_short_is_left_out_other_bad_lines_are_errors() -> None:
    assert read_trace(['{"step": 0}\n', '{"step": 1, "ev']) == [{"step": 0}]
    with pytest.raises(SlamrtError, match="trace line 1 is not JSON"):
        read_trace(['{"st', '{"step": 1}'])
    with pytest.raises(SlamrtError, match="trace line 1 is not a JSON object"):
        read_trace(["[1]", '{"step": 1}'])
    with pytest.raises(SlamrtError, match="trace line 1 is not JSON"):
        read_trace(["[" * 100_000, '{"step": 1}'])
