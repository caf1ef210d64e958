"""The baseline charts of statecharts/baselines/ against their columns of the paper's Table II.

Each chart reconstructs one system's modal logic from section IV of Colosi et al. 2019 with
the components and flags of slam.scxml. Dry runs with the fake components, driven by the
scripts in tests/scripts/baselines/ (table2.yaml's flags, with the deviations listed in
FLAG_DEVIATIONS), must give the chart's Table II column at 13 or more of the 15 steps; the
rows where a chart differs are listed with their reasons in MISMATCHES, exactly, so that a
change in a chart or a script is noticed. SLAM++ / Fusion++ (``slampp``) has no Table II column
(the paper analysed it from the literature only); its expected column is ProSLAM's with
``Localized`` in the known places, the one difference section IV-A states (DERIVED).

Limitation: the fake components compute nothing and change no flag, so what a chart's own
actions would change in the flags (a relocalizer never called, a map never built while lost,
a reset that clears a flag) is not computed here: it is written into the scripts, each case
with its reason, and FLAG_DEVIATIONS pins them. The case-study experiment, with the real
components on the simulated flat, is what shows whether those flags arise.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from lxml import etree
from typer.testing import CliRunner

from slamrt.chart import check_chart, default_bindings, load_chart
from slamrt.chart.guards import flag_names
from slamrt.chart.model import Call
from slamrt.cli import app
from slamrt.engine.dryrun import check_expectations, dry_run
from slamrt.engine.script import load_script, script_from_steps
from tests.paths import PROJECT_ROOT

ROOT = PROJECT_ROOT
BASELINES = ROOT / "statecharts" / "baselines"
SCRIPTS = ROOT / "tests" / "scripts"
CHARTS = ["orbslam2", "ldso", "proslam", "cartographer", "srrg_mapper2d", "slampp"]

IN, M, R, F, NA, LOC = "Init", "Mapping", "Relocalization", "Final", "N/A", "Localized"
# Table II, steps 0-14, one column per system (the paper's order of rows).
TABLE2 = {
    "orbslam2": [IN, M, M, M, R, R, R, R, R, M, R, R, R, NA, IN],
    "ldso": [IN, M, M, M, NA, NA, NA, NA, NA, NA, NA, NA, NA, NA, IN],
    "proslam": [IN, M, M, M, R, M, M, M, M, M, R, M, M, NA, IN],
    "cartographer": [IN, M, M, M, NA, M, M, M, M, M, NA, M, M, F, IN],
    "srrg_mapper2d": [IN, M, M, M, R, R, R, M, M, M, R, M, M, NA, IN],
}
# Not in Table II: SLAM++ / Fusion++ "results in a behavior similar to ProSLAM" and, "while it
# moves in a known location, the system localizes itself" (section IV-A): ProSLAM's column with
# Localized where the robot is in known places (2 the known room, 6 the aliased corridor, 9
# room 1 again, 12 room 2 again).
DERIVED = {"slampp": [IN, M, LOC, M, R, M, LOC, M, M, LOC, R, M, LOC, NA, IN]}
EXPECTED = {**TABLE2, **DERIVED}

# Where a chart's dry run differs from its Table II column: step -> (ours, why).
MISMATCHES = {
    "orbslam2": {},
    "ldso": {},
    "proslam": {},
    "cartographer": {
        4: (
            M,
            "Table II's N/A: no state for a tracking failure; it is not a stop (Mapping "
            "again at 5 with no recovery): the chart never notices and keeps mapping",
        ),
        10: (M, "as at 4: the kidnapping is not noticed, the scans of room 3 go into the map"),
    },
    "slampp": {},
    "srrg_mapper2d": {
        6: (
            M,
            "the relocalizer, given the map of the lost interval as slam.scxml's is, is "
            "fooled by the aliasing at 6; Table II has SRRG back in Mapping at 7",
        ),
        11: (
            R,
            "room 3 is mapped inside Relocalization, in a new map; Mapping only once the "
            "relocalizer joins it to room 2 at 12",
        ),
    },
}

# Where a chart's script sets other flags than tests/scripts/table2.yaml at a step, because
# the chart's own actions change what its components would report: (step, flag) -> value
# (None: table2.yaml sets it, the chart's script does not).
FLAG_DEVIATIONS = {
    "orbslam2": {
        (6, "able_to_relocalize"): None,  # one scan of the aliased corridor: no consensus
        (9, "able_to_relocalize"): True,  # a scan of room 1, which is in the map
        (10, "able_to_relocalize"): False,  # relocalizer.reset on entering Relocalization
        (12, "able_to_relocalize"): None,  # room 2 was dropped while lost: not in the map
    },
    "ldso": {},
    "proslam": {},
    "cartographer": {},
    "srrg_mapper2d": {},
    "slampp": {},
}

# The interrupt at power-off (step 13): the final state, and whether it saves the map.
STOP = {
    "orbslam2": "Stopped",
    "ldso": "Stopped",
    "proslam": "Stopped",
    "cartographer": "Final",
    "srrg_mapper2d": "Stopped",
    "slampp": "Stopped",
}

runner = CliRunner()


def chart_path(name: str) -> Path:
    return BASELINES / f"{name}.scxml"


def label(active: frozenset[str]) -> str:
    """A configuration as Table II writes it: the Table II state, or N/A once stopped."""
    if active == {"Final"}:
        return F
    for state in (IN, R, LOC, M):
        if state in active:
            return state
    return NA  # a final state other than Final: the run has stopped


def column(name: str) -> list[str]:
    """The chart's Table II column from its dry run (steps 0-13) and the power-on run (14)."""
    path = chart_path(name)
    run = dry_run(path, load_script(SCRIPTS / "baselines" / f"{name}.yaml"))
    again = dry_run(path, load_script(SCRIPTS / "baselines" / "poweron.yaml"))
    return [label(s.active) for s in (*run.steps, *again.steps)]


def script_flags(path: Path) -> list[dict[str, bool]]:
    return [step.flags for step in load_script(path).steps]


@pytest.mark.parametrize("name", CHARTS)
def test_chart_checks_clean_against_the_standard_bindings(name):
    assert check_chart(chart_path(name), bindings=default_bindings()) == []


def test_validate_command_passes_every_baseline_without_warnings():
    paths = [str(chart_path(n)) for n in CHARTS]
    result = runner.invoke(app, ["validate", *paths])
    assert result.exit_code == 0, result.output
    assert result.output.count("valid (0 errors, 0 warnings)") == len(CHARTS)


@pytest.mark.parametrize("name", CHARTS)
def test_uses_only_the_operations_and_flags_of_slam_chart(name):
    default = load_chart(ROOT / "statecharts" / "slam.scxml", bindings=default_bindings())
    chart = load_chart(chart_path(name), bindings=default_bindings())

    def ops(c):
        return {a.op for a in c.actions() if isinstance(a, Call)}

    def flags(c):
        return {f.name for t in c.transitions if t.guard for f in flag_names(t.guard)}

    assert ops(chart) <= ops(default)
    assert flags(chart) <= flags(default)


@pytest.mark.parametrize("name", CHARTS)
def test_every_transition_is_commented(name):
    """Each transition is preceded by the comment giving its sentence of the paper (or why)."""
    tree = etree.parse(str(chart_path(name)))
    bare = [
        t.sourceline
        for t in tree.iter("{http://www.w3.org/2005/07/scxml}transition")
        if not isinstance(t.getprevious(), etree._Comment)
    ]
    assert bare == []


@pytest.mark.parametrize("name", CHARTS)
def test_table2_state_names(name):
    chart = load_chart(chart_path(name), bindings=default_bindings())
    assert {"Init", "Mapping"} <= set(chart.states)
    assert ("Relocalization" in chart.states) == (R in EXPECTED[name])
    assert ("Localized" in chart.states) == (LOC in EXPECTED[name])
    assert STOP[name] in chart.states and chart.states[STOP[name]].kind == "final"


@pytest.mark.parametrize("name", CHARTS)
def test_scripts_expectations_hold(name):
    for script_name in (f"{name}.yaml", "poweron.yaml"):
        script = load_script(SCRIPTS / "baselines" / script_name)
        check_expectations(dry_run(chart_path(name), script), script)


@pytest.mark.parametrize("name", CHARTS)
def test_fast_path_changes_nothing(name):
    script = load_script(SCRIPTS / "baselines" / f"{name}.yaml")
    runs = [dry_run(chart_path(name), script, fast_path=fast) for fast in (True, False)]

    def seen(run):
        return [(s.active, [(r.entered, r.actions) for r in s.records]) for s in run.steps]

    assert seen(runs[0]) == seen(runs[1])


@pytest.mark.parametrize("name", CHARTS)
def test_table2_column(name):
    ours = column(name)
    paper = EXPECTED[name]
    assert len(ours) == len(paper) == 15
    mismatches = {step: ours[step] for step in range(15) if ours[step] != paper[step]}
    assert mismatches == {step: state for step, (state, _) in MISMATCHES[name].items()}
    assert 15 - len(mismatches) >= 13


@pytest.mark.parametrize("name", CHARTS)
def test_flags_are_table2s_but_for_the_listed_deviations(name):
    common = script_flags(SCRIPTS / "table2.yaml")
    ours = script_flags(SCRIPTS / "baselines" / f"{name}.yaml")
    assert len(ours) == len(common) == 14
    deviations = {}
    for step, (mine, theirs) in enumerate(zip(ours, common, strict=True)):
        for flag in set(mine) | set(theirs):
            if mine.get(flag) != theirs.get(flag):
                deviations[(step, flag)] = mine.get(flag)
    assert deviations == FLAG_DEVIATIONS[name]
    # step 14: the power-on run starts as step 0 did
    assert script_flags(SCRIPTS / "baselines" / "poweron.yaml") == [common[0]]


@pytest.mark.parametrize("name", CHARTS)
def test_power_off_saves_only_where_table2_says_final(name):
    steps = yaml.safe_load((SCRIPTS / "baselines" / f"{name}.yaml").read_text())[:4]
    for step in steps:
        step.pop("expect")
    result = dry_run(chart_path(name), script_from_steps([*steps, {"events": ["interrupt"]}]))
    assert result.terminated and result.final == {STOP[name]}
    actions = result.steps[-1].records[0].actions
    if STOP[name] == "Final":
        assert actions == ["global_optimizer.refine", "map_store.save"]
    else:
        assert actions == []


@pytest.mark.parametrize("name", CHARTS)
def test_interrupt_in_init_stops_too(name):
    result = dry_run(chart_path(name), script_from_steps([{"events": ["interrupt"]}]))
    assert result.terminated and result.final == {STOP[name]}


def actions_of(name, steps):
    result = dry_run(chart_path(name), script_from_steps(steps))
    return [set(s.active) for s in result.steps], [s.records[0].actions for s in result.steps]


TO_MAPPING = [{"flags": {"initialized": True}}, {"flags": {"able_to_track": True}}]


def test_orbslam2_drops_what_it_sees_while_relocalizing():
    actives, actions = actions_of(
        "orbslam2", [*TO_MAPPING, {"flags": {"able_to_track": False}}, {}]
    )
    assert actives[2:] == [{"Running", "Relocalization"}] * 2
    assert actions[3] == ["preprocessor.process", "relocalizer.relocalize"]


def test_orbslam2_relocalized_reenters_the_old_map():
    actives, actions = actions_of(
        "orbslam2",
        # the tracker is not called while lost: the script says it would track again (the
        # fake components change no flag; with able_to_track still false the dry run would
        # bounce between the two states, where the real relocalizer.reset clears the flag)
        [
            *TO_MAPPING,
            {"flags": {"able_to_track": False}},
            {"flags": {"able_to_relocalize": True, "able_to_track": True}},
        ],
    )
    assert actives[3] == {"Running", "Mapping", "Tracking"}
    assert actions[3][1:3] == ["tracker.load_local_map", "tracker.track"]
    assert "map_merger.new_map" not in actions[3]


def test_loop_closure_optimizes_once_per_valid_pool():
    actives, actions = actions_of(
        "cartographer", [*TO_MAPPING, {"flags": {"able_to_localize": True}}, {}]
    )
    assert actives[2:] == [{"Running", "Mapping", "LoopClosed"}] * 2
    assert [a.count("global_optimizer.optimize") for a in actions[2:]] == [1, 0]


def test_proslam_starts_a_disconnected_map_when_tracking_returns():
    actives, actions = actions_of(
        "proslam",
        [*TO_MAPPING, {"flags": {"able_to_track": False}}, {"flags": {"able_to_track": True}}],
    )
    assert actives[2] == {"Running", "Relocalization"}
    assert actives[3] == {"Running", "Mapping", "Tracking"}
    assert "map_merger.new_map" in actions[3]


def test_srrg_maps_into_a_new_map_while_relocalizing():
    _, actions = actions_of("srrg_mapper2d", [*TO_MAPPING, {"flags": {"able_to_track": False}}])
    assert actions[2][1:] == [
        "tracker.reset",
        "map_merger.new_map",
        "relocalizer.reset",
        "tracker.track",
        "map_merger.merge",
        "relocalizer.relocalize",
    ]


def test_laser_charts_need_no_initializer():
    for name in ("cartographer", "srrg_mapper2d"):
        chart = load_chart(chart_path(name), bindings=default_bindings())
        assert not any(a.op.startswith("initializer.") for a in chart.actions())
        actives, _ = actions_of(name, [{"flags": {"able_to_track": True}}])
        assert actives[0] == {"Running", "Mapping", "Tracking"}


def test_slampp_is_proslam_but_localized_in_known_places():
    """SLAM++ / Fusion++ differ from ProSLAM only where the robot is in a known location."""
    ours, proslam = column("slampp"), column("proslam")
    assert [i for i in range(15) if ours[i] != proslam[i]] == [2, 6, 9, 12]
    assert all(ours[i] == LOC for i in (2, 6, 9, 12))


def test_slampp_localized_adds_nothing_to_the_map():
    actives, actions = actions_of(
        "slampp", [*TO_MAPPING, {"flags": {"able_to_localize": True}}, {}]
    )
    assert actives[2:] == [{"Running", "Localized"}] * 2
    assert actions[2][1:3] == ["tracker.load_local_map", "global_optimizer.optimize"]
    assert "map_merger.merge" not in actions[3] and "tracker.track" in actions[3]


def test_slampp_lost_then_a_new_map_then_relocalized_into_the_old_one():
    actives, actions = actions_of(
        "slampp",
        [
            *TO_MAPPING,
            {"flags": {"able_to_track": False}},
            {"flags": {"able_to_track": True}},
            {"flags": {"able_to_relocalize": True}},
        ],
    )
    assert actives[2] == {"Running", "Relocalization"}
    assert "map_merger.merge" not in actions[2]  # nothing tracked to map while lost
    assert actives[3] == {"Running", "Mapping"}
    # a new map, and the relocalizer afresh: a held relocalization belongs to the old map
    assert actions[3][1:3] == ["map_merger.new_map", "relocalizer.reset"]
    assert actives[4] == {"Running", "Localized"}
    # the relocalization closures go into the validator's pool, then into the graph
    assert actions[4][1:4] == [
        "loop_validator.validate",
        "tracker.load_local_map",
        "global_optimizer.optimize",
    ]
