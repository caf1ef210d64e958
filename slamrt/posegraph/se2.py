"""SE(2) operations, vectorized over a leading batch axis.

A pose is (theta (m,), t (m, 2)). Tangent vectors are ordered (x, y, theta) as in gtsam's
``Pose2`` and g2o's ``EDGE_SE2``: ``Exp(vx, vy, w) = (w, V(w) v)``. Perturbations are on the
right: ``X <- X Exp(delta)``.
"""

from __future__ import annotations

import numpy as np

_SMALL = 1e-5


def wrap(theta: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-pi, pi)."""
    return (theta + np.pi) % (2 * np.pi) - np.pi


def rot(theta: np.ndarray) -> np.ndarray:
    """Rotation matrices (m, 2, 2)."""
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def rotate(theta: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R(theta) @ v for each row."""
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1]], axis=1)


def between(th_a: np.ndarray, t_a: np.ndarray, th_b: np.ndarray, t_b: np.ndarray):
    """A^-1 B for pose batches A and B."""
    return wrap(th_b - th_a), rotate(-th_a, t_b - t_a)


def compose(th_a: np.ndarray, t_a: np.ndarray, th_b: np.ndarray, t_b: np.ndarray):
    """A B for pose batches A and B."""
    return wrap(th_a + th_b), t_a + rotate(th_a, t_b)


def _coeffs(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """sin(w)/w and (1 - cos(w))/w, with their series near 0."""
    small = np.abs(w) < _SMALL
    ws = np.where(small, 1.0, w)
    a = np.where(small, 1 - w**2 / 6, np.sin(ws) / ws)
    b = np.where(small, w / 2 - w**3 / 24, (1 - np.cos(ws)) / ws)
    return a, b


def log(theta: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Tangent vectors (m, 3) = (vx, vy, w) of poses."""
    w = wrap(theta)
    a, b = _coeffs(w)
    det = a * a + b * b
    vx = (a * t[:, 0] + b * t[:, 1]) / det
    vy = (-b * t[:, 0] + a * t[:, 1]) / det
    return np.stack([vx, vy, w], axis=1)


def exp(xi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Poses (theta, t) of tangent vectors (m, 3)."""
    w = xi[:, 2]
    a, b = _coeffs(w)
    tx = a * xi[:, 0] - b * xi[:, 1]
    ty = b * xi[:, 0] + a * xi[:, 1]
    return w, np.stack([tx, ty], axis=1)


def right_jacobian_inv(xi: np.ndarray) -> np.ndarray:
    """Inverse right Jacobians (m, 3, 3): d Log(X Exp(d)) / d d at X = Exp(xi)."""
    vx, vy, w = xi[:, 0], xi[:, 1], xi[:, 2]
    small = np.abs(w) < _SMALL
    ws = np.where(small, 1.0, w)
    a, b = _coeffs(w)
    c = np.cos(ws)
    # Right Jacobian J = [[a, b, px], [-b, a, py], [0, 0, 1]].
    px = np.where(small, vx * w / 6 - vy / 2, (w * vx - vy + vy * c - vx * np.sin(ws)) / ws**2)
    py = np.where(small, vx / 2 + vy * w / 6, (vx + w * vy - vx * c - vy * np.sin(ws)) / ws**2)
    det = a * a + b * b
    ia, ib = a / det, b / det  # inverse of [[a, b], [-b, a]] is [[ia, -ib], [ib, ia]]
    out = np.zeros((xi.shape[0], 3, 3))
    out[:, 0, 0], out[:, 0, 1] = ia, -ib
    out[:, 1, 0], out[:, 1, 1] = ib, ia
    out[:, 0, 2] = -(ia * px - ib * py)
    out[:, 1, 2] = -(ib * px + ia * py)
    out[:, 2, 2] = 1.0
    return out


def adjoint(theta: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Adjoint matrices (m, 3, 3) in (x, y, theta) order."""
    out = np.zeros((theta.shape[0], 3, 3))
    out[:, :2, :2] = rot(theta)
    out[:, 0, 2] = t[:, 1]
    out[:, 1, 2] = -t[:, 0]
    out[:, 2, 2] = 1.0
    return out


def to_matrix(theta: float, x: float, y: float) -> np.ndarray:
    """A 4x4 homogeneous matrix of one planar pose (z = 0)."""
    m = np.eye(4)
    c, s = np.cos(theta), np.sin(theta)
    m[:2, :2] = [[c, -s], [s, c]]
    m[0, 3], m[1, 3] = x, y
    return m


def from_matrices(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(theta, t) of 4x4 matrices (m, 4, 4), ignoring z, roll and pitch."""
    return np.arctan2(m[:, 1, 0], m[:, 0, 0]), m[:, :2, 3].copy()
