"""The paper's Table II as data, the Table II name of a chart state, and when a cell matches.

``TABLE2`` is the expected result of the case study (Colosi et al. 2019, Table II), copied
from the paper: one column per system, rows 0 to 14. ``paper_name`` maps a chart's state id
to the name Table II uses, and ``cell_matches`` decides whether what a chart did during a step
(read from its trace) is what the paper's cell says.

The matching rule (docs/results.md points to it):

* A step's *observed cell* is the list of Table II names of the states the chart was in during
  the step, in order, consecutive repeats collapsed, starting with the state it was in when the
  step began.
* It matches the paper's cell when it equals it after two boundary allowances: a leading state
  carried over from the previous step (the step's event has not been noticed yet when the step
  begins) is dropped, and a trailing state that is the first state of the next row's paper cell
  (the next step's behaviour began a few frames early) is dropped. In the last row (power-on,
  the story ends while the run goes on), the paper's cell must be the beginning of the observed
  one.
* For ``slam.scxml``, the paper writes ``Mapping`` (rows 1 and 3) for what our chart does in
  ``Core`` with no unmerged map to relocalize against: ``Mapping`` and ``Relocalize`` are always
  active together, so ``Mapping`` in that column is read as ``Core (M&R)``. Row 14's cell
  ("Init, Core(M&R)") is also accepted as the paper's text tells it (``TEXT_CELLS``).

Every other difference is a mismatch.
"""

from __future__ import annotations

from collections.abc import Sequence

from slamrt.chart.model import Chart

STEPS = (
    "User turns robot on",
    "Robot explores Room 1",
    "Robot drives to corridor",
    "Robot explores corridor",
    "Robot enters dark area",
    "Robot exits dark area",
    "Robot keeps on moving",
    "Robot enters Room 2",
    "Robot explores Room 2",
    "Robot reenters Room 1",
    "User kidnaps robot to Room 3",
    "Robot explores Room 3",
    "Robot re-enters Room 2",
    "User turns robot off",
    "User turns robot on",
)

IN, M, R, F, NA = "Init", "Mapping", "Relocalization", "Final", "N/A"
IDLE, CORE, LOC, CORR = "Idle", "Core (M&R)", "Localized", "Corrupted Map"

# Table II of the paper, column by column (each cell: the states in the order written).
TABLE2: dict[str, tuple[tuple[str, ...], ...]] = {
    "orbslam2": tuple((s,) for s in (IN, M, M, M, R, R, R, R, R, M, R, R, R, NA, IN)),
    "ldso": tuple((s,) for s in (IN, M, M, M, NA, NA, NA, NA, NA, NA, NA, NA, NA, NA, IN)),
    "proslam": tuple((s,) for s in (IN, M, M, M, R, M, M, M, M, M, R, M, M, NA, IN)),
    "cartographer": tuple((s,) for s in (IN, M, M, M, NA, M, M, M, M, M, NA, M, M, F, IN)),
    "srrg_mapper2d": tuple((s,) for s in (IN, M, M, M, R, R, R, M, M, M, R, M, M, NA, IN)),
    "slam": (
        (IN, IDLE),
        (M,),
        (LOC,),
        (M,),
        (IDLE,),
        (CORE,),
        (LOC,),
        (CORR,),
        (IDLE, CORE),
        (LOC,),
        (IDLE,),
        (CORE,),
        (LOC,),
        (F,),
        (IN, CORE),  # "Init, Core(M&R)"
    ),
}

# Cells the paper's text states more fully than the table; accepted as well as TABLE2's.
TEXT_CELLS: dict[tuple[str, int], tuple[str, ...]] = {
    # "after initialization and map loading in the Init state, the state machine will
    # transition to the Idle and then the Core (M&R) state, in which it will successfully
    # relocalize based on the actual sensor readings."
    ("slam", 14): (IN, IDLE, CORE),
}

CHARTS = ("slam", "orbslam2", "ldso", "proslam", "cartographer", "srrg_mapper2d")
HEADINGS = {
    "slam": "Our State Machine",
    "orbslam2": "ORB-SLAM2",
    "ldso": "LDSO",
    "proslam": "ProSLAM",
    "cartographer": "Cartographer",
    "srrg_mapper2d": "SRRG Mapper 2D",
}

# State ids (or ids of an ancestor) -> Table II name; None: shown through another state.
_NAMES: dict[str, str | None] = {
    "Init": IN,
    "Idle": IDLE,
    "Localized": LOC,
    "CorruptedMap": CORR,
    "Relocalization": R,
    "Relocalize": None,  # the second region of Core: "Core (M&R)" comes from Mapping
    "Final": F,
}


def paper_name(chart: Chart, state_id: str) -> str | None:
    """The Table II name of an atomic state of ``chart`` (None: not shown on its own).

    ``Mapping`` is ``Core (M&R)`` in a chart where it runs beside a ``Relocalize`` region, else
    ``Mapping`` (sub-states such as ``Tracking`` take their ancestor's name); a final state
    other than ``Final`` (``Stopped``) is ``N/A``; an unknown state keeps its id.
    """
    states = chart.states
    node = states.get(state_id)
    if node is not None and node.kind == "final" and state_id != "Final":
        return NA
    current: str | None = state_id
    while current is not None:
        if current in _NAMES:
            return _NAMES[current]
        if current == "Mapping":
            return CORE if "Relocalize" in states and "Core" in states else M
        current = states[current].parent if current in states else None
    return state_id


def normalize(name: str) -> str:
    """``Core(M&R)`` and ``Core (M&R)`` are the same name."""
    return CORE if name.replace(" ", "") == CORE.replace(" ", "") else name


def expected_cells(chart: str, row: int) -> list[tuple[str, ...]]:
    """The accepted cells of ``chart`` at ``row``: Table II's, then the text's if any."""
    cells = [TABLE2[chart][row]]
    if (chart, row) in TEXT_CELLS:
        cells.append(TEXT_CELLS[(chart, row)])
    out = []
    for cell in cells:
        names = tuple(normalize(n) for n in cell)
        if chart == "slam":
            names = tuple(CORE if n == M else n for n in names)
        out.append(names)
    return out


def cell_matches(chart: str, row: int, observed: Sequence[str], carried: str | None) -> bool:
    """Whether the ``observed`` cell of ``chart`` at ``row`` is what the paper says.

    Args:
        chart: a column of TABLE2.
        row: 0 to 14.
        observed: Table II names in order (see the module docstring), consecutive repeats
            collapsed, starting with the state held when the step began.
        carried: the state held at the end of the previous step of the same run (None at the
            start of a session).
    """
    last = row == len(STEPS) - 1
    following = None if last else expected_cells(chart, row + 1)[0][0]
    for expected in expected_cells(chart, row):
        obs = [normalize(n) for n in observed]
        if len(obs) > 1 and carried is not None and obs[0] == carried and carried != expected[0]:
            obs = obs[1:]
        if last:
            if tuple(obs[: len(expected)]) == expected:
                return True
            continue
        if len(obs) > len(expected) and obs[-1] == following and obs[-1] != expected[-1]:
            obs = obs[:-1]
        if tuple(obs) == expected:
            return True
    return False
