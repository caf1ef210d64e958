"""The sensor test after a merge: the scans that follow a load that merged two maps are
compared with the map it joined for ``after_merge_frames`` frames, in Localized (``update``) and in
Mapping (``follow``), even while the tracker fits its own map well."""

import numpy as np
from slamrt_plugins.geometry.lie import se2
from slamrt_plugins.optimizer.agreement import AgreementParams, MapAgreement

from slamrt.components.board import TrackingResult
from tests.unit.plugins.optimizer.test_agreement import cast, room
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
