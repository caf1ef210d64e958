"""Relocalization on the real Intel log: a kidnapping merged back, and the time it costs.

The kidnapped log is written here (``reloc_helpers.kidnapped_log``): 60 scans removed and no
odometry motion across the gap. The first runs use the real tracker, merger, validator,
optimizer and the ``global2d`` relocalizer, without a loop detector, so that every merge is the
relocalizer's; the last test runs the default configuration (loop closing on), as a user would.
Ground truth (the relations file) is read by the evaluation only.
"""

from __future__ import annotations

import json

import pytest

from slamrt.eval.relations import INTEL_TIME_OFFSET, score_relations
from slamrt.io.relations import read_relations
from slamrt.io.trajectory import read_tum
from slamrt.pipeline import run
from tests.unit.plugins.relocalizer.test_reloc_helpers import (
    config_text,
    entered_sequence,
    kidnapped_log,
    relations_outside,
    scan_times,
)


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


def test_kidnapping_under_the_default_config_is_as_accurate_as_the_uncut_run(
    intel, intel_default_run, tmp_path
) -> None:
    """The kidnapped log under the default configuration, against the default uncut run, both
    scored on the relations with neither end among the removed scans (no run has a pose there;
    the evaluation would fill them in from odometry that shows no motion). Measured (SuperLU):
    0.141 m vs 0.132 m (1.07x) on 2812 of the 2984 relations; Idle at the kidnapping, Core
    (Mapping and Relocalize) on the next frame, one map at the end."""
    folder, log, relations = intel
    out = tmp_path / "kidnapped-default"
    run(folder / "kidnapped.log", output_dir=out, plot=False)
    entered = entered_sequence(out / "trace.jsonl")
    idle = [s for s, states in entered if "Idle" in states and s > 1]
    assert idle, "the kidnapping was not noticed"
    core = [s for s, states in entered if "Core" in states and s > idle[0]]
    assert core and {"Mapping", "Relocalize"} <= set(dict(entered)[core[0]])
    assert json.loads((out / "summary.json").read_text())["maps"] == 1
    times = scan_times(log)
    outside = relations_outside(relations, INTEL_TIME_OFFSET, times[300], times[360])
    assert len(outside) > 2500
    error = _relations_error(out, outside)
    uncut = _relations_error(intel_default_run, outside)
    print(f"relations outside the cut: kidnapped {error:.3f} m, uncut {uncut:.3f} m")
    assert error <= 1.2 * uncut
