"""ATE and RPE on fake trajectories: alignment modes, pair selection, association, stats."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from slamrt.errors import DataError
from slamrt.eval.ape import Alignment, ape
from slamrt.eval.association import Association, associate_by_index, associate_by_time
from slamrt.eval.geometry import interpolate, invert, rotation_angle, umeyama
from slamrt.eval.rpe import DeltaUnit, pairs_by_frames, pairs_by_path, rpe
from slamrt.eval.stats import ErrorStats
from slamrt.io.trajectory import Trajectory
from tests.unit.eval.test_eval_helpers import fake_trajectory, moved, perturbed


def test_stats_of_known_errors() -> None:
    stats = ErrorStats.from_errors(np.array([3.0, 4.0, 0.0, 5.0]))
    assert stats.count == 4
    assert stats.mean == pytest.approx(3.0)
    assert stats.median == pytest.approx(3.5)
    assert stats.rmse == pytest.approx(math.sqrt(50 / 4))
    assert stats.std == pytest.approx(math.sqrt((0 + 1 + 9 + 4) / 4))
    assert (stats.max, stats.min) == (5.0, 0.0)
    with pytest.raises(DataError, match="no errors"):
        ErrorStats.from_errors(np.array([]))


def test_umeyama_recovers_a_similarity() -> None:
    rng = np.random.default_rng(4)
    points = rng.normal(size=(50, 3))
    rotation = Rotation.from_euler("xyz", (0.3, -0.2, 1.1)).as_matrix()
    target = 2.5 * points @ rotation.T + (1.0, 2.0, -3.0)
    found = umeyama(points, target, with_scale=True)
    assert np.allclose(found.rotation, rotation)
    assert found.scale == pytest.approx(2.5)
    assert np.allclose(found.translation, (1.0, 2.0, -3.0))
    assert umeyama(points, target).scale == 1.0
    with pytest.raises(DataError, match="degenerate"):
        umeyama(np.zeros((5, 3)), np.zeros((5, 3)))


def test_pose_helpers() -> None:
    traj = fake_trajectory(3)
    assert np.allclose(invert(traj.poses) @ traj.poses, np.eye(4))
    half = interpolate(np.eye(4), traj.poses[2], 0.5)
    assert np.allclose(half[:3, 3], traj.poses[2, :3, 3] / 2)
    angle = rotation_angle(traj.poses[2, :3, :3])
    assert rotation_angle(half[:3, :3]) == pytest.approx(angle / 2)


def test_identical_trajectories_score_zero() -> None:
    traj = fake_trajectory()
    for alignment in Alignment:
        assert ape(traj, traj, alignment=alignment).stats.max == pytest.approx(0.0, abs=1e-9)
    assert rpe(traj, traj).stats.max == pytest.approx(0.0, abs=1e-9)


def test_se3_alignment_removes_a_rigid_motion_only() -> None:
    gt = fake_trajectory()
    est = moved(gt, 0.8, (5.0, -3.0, 1.0))
    assert ape(est, gt, alignment=Alignment.SE3).stats.rmse == pytest.approx(0.0, abs=1e-9)
    assert ape(est, gt, alignment=Alignment.NONE).stats.rmse > 1.0
    scaled = moved(gt, 0.8, (5.0, -3.0, 1.0), scale=1.5)
    assert ape(scaled, gt, alignment=Alignment.SIM3).stats.rmse == pytest.approx(0.0, abs=1e-9)
    assert ape(scaled, gt, alignment=Alignment.SE3).stats.rmse > 0.5
    result = ape(scaled, gt, alignment=Alignment.SIM3)
    assert result.transform.scale == pytest.approx(1 / 1.5)


def test_unaligned_offset_is_the_error() -> None:
    gt = fake_trajectory()
    est = moved(gt, 0.0, (3.0, 4.0, 0.0))
    result = ape(est, gt, alignment=Alignment.NONE)
    assert np.allclose(result.errors, 5.0)
    assert result.stats.count == len(gt)


def test_rpe_ignores_a_global_offset_but_sees_noise() -> None:
    gt = fake_trajectory()
    est = moved(gt, 0.5, (1.0, 2.0, 3.0))
    assert rpe(est, gt).stats.max == pytest.approx(0.0, abs=1e-9)
    noisy = rpe(perturbed(gt, 0.05), gt)
    assert 0.02 < noisy.stats.rmse < 0.2
    assert noisy.stats.count == len(gt) - 1


def test_rpe_pair_selection() -> None:
    assert pairs_by_frames(7, 3).tolist() == [[0, 3], [3, 6]]
    assert pairs_by_frames(2, 3).shape == (0, 2)
    line = np.column_stack([np.arange(11.0), np.zeros(11), np.zeros(11)])
    assert pairs_by_path(line, 2.5).tolist() == [[3, 6], [6, 9]]
    gt = fake_trajectory(100)
    by_path = rpe(gt, gt, delta=10.0, unit=DeltaUnit.METERS)
    assert by_path.stats.count == len(by_path.pairs) >= 3
    with pytest.raises(DataError, match="yields no pose pairs"):
        rpe(gt, gt, delta=1000.0, unit=DeltaUnit.METERS)
    with pytest.raises(DataError, match="positive"):
        rpe(gt, gt, delta=1.5)


def test_association_by_time_with_jitter_and_gaps() -> None:
    gt = fake_trajectory(50)
    jitter = np.random.default_rng(2).uniform(-0.004, 0.004, size=50)
    est = Trajectory(gt.timestamps + jitter, gt.poses)
    matched = associate_by_time(est.subset(np.arange(10, 40)), gt, max_diff=0.01)
    assert len(matched) == 30
    assert np.allclose(matched.estimate.poses, matched.reference.poses)
    sparse = associate_by_time(est, gt, max_diff=0.002)
    assert 0 < len(sparse) < 50
    late = Trajectory(gt.timestamps + 5.0, gt.poses)
    with pytest.raises(DataError, match="same clock"):
        associate_by_time(late, gt)


def test_association_is_one_to_one() -> None:
    gt = fake_trajectory(5, dt=1.0)
    doubled = Trajectory(np.array([100.0, 100.001, 101.0]), gt.poses[[0, 0, 1]])
    matched = associate_by_time(doubled, gt)
    assert len(matched) == 2
    assert np.allclose(matched.reference.timestamps, (100.0, 101.0))


def test_association_by_index_needs_equal_lengths() -> None:
    gt = fake_trajectory(5)
    with pytest.raises(DataError, match="same number of poses"):
        associate_by_index(gt.subset(np.arange(4)), gt)


def test_ape_by_time_uses_only_matched_poses() -> None:
    gt = fake_trajectory(40)
    est = moved(gt.subset(np.arange(0, 40, 2)), 0.3, (1.0, 0.0, 0.0))
    result = ape(est, gt, association=Association.TIME)
    assert result.stats.count == 20
    assert result.stats.rmse == pytest.approx(0.0, abs=1e-9)
