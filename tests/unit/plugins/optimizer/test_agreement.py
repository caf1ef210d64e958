"""The sensor test: scans placed right agree with the map, scans placed wrong do not."""

import numpy as np
from slamrt_plugins.geometry.lie import se2
from slamrt_plugins.optimizer.agreement import AgreementParams, MapAgreement

from slamrt.atlas import Atlas
from slamrt.components.board import TrackingResult
from slamrt.posegraph.graph import Edge, EdgeKind
from tests.unit.plugins.records import tracking_result


def room() -> tuple[Atlas, np.ndarray]:
    """Two local maps of a 10 x 6 m room (anchors at x = 2 and 7 m), localized by a closure."""
    side = np.linspace(0.0, 1.0, 200)[:, None]
    zero = 0 * side
    walls = np.concatenate(
        [
            np.hstack([side * 10, zero, zero]),
            np.hstack([side * 10, zero + 6, zero]),
            np.hstack([zero, side * 6, zero]),
            np.hstack([zero + 10, side * 6, zero]),
            np.hstack([zero + 4, side * 3, zero]),
        ]
    )
    return merged_atlas(walls, 2.0, 3.0), walls


def merged_atlas(walls: np.ndarray, x: float, y: float) -> Atlas:
    """Two local maps of ``walls`` anchored at (x, y) and (x + 5, y), joined by an odometry
    edge and a closure (pool 0)."""
    atlas = Atlas(dimension=2)
    for ax in (x, x + 5.0):
        anchor = se2(ax, y, 0.0)
        atlas.new_local_map(anchor, walls - anchor[:3, 3])
    step = se2(5.0, 0.0, 0.0)
    atlas.graph.add_edge(Edge(0, 1, step, np.eye(3) * 100.0))
    atlas.graph.add_edge(Edge(0, 1, step, np.eye(3) * 100.0, EdgeKind.LOOP, pool=0))
    return atlas


def tracking(pose: np.ndarray, scan: np.ndarray, inliers: float) -> TrackingResult:
    return tracking_result(pose=pose, points=scan, frame_node=0, inlier_ratio=inliers, frame_id=1)


def test_a_right_scan_agrees_and_a_shifted_one_is_evidence_after_frames() -> None:
    atlas, walls = room()
    test = MapAgreement(AgreementParams(exclude_recent_nodes=0, frames=3))
    right = se2(1.0, -1.0, 0.0)  # the sensor at (3, 2) in the map, in node 0's frame
    scan = walls[::3] - np.array([3.0, 2.0, 0.0])
    for _ in range(5):
        assert not test.update(atlas, tracking(right, scan, 0.3), version=0)
    assert test.last is not None and test.last > 0.9
    wrong = right @ se2(0.25, 0.6, -0.4)
    evidence = [test.update(atlas, tracking(wrong, scan, 0.3), version=0) for _ in range(4)]
    assert evidence == [False, False, True, True]
    assert test.last is not None and test.last < 0.5


def test_a_confident_tracker_or_an_unexplained_load_is_no_evidence() -> None:
    atlas, walls = room()
    test = MapAgreement(AgreementParams(exclude_recent_nodes=0, frames=1))
    wrong = se2(1.0, -1.0, 0.0) @ se2(0.25, 0.6, -0.4)
    scan = walls[::3] - np.array([3.0, 2.0, 0.0])
    assert not test.update(atlas, tracking(wrong, scan, 0.9), version=0)  # tracker still fits
    assert test.update(atlas, tracking(wrong, scan, 0.3), version=0)
    atlas.graph.remove_pool(0)  # no closure explains the load any more
    fresh = MapAgreement(AgreementParams(exclude_recent_nodes=0, frames=1))
    assert not fresh.update(atlas, tracking(wrong, scan, 0.3), version=0)
    assert not fresh.update(atlas, None, version=0) and fresh.streak == 0


def lost(pose: np.ndarray, scan: np.ndarray, inliers: float, reason: str) -> TrackingResult:
    """A frame after the load with ``reason`` (``ok``: tracked)."""
    return tracking_result(
        ok=reason == "ok",
        reason=reason,
        pose=pose,
        points=scan,
        frame_node=0,
        inlier_ratio=inliers,
        frame_id=1,
    )


#: the room's walls as segments (x0, y0, x1, y1), as :func:`room` draws them
SEGMENTS = np.array(
    [[0, 0, 10, 0], [0, 6, 10, 6], [0, 0, 0, 6], [10, 0, 10, 6], [4, 0, 4, 3]], dtype=float
)


def cast(
    x: float, y: float, beams: int = 360, segments: np.ndarray | tuple = SEGMENTS
) -> np.ndarray:
    """A laser scan of the room (or of wall ``segments`` (x0, y0, x1, y1)) taken at (x, y),
    heading 0: each beam's first wall, sensor frame."""
    angles = np.linspace(-np.pi, np.pi, beams, endpoint=False)
    direction = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    best = np.full(beams, np.inf)
    for x0, y0, x1, y1 in segments:
        edge = np.array([x1 - x0, y1 - y0])
        offset = np.array([x0 - x, y0 - y])
        det = direction[:, 0] * -edge[1] + direction[:, 1] * edge[0]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (offset[0] * -edge[1] + offset[1] * edge[0]) / det
            u = (direction[:, 0] * offset[1] - direction[:, 1] * offset[0]) / det
        hit = (np.abs(det) > 1e-12) & (t > 0) & (u >= 0) & (u <= 1)
        best = np.where(hit & (t < best), t, best)
    points = direction * best[:, None]
    return np.hstack([points, np.zeros((beams, 1))])


def test_a_frame_barely_fit_right_after_a_wrong_load_is_evidence_at_once() -> None:
    """The tracker barely fits the loaded map on the next frame (tracked, or lost not for its
    inliers): at a wrong load the scan's beams pass through the map's walls, at a right one they
    end on them. The wrong scan is taken at (7, 4.5), behind the inner wall, placed at (3, 2)."""
    atlas, _ = room()
    right = se2(1.0, -1.0, 0.0)  # the sensor at (3, 2) in the map, in node 0's frame
    here, elsewhere = cast(3.0, 2.0), cast(7.0, 4.5)
    for reason in ("ok", *MapAgreement.AFTER_LOAD):
        test = MapAgreement(AgreementParams(exclude_recent_nodes=0, frames=3))
        assert test.update(atlas, lost(right, elsewhere, 0.1, reason), version=0)
        share = test.seen_through(atlas, 0, lost(right, elsewhere, 0.1, reason))
        assert share is not None and share > 0.25  # measured 0.30 (agreement 0.23)
        test = MapAgreement(AgreementParams(exclude_recent_nodes=0, frames=3))
        assert not test.update(atlas, lost(right, here, 0.1, reason), version=0)
        assert test.last is not None and test.last > 0.9 and test.streak == 0
        # the tracker still matched a share of the scan: a loss of its own, no evidence
        test = MapAgreement(AgreementParams(exclude_recent_nodes=0, frames=3))
        assert not test.update(atlas, lost(right, elsewhere, 0.5, reason), version=0)


def test_a_right_load_whose_scan_lies_off_the_walls_is_no_evidence() -> None:
    """Right after a right load, a scan mostly of clutter 0.6 m in front of the walls (known
    ground, off the map: agreement under ``min_agreement``) whose beams end before the walls is
    no evidence: on Intel such a frame (inliers 0.23, agreement 0.34, 0.03 seen through) came
    after a right relocalization."""
    atlas, _ = room()
    right = se2(1.0, -1.0, 0.0)
    clutter_x = np.linspace(5.0, 9.5, 120)
    clutter = np.concatenate(
        [
            np.stack([clutter_x, 0 * clutter_x + 0.6], 1),
            np.stack([clutter_x, 0 * clutter_x + 5.4], 1),
        ]
    )
    clutter = np.hstack([clutter - np.array([3.0, 2.0]), np.zeros((len(clutter), 1))])
    scan = np.concatenate([cast(3.0, 2.0, beams=90), clutter])
    test = MapAgreement(AgreementParams(exclude_recent_nodes=0, frames=3))
    frame = lost(right, scan, 0.1, "ok")
    assert not test.update(atlas, frame, version=0)
    assert test.last is not None and test.last < AgreementParams().min_agreement
    share = test.seen_through(atlas, 0, frame)
    assert share is not None and share < 0.1


def test_a_loss_long_after_the_load_is_no_evidence() -> None:
    atlas, walls = room()
    scan = walls[::3] - np.array([3.0, 2.0, 0.0])
    right = se2(1.0, -1.0, 0.0)
    wrong = right @ se2(0.25, 0.6, -0.4)
    test = MapAgreement(AgreementParams(exclude_recent_nodes=0, frames=3, lost_after_load=2))
    for _ in range(2):
        assert not test.update(atlas, tracking(right, scan, 0.9), version=0)
    assert not test.update(atlas, lost(wrong, scan, 0.1, "odometry_disagreement"), version=0)


def test_beams_through_a_map_wall_right_after_the_load_are_evidence() -> None:
    """The scan lies on the map (agreement 1.0) but its beams pass where the map has the wall
    at x = 4 m: 0.078 of the tested map points seen through (measured), 0 for the full scan."""
    atlas, walls = room()
    inner = (np.abs(walls[:, 0] - 4.0) < 1e-9) & (walls[:, 1] <= 3.0)
    right = se2(1.0, -1.0, 0.0)
    params = AgreementParams(exclude_recent_nodes=0, frames=3, max_see_through=0.04)
    through = walls[~inner][::3] - np.array([3.0, 2.0, 0.0])
    test = MapAgreement(params)
    assert test.update(atlas, lost(right, through, 0.1, "ok"), version=0)
    assert test.last is not None and test.last > 0.9
    full = walls[::3] - np.array([3.0, 2.0, 0.0])
    assert not MapAgreement(params).update(atlas, lost(right, full, 0.1, "ok"), version=0)
    # the tracker fits the scan: its own map holds what the beams saw, no evidence
    assert not MapAgreement(params).update(atlas, lost(right, through, 0.5, "ok"), version=0)
