"""The shared 2D matching code: correlative branch-and-bound search and point-to-line ICP."""

from __future__ import annotations

import math

import numpy as np
import pytest
from slamrt_plugins.geometry.icp2d import LineTarget, icp_point_to_line
from slamrt_plugins.geometry.lie import pose_difference, se2, se2_params
from slamrt_plugins.geometry.scan_matching import LikelihoodGrid, correlative_match, thin_points

from tests.unit.plugins.loops.test_loop_world import scan, scans_merged

TARGET_POSE = se2(4.0, 4.5, 0.2)


@pytest.fixture(scope="module")
def target() -> np.ndarray:
    poses = [TARGET_POSE @ se2(0.3 * k, 0.1 * k, 0.05 * k) for k in range(4)]
    return scans_merged(poses, TARGET_POSE)


@pytest.mark.parametrize(
    "offset", [(0.8, -0.6, 25.0), (-0.9, 0.95, -28.0), (0.3, 0.2, 5.0), (-0.5, -0.9, 15.0)]
)
def test_correlative_match_recovers_a_known_offset(target, offset) -> None:
    dx, dy, dtheta = offset
    truth = se2(1.2, -0.4, 0.4)  # source in target frame
    source = scan(TARGET_POSE @ truth, seed=7)
    x, y, theta = se2_params(truth)
    guess = se2(x + dx, y + dy, theta + math.radians(dtheta))  # the window's centre
    grid = LikelihoodGrid(target, resolution=0.05, sigma=0.1)
    match = correlative_match(
        grid, thin_points(source, 0.1, 400), guess, 1.0, math.radians(30.0), math.radians(0.5)
    )
    assert match is not None
    trans, rot = pose_difference(truth, match.pose)
    assert trans < 0.05 and math.degrees(rot) < 1.0, (trans, math.degrees(rot))
    assert match.score > 0.6
    # the branch and bound scores a part of the window: 121 rotations x 41 x 41 offsets an
    # exhaustive search would score; measured 0.3-28% of them over these offsets, half allowed
    exhaustive = (2 * 60 + 1) * (2 * 20 + 1) ** 2
    assert match.evaluated < exhaustive / 2, match.evaluated
    # ICP from the match lands on the truth closely and reports a good overlap
    refined = icp_point_to_line(thin_points(source, 0.05), LineTarget(target), match.pose)
    trans, rot = pose_difference(truth, refined.pose)
    assert trans < 0.02 and math.degrees(rot) < 0.3, (trans, math.degrees(rot))
    assert refined.overlap > 0.8 and refined.rmse < 0.03
    assert np.all(np.linalg.eigvalsh(refined.information) > 0)


def test_branch_and_bound_equals_exhaustive_search(target) -> None:
    truth = se2(1.0, 0.5, -0.3)
    source = thin_points(scan(TARGET_POSE @ truth, seed=3), 0.2, 120)
    grid = LikelihoodGrid(target, resolution=0.1, sigma=0.15)
    guess = se2(0.3, -0.2, 0.05) @ truth
    match = correlative_match(grid, source, guess, 0.5, math.radians(4), math.radians(1))
    assert match is not None
    x0, y0, t0 = se2_params(guess)
    best = -1.0
    for a in np.radians(np.arange(-4, 5, 1.0)):
        for ox in range(-5, 6):
            for oy in range(-5, 6):
                c, s = math.cos(t0 + a), math.sin(t0 + a)
                pts = source @ np.array([[c, s], [-s, c]]) + (x0, y0)
                cells = grid.cells(pts) + (ox, oy)
                best = max(best, float(grid.lookup(cells).mean()))
    assert match.score == pytest.approx(best, abs=1e-6)
    assert match.evaluated < 9 * 11 * 11


def test_no_match_above_the_minimum_score(target) -> None:
    grid = LikelihoodGrid(target)
    far = np.column_stack([np.linspace(50, 60, 100), np.zeros(100)])
    assert correlative_match(grid, far, np.eye(4), 0.5, 0.1, 0.05, min_score=0.2) is None
    assert correlative_match(grid, np.zeros((0, 2)), np.eye(4)) is None


def test_icp_reports_low_overlap_for_a_wrong_place(target) -> None:
    wrong = scan(se2(9.0, 1.0, 2.0), seed=5)  # another corner of the room
    result = icp_point_to_line(thin_points(wrong, 0.05), LineTarget(target), se2(1.2, -0.4, 0.4))
    assert result.overlap < 0.5
