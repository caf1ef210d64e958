"""Relocalization on the real Intel log: a kidnapping merged back, and the time it costs.

The kidnapped log is written here (``reloc_helpers.kidnapped_log``): 60 scans removed and no
odometry motion across the gap. The run uses the real tracker, merger, validator, optimizer and
the ``global2d`` relocalizer, without a loop detector, so that every merge is the
relocalizer's. Ground truth (the relations file) is read by the evaluation only.
"""

from __future__ import annotations

import json

import pytest
from test_reloc_helpers import config_text, entered_sequence, kidnapped_log

from slamrt.eval.relations import INTEL_TIME_OFFSET, score_relations
from slamrt.io.relations import read_relations
from slamrt.io.trajectory import read_tum
from slamrt.pipeline import run


def _relations_error(out, relations) -> float:
    estimate = read_tum(out / "trajectory.tum")
    return score_relations(estimate, relations, time_offset=INTEL_TIME_OFFSET).trans_mean


@pytest.fixture(scope="module")
def intel(shared_data, tmp_path_factory):
    log = shared_data / "intel" / "intel-corrected.log.gz"
    relations = shared_data / "intel" / "intel.relations"
    if not log.is_file() or not relations.is_file():
        pytest.skip(f"{log} or {relations} not found")
    folder = tmp_path_factory.mktemp("reloc-intel")
    (folder / "reloc.toml").write_text(config_text("global2d"))
    (folder / "mapping.toml").write_text(config_text("fake"))
    run(log, output_dir=folder / "uncut", config=folder / "reloc.toml", plot=False)
    cut = kidnapped_log(log, folder / "kidnapped.log", 300, 360)
    run(cut, output_dir=folder / "kidnapped", config=folder / "reloc.toml", plot=False)
    run(cut, output_dir=folder / "mapping", config=folder / "mapping.toml", plot=False)
    return folder, log, read_relations(relations)


def test_kidnapping_gives_a_new_map_that_relocalizes_and_merges(intel) -> None:
    folder, log, relations = intel
    out = folder / "kidnapped"
    entered = entered_sequence(out / "trace.jsonl")
    idle = [s for s, states in entered if "Idle" in states and s > 1]
    assert idle, "the kidnapping was not noticed"
    core = [s for s, states in entered if "Core" in states and s > idle[0]]
    assert core and {"Mapping", "Relocalize"} <= set(dict(entered)[core[0]])
    localized = [s for s, states in entered if "Localized" in states and s > core[0]]
    assert localized, "no relocalization after the kidnapping"
    summary = json.loads((out / "summary.json").read_text())
    starts = sum(1 for _, states in entered if "Core" in states)
    assert summary["maps"] < starts, "the maps started after losses were never merged"
    assert summary["edges_by_kind"]["relocalization"] >= 3
    error, uncut = _relations_error(out, relations), _relations_error(folder / "uncut", relations)
    print(f"relations error: kidnapped {error:.3f} m, uncut {uncut:.3f} m")
    assert error <= 1.2 * uncut


def test_relocalization_costs_less_than_twice_mapping_alone(intel) -> None:
    """The kidnapped log with the relocalizer searching (from the kidnapping on) and without."""
    folder, _, _ = intel
    reloc = json.loads((folder / "kidnapped" / "summary.json").read_text())
    mapping = json.loads((folder / "mapping" / "summary.json").read_text())
    per_frame = reloc["wall_time_s"] / reloc["frames"]
    alone = mapping["wall_time_s"] / mapping["frames"]
    spent = reloc["component_time_s"].get("relocalizer.relocalize", 0.0) / reloc["frames"]
    print(
        f"per frame: {1e3 * per_frame:.1f} ms with relocalization ({1e3 * spent:.2f} ms in it), "
        f"{1e3 * alone:.1f} ms mapping alone"
    )
    assert per_frame <= 2.0 * alone
