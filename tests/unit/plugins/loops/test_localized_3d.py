"""The 3D Localized mode weighs each fit of the scan to the known map against the tracker.

A synthetic room (``room_cloud`` of the 3D detector's tests: a floor, walls and boxes) is the
known map; the scan is the same room seen from the true pose. A fit that moves the pose further
than the tracker's motion and the map's resolution allow is refused, a small one is taken in
part (the Kalman gain), and a disagreement that lasts while the robot drives is taken in the
end. The loop candidates' own bound (``max_icp_shift``) is not touched.
"""

from __future__ import annotations

import numpy as np
from slamrt_plugins.geometry.icp3d import PlaneTarget
from slamrt_plugins.geometry.lie import pose_difference_3d, so3, transform
from slamrt_plugins.loops.validator_3d import LocalizedMode3D, LoopValidator3DParams

from slamrt.atlas import Atlas
from slamrt.components.context import SlamContext
from tests.unit.plugins.loops.test_loop_detector_3d import room_cloud


def pose_at(x: float, y: float, yaw: float = 0.0) -> np.ndarray:
    """A sensor pose 0.5 m over the floor."""
    pose = np.eye(4)
    pose[:3, :3] = so3(np.array([0.0, 0.0, yaw]))
    pose[:3, 3] = [x, y, 0.5]
    return pose


TRUTH = pose_at(3.0, 3.0, 0.1)


def mode(**changes: object) -> tuple[LocalizedMode3D, SlamContext]:
    """A 3D Localized mode on the room (the next ``localize`` fits), and its context."""
    params = LoopValidator3DParams.model_validate({"localize_every": 1, **changes})
    localized = LocalizedMode3D(params)
    localized._known = PlaneTarget(room_cloud(0))
    return localized, SlamContext(atlas=Atlas(dimension=3, sensor="lidar3d"))


def scan() -> np.ndarray:
    """The room seen from ``TRUTH`` (sensor frame)."""
    return transform(np.linalg.inv(TRUTH), room_cloud(1))


def off(pose: np.ndarray, dx: float, dy: float) -> np.ndarray:
    """``pose`` moved by (dx, dy) in the world."""
    moved = pose.copy()
    moved[:2, 3] += [dx, dy]
    return moved


def test_a_fit_that_jumps_is_refused_though_within_the_loop_candidates_bound() -> None:
    predicted = off(TRUTH, 0.4, -0.2)  # 0.45 m off, under max_icp_shift (1.0 m)
    localized, ctx = mode()
    assert localized.params.max_icp_shift == 1.0  # the loop candidates' bound is unchanged
    pose = localized.localize(ctx, predicted, scan())
    assert np.allclose(pose, predicted)  # refused: the tracker's pose stands
    assert localized.refused_fits == 1 and localized.used_fits == 0
    assert localized.last_score is not None and localized.last_score > 2 * 16.81
    # without the gate the fit is taken as it is, and it is the room's true pose
    ungated, ctx = mode(fit_gate=None)
    pose = ungated.localize(ctx, predicted, scan())
    shift, angle = pose_difference_3d(TRUTH, pose)
    assert shift < 0.02 and np.degrees(angle) < 0.3


def test_a_small_disagreement_is_taken_in_part() -> None:
    predicted = off(TRUTH, 0.05, 0.0)
    localized, ctx = mode()
    pose = localized.localize(ctx, predicted, scan())
    assert localized.used_fits == 1
    # the gain at a load: a closure's variance (0.05 m) against a voxel's (0.15 m / sqrt 12),
    # 0.57 of the move; the fit itself lands within 0.01 m of the truth
    moved = float(np.linalg.norm(pose[:3, 3] - predicted[:3, 3]))
    assert 0.4 * 0.05 < moved < 0.75 * 0.05
    assert np.linalg.norm(pose[:3, 3] - TRUTH[:3, 3]) < 0.6 * 0.05
    # the next fit from there closes most of what is left
    again = localized.localize(ctx, pose, scan())
    assert np.linalg.norm(again[:3, 3] - TRUTH[:3, 3]) < 0.5 * np.linalg.norm(
        pose[:3, 3] - TRUTH[:3, 3]
    )


def test_a_lasting_disagreement_is_taken_once_the_robot_has_driven_far_enough() -> None:
    localized, _ = mode()
    p = localized.params
    assert p.fit_gate is not None
    points = scan()
    step, offset = 0.25, 0.4  # the tracker drives 0.25 m a fit, every fit says 0.4 m further
    used_at = None
    for k in range(200):
        tracked = off(TRUTH, step * k, 0.0)
        if localized.weigh(tracked, off(tracked, 0.0, offset), tracked, points) is not None:
            used_at = k
            break
    # refused until the tracker's drift over the travel (odometry_sigma per sqrt metre) and
    # the map's resolution make a 0.4 m move a 6-dof chi2 below fit_gate
    need = offset**2 / p.fit_gate - p.voxel**2 / 12 - p.closure_sigma**2
    expected = need / (p.odometry_sigma**2 * step)
    assert used_at is not None and abs(used_at - expected) <= 1.5
    assert localized.refused_fits == used_at
