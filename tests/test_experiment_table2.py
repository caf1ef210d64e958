"""Table II data, state names, the matching rule, and trace records read into step cells."""

from __future__ import annotations

import pytest

from slamrt.chart import load_chart
from slamrt.config.model import shipped_charts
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


def _repair_trace(detect: int, frames: int, rate: float = 10.0) -> list[dict]:
    """Localized, then CorruptedMap at ``detect``, Idle one frame later, Core the next."""
    core = ["Core", "MappingRegion", "Mapping", "RelocalizeRegion", "Relocalize"]
    localized = ["Core", "MappingRegion", "Localized", "RelocalizeRegion", "Relocalize"]
    records = [dict(rec("start", ["Interruptible", "Init"]), time=None)]
    for f in range(frames):
        entered, exited = [], []
        if f == 0:
            entered, exited = localized, ["Init"]
        elif f == detect:
            entered, exited = ["CorruptedMap", "Repairing"], [*reversed(localized)]
        elif f == detect + 1:
            entered, exited = ["RepairCheck", "Idle"], ["Repairing", "RepairCheck", "CorruptedMap"]
        elif f == detect + 2:
            entered, exited = core, ["Idle"]
        records.append(dict(rec("measurement", entered, exited), time=f / rate))
    return records


@pytest.mark.parametrize(
    ("detect", "strict", "slack"),
    [
        (46, False, True),  # 0.4 s before the boundary: the boundary moves before the repair
        (52, False, True),  # 0.2 s after it: the boundary moves after the detection
        (20, False, False),  # 3 s before it: beyond the 2 s slack, nothing moves
    ],
)
def test_boundary_slack_moves_a_boundary_only_within_its_seconds(detect, strict, slack):
    from slamrt.experiments.table2 import BOUNDARY_SLACK_S
    from slamrt.experiments.timeline import slack_cells

    slam = chart("slam")
    steps = [  # a step 6 (Localized, not judged) so that step 7 starts with a carried state
        {"label": "6", "frames": [0, 9]},
        {"label": "7", "frames": [10, 49]},
        {"label": "8", "frames": [50, 99]},
    ]
    records = _repair_trace(detect, 100)

    def ok(k, cell):
        return k == 0 or cell_matches("slam", 6 + k, cell.names, cell.carried)

    plain = step_cells(slam, records, steps)
    assert all(ok(k, c) for k, c in enumerate(plain)) is strict
    cells, shifts = slack_cells(slam, records, steps, ok, BOUNDARY_SLACK_S)
    assert all(ok(k, c) for k, c in enumerate(cells)) is slack
    assert shifts[0] == 0
    if slack:
        assert cells[2].names[-2:] == ["Idle", CORE]
        assert "Corrupted Map" in cells[1].names and 0 < abs(shifts[1]) <= 20
    else:
        assert shifts == [0, 0]
    assert slack_cells(slam, records, steps, ok, 0.0)[1] == [0, 0]
