"""The paper's Table II as data, the Table II name of a chart state, and when a cell matches.

``TABLE2`` is the expected result of the case study (Colosi et al. 2019, Table II), copied
from the paper: one column per system, rows 0 to 14. ``DERIVED`` holds the column of a system
the paper describes but leaves out of the table (SLAM++ / Fusion++), derived from its text.
``paper_name`` maps a chart's state id to the name Table II uses, and ``cell_matches`` decides
whether what a chart did during a step (read from its trace) is what the paper's cell says.

The matching rule (docs/table2.md shows every difference of the slam column with its trace):

* A step's *observed cell* is the list of Table II names of the states the chart was in during
  the step, in order, consecutive repeats collapsed, starting with the state it was in when the
  step began (``carried``).
* It matches when it equals the paper's cell. There is no prefix or suffix matching; the only
  allowances are these, each checked on the trace (``StepEvidence``), not on the names:

  - *carried in*: the state the chart was in when the step began (the configuration at the
    step's first record) is dropped from the front, unless the paper's cell begins with it: a
    cell names what the step's event leads to;
  - *power-on* (rows 0 and 14, the baselines; row 0 of every chart): the paper's cell names
    the state turning the robot on leads to, and Table II puts the start of mapping in row 1.
    A trailing state after it is dropped when it was entered on the first record of the step
    whose tracker reported ``able_to_track`` (the chart left Init/Idle because the tracker
    tracked the standing robot, nothing else);
  - *end of data* (row 14): a trailing ``Final`` / ``N/A`` is dropped when it was entered by
    the ``interrupt`` that closes the session's trace (the scenario's end, not a state of the
    story);
  - ``slam`` row 14 is the paper's text, not its cell ("after initialization and map loading
    in the Init state, the state machine will transition to the Idle and then the Core (M&R)
    state, in which it will successfully relocalize based on the actual sensor readings"):
    ``Init, Idle, Core (M&R), Localized``, with ``Localized`` entered on a record whose
    relocalizer reported ``able_to_relocalize`` (a relocalization in the loaded map, not a
    loop closure of the new session's own map).

* For ``slam.scxml``, the paper writes ``Mapping`` (rows 1 and 3) for what our chart does in
  ``Core`` with no unmerged map to relocalize against: ``Mapping`` and ``Relocalize`` are always
  active together, so ``Mapping`` in that column is read as ``Core (M&R)``.

Every other difference is a mismatch.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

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

# Not in Table II: SLAM++ / Fusion++ (section IV-A, from the literature) "results in a behavior
# similar to ProSLAM", and "while it moves in a known location, the system localizes itself":
# ProSLAM's column with Localized where the story has the robot in known places (2 the known
# room, 6 the aliased corridor, 9 room 1 again, 12 room 2 again).
DERIVED: dict[str, tuple[tuple[str, ...], ...]] = {
    "slampp": tuple((s,) for s in (IN, M, LOC, M, R, M, LOC, M, M, LOC, R, M, LOC, NA, IN)),
}

# Row 14 of the slam column as the paper's text tells it (see the module docstring).
POWER_ON_TEXT: tuple[str, ...] = (IN, IDLE, CORE, LOC)

CHARTS = ("slam", "orbslam2", "ldso", "proslam", "cartographer", "srrg_mapper2d", "slampp")
HEADINGS = {
    "slam": "Our State Machine",
    "orbslam2": "ORB-SLAM2",
    "ldso": "LDSO",
    "proslam": "ProSLAM",
    "cartographer": "Cartographer",
    "srrg_mapper2d": "SRRG Mapper 2D",
    "slampp": "SLAM++ / Fusion++ (not in Table II)",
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


@dataclass(frozen=True)
class StepEvidence:
    """What a step's trace records show, for the rule's allowances (module docstring).

    Attributes:
        first_track: the Table II name entered on the first record of the step whose flags
            have ``able_to_track`` (None: nothing entered there, or no such record).
        end_of_data: the Table II name entered by the ``interrupt`` record that closes the
            session's trace, when that record is in the step.
        relocalized: ``Localized`` was entered during the step on a record whose flags have
            ``able_to_relocalize``.
    """

    first_track: str | None = None
    end_of_data: str | None = None
    relocalized: bool = False


def expected_cell(chart: str, row: int) -> tuple[str, ...] | None:
    """The cell ``chart`` should show at ``row`` (Table II's, else DERIVED's; None: none)."""
    column = TABLE2.get(chart, DERIVED.get(chart))
    if column is None or not 0 <= row < len(column):
        return None
    names = tuple(normalize(n) for n in column[row])
    if chart == "slam":
        names = tuple(CORE if n == M else n for n in names)
    return names


def cell_matches(
    chart: str,
    row: int,
    observed: Sequence[str],
    carried: str | None,
    evidence: StepEvidence | None = None,
) -> bool:
    """Whether the ``observed`` cell of ``chart`` at ``row`` is what the paper says.

    Args:
        chart: a column of TABLE2 or DERIVED.
        row: 0 to 14.
        observed: Table II names in order (see the module docstring), consecutive repeats
            collapsed, starting with the state held when the step began.
        carried: the state held at the end of the previous step of the same run (None at the
            start of a session).
        evidence: what the step's trace records show (None: nothing, so no allowance but the
            carried-in state applies).
    """
    expected = expected_cell(chart, row)
    if expected is None:
        return False
    ev = evidence if evidence is not None else StepEvidence()
    obs = [normalize(n) for n in observed]
    last = row == len(STEPS) - 1
    if len(obs) > 1 and carried is not None and obs[0] == carried != expected[0]:
        obs = obs[1:]
    if last and len(obs) > 1 and obs[-1] not in expected and obs[-1] == ev.end_of_data:
        obs = obs[:-1]
    if chart == "slam" and last:
        return tuple(obs) == POWER_ON_TEXT and ev.relocalized
    power_on = row == 0 or last
    if power_on and len(obs) == len(expected) + 1 and obs[-1] == ev.first_track:
        obs = obs[:-1]
    return tuple(obs) == expected
