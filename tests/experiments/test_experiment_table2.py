"""Table II data, state names, the matching rule, and trace records read into step cells."""

from __future__ import annotations

import pytest

from slamrt.chart import load_chart
from slamrt.chart.loader import shipped_charts
from slamrt.experiments.table2 import CHARTS, STEPS, TABLE2, cell_matches, paper_name
from slamrt.experiments.timeline import step_cells, timeline_text

CORE = "Core (M&R)"


def chart(name: str):
    return load_chart(shipped_charts()[name])


def test_table2_has_15_rows_per_chart():
    assert set(TABLE2) == set(CHARTS)
    assert all(len(col) == len(STEPS) == 15 for col in TABLE2.values())
    assert TABLE2["slam"][8] == ("Idle", CORE)
    assert TABLE2["cartographer"][13] == ("Final",)


def test_paper_names_of_chart_states():
    slam = chart("slam")
    assert paper_name(slam, "Mapping") == CORE
    assert paper_name(slam, "Relocalize") is None
    assert paper_name(slam, "Repairing") == "Corrupted Map"
    assert paper_name(slam, "RepairCheck") == "Corrupted Map"
    assert paper_name(slam, "Localized") == "Localized"
    orb = chart("orbslam2")
    assert paper_name(orb, "Tracking") == "Mapping"
    assert paper_name(orb, "LoopClosed") == "Mapping"
    assert paper_name(orb, "Relocalization") == "Relocalization"
    assert paper_name(orb, "Stopped") == "N/A"
    assert paper_name(chart("cartographer"), "Final") == "Final"


@pytest.mark.parametrize(
    ("name", "row", "observed", "carried", "ok"),
    [
        ("slam", 0, ["Init", "Idle", CORE], None, True),  # Core a few frames early (row 1)
        ("slam", 0, ["Init", CORE], None, False),
        ("slam", 1, [CORE], CORE, True),  # the paper's "Mapping" is our Core (M&R)
        ("slam", 2, [CORE, "Localized"], CORE, True),  # carried over, then Localized
        ("slam", 2, [CORE], CORE, False),
        ("slam", 4, [CORE, "Idle"], CORE, True),
        ("slam", 7, ["Localized", "Corrupted Map", "Idle"], "Localized", True),
        ("slam", 7, ["Localized", "Corrupted Map", CORE], "Localized", False),
        ("slam", 13, [CORE, "Final"], CORE, True),
        ("slam", 14, ["Init", "Idle", CORE, "Localized", "Final"], None, True),  # the text's
        ("slam", 14, ["Init", "Idle", "Final"], None, False),
        ("orbslam2", 13, ["Relocalization", "N/A"], "Relocalization", True),
        ("orbslam2", 14, ["Init", "Mapping", "N/A"], None, True),
        ("ldso", 5, ["N/A"], "N/A", True),
        ("cartographer", 4, ["Mapping"], "Mapping", False),
        ("cartographer", 13, ["Mapping", "Final"], "Mapping", True),
        ("proslam", 4, ["Mapping", "Relocalization", "Mapping"], "Mapping", True),  # 5 early
        ("proslam", 4, ["Mapping", "Relocalization", "Mapping", "N/A"], "Mapping", False),
        ("proslam", 4, ["Mapping"], "Mapping", False),
    ],
)
def test_cell_matching_rule(name, row, observed, carried, ok):
    assert cell_matches(name, row, observed, carried) is ok


def rec(event, entered=(), exited=()):
    return {"event": event, "time": 0.0, "entered": list(entered), "exited": list(exited)}


def test_step_cells_replay_the_trace():
    slam = chart("slam")
    steps = [
        {"label": "on", "frames": [0, 2]},
        {"label": "dark", "frames": [3, 4]},
        {"label": "off", "frames": [5, 4]},  # no scans: the interrupt at the end
    ]
    core = ["Core", "MappingRegion", "Mapping", "RelocalizeRegion", "Relocalize"]
    records = [
        rec("start", ["Interruptible", "Init"]),
        rec("measurement", ["Idle"], ["Init"]),
        {"event": "measurement", "error": {"component": "tracker"}},  # error lines skipped
        rec("measurement", core, ["Idle"]),
        rec("measurement"),
        rec("measurement", ["Idle"], [*reversed(core)]),
        rec("measurement", core, ["Idle"]),
        rec("interrupt", ["Final"], [*reversed(core), "Interruptible"]),
    ]
    cells = step_cells(slam, records, steps)
    assert [c.names for c in cells] == [
        ["Init", "Idle", CORE],
        [CORE, "Idle", CORE],
        [CORE, "Final"],
    ]
    assert cells[0].states == ["Init", "Idle", "Mapping", "Relocalize"]
    assert cells[1].carried == CORE and cells[0].carried is None
    assert cells[2].states[-1] == "Final"
    text = timeline_text(cells)
    assert "dark" in text and "Core (M&R) -> Final" in text


def test_a_stopped_chart_shows_na_in_the_steps_after_the_stop():
    ldso = chart("ldso")
    steps = [{"label": str(i), "frames": [i, i]} for i in range(3)]
    records = [
        rec("start", ["Running", "Init"]),
        rec("measurement", ["Mapping", "Tracking"], ["Init"]),
        rec("measurement", ["Stopped"], ["Tracking", "Mapping", "Running"]),
    ]
    cells = step_cells(ldso, records, steps)
    assert [c.names for c in cells] == [["Init", "Mapping"], ["Mapping", "N/A"], ["N/A"]]
    assert cells[2].records == 0
