"""The localization-only chart statecharts/localization.scxml, stepped with the fake components.

Each test sets the flags the components would report and checks the active states and the
operations called: Init, Idle, Relocalize, Localized; lost goes back through Idle to Relocalize;
nothing that changes the atlas runs outside Relocalize, and nothing is saved.
"""

from __future__ import annotations

from slamrt.chart import check_chart, default_bindings, load_chart
from slamrt.chart.loader import resolve_chart, shipped_charts
from slamrt.engine.dryrun import dry_run
from slamrt.engine.script import script_from_steps
from tests.paths import PROJECT_ROOT

CHART = PROJECT_ROOT / "statecharts" / "localization.scxml"

INIT = {"Interruptible", "Init"}
IDLE = {"Interruptible", "Idle"}
RELOCALIZE = {"Interruptible", "Relocalize"}
LOCALIZED = {"Interruptible", "Localized"}

#: The operations that change an atlas (mapping, loop closing, optimization, saving); only the
#: map merger's run in Relocalize (the relocalizer's query map, dropped again).
MUTATING = ("map_merger.", "global_optimizer.", "map_repair.", "map_store.checkpoint")

#: power-on, tracking, relocalized (the map store reports able_to_localize on that step).
TO_LOCALIZED = [
    {"flags": {"initialized": True}},
    {"flags": {"able_to_track": True}},
    {"flags": {"able_to_relocalize": True, "able_to_localize": True}},
]


def run(steps):
    result = dry_run(CHART, script_from_steps(steps))
    return [set(s.active) for s in result.steps], result


def actions(result) -> list[tuple[frozenset[str], str]]:
    """Every operation of the run with the states active after its step."""
    return [(s.active, a) for s in result.steps for r in s.records for a in r.actions]


def test_shipped_under_its_name_and_checks_clean() -> None:
    assert resolve_chart("localization") == shipped_charts()["localization"]
    assert resolve_chart("localization").samefile(CHART)
    assert check_chart(CHART, bindings=default_bindings()) == []
    chart = load_chart(CHART, bindings=default_bindings())
    assert {"Init", "Idle", "Relocalize", "Localized", "Final"} <= set(chart.states)


def test_init_loads_the_atlas_read_only_and_waits_for_initialized() -> None:
    actives, result = run([{}, {"flags": {"initialized": True}}])
    assert set(result.start.configuration) == INIT
    assert result.start.actions == ["map_store.load_read_only"]
    assert actives == [INIT, IDLE]


def test_power_on_relocalize_localized_lost_and_relocalize_again() -> None:
    actives, result = run(
        [
            *TO_LOCALIZED,
            {},  # a frame on the known map
            {"flags": {"able_to_track": False}},  # lost: tracking failed
            {"flags": {"able_to_track": True, "able_to_relocalize": False}},
            {"flags": {"able_to_relocalize": True}},
            # lost: the scan left the known map (tracking still works: Idle's reset of the
            # relocalizer clears its flag, and Relocalize starts again within the step)
            {"flags": {"able_to_localize": False, "able_to_relocalize": False}},
        ]
    )
    assert actives == [
        IDLE,
        RELOCALIZE,
        LOCALIZED,
        LOCALIZED,
        IDLE,
        RELOCALIZE,
        LOCALIZED,
        RELOCALIZE,
    ]
    assert result.steps[-1].records[-1].entered == ["Idle", "Relocalize"]
    entering = result.steps[2].records[-1].actions
    # the map store takes the relocalizer's pool and hands the tracker the known map (the
    # script's flags are set before the step's measurement: the transition is taken first)
    at = entering.index("map_store.localize")
    assert entering[at : at + 2] == ["map_store.localize", "tracker.load_local_map"]
    assert result.steps[3].records[-1].actions[-2:] == ["tracker.track", "map_store.follow"]
    # entering Idle drops what the session built beside the known map
    lost = result.steps[4].records[-1].actions
    at = lost.index("tracker.reset")
    assert lost[at : at + 3] == ["tracker.reset", "relocalizer.reset", "map_store.release"]


def test_relocalize_runs_the_relocalizer_on_the_sessions_scans() -> None:
    actives, result = run([*TO_LOCALIZED[:2], {}])
    assert actives[-1] == RELOCALIZE
    assert result.steps[2].records[-1].actions[-3:] == [
        "tracker.track",
        "map_merger.merge",
        "relocalizer.relocalize",
    ]
    # tracking lost while relocalizing: back to Idle
    actives, _ = run([*TO_LOCALIZED[:2], {"flags": {"able_to_track": False}}])
    assert actives[-1] == IDLE


def test_nothing_changes_the_atlas_outside_relocalize_and_nothing_is_saved() -> None:
    steps = [*TO_LOCALIZED, {}, {}, {"flags": {"able_to_track": False}}, {}]
    steps.append({"events": ["interrupt"]})
    _, result = run(steps)
    assert result.terminated
    for active, action in actions(result):
        if action.startswith(MUTATING):
            assert "Relocalize" in active or action == "map_merger.new_map", (action, active)
    called = {a for _, a in actions(result)}
    assert not any(a.startswith(("global_optimizer.", "map_repair.", "loop_")) for a in called)
    assert "map_store.checkpoint" not in called and "map_store.load" not in called
    assert result.steps[-1].records[-1].actions == ["map_store.save"]  # a no-op after read-only
