"""The case-study harness on a shortened case study: every chart, shared data, JSON shape.

The shortened scenario keeps the story's frame (power on, a pause in room 1, power off, power on
in room 2), so that both sessions run and session 2 starts from the atlas session 1 saved when
the chart saved one. The full case study (Table II's 15 rows) is the slow test at the end.
"""

from __future__ import annotations

import json
from dataclasses import replace

import pytest

from slamrt.chart import load_chart
from slamrt.chart.loader import shipped_charts
from slamrt.experiments.case_study import markdown, run_case_study
from slamrt.experiments.kidnap import run_kidnap
from slamrt.experiments.table2 import CHARTS
from slamrt.sim.scenario import load_scenario
from tests.paths import PROJECT_ROOT


def short_case_study():
    sc = load_scenario("case_study")
    on, explore, off, again = sc.steps[0], sc.steps[1], sc.steps[13], sc.steps[14]
    steps = (
        replace(on, wait=1.0),
        replace(explore, path=(), wait=1.5),  # the robot turns nothing and stays: cheap
        off,
        replace(again, wait=1.0, path=()),
    )
    return replace(sc, steps=steps)


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("case-study")
    return run_case_study(out, scenario=short_case_study())


def test_every_chart_ran_on_the_same_data(study):
    doc = study.to_json()
    assert set(doc) >= {"steps", "charts"}
    assert doc["steps"] == [
        "User turns robot on",
        "Robot explores Room 1",
        "User turns robot off",
        "User turns robot on",
    ]
    assert list(doc["charts"]) == list(CHARTS)
    for name, info in doc["charts"].items():
        assert isinstance(info["topologically_correct"], bool), name
        assert len(info["cells"]) == len(doc["steps"]), name
        assert all(
            isinstance(c, list) and all(isinstance(s, str) for s in c) for c in info["cells"]
        )
        assert len(info["matches"]) == len(doc["steps"])
        assert len(info["sessions"]) == 2
    assert (study.output_dir / "data" / "session-0" / "scans.npy").is_file()
    assert not (study.output_dir / "slam" / "data").exists()  # one simulation for all charts
    json.dumps(doc)


def test_cells_are_the_atomic_states_of_each_chart_read_from_its_trace(study):
    doc = study.to_json()
    for name, info in doc["charts"].items():
        chart = load_chart(shipped_charts()[name])
        for cell in info["cells"]:
            assert cell, name
            for state in cell:
                assert state in chart.states and chart.states[state].is_atomic, (name, state)
        trace = study.output_dir / name / "session-0" / "trace.jsonl"
        first = json.loads(trace.read_text(encoding="utf-8").splitlines()[0])
        entered = [s for s in first["entered"] if chart.states[s].is_atomic]
        assert info["cells"][0][: len(entered)] == entered, name
        assert info["cells"][0][0] == "Init", name  # every chart starts in Init
    slam = doc["charts"]["slam"]
    assert "Final" in slam["cells"][2]  # power off: our chart's Final (refine, save)
    assert slam["sessions"][0]["saved_atlas"] and slam["sessions"][1]["loaded_atlas"]
    orb = doc["charts"]["orbslam2"]
    assert "Stopped" in orb["cells"][2] and orb["names"][2][-1] == "N/A"
    assert not orb["sessions"][0]["saved_atlas"] and not orb["sessions"][1]["loaded_atlas"]


def test_pictures_and_markdown(study):
    for name in CHARTS:
        assert (study.output_dir / f"{name}.png").stat().st_size > 1000
    text = markdown(study)
    assert text.count("\n|") >= 6 and "Our State Machine" in text and "(paper: " in text


@pytest.fixture(scope="module")
def full_study(tmp_path_factory):
    return run_case_study(tmp_path_factory.mktemp("full-case-study")).to_json()


@pytest.mark.slow
def test_full_case_study_table2(full_study):
    """The bar of today on the full case study (seed 0) under the strict rule. Measured: slam
    11/15 (docs/table2.md shows each difference with its trace: row 2, Mapping again 6 s
    before door B, on ground step 1 never came within 4.7 m of; rows 7 and 8, the repair takes
    one frame, so Idle and Core come in step 7 too; row 9, a loop closure of room 2's map on
    the way out gives Localized before the relocalization in room 1); at commit 1edc231,
    ORB-SLAM2 14, LDSO 15, ProSLAM 15, Cartographer 13, SRRG 12."""
    doc = full_study
    assert len(doc["steps"]) == 15
    for name, info in doc["charts"].items():
        print(name, info["matched"], info["topologically_correct"])
    slam = doc["charts"]["slam"]
    assert slam["matched"] >= 11 and slam["topologically_correct"]
    assert all(slam["matches"][i] for i in (0, 6, 12)), slam["names"]  # the relocalizations
    assert "Repairing" in {s for cell in slam["cells"][7:9] for s in cell}  # CorruptedMap
    assert slam["names"][9][-1] == "Localized"  # relocalized in room 1, the maps merged
    assert slam["evidence"][9]["relocalized"]
    for name in ("orbslam2", "ldso", "proslam", "cartographer", "srrg_mapper2d"):
        assert doc["charts"][name]["matched"] >= 12, (name, doc["charts"][name]["names"])
        assert doc["charts"][name]["expected_from"] == "paper"
    slampp = doc["charts"]["slampp"]
    assert slampp["expected_from"] == "text"
    assert all(slampp["matches"][i] for i in (0, 4, 5, 10, 11, 13, 14)), slampp["names"]


@pytest.mark.slow
def test_full_case_study_row_14_the_power_on_session_relocalizes(full_study):
    slam = full_study["charts"]["slam"]
    assert slam["matches"][14], (slam["names"][14], slam["evidence"][14])
    assert slam["evidence"][14]["relocalized"]


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason="issue 20's target is not met: slam matches 11 of 15 rows under the strict rule "
    "(rows 2, 7, 8, 9: docs/table2.md); strict, so that reaching 15/15 turns this into a "
    "failure that asks for the mark to go",
)
def test_full_case_study_slam_column_is_the_papers(full_study):
    slam = full_study["charts"]["slam"]
    assert slam["matched"] == 15, slam["names"]


@pytest.fixture(scope="module")
def kidnap_study(tmp_path_factory):
    folder = tmp_path_factory.mktemp("fig10")
    return folder, run_kidnap(folder).to_json()["charts"]


@pytest.mark.slow
def test_full_kidnap_fig10(kidnap_study):
    """Fig. 10: slam's map is topologically correct, the Cartographer-like chart's is not
    (measured: slam 1 map, 30 nodes; cartographer 46 of 46 nodes off, up to 28 m)."""
    folder, charts = kidnap_study
    assert charts["slam"]["topologically_correct"], charts["slam"]["reasons"]
    assert not charts["cartographer"]["topologically_correct"]
    assert (folder / "fig10.png").is_file()


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason="the paper's claim, not met since the relocalizer checks the half-turned placement: "
    "the SRRG-like chart (a new map when lost, merged back by the same relocalizer) now merges "
    "both kidnappings right on the built-in scenario (1 map, 48 nodes); it has no repair, so "
    "it fails only where a wrong merge happens (as on kidnap_aliased, tested below; "
    "docs/table2.md, Fig. 10)",
)
def test_full_kidnap_fig10_srrg_map_is_wrong(kidnap_study):
    _, charts = kidnap_study
    assert not charts["srrg_mapper2d"]["topologically_correct"]


@pytest.fixture(scope="module")
def aliased_kidnap(tmp_path_factory):
    folder = tmp_path_factory.mktemp("fig10-aliased")
    return run_kidnap(folder, scenario="kidnap_aliased").to_json()["charts"]


@pytest.mark.slow
def test_aliased_kidnap_only_the_chart_with_a_repair_undoes_the_merge(aliased_kidnap):
    """The stress test ``kidnap_aliased`` (E1 furnished as W1): after the second kidnapping
    the relocalizer merges E1 onto W1. slam.scxml is Localized there, sees the mismatch from
    the hallway (Corrupted Map), repairs and ends right; the SRRG-like chart makes the same
    merge and has no repair (measured: 48 of 48 nodes off, up to 14 m); the Cartographer-like
    chart never notices the kidnappings."""
    east = aliased_kidnap["slam"]["states"][5]  # "Robot explores the east wing"
    assert "Localized" in east and "Corrupted Map" in east, east
    assert east.index("Localized") < east.index("Corrupted Map")
    assert aliased_kidnap["slam"]["topologically_correct"], aliased_kidnap["slam"]["reasons"]
    assert "Relocalization" in aliased_kidnap["srrg_mapper2d"]["states"][5]
    assert not aliased_kidnap["srrg_mapper2d"]["topologically_correct"]
    assert not aliased_kidnap["cartographer"]["topologically_correct"]


@pytest.mark.slow
@pytest.mark.parametrize("seed", [2, 4])
def test_aliased_kidnap_variants_are_repaired_with_the_free_space_test(seed: int) -> None:
    """kidnap_aliased variants that end wrong without the walls-in-free-space test (on in the
    experiment config, off in docs/configs/experiments-without-free-space.toml): on 2 the
    robot left the relocalized ground (into E2) before the seen-through test had five frames
    (at most 39 map points seen through in a frame, 40 needed), and hallway closures that fit
    the wrong merge, 20 m off, confirmed it. On 4 the merge came in the hallway, so the
    query's own hallway local map held the end wall that gives it away: the test leaves the
    robot's own newest local maps out."""
    from slamrt.experiments.sweep import SweepTask, run_task

    result = run_task(SweepTask(load_scenario("kidnap_aliased"), seed, "slam", None, None))
    assert result["error"] is None
    assert result["correct"], result["reasons"]


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason="known limit without the walls-in-free-space test: on kidnap_aliased variants the "
    "robot leaves the wrongly relocalized ground before the seen-through test has five frames "
    "of evidence, and Mapping runs no sensor test",
)
def test_aliased_kidnap_variant_2_without_the_free_space_test() -> None:

    from slamrt.experiments.sweep import SweepTask, run_task

    name = "docs/configs/experiments-without-free-space.toml"
    config = PROJECT_ROOT / name
    task = SweepTask(load_scenario("kidnap_aliased"), 2, "slam", None, str(config))
    result = run_task(task)
    assert result["error"] is None
    assert result["correct"], result["reasons"]


@pytest.mark.slow
def test_case_study_variant_0_resumes_mapping_where_the_robot_is_after_the_early_repair() -> None:
    """With the walls-in-free-space test the aliased corridor merge of case study variant 0 is
    repaired 9 s earlier, at door C, so the map after the repair starts in the doorway; driving
    out of room 2 the robot is Localized on it, and leaving its known stretch of corridor two
    fits of the scan snapped 0.2 m back along the corridor while the tracker was right:
    mapping resumed 0.44 m off (83% of the points on walls, 90% needed). The fits that jump
    further than the tracker's drift allows are not used (``max_fit_move``)."""
    from slamrt.experiments.sweep import SweepTask, run_task

    result = run_task(SweepTask(load_scenario("case_study"), 0, "slam", None, None))
    assert result["error"] is None
    assert result["correct"], result["reasons"]


@pytest.mark.slow
@pytest.mark.parametrize("seed", [32, 48])
def test_queries_that_fit_two_maps_merge_into_the_right_one(seed: int) -> None:
    """Sweep variants of the case study where, driving back along the corridor by door B, the
    queries fitted both the old map (right) and the map the repair split off, by door C (the
    designed aliasing). Counted as independent evidence, the door-C pool was complete first
    and won (16.7 m off) while each earlier map had its own consensus; decided against the
    other map's set of the same queries, the map is right."""
    from slamrt.experiments.sweep import SweepTask, run_task

    result = run_task(SweepTask(load_scenario("case_study"), seed, "slam", None, None))
    assert result["error"] is None
    assert result["correct"], result["reasons"]
