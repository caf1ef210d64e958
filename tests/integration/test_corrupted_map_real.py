"""A wrong relocalization on a real log, from the real components: caught by the sensor test
and undone by the map repair.

belgioioso (radish, GMapping-corrected) loses tracking at a sharp turn near scan 90; the map
started after it matches the old one 8.2-8.4 m off (scans 104-108) by appearance. The
relocalizer's local free-space check refuses that pool by default; here it is switched off
(``max_local_conflict = 1.0``, the only change to the default configuration) so that the wrong
pool is accepted and merged, as it was before that check existed. The scans that follow must
then take the chart to ``CorruptedMap`` and the repair must remove the pool. The log's
reference poses (its FLASER pose fields) judge the closures here, in the test only; they never
reach a component.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from slamrt.experiments.log_scoring import choose_clock, read_reference, trace_counts
from slamrt.mapstore import MapStore
from slamrt.pipeline import run
from slamrt.posegraph.graph import EdgeKind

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
    reference = read_reference(log)
    stamps = np.array([n.timestamp for n in atlas.graph.nodes.values()])
    clock = reference.stamps[choose_clock(reference, stamps)]
    errors = []
    for e in atlas.graph.edges:
        if e.kind == EdgeKind.ODOMETRY:
            continue
        a, b = atlas.graph.nodes[e.source], atlas.graph.nodes[e.target]
        ra, rb = (reference.poses[int(np.argmin(np.abs(clock - n.timestamp)))] for n in (a, b))
        off = np.linalg.inv(np.linalg.inv(ra) @ rb) @ np.asarray(e.measurement)
        errors.append((a.timestamp, b.timestamp, float(np.hypot(off[0, 3], off[1, 3]))))
    return {"trace": trace_counts(out / "trace.jsonl"), "errors": errors}


def test_the_wrong_relocalization_is_caught_and_removed(belgioioso) -> None:
    trace = belgioioso["trace"]
    assert trace["final"]
    assert trace["corrupted_map"] >= 1
    low, high = WRONG_SCANS
    around = [off for ta, tb, off in belgioioso["errors"] if low <= ta <= high or low <= tb <= high]
    # measured: the repaired map relocalized again at scans 115-119 onto scans 100-108, within
    # 0.11 m of the reference
    assert around, "no relocalization touches the wrong one's scans after the repair"
    assert max(around) < 1.0


@pytest.mark.xfail(
    strict=True,
    reason="a second wrong relocalization (scans 193-199, 8-15 m and 180 degrees off: the "
    "corridor matched turned round) is Localized for one frame, then Mapping: the sensor test "
    "runs only while Localized, and its scans agree with the turned corridor (0.9)",
)
def test_no_wrong_relocalization_is_left(belgioioso) -> None:
    assert max(off for _, _, off in belgioioso["errors"]) < 1.0
