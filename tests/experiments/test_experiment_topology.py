"""Topological correctness on synthetic atlases: correct maps pass, wrong merges and drift fail."""

from __future__ import annotations

import math

import numpy as np
import pytest

from slamrt.atlas import Atlas
from slamrt.experiments.topology import (
    GroundTruth,
    TopologyParams,
    align_se2,
    apply_se2,
    topological_check,
    wall_distances,
)
from slamrt.io.carmen import se2_matrix

# A 20 m x 6 m room: the robot drives along y = 3 from x = 1 to x = 19.
WALLS = np.array([[0, 0, 20, 0], [20, 0, 20, 6], [20, 6, 0, 6], [0, 6, 0, 0]], dtype=float)


def wall_points(spacing: float = 0.05) -> np.ndarray:
    out = []
    for x0, y0, x1, y1 in WALLS:
        n = int(math.hypot(x1 - x0, y1 - y0) / spacing)
        t = np.linspace(0, 1, n)[:, None]
        out.append(np.array([x0, y0]) + t * np.array([x1 - x0, y1 - y0]))
    return np.concatenate(out)


POINTS = wall_points()


def true_poses(n: int = 19, y: float = 3.0) -> np.ndarray:
    xs = np.linspace(1.0, 19.0, n)
    return np.column_stack([xs, np.full(n, y), np.full(n, 0.1)])


def truth_of(poses: np.ndarray, times: np.ndarray) -> GroundTruth:
    order = np.argsort(times)
    return GroundTruth(times[order], poses[order], WALLS)


def frame_points(pose: np.ndarray, radius: float = 4.0) -> np.ndarray:
    """The wall points within ``radius`` of a true pose, in that pose's frame (z = 0)."""
    near = POINTS[np.linalg.norm(POINTS - pose[:2], axis=1) < radius]
    c, s = math.cos(pose[2]), math.sin(pose[2])
    local = (near - pose[:2]) @ np.array([[c, -s], [s, c]])
    return np.column_stack([local, np.zeros(len(local))])


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    c, s = math.cos(a[2]), math.sin(a[2])
    return np.array([a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], a[2] + b[2]])


def inverse(a: np.ndarray) -> np.ndarray:
    c, s = math.cos(a[2]), math.sin(a[2])
    return np.array([-c * a[0] - s * a[1], s * a[0] - c * a[1], -a[2]])


def add_map(
    atlas: Atlas, truth: np.ndarray, times: np.ndarray, world_to_map: np.ndarray, map_id: int
) -> None:
    """Nodes (one local map and one trajectory sample each) of ``truth`` in a map frame."""
    atlas.current_map = map_id
    for pose, t in zip(truth, times, strict=True):
        est = compose(world_to_map, pose)
        lm = atlas.new_local_map(se2_matrix(*est), frame_points(pose), timestamp=float(t))
        atlas.add_sample(float(t), lm.node_id, np.eye(4))


def correct_atlas() -> tuple[Atlas, GroundTruth]:
    poses, times = true_poses(), np.arange(19) * 1.0
    atlas = Atlas(dimension=2)
    add_map(atlas, poses, times, inverse(np.array([1.0, 3.0, 0.1])), 0)
    return atlas, truth_of(poses, times)


def test_a_correct_map_in_its_own_frame_passes():
    atlas, truth = correct_atlas()
    result = topological_check(atlas, truth)
    assert result.correct, result.reasons
    check = result.maps[0]
    assert result.coverage == 1.0  # every true frame has a sample
    assert check.nodes == 19 and check.bad_nodes == 0 and check.bad_pairs == 0
    assert check.wall_share > 0.99
    assert check.max_node_error_m < 1e-6


def test_two_unmerged_maps_each_correct_pass_even_when_their_frames_overlap():
    poses, times = true_poses(), np.arange(19) * 1.0
    atlas = Atlas(dimension=2)
    identity = np.zeros(3)
    add_map(atlas, poses[:9], times[:9], identity, 0)
    add_map(atlas, poses[9:], times[9:], inverse(poses[9]), 1)  # starts at its own origin
    result = topological_check(atlas, truth_of(poses, times))
    assert result.correct, result.reasons
    assert len(result.maps) == 2


def test_a_drifted_part_fails():
    poses, times = true_poses(), np.arange(19) * 1.0
    est = poses.copy()
    est[12:, 1] += 1.2  # the last seven nodes slid 1.2 m sideways (e.g. a bad scan match)
    atlas = Atlas(dimension=2)
    atlas.current_map = 0
    for true, e, t in zip(poses, est, times, strict=True):
        lm = atlas.new_local_map(se2_matrix(*e), frame_points(true), timestamp=float(t))
        atlas.add_sample(float(t), lm.node_id, np.eye(4))
    result = topological_check(atlas, truth_of(poses, times))
    assert not result.correct
    assert result.maps[0].bad_nodes > 0
    assert "off their true pose" in result.reasons[0]


def test_a_wrong_merge_fails():
    # Two corridors that look alike: y = 1.5 and y = 4.5. The second is merged onto the first.
    first, second = true_poses(8, 1.5), true_poses(8, 4.5)
    t1, t2 = np.arange(8) * 1.0, 100 + np.arange(8) * 1.0
    atlas = Atlas(dimension=2)
    add_map(atlas, first, t1, np.zeros(3), 0)
    atlas.current_map = 0
    for pose, t in zip(second, t2, strict=True):
        wrong = pose.copy()
        wrong[1] -= 3.0  # drawn on top of the first corridor
        lm = atlas.new_local_map(se2_matrix(*wrong), frame_points(pose), timestamp=float(t))
        atlas.add_sample(float(t), lm.node_id, np.eye(4))
    truth = truth_of(np.concatenate([first, second]), np.concatenate([t1, t2]))
    result = topological_check(atlas, truth)
    assert not result.correct
    assert result.maps[0].bad_pairs > 0  # same place in the map, 3 m apart in truth
    # The same two parts left unmerged (their own maps) are correct.
    split = Atlas(dimension=2)
    add_map(split, first, t1, np.zeros(3), 0)
    add_map(split, second, t2, np.array([0.0, -3.0, 0.0]), 1)
    assert topological_check(split, truth).correct


def test_points_off_the_walls_fail():
    atlas, truth = correct_atlas()
    for lm in atlas.local_maps.values():
        lm.points = lm.points + np.array([0.0, 0.6, 0.0])  # every point 0.6 m off
    result = topological_check(atlas, truth)
    assert not result.correct
    assert result.maps[0].wall_share < 0.9
    assert any("within 0.3 m of a wall" in r for r in result.reasons)


def test_an_empty_atlas_is_not_a_correct_map():
    _, truth = correct_atlas()
    result = topological_check(Atlas(dimension=2), truth)
    assert not result.correct and "no map" in result.reasons[0]


def test_thresholds_are_parameters():
    poses, times = true_poses(), np.arange(19) * 1.0
    est = poses.copy()
    est[12:, 1] += 0.3
    atlas = Atlas(dimension=2)
    for true, e, t in zip(poses, est, times, strict=True):
        lm = atlas.new_local_map(se2_matrix(*e), frame_points(true), timestamp=float(t))
        atlas.add_sample(float(t), lm.node_id, np.eye(4))
    truth = truth_of(poses, times)
    assert topological_check(atlas, truth).correct
    strict = TopologyParams(node_translation=0.1, pair_translation=0.1)
    assert not topological_check(atlas, truth, strict).correct


@pytest.mark.parametrize("theta", [0.0, 1.0, -2.5, math.pi])
def test_se2_alignment_recovers_a_rigid_motion(theta):
    rng = np.random.default_rng(1)
    source = np.column_stack([rng.uniform(-5, 5, (30, 2)), rng.uniform(-3, 3, 30)])
    motion = np.array([2.0, -1.0, theta])
    found = align_se2(source, apply_se2(motion, source))
    assert np.allclose(found[:2], motion[:2], atol=1e-9)
    assert abs(math.remainder(found[2] - theta, 2 * math.pi)) < 1e-9


def test_wall_distance_of_points():
    d = wall_distances(np.array([[10.0, 0.0], [10.0, 1.0], [-1.0, -1.0]]), WALLS)
    assert np.allclose(d, [0.0, 1.0, math.sqrt(2)])
