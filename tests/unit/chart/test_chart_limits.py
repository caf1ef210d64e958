"""Chart limits and hostile files: every limit passed is a ChartError naming file and line.

Generated charts stand for what cannot be committed: thousands of transitions, deep nesting,
long guards, FIFOs and devices, non-UTF-8 encodings. Large generated charts near the limits
must validate (their speed is measured by hand, never asserted here).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from slamrt.chart import check_chart, default_bindings, load_chart
from slamrt.chart.checks import MAX_DELAY_S
from slamrt.chart.diagnostics import MAX_DIAGNOSTICS
from slamrt.chart.guards import MAX_GUARD_CHARS, MAX_GUARD_DEPTH, first_overlaps, parse_guard
from slamrt.chart.limits import MAX_ATTRIBUTES, MAX_STATE_DEPTH, MAX_TRANSITIONS_PER_STATE
from slamrt.errors import ChartError

HEAD = (
    '<?xml version="1.0" encoding="UTF-8"?>\n'
    '<scxml xmlns="http://www.w3.org/2005/07/scxml" '
    'xmlns:slam="https://slamrt.dev/ns/chart/1" version="1.0" initial="S0">\n'
)


def write(tmp_path: Path, body: str, name: str = "chart.scxml") -> Path:
    path = tmp_path / name
    path.write_text(HEAD + body + "</scxml>\n", encoding="utf-8")
    return path


def errors(path: Path) -> list[str]:
    return [str(d) for d in check_chart(path, bindings=default_bindings()) if d.severity == "error"]


def eventless(n: int) -> str:
    line = '  <transition cond="able_to_track and not initialized" target="F"/>\n'
    return '<state id="S0">\n' + line * n + '</state>\n<final id="F"/>\n'


def test_many_eventless_transitions_validate_with_one_warning_each(tmp_path):
    path = write(tmp_path, eventless(MAX_TRANSITIONS_PER_STATE))
    found = check_chart(path, bindings=default_bindings())
    assert [d for d in found if d.severity == "error"] == []
    warnings = [d for d in found if "can be enabled together" in d.message]
    assert len(warnings) == MAX_TRANSITIONS_PER_STATE - 1  # each later one against line 4
    assert all("at lines 4 and" in d.message for d in warnings)


def test_too_many_transitions_in_one_state_is_an_error(tmp_path):
    path = write(tmp_path, eventless(MAX_TRANSITIONS_PER_STATE + 1))
    [error] = errors(path)
    line = 4 + MAX_TRANSITIONS_PER_STATE
    assert error.startswith(f"{path}:{line}:1: error: state 'S0' has more than")
    with pytest.raises(ChartError, match="transitions"):
        load_chart(path)


def test_many_states_validate(tmp_path):
    body = "".join(
        f'<state id="S{i}"><transition event="measurement" target="S{i + 1}"/></state>\n'
        for i in range(2000)
    )
    path = write(tmp_path, body + '<final id="S2000"/>\n')
    assert errors(path) == []


def test_deep_state_nesting_is_an_error(tmp_path):
    depth = MAX_STATE_DEPTH + 1
    body = "".join(f'<state id="S{i}">' for i in range(depth)) + "</state>" * depth
    path = write(tmp_path, body)
    [error] = errors(path)
    assert error.startswith(f"{path}:3:1: error: states are nested more than")


@pytest.mark.parametrize(
    ("guard", "message"),
    [
        ("not " * 10_000 + "initialized", "more than the limit"),
        ("(" * 10_000 + "initialized" + ")" * 10_000, "more than the limit"),
        ("not " * (MAX_GUARD_DEPTH + 1) + "initialized", f"more than {MAX_GUARD_DEPTH} deep"),
        ("(" * (MAX_GUARD_DEPTH + 1) + "a" + ")" * (MAX_GUARD_DEPTH + 1), "deep"),
    ],
)
def test_long_or_deep_guards_are_errors_at_their_line(tmp_path, guard, message):
    body = f'<state id="S0">\n<transition cond="{guard}" target="F"/>\n</state><final id="F"/>\n'
    path = write(tmp_path, body)
    [error] = errors(path)
    assert error.startswith(f"{path}:4:")
    assert message in error


def test_guard_limits_in_the_parser():
    assert str(parse_guard("not " * MAX_GUARD_DEPTH + "a")).count("not") == MAX_GUARD_DEPTH
    with pytest.raises(ValueError, match="characters long"):
        parse_guard("a" * (MAX_GUARD_CHARS + 1))


def test_first_overlaps_names_the_first_earlier_guard():
    guards = [parse_guard(g) for g in ("a", "not a", "a and b")] + [None]
    assert first_overlaps(guards) == [None, None, 0, 0]


def test_deep_history_whose_default_targets_itself_is_an_error(tmp_path):
    body = (
        '<state id="S0">\n<history id="H" type="deep"><transition target="H"/></history>\n'
        '<state id="B"><transition event="go" target="H"/></state>\n</state>\n'
    )
    path = write(tmp_path, body)
    [error] = errors(path)
    assert error.startswith(f"{path}:4:")
    assert "targets the history state 'H'" in error


def test_chart_without_states_is_an_error(tmp_path):
    path = tmp_path / "empty.scxml"
    path.write_text(HEAD.replace(' initial="S0"', "") + "</scxml>\n", encoding="utf-8")
    with pytest.raises(ChartError, match="holds no state") as info:
        load_chart(path)
    assert info.value.path == str(path)


@pytest.mark.parametrize(
    ("delay", "message"),
    [
        ("86400s", f"longer than the limit of {MAX_DELAY_S:g} s"),
        ("99999999999999999999999999ms", "longer than the limit"),
        ("1e9s", "is not a time"),
        ("-1s", "is not a time"),
    ],
)
def test_long_or_malformed_delays_are_errors(tmp_path, delay, message):
    body = f'<state id="S0"><onentry><send event="e" delay="{delay}"/></onentry></state>\n'
    path = write(tmp_path, body)
    [error] = errors(path)
    assert error.startswith(f"{path}:3:")
    assert message in error


def test_fifo_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "chart.scxml"
    os.mkfifo(fifo)
    with pytest.raises(ChartError, match="not a regular file") as info:
        load_chart(fifo)
    assert info.value.path == str(fifo)


def test_device_is_refused():
    with pytest.raises(ChartError, match="not a regular file"):
        load_chart("/dev/zero")


@pytest.mark.parametrize("codec", ["utf-32", "utf-32-le", "utf-16", "utf-16-be"])
def test_non_utf8_chart_with_a_dtd_is_refused_before_parsing(tmp_path, codec):
    text = (
        '<?xml version="1.0"?><!DOCTYPE scxml [<!ENTITY a "b">]>'
        '<scxml xmlns="http://www.w3.org/2005/07/scxml"><final id="F"/></scxml>'
    )
    path = tmp_path / "chart.scxml"
    path.write_bytes(text.encode(codec))
    with pytest.raises(ChartError, match="charts must be UTF-8") as info:
        load_chart(path)
    assert info.value.path == str(path)


def test_declared_foreign_encoding_is_refused(tmp_path):
    path = tmp_path / "chart.scxml"
    path.write_bytes(
        b'<?xml version="1.0" encoding="ISO-8859-1"?>'
        b'<scxml xmlns="http://www.w3.org/2005/07/scxml"><final id="F"/></scxml>'
    )
    [diagnostic] = check_chart(path)
    assert str(diagnostic).startswith(f"{path}:1:0: error: chart file declares encoding")


def test_too_many_attributes_is_an_error(tmp_path):
    attributes = " ".join(f'a{i}="x"' for i in range(MAX_ATTRIBUTES + 1))
    path = write(tmp_path, f'<state id="S0" {attributes}/>\n')
    [error] = errors(path)
    assert error.startswith(
        f"{path}:3:1: error: <state> has {MAX_ATTRIBUTES + 2} attributes"
    )  # and id


def test_many_dangling_targets_stay_fast_and_are_capped(tmp_path):
    """Thousands of errors: each listed up to the cap, did-you-mean only for the first few."""
    body = "".join(
        f'<state id="S{i}"><transition event="e" target="T{i}"/></state>\n' for i in range(1200)
    )
    path = write(tmp_path, body)
    found = check_chart(path, bindings=default_bindings())
    assert len(found) == MAX_DIAGNOSTICS
    assert found[-1].severity == "error" and "the rest are not listed" in found[-1].message
    assert str(found[0]).startswith(f"{path}:3:")
