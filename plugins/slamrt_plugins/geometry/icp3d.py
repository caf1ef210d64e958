"""Point-to-plane ICP and 6-dof cycle consistency, to verify 3D loop-closure candidates.

The 3D counterparts of :mod:`slamrt_plugins.geometry.icp2d` and
:mod:`slamrt_plugins.loops.consistency`
(which work in the plane):

* :class:`PlaneTarget`: target points (N, 3) with a KD-tree and a unit normal per point (PCA
  of its neighbours; points whose neighbourhood is not flat are not used as planes);
* :func:`icp_point_to_plane`: aligns source points (source frame) onto a target from an
  initial pose (source in target frame): the iterations of
  :func:`slamrt_plugins.geometry.icp.icp` on point-to-plane residuals, a step being
  (x, y, z, rx, ry, rz), the pairing distance shrinking from ``max_distance`` to
  ``3 inlier_distance``;
* the *overlap* of a fit counts only the source's *structure* points (those whose own normal
  is not vertical: walls, poles, objects), because the ground plane pairs within any inlier
  distance whatever the horizontal error, so it would vouch for a wrong fit on any flat floor;
* information: ``J^T J / n * min(n, information_points) / sigma^2`` on (x, y, z, rx, ry, rz)
  for a perturbation of the source pose on the left in the target frame, which is (up to
  sign) the right perturbation of ``measurement = pose^-1``: the graph's 6x6 order;
* :func:`chi2_6`, :class:`ChainNoise3D`: the error of a cycle as (translation, rotation
  vector: :func:`slamrt_plugins.geometry.lie.log6`) and its covariance from the travel of the
  chains, as the planar model of :class:`slamrt_plugins.loops.consistency.ChainNoise` with
  every axis.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from kiss_icp.voxelization import voxel_down_sample
from scipy.spatial import cKDTree

from slamrt_plugins.geometry.icp import IcpModel, IcpResult, icp
from slamrt_plugins.geometry.lie import log6, so3, transform
from slamrt_plugins.loops.consistency import cycle_variances


def voxel_thin(points: np.ndarray, voxel: float) -> np.ndarray:
    """One point per ``voxel`` cube (N, 3)."""
    pts = np.ascontiguousarray(np.asarray(points, dtype=np.float64)[:, :3])
    if len(pts) == 0:
        return pts
    return np.asarray(voxel_down_sample(pts, voxel), dtype=np.float64)


def normals_of(points: np.ndarray, tree: cKDTree, neighbours: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals (N, 3) by PCA of ``neighbours`` nearest points, and the flatness ratio."""
    k = min(neighbours, len(points))
    _, index = tree.query(points, k=k)
    index = np.asarray(index).reshape(len(points), -1)
    nb = points[index] - points[index].mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", nb, nb) / max(k, 1)
    values, vectors = np.linalg.eigh(cov)
    flat = values[:, 0] / np.maximum(values[:, 1], 1e-12)
    return vectors[:, :, 0], flat


class PlaneTarget:
    """Target points (x, y, z) with a KD-tree, unit normals and which of them are planar."""

    def __init__(self, points: np.ndarray, neighbours: int = 10, max_flatness: float = 0.3):
        self.xyz = np.asarray(points, dtype=float)[:, :3]
        self.tree = cKDTree(self.xyz)
        self.normals, flat = normals_of(self.xyz, self.tree, neighbours)
        self.valid = (flat < max_flatness) & (len(self.xyz) >= 3)

    @property
    def points(self) -> np.ndarray:
        """The target points (N, 3)."""
        return self.xyz


def structure_mask(
    points: np.ndarray, max_vertical: float = 0.8, neighbours: int = 10
) -> np.ndarray:
    """Which points (own frame, z up) are not on horizontal surfaces (|normal z| below)."""
    pts = np.asarray(points, dtype=float)[:, :3]
    if len(pts) < 3:
        return np.zeros(len(pts), dtype=bool)
    normals, _ = normals_of(pts, cKDTree(pts), neighbours)
    return np.abs(normals[:, 2]) < max_vertical


def _plane_jacobian(p: np.ndarray, n: np.ndarray) -> np.ndarray:
    """d residual / d (x, y, z, rx, ry, rz) of point-to-plane residuals, on the left."""
    return np.hstack([n, np.cross(p, n)])


def _se3_step(step: np.ndarray) -> np.ndarray:
    update = np.eye(4)
    update[:3, :3], update[:3, 3] = so3(step[3:]), step[:3]
    return update


POINT_TO_PLANE = IcpModel(
    dof=6,
    translation_dof=3,
    min_pairs=20,
    move=transform,
    jacobian=_plane_jacobian,
    update=_se3_step,
)


def icp_point_to_plane(
    source: np.ndarray,
    target: PlaneTarget,
    initial: np.ndarray,
    max_distance: float = 1.0,
    inlier_distance: float = 0.15,
    iterations: int = 30,
    huber: float = 0.1,
    sigma: float = 0.05,
    information_points: int = 100,
    structure: np.ndarray | None = None,
) -> IcpResult:
    """Align ``source`` (N, 3) onto ``target`` starting at ``initial`` (source in target frame).

    Args:
        source: source points in the source frame.
        target: the target points, normals and tree.
        initial: 4x4 initial pose of the source in the target frame.
        max_distance: pairing distance of the first iteration (shrinks to ``3 inlier_distance``).
        inlier_distance: a source point within this of the target counts as overlapping.
        iterations: Gauss-Newton iterations at most.
        huber: Huber threshold on the point-to-plane residual, metres.
        sigma: point noise for the information matrix, metres.
        information_points: cap on the number of points the information is scaled by.
        structure: which source points the overlap counts (default: all).
    """
    xyz = np.asarray(source, dtype=float)[:, :3]
    return icp(
        POINT_TO_PLANE,
        xyz,
        target,
        initial,
        max_distance,
        inlier_distance,
        iterations,
        huber,
        sigma,
        information_points,
        structure,
    )


@dataclass(frozen=True)
class ChainNoise3D:
    """Uncertainty of relative poses read from a 3D graph (per axis, as the planar model)."""

    translation_per_metre: float = 0.05**2
    rotation_per_metre: float = np.radians(0.5) ** 2
    closure_translation: float = 0.05
    closure_rotation: float = np.radians(1.0)

    def covariance(self, travel: float, lever: float, closures: int) -> np.ndarray:
        """Covariance (6x6) of a cycle error over ``travel`` metres with ``closures`` closures."""
        rot = self.rotation_per_metre * travel + closures * self.closure_rotation**2
        trans = self.translation_per_metre * travel + closures * self.closure_translation**2
        trans += rot * lever**2
        return np.diag([trans] * 3 + [rot] * 3)

    def cycle_covariance(self, chains: Sequence[tuple[float, float]], closures: int) -> np.ndarray:
        """Covariance (6x6) of a cycle of graph chains, (travel, span) each, and ``closures``
        closures: each chain's rotation drift on its own lever, as
        :meth:`slamrt_plugins.loops.consistency.ChainNoise.cycle_covariance`."""
        trans, rot = cycle_variances(self, chains, closures)
        return np.diag([trans] * 3 + [rot] * 3)


def chi2_6(error: np.ndarray, covariance: np.ndarray) -> float:
    """Mahalanobis square of the 6-dof ``error`` pose (4x4) under ``covariance``."""
    e = log6(error)
    return float(e @ np.linalg.solve(covariance, e))
