"""The 2D point-to-line refinement: it recovers a pose and does not slide along a corridor."""

from __future__ import annotations

import math

import numpy as np
from slamrt_plugins.tracker.line_refine import LineWindow, _prior_along_weak, line_normals


def pose2d(x: float, y: float, yaw_deg: float) -> np.ndarray:
    pose = np.eye(4)
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    pose[:2, :2] = ((c, -s), (s, c))
    pose[:2, 3] = (x, y)
    return pose


def walls(segments: list[tuple[tuple[float, float], tuple[float, float]]], step=0.05):
    points = []
    for (x0, y0), (x1, y1) in segments:
        n = int(math.hypot(x1 - x0, y1 - y0) / step)
        t = np.linspace(0.0, 1.0, n)[:, None]
        points.append(np.column_stack([x0 + t[:, 0] * (x1 - x0), y0 + t[:, 0] * (y1 - y0)]))
    out = np.concatenate(points)
    return np.column_stack([out, np.zeros(len(out))])


ROOM = [((-4, -3), (4, -3)), ((4, -3), (4, 3)), ((4, 3), (-4, 3)), ((-4, 3), (-4, -3)),
        ((1, 1), (2, 1)), ((2, 1), (2, 2))]  # fmt: skip
CORRIDOR = [((-20, -1), (20, -1)), ((-20, 1), (20, 1))]


def body(world: np.ndarray, pose: np.ndarray) -> np.ndarray:
    return (world - pose[:3, 3]) @ pose[:3, :3]


def test_normals_of_a_line_are_perpendicular_and_flat() -> None:
    points = walls([((0, 0), (3, 0))])[:, :2]
    normals, flatness = line_normals(points, 6)
    assert np.allclose(np.abs(normals[:, 1]), 1.0, atol=1e-6)
    assert flatness.max() < 1e-6


def test_refinement_recovers_the_pose_from_a_perturbed_start() -> None:
    rng = np.random.default_rng(1)
    world = walls(ROOM)
    window = LineWindow()
    window.add(
        world + np.column_stack([rng.normal(0, 0.005, (len(world), 2)), np.zeros(len(world))])
    )
    truth = pose2d(0.4, -0.2, 7.0)
    scan = body(world[::2], truth)
    start = pose2d(0.5, -0.1, 5.0)  # 14 cm and 2 degrees off
    result = window.refine(scan, start)
    error = np.linalg.inv(truth) @ result.pose
    assert np.linalg.norm(error[:2, 3]) < 0.01
    assert abs(math.degrees(math.atan2(error[1, 0], error[0, 0]))) < 0.1
    assert result.matched > 0.9 * len(scan)
    assert np.linalg.eigvalsh(result.information)[0] > 0.02


def test_refinement_does_not_slide_along_a_corridor() -> None:
    world = walls(CORRIDOR)
    window = LineWindow()
    window.add(world)
    truth = pose2d(0.0, 0.0, 0.0)
    scan = body(world[np.abs(world[:, 0]) < 8], truth)
    start = pose2d(0.3, 0.1, 1.0)  # 0.3 m along the corridor, which the lines cannot see
    result = window.refine(scan, start)
    assert abs(result.pose[0, 3] - 0.3) < 1e-6  # left where the start put it
    assert abs(result.pose[1, 3]) < 0.01  # across the corridor: corrected
    assert abs(math.degrees(math.atan2(result.pose[1, 0], result.pose[0, 0]))) < 0.1


def test_along_a_corridor_the_prior_decides() -> None:
    """The direction the lines leave free takes the prior's value (the odometry's prediction:
    KISS-ICP's point-to-point fit falls short along a corridor); across it the lines decide."""
    world = walls(CORRIDOR)
    window = LineWindow(min_eigenvalue=0.1)
    window.add(world)
    scan = body(world[np.abs(world[:, 0]) < 8], pose2d(0.0, 0.0, 0.0))
    start = pose2d(0.3, 0.1, 1.0)  # where the point-to-point fit left it
    prior = pose2d(0.05, 0.2, 0.5)  # the odometry: 5 cm along, and off across the corridor
    result = window.refine(scan, start, prior=prior)
    assert abs(result.pose[0, 3] - 0.05) < 1e-3  # along: the prior's value
    assert abs(result.pose[1, 3]) < 0.01  # across: the lines', not the prior's 0.2
    assert abs(math.degrees(math.atan2(result.pose[1, 0], result.pose[0, 0]))) < 0.1
    room = walls(ROOM)
    window = LineWindow(min_eigenvalue=0.1)
    window.add(room)
    start = pose2d(0.1, -0.05, 2.0)
    free = window.refine(body(room, pose2d(0, 0, 0)), start)
    held = window.refine(body(room, pose2d(0, 0, 0)), start, prior=pose2d(0.3, 0.3, 5.0))
    np.testing.assert_allclose(held.pose, free.pose)  # no weak direction: the prior is unused


def test_empty_window_returns_the_start() -> None:
    start = pose2d(1.0, 2.0, 30.0)
    result = LineWindow().refine(walls(ROOM), start)
    assert result.matched == 0
    assert np.allclose(result.pose, start)


HALL = [((-12, -5), (12, -5)), ((12, -5), (12, 5)), ((12, 5), (-12, 5)), ((-12, 5), (-12, -5)),
        ((6, -5), (6, -2)), ((-7, 5), (-7, 2))]  # fmt: skip


def test_a_wide_first_fit_takes_out_a_heading_error_the_fine_fit_cannot_reach() -> None:
    """10 degrees off in a hall whose walls are 5-12 m away: every point is 0.9-2 m from its
    wall, beyond the fine fit's 0.3 m pairing; measured: the fine fit alone ends 6.1 degrees
    off with 222 of 740 points matched, a first fit pairing up to 1 m then the fine fit end
    under 0.001 degrees off with all matched."""
    world = walls(HALL)
    window = LineWindow()
    window.add(world)
    scan = body(world[::2], pose2d(0.0, 0.0, 0.0))
    start = pose2d(0.0, 0.0, 10.0)

    def yaw_error(pose: np.ndarray) -> float:
        return abs(math.degrees(math.atan2(pose[1, 0], pose[0, 0])))

    fine = window.refine(scan, start)
    assert yaw_error(fine.pose) > 3.0
    first = window.refine(scan, start, max_distance=1.0)
    both = window.refine(scan, first.pose)
    assert yaw_error(both.pose) < 0.05
    assert np.linalg.norm(both.pose[:2, 3]) < 0.01
    assert both.matched == len(scan)


def test_prior_along_weak_is_the_eigendecomposition_s_answer() -> None:
    # where the closed form shows every eigenvalue clear of the floor, the decomposition is
    # skipped; near the floor (and below) it decides, as it always did
    def by_eigh(information, floor, now, prior):
        values, vectors = np.linalg.eigh(information)
        weak = vectors[:, values <= floor]
        if not weak.shape[1]:
            return now
        start = np.array((prior[0, 3], prior[1, 3], math.atan2(prior[1, 0], prior[0, 0])))
        d = np.asarray(now) - start
        d[2] = math.atan2(math.sin(d[2]), math.cos(d[2]))
        return tuple((np.asarray(now) - weak @ (weak.T @ d)).tolist())

    rng = np.random.default_rng(4)
    prior, now, floor = pose2d(0.3, -0.2, 4.0), (0.5, 0.1, 0.2), 0.1
    for smallest in (0.05, 0.1, 0.1 + 1e-9, 0.1 + 1e-6, 0.11, 0.5):
        axes, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        information = (axes * (smallest, 2.0, 30.0)) @ axes.T
        assert _prior_along_weak(information, floor, now, prior) == by_eigh(
            information, floor, now, prior
        )
    assert _prior_along_weak(np.diag([0.05, 1.0, 1.0]), floor, now, prior) != now
