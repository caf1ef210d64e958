"""The sensor test after a merge: the scans that follow a load that merged two maps are
compared with the map it joined for ``after_merge_frames`` frames, in Localized (``update``) and in
Mapping (``follow``), even while the tracker fits its own map well."""

import numpy as np
from slamrt_plugins.geometry.lie import se2
from slamrt_plugins.optimizer.agreement import AgreementParams, MapAgreement

from slamrt.atlas import Atlas
from slamrt.components.board import TrackingResult
from tests.unit.plugins.optimizer.test_agreement import cast, merged_atlas, room
from tests.unit.plugins.records import tracking_result

#: the sensor at (3, 2) in the map, in node 0's frame
AT = se2(1.0, -1.0, 0.0)
JOINED = frozenset({0, 1})


def frame(scan: np.ndarray, k: int, frame_id: int = 1) -> TrackingResult:
    """A tracked frame of the load ``frame_id`` that the tracker fits well (its own map)."""
    return tracking_result(
        pose=AT, points=scan, frame_node=0, inlier_ratio=0.9, frame_id=frame_id, frame=k
    )


def params(**kw: object) -> AgreementParams:
    return AgreementParams(exclude_recent_nodes=0, **kw)


def test_a_wrong_merge_is_evidence_in_mapping_after_merge_frames_bad_frames() -> None:
    """The scan is taken at (7, 4.5), behind the inner wall, placed at (3, 2): its beams pass
    through the map it joined's walls (0.30 of the tested points, measured), frame after frame."""
    atlas, _ = room()
    test = MapAgreement(params(merge_frames=5))
    test.merged(JOINED)
    wrong = cast(7.0, 4.5)
    assert not test.update(atlas, frame(wrong, 1), version=0)  # Localized, the frame after
    assert test.merge_bad == 1 and test.last_merge_through is not None
    assert test.last_merge_through > 0.2
    assert test.streak == 0  # the tracker fits: no other test sees it
    verdicts = [test.follow(atlas, frame(wrong, k), version=0) for k in range(2, 7)]
    assert verdicts == [False, False, False, True, True]  # Mapping: the 5th bad frame


def test_a_right_merge_and_a_load_without_merge_are_no_evidence() -> None:
    atlas, _ = room()
    right = cast(3.0, 2.0)
    test = MapAgreement(params())
    test.merged(JOINED)
    assert not test.update(atlas, frame(right, 1), version=0)
    assert not any(test.follow(atlas, frame(right, k), version=0) for k in range(2, 30))
    assert test.merge_bad == 0 and test.last_merge_through is not None
    assert test.last_merge_through < 0.02
    # a load that merged nothing (a loop closure in one map): Mapping runs no test
    plain = MapAgreement(params(merge_frames=1))
    assert not plain.update(atlas, frame(cast(7.0, 4.5), 1), version=0)
    assert not plain.follow(atlas, frame(cast(7.0, 4.5), 2), version=0)
    assert plain.merge_bad == 0


def test_mapping_checks_only_the_first_frames_of_the_load_it_saw() -> None:
    atlas, _ = room()
    wrong = cast(7.0, 4.5)
    test = MapAgreement(params(merge_frames=3, after_merge_frames=4))
    test.merged(JOINED)
    assert not test.update(atlas, frame(wrong, 1), version=0)
    assert not test.follow(atlas, frame(wrong, 2), version=0)
    # another tracker frame (a reset or another load this test did not see): nothing
    assert not test.follow(atlas, frame(wrong, 3, frame_id=2), version=0)
    assert test.follow(atlas, frame(wrong, 3), version=0)  # the 3rd bad frame
    late = MapAgreement(params(merge_frames=3, after_merge_frames=2))
    late.merged(JOINED)
    assert not late.update(atlas, frame(wrong, 1), version=0)
    # past the window: the frames are not compared any more
    assert not any(late.follow(atlas, frame(wrong, k), version=0) for k in range(2, 8))
    assert late.merge_bad == 2


#: a corridor 30 m long and 2 m wide, closed at both ends: wall segments (x0, y0, x1, y1)
CORRIDOR = (
    (0.0, 0.0, 30.0, 0.0),
    (0.0, 2.0, 30.0, 2.0),
    (0.0, 0.0, 0.0, 2.0),
    (30.0, 0.0, 30.0, 2.0),
)


def corridor() -> Atlas:
    """Two local maps of the corridor (anchors at x = 6 and 11 m, y = 1), joined by a closure."""
    side = np.linspace(0.0, 1.0, 600)[:, None]
    walls = np.concatenate(
        [
            np.hstack([x0 + side * (x1 - x0), y0 + side * (y1 - y0), 0 * side])
            for x0, y0, x1, y1 in CORRIDOR
        ]
    )
    return merged_atlas(walls, 6.0, 1.0)


def test_a_right_merge_tracked_a_few_degrees_off_is_judged_where_its_scan_fits() -> None:
    """A right merge whose tracker puts the robot 4 degrees and 0.2 m off (Intel kidnapped at
    scan 200 merged right, then was tracked 4 degrees and 0.25 m off): at the tracked pose the
    beams down the corridor pass the joined map's walls (0.14 of the tested points, 91 points,
    measured), at the pose refined on that map they end on them, so no frame is bad."""
    atlas = corridor()
    scan = cast(5.0, 1.0, segments=CORRIDOR)  # the sensor at (5, 1): (-1, 0) in node 0's frame
    off = se2(-1.0, 0.0, 0.0) @ se2(0.0, 0.2, np.radians(4.0))
    test = MapAgreement(params(merge_frames=5))

    def at(k: int) -> TrackingResult:
        return tracking_result(
            pose=off, points=scan, frame_node=0, inlier_ratio=0.9, frame_id=1, frame=k
        )

    share = test.seen_through(atlas, 0, at(1), among=JOINED)
    assert share is not None and share > 0.12 and test.last_through_points >= 40
    test.merged(JOINED)
    assert not test.update(atlas, at(1), version=0)
    refined = test._refined(atlas, 0, at(1))
    assert refined is not None
    heading = np.degrees(np.arctan2(refined.pose[1, 0], refined.pose[0, 0]))
    assert abs(heading) < 1.0 and abs(refined.pose[1, 3]) < 0.05  # measured 0.0 deg, 0.0 m
    assert not any(test.follow(atlas, at(k), version=0) for k in range(2, 16))
    assert test.merge_bad == 0
