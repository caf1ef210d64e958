"""The ICP loop shared by point-to-line (2D) and point-to-plane (3D) registration.

:func:`icp` aligns source points (source frame) onto a target with a unit normal per point
(:class:`NormalTarget`), from an initial pose (source in target frame). Each iteration moves
the source by the current pose, pairs every moved point with its nearest target point within
the pairing distance (only target points whose normal is valid), takes a Gauss-Newton step on
the point-to-feature residuals ``(p - q) . n`` with Huber weights, and applies it on the left;
the pairing distance shrinks by 0.7 an iteration down to ``3 inlier_distance``. It stops after
``iterations``, when fewer than ``min_pairs`` points pair, or when the step's translation is
below 0.1 mm and its rotation below 1e-5 rad.

The result (:class:`IcpResult`) says how well the points agree at the end: the *overlap* (share
of the counted source points within ``inlier_distance`` of the target), the RMS residual of
the paired points with a valid normal, and the information of the pose,
``J^T J / n * min(n, information_points) / sigma^2`` over those pairs (zero, and an infinite
RMS, with fewer pairs than degrees of freedom).

What differs between the variants is an :class:`IcpModel`: how points are moved, the residual's
Jacobian in the step's parameters, the pose of a step, and how many pairs an iteration needs
(:mod:`slamrt_plugins.geometry.icp2d`, :mod:`slamrt_plugins.geometry.icp3d`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from scipy.spatial import cKDTree


@dataclass
class IcpResult:
    """An ICP outcome: the pose (source in target frame) and how well the points agree."""

    pose: np.ndarray
    overlap: float
    rmse: float
    inliers: int
    information: np.ndarray
    iterations: int


class NormalTarget(Protocol):
    """Target points with a KD-tree, a unit normal per point and which normals are valid."""

    @property
    def points(self) -> np.ndarray: ...

    @property
    def tree(self) -> cKDTree: ...

    @property
    def normals(self) -> np.ndarray: ...

    @property
    def valid(self) -> np.ndarray: ...


@dataclass(frozen=True)
class IcpModel:
    """What a variant of :func:`icp` supplies.

    Attributes:
        dof: parameters of a step (3: x, y, theta; 6: x, y, z, rx, ry, rz).
        translation_dof: the leading ones that are a translation (the convergence test's split).
        min_pairs: pairs an iteration needs, else the loop stops.
        move: ``(pose, points) -> moved points`` in the target frame.
        jacobian: ``(moved points, normals) -> d residual / d step`` (n, dof).
        update: ``step -> 4x4 pose`` applied on the left of the current pose.
    """

    dof: int
    translation_dof: int
    min_pairs: int
    move: Callable[[np.ndarray, np.ndarray], np.ndarray]
    jacobian: Callable[[np.ndarray, np.ndarray], np.ndarray]
    update: Callable[[np.ndarray], np.ndarray]


def icp(
    model: IcpModel,
    source: np.ndarray,
    target: NormalTarget,
    initial: np.ndarray,
    max_distance: float,
    inlier_distance: float,
    iterations: int,
    huber: float,
    sigma: float,
    information_points: int,
    counted: np.ndarray | None = None,
) -> IcpResult:
    """Align ``source`` onto ``target`` from ``initial`` (see the module docstring).

    Args:
        model: the variant (point motion, Jacobian, step pose, pairs needed).
        source: source points in the source frame, as ``model.move`` takes them.
        target: the target points, normals and tree.
        initial: 4x4 initial pose of the source in the target frame.
        max_distance: pairing distance of the first iteration.
        inlier_distance: a source point within this of the target counts as overlapping.
        iterations: Gauss-Newton iterations at most.
        huber: Huber threshold on the residual, metres.
        sigma: point noise for the information matrix, metres.
        information_points: cap on the number of points the information is scaled by.
        counted: which source points the overlap counts (default: all).
    """
    k = model.translation_dof
    pose = np.asarray(initial, dtype=float).copy()
    distance = max_distance
    done = 0
    # a neighbour the tree does not find has index len(points): pairs with a valid normal in
    # one lookup
    valid = np.append(np.asarray(target.valid, dtype=bool), False)
    ridge = 1e-9 * np.eye(model.dof)
    for _ in range(iterations):
        done += 1
        moved = model.move(pose, source)
        _, idx = target.tree.query(moved, distance_upper_bound=distance)
        ok = valid[idx]
        if np.count_nonzero(ok) < model.min_pairs:
            break
        paired = idx[ok]
        p, n = moved[ok], target.normals[paired]
        r = np.einsum("ij,ij->i", p - target.points[paired], n)
        jac = model.jacobian(p, n)
        size = np.abs(r)
        w = np.where(size <= huber, 1.0, huber / np.maximum(size, 1e-12))
        h = jac.T @ (jac * w[:, None]) + ridge
        step = -np.linalg.solve(h, jac.T @ (w * r))
        pose = model.update(step) @ pose
        distance = max(3.0 * inlier_distance, 0.7 * distance)
        if np.abs(step[:k]).max() < 1e-4 and np.abs(step[k:]).max() < 1e-5:
            break
    moved = model.move(pose, source)
    d, idx = target.tree.query(moved, distance_upper_bound=inlier_distance)
    ok = np.isfinite(d)
    counts = np.ones(len(source), dtype=bool) if counted is None else np.asarray(counted)
    inliers = int((ok & counts).sum())
    overlap = inliers / max(int(counts.sum()), 1)
    good = valid[idx]
    if np.count_nonzero(good) >= model.dof:
        paired = idx[good]
        p, n = moved[good], target.normals[paired]
        r = np.einsum("ij,ij->i", p - target.points[paired], n)
        rmse = float(np.sqrt(np.mean(r**2)))
        jac = model.jacobian(p, n)
        count = len(r)
        information = jac.T @ jac / count * min(count, information_points) / sigma**2
    else:
        rmse, information = float("inf"), np.zeros((model.dof, model.dof))
    return IcpResult(pose, overlap, rmse, inliers, information, done)
