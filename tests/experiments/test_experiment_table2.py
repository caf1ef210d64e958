"""Table II data, state names, the strict matching rule, and trace records read into cells."""

from __future__ import annotations

import pytest

from slamrt.chart import load_chart
from slamrt.chart.loader import shipped_charts
from slamrt.experiments.case_study import step_evidence
from slamrt.experiments.table2 import (
    CHARTS,
    DERIVED,
    STEPS,
    TABLE2,
    StepEvidence,
    cell_matches,
    paper_name,
)
from slamrt.experiments.timeline import step_cells, timeline_text

CORE = "Core (M&R)"
IN, IDLE, LOC, CORR, F, M, R, NA = (
    "Init", "Idle", "Localized", "Corrupted Map", "Final", "Mapping", "Relocalization", "N/A"
)  # fmt: skip


def ev(**kwargs) -> StepEvidence:
    return StepEvidence(**kwargs)


def chart(name: str):
    return load_chart(shipped_charts()[name])


def test_table2_has_15_rows_per_chart():
    assert set(TABLE2) | set(DERIVED) == set(CHARTS) and not set(TABLE2) & set(DERIVED)
    assert all(len(col) == len(STEPS) == 15 for col in (*TABLE2.values(), *DERIVED.values()))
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
    ("name", "row", "observed", "carried", "evidence", "ok"),
    [
        # power-on (row 0): Core on the first tracked frame is row 1's start
        ("slam", 0, [IN, IDLE, CORE], None, ev(first_track=CORE), True),
        ("slam", 0, [IN, IDLE, CORE], None, None, False),  # not shown on the trace
        ("slam", 0, [IN, CORE], None, ev(first_track=CORE), False),
        ("slam", 1, [CORE], CORE, None, True),  # the paper's "Mapping" is our Core (M&R)
        ("slam", 2, [CORE, LOC], CORE, None, True),  # carried over, then Localized
        ("slam", 2, [CORE, LOC, CORE], CORE, None, False),  # no suffix allowance
        ("slam", 2, [CORE], CORE, None, False),
        ("slam", 4, [CORE, IDLE], CORE, None, True),
        ("slam", 7, [LOC, CORR], LOC, None, True),
        ("slam", 7, [LOC, CORR, IDLE], LOC, None, False),  # Idle is row 8's
        ("slam", 8, [CORR, IDLE, CORE], CORR, None, True),
        ("slam", 13, [CORE, F], CORE, None, True),
        # row 14: the text's promise, a relocalization in the power-on session
        ("slam", 14, [IN, IDLE, CORE, LOC, F], None, ev(end_of_data=F, relocalized=True), True),
        ("slam", 14, [IN, IDLE, CORE, LOC], None, ev(relocalized=True), True),
        ("slam", 14, [IN, IDLE, CORE, LOC, F], None, ev(end_of_data=F), False),  # own closure
        ("slam", 14, [IN, IDLE, CORE, F], None, ev(end_of_data=F), False),  # never relocalized
        ("slam", 14, [IN, IDLE, CORE, LOC, F], None, ev(relocalized=True), False),  # Final: why?
        ("slam", 14, [IN, CORE], None, ev(first_track=CORE), False),  # the cell, as a string
        ("slam", 14, [IN, IDLE, CORE, LOC, CORE, LOC], None, ev(relocalized=True), False),
        ("orbslam2", 13, [R, NA], R, None, True),
        ("orbslam2", 14, [IN, M, NA], None, ev(first_track=M, end_of_data=NA), True),
        ("orbslam2", 14, [IN, M, NA], None, ev(first_track=M), False),
        ("orbslam2", 14, [IN, M, R, NA], None, ev(first_track=M, end_of_data=NA), False),
        ("ldso", 5, [NA], NA, None, True),
        ("cartographer", 4, [M], M, None, False),
        ("cartographer", 13, [M, F], M, None, True),
        ("proslam", 4, [M, R], M, None, True),
        ("proslam", 4, [M, R, M], M, None, False),  # row 5's Mapping early: not accepted
        ("proslam", 4, [M], M, None, False),
        ("slampp", 2, [M, LOC], M, None, True),  # the column derived from the text
        ("slampp", 14, [IN, M, NA], None, ev(first_track=M, end_of_data=NA), True),
        ("nochart", 1, [M], M, None, False),  # no expected column
    ],
)
def test_cell_matching_rule(name, row, observed, carried, evidence, ok):
    assert cell_matches(name, row, observed, carried, evidence) is ok


def flagged(event, entered=(), exited=(), **flags):
    return {**rec(event, entered, exited), "flags": flags}


def test_step_evidence_reads_the_trace():
    slam = chart("slam")
    core = ["Core", "MappingRegion", "Mapping", "RelocalizeRegion", "Relocalize"]
    steps = [{"label": "on", "frames": [0, 2]}, {"label": "stay", "frames": [3, 5]}]
    records = [
        flagged("start", ["Interruptible", "Init"]),
        flagged("measurement", ["Idle"], ["Init"], initialized=True),
        flagged("measurement", core, ["Idle"], able_to_track=True),
        flagged("measurement", able_to_track=True),
        flagged("measurement", able_to_track=True),
        flagged("measurement", ["Localized"], ["Mapping"], able_to_relocalize=True),
        flagged("measurement", able_to_track=True),
        flagged("interrupt", ["Final"], [*reversed(core), "Interruptible"]),
    ]
    evidence = step_evidence(slam, records, steps)
    assert evidence[0] == StepEvidence(first_track=CORE)
    assert evidence[1] == StepEvidence(first_track=None, end_of_data=F, relocalized=True)
    cells = step_cells(slam, records, steps)
    assert cells[1].names == [CORE, LOC, F]
    assert cell_matches("slam", 14, cells[1].names, cells[1].carried, evidence[1]) is False
    # a Localized reached by a loop closure of the session's own map is not the promise
    records[5] = flagged("measurement", ["Localized"], ["Mapping"], able_to_localize=True)
    assert step_evidence(slam, records, steps)[1].relocalized is False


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
