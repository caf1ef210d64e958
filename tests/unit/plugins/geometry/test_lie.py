"""The plugins' rigid-transform helpers against their definitions."""

import math

import numpy as np
import pytest
from slamrt_plugins.geometry.lie import (
    adjoint,
    adjoints,
    log6,
    planar_log,
    pose_difference,
    pose_difference_3d,
    rigid_inverse,
    rotation_angle,
    se2,
    se2_params,
    so3,
    transform,
    transform_xy,
)


def random_pose(rng: np.random.Generator) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :3] = so3(rng.normal(0.0, 1.0, 3))
    pose[:3, 3] = rng.normal(0.0, 5.0, 3)
    return pose


def test_se2_round_trips_through_its_parameters() -> None:
    pose = se2(1.5, -2.0, 2.5)
    assert se2_params(pose) == pytest.approx((1.5, -2.0, 2.5), abs=1e-12)
    assert planar_log(pose) == pytest.approx([1.5, -2.0, 2.5], abs=1e-12)
    assert np.allclose(pose[:3, :3].T @ pose[:3, :3], np.eye(3))
    assert pose[2, 3] == 0.0 and pose[2, 2] == 1.0
    # angles past pi come back wrapped
    assert se2_params(se2(0.0, 0.0, 3.5))[2] == pytest.approx(3.5 - 2 * math.pi)


def test_points_move_by_the_pose() -> None:
    pose = se2(2.0, 1.0, math.pi / 2)
    moved = transform_xy(pose, np.array([[1.0, 0.0, 7.0], [0.0, 2.0, 7.0]]))
    assert moved == pytest.approx(np.array([[2.0, 2.0], [0.0, 1.0]]), abs=1e-12)
    pose3 = np.eye(4)
    pose3[:3, :3], pose3[:3, 3] = so3([0.0, 0.0, math.pi]), (1.0, 2.0, 3.0)
    assert transform(pose3, np.array([[1.0, 1.0, 1.0]])) == pytest.approx(
        np.array([[0.0, 1.0, 4.0]]), abs=1e-12
    )


def test_rigid_inverse_inverts() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        pose = random_pose(rng)
        assert np.allclose(rigid_inverse(pose) @ pose, np.eye(4), atol=1e-12)
        assert np.allclose(rigid_inverse(pose), np.linalg.inv(pose), atol=1e-12)


def test_rotation_vector_angle_and_log() -> None:
    w = np.array([0.3, -0.2, 0.5])
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = so3(w), (1.0, -1.0, 0.5)
    assert rotation_angle(pose) == pytest.approx(np.linalg.norm(w), abs=1e-12)
    assert log6(pose) == pytest.approx([1.0, -1.0, 0.5, *w], abs=1e-12)
    assert rotation_angle(np.eye(4)) == 0.0
    assert rotation_angle(se2(0.0, 0.0, math.pi)) == pytest.approx(math.pi)


def test_pose_differences_measure_the_relative_pose() -> None:
    a = se2(1.0, 2.0, 0.3)
    b = a @ se2(3.0, 4.0, -0.2)
    trans, rot = pose_difference(a, b)
    assert trans == pytest.approx(5.0) and rot == pytest.approx(0.2)
    a3 = random_pose(np.random.default_rng(1))
    step = np.eye(4)
    step[:3, :3], step[:3, 3] = so3([0.0, 0.1, 0.0]), (0.0, 0.0, 2.0)
    trans, rot = pose_difference_3d(a3, a3 @ step)
    assert trans == pytest.approx(2.0) and rot == pytest.approx(0.1)


def test_adjoint_moves_a_body_perturbation_to_the_world_frame() -> None:
    """``T exp(xi) T^-1 = exp(Ad(T) xi)``, checked to first order with a small ``xi``."""
    rng = np.random.default_rng(7)
    eps = 1e-6
    pose2 = se2(1.0, 2.0, 0.4)
    xi2 = np.array([0.3, -0.2, 0.5]) * eps
    world2 = planar_log(pose2 @ se2(*xi2) @ np.linalg.inv(pose2))
    assert adjoint(pose2, 2) @ xi2 == pytest.approx(world2, abs=1e-11)
    pose3 = random_pose(rng)
    xi3 = np.array([0.3, -0.2, 0.5, 0.1, 0.4, -0.3]) * eps
    small = np.eye(4)
    small[:3, :3], small[:3, 3] = so3(xi3[3:]), xi3[:3]
    world3 = log6(pose3 @ small @ np.linalg.inv(pose3))
    assert adjoint(pose3, 3) @ xi3 == pytest.approx(world3, abs=1e-10)


def test_adjoints_of_a_stack_are_each_adjoint() -> None:
    rng = np.random.default_rng(5)
    poses = np.stack([random_pose(rng) for _ in range(4)])
    planar = np.stack([se2(*rng.normal(0.0, 2.0, 3)) for _ in range(4)])
    for stack, dim in ((poses, 3), (planar, 2)):
        for pose, ad in zip(stack, adjoints(stack, dim), strict=True):
            assert ad == pytest.approx(adjoint(pose, dim), abs=1e-12)
