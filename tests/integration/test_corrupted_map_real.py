"""A wrong relocalization on a real log, from the real components: caught by the sensor test
and undone by the map repair.

belgioioso (radish, GMapping-corrected) loses tracking at a sharp turn near scan 90; the map
started after it matches the old one 8.2-8.4 m off (scans 104-108) by appearance. The
relocalizer's local free-space check refuses that pool by default; here it is switched off
(``max_local_conflict = 1.0``, the only change to the default configuration) so that the wrong
pool is accepted and merged. The scans that follow must then take the chart to
``CorruptedMap`` and the repair must remove the pool; so for a second wrong relocalization
that the chart leaves ``Localized`` for ``Mapping`` right after. No closure more than 1 m off
the reference may be left (:func:`~slamrt.experiments.log_scoring.closure_errors`). The log's
reference poses (its FLASER pose fields) judge the closures here, in the test only; they never
reach a component. A right merge that the tracker follows a few degrees off must not be taken
for a wrong one (Intel kidnapped at scan 200).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from slamrt.experiments.log_scoring import (
    ClosureError,
    closure_errors,
    read_reference,
    trace_counts,
)
from slamrt.experiments.splits import read_log_lines, write_kidnap
from slamrt.mapstore import MapStore
from slamrt.pipeline import run

CONFIG = """
[components.relocalizer.planar]
max_local_conflict = 1.0
"""
#: the wrong relocalization's new-map nodes lie at scans 104-108 (8.2-8.4 m off the reference)
WRONG_SCANS = (100.0, 112.0)


@pytest.fixture(scope="module")
def belgioioso(shared_data: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    log = shared_data / "radish-gfs-corrected" / "belgioioso-corrected.log.gz"
    if not log.is_file():
        pytest.skip(f"{log} not found")
    folder = tmp_path_factory.mktemp("belgioioso")
    (folder / "run.toml").write_text(CONFIG)
    out = folder / "out"
    run(log, output_dir=out, config=folder / "run.toml", plot=False)
    atlas = MapStore(out / "atlas").load()
    errors = closure_errors(atlas.graph, read_reference(log))
    return {"trace": trace_counts(out / "trace.jsonl"), "errors": errors}


def test_the_wrong_relocalization_is_caught_and_removed(belgioioso) -> None:
    trace = belgioioso["trace"]
    assert trace["final"]
    assert trace["corrupted_map"] >= 1
    low, high = WRONG_SCANS
    errors: list[ClosureError] = belgioioso["errors"]
    around = [
        e.metres for e in errors if low <= e.source_stamp <= high or low <= e.target_stamp <= high
    ]
    # measured: the repaired map relocalized again at scans 115-119 onto scans 100-108, within
    # 0.11 m of the reference
    assert around, "no relocalization touches the wrong one's scans after the repair"
    assert max(around) < 1.0


def test_no_wrong_relocalization_is_left(belgioioso) -> None:
    """A second wrong relocalization (scans 193-199, 8-19 m and 180 degrees off: the corridor
    matched turned round) is Localized for one frame, then Mapping, its scans agreeing with the
    turned corridor (0.9): the sensor test after a merge, run in Mapping too, sees its beams
    pass through the older map (measured: bad from its 4th frame, 9 of its first 15 when not
    acted on; caught at the 5th) and the repair removes it. With CHOLMOD a third one follows
    (scans 272-275 onto 134-142, 49 m off), caught as well (agreement below 0.2)."""
    assert belgioioso["trace"]["corrupted_map"] >= 2
    assert max(e.metres for e in belgioioso["errors"]) < 1.0


def test_a_right_merge_tracked_a_few_degrees_off_is_kept(shared_data: Path, tmp_path: Path) -> None:
    """Intel kidnapped at scan 200 (scans 200-259 left out, no odometry motion across the gap)
    relocalizes right onto its old map; the tracker then follows it 0.2-0.3 m and 4 degrees off
    (measured with CHOLMOD), so the beams down the corridor pass the old map's walls on every
    frame at the tracked pose. Judged at the pose refined on the old map as well, the frames
    are no evidence: the run ends as one map with every closure within 1 m of the reference."""
    log = shared_data / "intel" / "intel-corrected.log.gz"
    if not log.is_file():
        pytest.skip(f"{log} not found")
    cut = write_kidnap(read_log_lines(log), tmp_path / "kidnap200.log", 200, 260)
    out = tmp_path / "out"
    run(cut, output_dir=out, plot=False)
    atlas = MapStore(out / "atlas").load()
    assert json.loads((out / "summary.json").read_text(encoding="utf-8"))["maps"] == 1
    errors = closure_errors(atlas.graph, read_reference(log))
    assert errors and max(e.metres for e in errors) < 1.0
