"""Fake trajectories for the evaluation tests (and tests of the fakes themselves).

Other test modules import these helpers: ``from test_eval_helpers import fake_trajectory``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from slamrt.eval.geometry import Similarity
from slamrt.io.trajectory import Trajectory


def fake_trajectory(
    count: int = 60,
    *,
    seed: int = 0,
    dt: float = 0.1,
    start_time: float = 100.0,
    planar: bool = False,
) -> Trajectory:
    """A smooth random drive: forward steps of about 0.5 m with small turns.

    Args:
        count: number of poses.
        seed: random seed.
        dt: time between poses (s).
        start_time: time of the first pose.
        planar: keep the motion in the x-y plane (yaw only), as in 2D SLAM.
    """
    rng = np.random.default_rng(seed)
    poses = np.empty((count, 4, 4))
    pose = np.eye(4)
    for i in range(count):
        poses[i] = pose
        step = np.eye(4)
        angles = rng.normal(0.0, [0.02, 0.02, 0.15])
        if planar:
            angles[:2] = 0.0
        step[:3, :3] = Rotation.from_euler("xyz", angles).as_matrix()
        step[:3, 3] = (0.5 + 0.1 * rng.random(), 0.05 * rng.normal(), 0.0 if planar else 0.02)
        pose = pose @ step
    timestamps = start_time + dt * np.arange(count)
    return Trajectory(timestamps, poses)


def perturbed(trajectory: Trajectory, sigma: float, *, seed: int = 1) -> Trajectory:
    """The trajectory with Gaussian noise (std ``sigma`` m) added to every position."""
    rng = np.random.default_rng(seed)
    poses = trajectory.poses.copy()
    poses[:, :3, 3] += rng.normal(0.0, sigma, size=(len(trajectory), 3))
    return Trajectory(trajectory.timestamps.copy(), poses)


def moved(
    trajectory: Trajectory, yaw: float, shift: tuple[float, float, float], scale: float = 1.0
):
    """The trajectory seen from another world frame (rotated, shifted and scaled)."""
    rotation = Rotation.from_euler("z", yaw).as_matrix()
    transform = Similarity(rotation, np.asarray(shift, dtype=float), scale)
    return Trajectory(trajectory.timestamps.copy(), transform.apply(trajectory.poses))


def test_fake_trajectory_is_smooth_and_valid() -> None:
    traj = fake_trajectory(40, seed=3)
    assert len(traj) == 40
    steps = np.linalg.norm(np.diff(traj.positions, axis=0), axis=1)
    assert np.all((steps > 0.4) & (steps < 0.8))
    rotations = traj.poses[:, :3, :3]
    assert np.allclose(rotations @ np.swapaxes(rotations, 1, 2), np.eye(3), atol=1e-9)


def test_planar_fake_stays_in_plane() -> None:
    traj = fake_trajectory(30, planar=True)
    assert np.allclose(traj.positions[:, 2], 0.0)


def test_moved_keeps_shape() -> None:
    traj = fake_trajectory(20)
    other = moved(traj, 0.7, (1.0, -2.0, 3.0))
    original = np.linalg.norm(np.diff(traj.positions, axis=0), axis=1)
    assert np.allclose(np.linalg.norm(np.diff(other.positions, axis=0), axis=1), original)
