"""Invalid charts: each file in tests/charts/invalid/ has its expected diagnostics beside it.

``name.expected`` holds one ``line:col: severity: message`` substring per line; every one must
appear among the chart's diagnostics, and a chart with an expected error must not load.
Bad inputs that cannot be committed (a huge file, a missing one) are made here.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from slamrt.chart import check_chart, default_bindings, load_chart, loader
from slamrt.chart.xmlread import MAX_BYTES
from slamrt.errors import ChartError
from tests.paths import TEST_CHARTS

INVALID = TEST_CHARTS / "invalid"
CASES = sorted(INVALID.glob("*.scxml"))


def test_there_are_enough_invalid_charts():
    assert len(CASES) >= 30
    missing = [p.name for p in CASES if not p.with_suffix(".expected").is_file()]
    assert missing == []


@pytest.mark.parametrize("path", CASES, ids=[p.stem for p in CASES])
def test_invalid_chart_reports_expected_diagnostics(path: Path):
    expected = [line for line in path.with_suffix(".expected").read_text().splitlines() if line]
    assert expected, f"{path.name}: empty .expected"
    found = [str(d) for d in check_chart(path, bindings=default_bindings())]
    for line in expected:
        assert any(f"{path}:{line}" in d for d in found), f"{line!r} not in {found}"
    if any(": error: " in f": {line}" for line in expected):
        with pytest.raises(ChartError) as info:
            load_chart(path, bindings=default_bindings())
        assert str(path) in str(info.value)
        assert expected[0].split(": ", 2)[-1] in str(info.value)


def test_missing_file_is_a_clear_error(tmp_path: Path):
    path = tmp_path / "nope.scxml"
    with pytest.raises(ChartError, match="chart file not found") as info:
        load_chart(path)
    assert info.value.path == str(path)
    [diagnostic] = check_chart(path)
    assert str(diagnostic).startswith(f"{path}:0:0: error: chart file not found")


def test_folder_is_a_clear_error(tmp_path: Path):
    with pytest.raises(ChartError, match="is a folder"):
        load_chart(tmp_path)


def test_huge_file_is_refused_before_parsing(tmp_path: Path, monkeypatch):
    path = tmp_path / "huge.scxml"
    head = b'<scxml xmlns="http://www.w3.org/2005/07/scxml" version="1.0"><!-- '
    with path.open("wb") as handle:
        handle.write(head)
        handle.write(b"x" * (MAX_BYTES + 10))
        handle.write(b' --><final id="F"/></scxml>')

    def parsed(*args: object) -> None:
        raise AssertionError("the huge file was parsed")

    monkeypatch.setattr(loader, "parse_xml", parsed)
    with pytest.raises(ChartError, match="more than the limit") as info:
        load_chart(path)
    assert str(path) in str(info.value)


def test_random_bytes_of_many_seeds_never_traceback(tmp_path: Path):
    import random

    rng = random.Random(1234)
    for index in range(50):
        path = tmp_path / f"r{index}.scxml"
        path.write_bytes(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 400))))
        diagnostics = check_chart(path)
        assert diagnostics and diagnostics[0].severity == "error"
        with pytest.raises(ChartError):
            load_chart(path)


def test_guard_with_python_is_never_evaluated(tmp_path: Path, monkeypatch):
    import os

    called = []
    monkeypatch.setattr(os, "system", lambda *a: called.append(a))
    with pytest.raises(ChartError, match="guard must be a boolean combination of flag names"):
        load_chart(INVALID / "python_in_guard.scxml")
    assert called == []


def test_all_problems_are_listed_in_one_error():
    with pytest.raises(ChartError) as info:
        load_chart(INVALID / "many_problems.scxml", bindings=default_bindings())
    message = str(info.value)
    assert "chart has 3 errors" in message
    assert "'Nowhere'" in message and "'initialised'" in message and "'tracker.trak'" in message
    assert len(info.value.diagnostics) == 3


VALID_TEXT = (TEST_CHARTS / "valid" / "parallel.scxml").read_text()


def test_mutated_charts_give_diagnostics_never_tracebacks(tmp_path: Path):
    """Random cuts, duplications and insertions in a valid chart: diagnostics or a clean load."""
    import random

    rng = random.Random(99)
    snippets = [
        '<state id="X">',
        "</state>",
        '<transition target="',
        'cond="',
        "<slam:call/>",
        "&amp;",
        "<!--",
        "]]>",
        '"',
        "<",
        ">",
        'initial="',
        "<parallel/>",
        "<history/>",
    ]
    for index in range(300):
        text = VALID_TEXT
        for _ in range(rng.randrange(1, 4)):
            at = rng.randrange(len(text))
            kind = rng.randrange(3)
            if kind == 0:
                text = text[:at] + text[at + rng.randrange(1, 40) :]
            elif kind == 1:
                text = text[:at] + rng.choice(snippets) + text[at:]
            else:
                piece = text[at : at + rng.randrange(1, 80)]
                text = text[:at] + piece + text[at:]
        path = tmp_path / f"m{index}.scxml"
        path.write_text(text)
        diagnostics = check_chart(path, bindings=default_bindings())
        if any(d.severity == "error" for d in diagnostics):
            with pytest.raises(ChartError):
                load_chart(path, bindings=default_bindings())
        else:
            chart = load_chart(path, bindings=default_bindings())
            chart.build(guard=lambda _: True, call=lambda _: None)
