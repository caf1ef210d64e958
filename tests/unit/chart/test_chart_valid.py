"""Valid charts (tests/charts/valid and the shipped statecharts) check clean and build."""

from __future__ import annotations

from pathlib import Path

import pytest

from slamrt.chart import check_chart, default_bindings, load_chart
from tests.paths import PROJECT_ROOT

ROOT = PROJECT_ROOT
VALID = sorted((ROOT / "tests" / "charts" / "valid").glob("*.scxml"))
SHIPPED = sorted((ROOT / "statecharts").glob("**/*.scxml"))


@pytest.mark.parametrize("path", VALID, ids=[p.stem for p in VALID])
def test_valid_chart_has_no_diagnostics(path: Path):
    assert [str(d) for d in check_chart(path, bindings=default_bindings())] == []
    chart = load_chart(path, bindings=default_bindings())
    machine = chart.build(guard=lambda _: False, call=lambda _: None)
    assert machine.configuration


@pytest.mark.parametrize("path", SHIPPED, ids=[p.stem for p in SHIPPED] or None)
def test_shipped_chart_has_no_errors(path: Path):
    errors = [d for d in check_chart(path, bindings=default_bindings()) if d.severity == "error"]
    assert [str(d) for d in errors] == []
    chart = load_chart(path, bindings=default_bindings())
    chart.build(guard=lambda _: False, call=lambda _: None)


def test_positions_point_at_the_start_tag():
    chart = load_chart(ROOT / "tests" / "charts" / "valid" / "minimal.scxml")
    tracking = chart.states["Tracking"]
    assert (tracking.where.line, tracking.where.column) == (12, 3)
    [call] = tracking.onentry[0]
    assert (call.where.line, call.where.column) == (13, 14)
    eventless = [t for t in tracking.transitions if t.is_eventless][0]
    assert eventless.cond_at is not None and eventless.cond_at.line == 15
