"""3D loop closing and relocalization on the simulator's kidnap scenario, default configuration.

``slamrt simulate kidnap --sensor lidar3d`` (2459 frames; a teleport back to the start at
frame 754, one into the unseen east wing at frame 1496, then a drive back into the mapped
part), run with the default chart and plugins (``gicp`` tracker, ``map_closures`` detector and
relocalizer with density images sized from the data, ``consensus3d`` validator). Ground truth
is read only to score the run.

Guards: the first kidnapping is merged by relocalization edges; the map up to the second
kidnapping is right (measured 0.018 m RMSE); the second teleport is flagged on its first frame
(``free_space_conflict``: after the merge its inlier share, 0.56, passes); every map of the
run is right; the east wing is merged back on the drive back (the relocalizer's plan search
places the drive-back queries, driven the other way than the corridor was mapped, where
``map_closures`` finds no place), so the run ends with one map, right over the whole run
(measured 0.034 m RMSE, 0.065 m max). Slow (about 80-180 s).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from slamrt.eval.ape import ape
from slamrt.eval.stats import ErrorStats
from slamrt.io.trajectory import Trajectory, read_trajectory
from slamrt.posegraph.graph import EdgeKind
from slamrt.session import Session
from slamrt.sim.dataset import write_dataset
from slamrt.sim.scenario import load_scenario

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def merge_run(tmp_path_factory: pytest.TempPathFactory):
    tmp = tmp_path_factory.mktemp("lidar3d_merge")
    (folder,) = write_dataset(load_scenario("kidnap"), tmp / "data", "lidar3d")
    steps = json.loads((Path(folder) / "steps.json").read_text(encoding="utf-8"))["steps"]
    teleports = [s["frames"][0] for s in steps if any("kidnap" in e for e in s["events"])]
    session = Session.open(folder, output_dir=tmp / "out")
    first_map_nodes: set[int] = set()
    tracked: dict[int, tuple[bool, str]] = {}
    while session.step() is not None:
        atlas = session.context.atlas
        if atlas is not None and session.context.frame == teleports[0] - 2:
            first_map_nodes = set(atlas.graph.nodes)
        t = session.context.board.tracking
        if t is not None and t.timestamp is not None:
            tracked[t.frame] = (t.ok, t.reason)
    atlas = session.context.atlas
    session.close()
    assert atlas is not None
    truth = read_trajectory(Path(folder) / "ground_truth.tum")
    estimate = read_trajectory(tmp / "out" / "trajectory.tum")
    pieces = [read_trajectory(f) for f in sorted((tmp / "out").glob("trajectory*.tum"))]
    return atlas, teleports, first_map_nodes, estimate, truth, tracked, pieces


def _ate(estimate: Trajectory, truth: Trajectory, before: float) -> ErrorStats:
    keep = estimate.timestamps < before
    return ape(Trajectory(estimate.timestamps[keep], estimate.poses[keep]), truth).stats


def test_the_first_kidnapping_is_merged(merge_run) -> None:
    atlas, teleports, first, *_ = merge_run
    graph = atlas.graph
    assert len(teleports) == 2 and first
    merged = [
        e
        for e in graph.edges
        if e.kind == EdgeKind.RELOCALIZATION and (e.source in first) != (e.target in first)
    ]
    assert len(merged) >= 2, [(e.source, e.target, e.kind) for e in graph.edges]
    back = [k for k in graph.nodes if k not in first and graph.nodes[k].timestamp < 149.0]
    assert back and all(graph.nodes[k].map_id == graph.nodes[min(first)].map_id for k in back)


def test_the_map_is_right_up_to_the_second_kidnapping(merge_run) -> None:
    _, teleports, _, estimate, truth, *_ = merge_run
    stats = _ate(estimate, truth, before=teleports[1] / 10.0)
    # measured 0.018 m RMSE, 0.053 m max: margins of about 3x and 2x
    assert stats.rmse < 0.05 and stats.max < 0.1, stats


def test_the_second_teleport_is_flagged_and_every_map_is_right(merge_run) -> None:
    _, teleports, _, _, truth, tracked, pieces = merge_run
    frame = teleports[1]
    near = [(f, tracked.get(f)) for f in range(frame - 1, frame + 3)]
    assert tracked[frame - 1][0], near
    assert any(not tracked[f][0] for f in range(frame, frame + 3) if f in tracked), near
    assert pieces
    for piece in pieces:
        stats = ape(piece, truth).stats
        # measured 0.034 m RMSE, 0.065 m max (one map): margins of about 3x and 2x
        assert stats.rmse < 0.1 and stats.max < 0.15, stats


def test_one_map_after_each_kidnapping_and_ate_over_the_run(merge_run) -> None:
    atlas, teleports, _, estimate, truth, *_ = merge_run
    graph = atlas.graph
    assert len({n.map_id for n in graph.nodes.values()}) == 1
    east = {k for k, n in graph.nodes.items() if n.timestamp > teleports[1] / 10.0}
    joined = [
        e
        for e in graph.edges
        if e.kind == EdgeKind.RELOCALIZATION and (e.source in east) != (e.target in east)
    ]
    assert joined, [(e.source, e.target, e.kind) for e in graph.edges]
    stats = ape(estimate, truth).stats
    # measured 0.034 m RMSE, 0.065 m max over 2450 poses
    assert len(estimate.timestamps) > 2400
    assert stats.rmse <= 0.1 and stats.max < 0.2, stats
