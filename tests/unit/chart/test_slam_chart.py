"""The default chart statecharts/slam.scxml, stepped with the fake components (dry runs).

Each test sets the flags the paper's components would report and checks the exact set of
active states, following section V of Colosi et al. 2019 and Table II.
"""

from __future__ import annotations

import pytest

from slamrt.chart import check_chart, default_bindings
from slamrt.engine.dryrun import check_expectations, dry_run
from slamrt.engine.script import load_script, script_from_steps
from tests.paths import PROJECT_ROOT

ROOT = PROJECT_ROOT
CHART = ROOT / "statecharts" / "slam.scxml"
SCRIPTS = ROOT / "tests" / "scripts"

IDLE = {"Interruptible", "Idle"}
INIT = {"Interruptible", "Init"}
MAPPING = {"Interruptible", "Core", "MappingRegion", "Mapping", "RelocalizeRegion", "Relocalize"}
LOCALIZED = (MAPPING - {"Mapping"}) | {"Localized"}
CORRUPTED = {"Interruptible", "CorruptedMap", "RepairCheck"}
FINAL = {"Final"}

# steps that bring the chart from power-on to Core/Mapping
TO_MAPPING = [{"flags": {"initialized": True}}, {"flags": {"able_to_track": True}}]


def run(steps):
    result = dry_run(CHART, script_from_steps(steps))
    return [set(s.active) for s in result.steps], result


def test_chart_checks_clean_against_the_standard_bindings():
    assert check_chart(CHART, bindings=default_bindings()) == []


def test_starts_in_init_and_stays_until_initialized():
    actives, result = run([{}, {}, {"flags": {"initialized": True}}])
    assert set(result.start.configuration) == INIT
    assert result.start.actions == ["map_store.load"]
    assert actives == [INIT, INIT, IDLE]


def test_idle_tries_the_tracker_on_each_measurement():
    actives, result = run([{"flags": {"initialized": True}}, {}])
    assert actives == [IDLE, IDLE]
    assert result.steps[1].records[0].actions == ["preprocessor.process", "tracker.track"]


def test_tracking_gives_core_with_mapping_and_relocalize():
    actives, result = run(TO_MAPPING)
    assert actives == [IDLE, MAPPING]
    record = result.steps[1].records[0]
    assert record.entered == ["Core", "MappingRegion", "Mapping", "RelocalizeRegion", "Relocalize"]
    assert record.actions[-7:] == [
        "tracker.track",
        "global_optimizer.check",
        "map_merger.merge",
        "map_store.checkpoint",
        "loop_detector.detect",
        "loop_validator.validate",
        "relocalizer.relocalize",
    ]


def test_tracking_lost_in_mapping_gives_idle_and_regained_gives_core():
    actives, _ = run(
        [*TO_MAPPING, {"flags": {"able_to_track": False}}, {}, {"flags": {"able_to_track": True}}]
    )
    assert actives[2:] == [IDLE, IDLE, MAPPING]


def test_tracking_lost_in_localized_gives_idle():
    actives, _ = run(
        [*TO_MAPPING, {"flags": {"able_to_localize": True}}, {"flags": {"able_to_track": False}}]
    )
    assert actives[2:] == [LOCALIZED, IDLE]


def test_valid_closure_pool_gives_localized_which_loads_the_map_and_optimizes():
    actives, result = run([*TO_MAPPING, {"flags": {"able_to_localize": True}}])
    assert actives[2] == LOCALIZED
    record = result.steps[2].records[0]
    assert record.exited == ["Mapping"] and record.entered == ["Localized"]
    assert record.actions[1:3] == ["tracker.load_local_map", "global_optimizer.optimize"]
    # Localized: track against the known map, no map merger (no new nodes)
    assert "map_merger.merge" not in record.actions[3:]


def test_leaving_the_known_area_gives_mapping_again():
    actives, _ = run(
        [*TO_MAPPING, {"flags": {"able_to_localize": True}}, {"flags": {"able_to_localize": False}}]
    )
    assert actives[2:] == [LOCALIZED, MAPPING]


def test_relocalization_in_the_other_region_gives_localized_without_leaving_core():
    actives, result = run([*TO_MAPPING, {"flags": {"able_to_relocalize": True}}])
    assert actives[2] == LOCALIZED
    record = result.steps[2].records[0]
    assert "Core" not in record.exited and "Relocalize" not in record.exited
    assert "loop_validator.validate" in record.actions[:2]  # merges relocalization closures


def test_inconsistent_map_gives_corrupted_map_and_runs_the_repair():
    actives, result = run([*TO_MAPPING, {"flags": {"consistent_map": False}}])
    assert actives[2] == CORRUPTED
    assert "map_repair.repair" in result.steps[2].records[0].actions


def test_repaired_map_gives_idle():
    actives, result = run(
        [
            *TO_MAPPING,
            {"flags": {"consistent_map": False, "able_to_track": False}},
            {"flags": {"repaired": True, "consistent_map": True}},
        ]
    )
    assert actives[2:] == [CORRUPTED, IDLE]
    assert "global_optimizer.optimize" in result.steps[3].records[0].actions


def test_failed_repair_stops_in_final():
    actives, result = run(
        [*TO_MAPPING, {"flags": {"consistent_map": False}}, {"flags": {"repaired": False}}]
    )
    assert actives[2:] == [CORRUPTED, FINAL]
    assert result.terminated
    assert result.steps[3].records[0].actions[-2:] == ["global_optimizer.refine", "map_store.save"]


def test_reset_goes_back_to_init_and_resets_components():
    actives, result = run([*TO_MAPPING, {"flags": {"initialized": False}, "events": ["reset"]}])
    assert actives[2] == INIT
    assert result.steps[2].records[0].actions[:4] == [
        "initializer.reset",
        "tracker.reset",
        "loop_validator.reset",
        "relocalizer.reset",
    ]


PATHS = {
    "Init": [],
    "Idle": [{"flags": {"initialized": True}}],
    "Mapping": TO_MAPPING,
    "Localized": [*TO_MAPPING, {"flags": {"able_to_localize": True}}],
    "CorruptedMap": [*TO_MAPPING, {"flags": {"consistent_map": False}}],
}


@pytest.mark.parametrize("state", sorted(PATHS))
def test_interrupt_from_every_state_gives_final_which_refines_and_saves(state):
    actives, result = run([*PATHS[state], {"events": ["interrupt"]}])
    before = actives[-2] if len(actives) > 1 else set(result.start.configuration)
    assert state in before
    assert actives[-1] == FINAL
    assert result.terminated
    assert result.steps[-1].records[0].actions == ["global_optimizer.refine", "map_store.save"]


def test_table2_last_column():
    script = load_script(SCRIPTS / "table2.yaml")
    result = dry_run(CHART, script)
    check_expectations(result, script)  # every step's expect holds
    assert len(result.steps) == 14
    # step 0 "Init, Idle": started in Init, the first measurement enters Idle
    assert set(result.start.configuration) == INIT
    assert result.steps[0].records[0].entered == ["Idle"]
    # step 8 "Idle, Core (M&R)": Idle is passed through within the step
    assert result.steps[8].records[0].entered[:2] == ["Idle", "Core"]
    assert result.final == frozenset(FINAL)


def test_table2_power_on_again():
    script = load_script(SCRIPTS / "table2_poweron.yaml")
    result = dry_run(CHART, script)
    check_expectations(result, script)
    # step 14 "Init, Core (M&R)": Init loads the atlas, then Idle and Core in one measurement
    assert "map_store.load" in result.start.actions
    assert result.steps[0].records[0].entered[:2] == ["Idle", "Core"]
    assert set(result.steps[1].active) == LOCALIZED
