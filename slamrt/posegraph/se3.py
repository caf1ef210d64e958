"""SO(3) and SE(3) operations, vectorized over a leading batch axis.

Tangent vectors of SE(3) are ordered (rotation, translation) = (w, v), as in gtsam's ``Pose3``:
``Exp(w, v) = (exp(w), V(w) v)``. Perturbations are on the right: ``X <- X Exp(delta)``.
Every function takes arrays of shape (m, 3) / (m, 3, 3) and returns arrays of the same batch size.
"""

from __future__ import annotations

import numpy as np

_SMALL = 1e-5


def hat(w: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrices (m, 3, 3) of vectors (m, 3)."""
    out = np.zeros(w.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -w[..., 2], w[..., 1]
    out[..., 1, 0], out[..., 1, 2] = w[..., 2], -w[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -w[..., 1], w[..., 0]
    return out


def _theta(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    theta = np.linalg.norm(w, axis=-1)
    small = theta < _SMALL
    return theta, small


def so3_exp(w: np.ndarray) -> np.ndarray:
    """Rotation matrices exp(hat(w)) by Rodrigues' formula."""
    theta, small = _theta(w)
    t = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta**2 / 6.0, np.sin(t) / t)
    b = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(t)) / t**2)
    k = hat(w)
    return np.eye(3) + a[:, None, None] * k + b[:, None, None] * (k @ k)


def matrix_to_quat(r: np.ndarray) -> np.ndarray:
    """Unit quaternions (m, 4) as (x, y, z, w) with w >= 0, from rotation matrices (Shepperd)."""
    m = r.shape[0]
    tr = np.trace(r, axis1=1, axis2=2)
    diag = np.stack([r[:, 0, 0], r[:, 1, 1], r[:, 2, 2], tr], axis=1)
    case = np.argmax(diag, axis=1)
    q = np.empty((m, 4))
    for c in range(4):
        s = case == c
        if not np.any(s):
            continue
        rr = r[s]
        if c == 3:
            w = 0.5 * np.sqrt(np.maximum(1.0 + tr[s], 1e-300))
            f = 0.25 / w
            q[s] = np.stack(
                [
                    (rr[:, 2, 1] - rr[:, 1, 2]) * f,
                    (rr[:, 0, 2] - rr[:, 2, 0]) * f,
                    (rr[:, 1, 0] - rr[:, 0, 1]) * f,
                    w,
                ],
                axis=1,
            )
        else:
            i, j, k = c, (c + 1) % 3, (c + 2) % 3
            v = 0.5 * np.sqrt(np.maximum(1.0 + 2.0 * rr[:, i, i] - tr[s], 1e-300))
            f = 0.25 / v
            out = np.empty((rr.shape[0], 4))
            out[:, i] = v
            out[:, j] = (rr[:, j, i] + rr[:, i, j]) * f
            out[:, k] = (rr[:, k, i] + rr[:, i, k]) * f
            out[:, 3] = (rr[:, k, j] - rr[:, j, k]) * f
            q[s] = out
    q *= np.where(q[:, 3] < 0, -1.0, 1.0)[:, None]
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices from quaternions (m, 4) ordered (x, y, z, w); normalizes them first."""
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    x, y, z, w = q.T
    r = np.empty((q.shape[0], 3, 3))
    r[:, 0, 0] = 1 - 2 * (y * y + z * z)
    r[:, 0, 1] = 2 * (x * y - z * w)
    r[:, 0, 2] = 2 * (x * z + y * w)
    r[:, 1, 0] = 2 * (x * y + z * w)
    r[:, 1, 1] = 1 - 2 * (x * x + z * z)
    r[:, 1, 2] = 2 * (y * z - x * w)
    r[:, 2, 0] = 2 * (x * z - y * w)
    r[:, 2, 1] = 2 * (y * z + x * w)
    r[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def so3_log(r: np.ndarray) -> np.ndarray:
    """Rotation vectors (m, 3) of rotation matrices, robust near 0 and pi (via quaternions)."""
    q = matrix_to_quat(r)
    n = np.linalg.norm(q[:, :3], axis=1)
    angle = 2.0 * np.arctan2(n, q[:, 3])
    small = n < 1e-12
    scale = np.where(small, 2.0 / np.maximum(q[:, 3], 1e-300), angle / np.where(small, 1.0, n))
    return q[:, :3] * scale[:, None]


def so3_left_jacobian_inv(w: np.ndarray) -> np.ndarray:
    """Inverse left Jacobian of SO(3); also ``V(w)^-1`` of the SE(3) exponential."""
    theta, small = _theta(w)
    t = np.where(small, 1.0, theta)
    c = np.where(
        small, 1.0 / 12.0 + theta**2 / 720.0, 1.0 / t**2 - (1 + np.cos(t)) / (2 * t * np.sin(t))
    )
    k = hat(w)
    return np.eye(3) - 0.5 * k + c[:, None, None] * (k @ k)


def so3_left_jacobian(w: np.ndarray) -> np.ndarray:
    """Left Jacobian of SO(3); equals ``V(w)`` of the SE(3) exponential."""
    theta, small = _theta(w)
    t = np.where(small, 1.0, theta)
    a = np.where(small, 0.5 - theta**2 / 24.0, (1 - np.cos(t)) / t**2)
    b = np.where(small, 1.0 / 6.0 - theta**2 / 120.0, (t - np.sin(t)) / t**3)
    k = hat(w)
    return np.eye(3) + a[:, None, None] * k + b[:, None, None] * (k @ k)


def se3_log(r: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Tangent vectors (m, 6) = (w, v) of poses (r, t)."""
    w = so3_log(r)
    v = np.einsum("mij,mj->mi", so3_left_jacobian_inv(w), t)
    return np.concatenate([w, v], axis=1)


def se3_exp(xi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Poses (r, t) of tangent vectors (m, 6) = (w, v)."""
    w, v = xi[:, :3], xi[:, 3:]
    return so3_exp(w), np.einsum("mij,mj->mi", so3_left_jacobian(w), v)


def _q_matrix(w: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Barfoot's Q(v, w): the off-diagonal block of SE(3)'s left Jacobian.

    With W = hat(w), V = hat(v), s = w.v and theta = |w|, the products of Barfoot's series
    reduce to outer products (WV = v w^T - s I, WVW = -s W, W^2 = w w^T - theta^2 I), so
    ``Q = a (v w^T + w v^T - 2 s I - s W) + b (2 s W - theta^2 V) - 2 c s W^2 + V / 2``.
    """
    theta, small = _theta(w)
    t = np.where(small, 1.0, theta)
    th2 = theta**2
    sin, cos = np.sin(t), np.cos(t)
    a = np.where(small, 1 / 6 - th2 / 120, (t - sin) / t**3)
    b = np.where(small, 1 / 24 - th2 / 720, (t**2 + 2 * cos - 2) / (2 * t**4))
    c = np.where(small, 1 / 120 - th2 / 2520, (2 * t - 3 * sin + t * cos) / (2 * t**5))
    s = np.einsum("mi,mi->m", w, v)
    wv = w[:, :, None] * v[:, None, :]
    out = a[:, None, None] * (wv + np.swapaxes(wv, 1, 2))
    out -= (2 * c * s)[:, None, None] * (w[:, :, None] * w[:, None, :])
    diag = np.arange(3)
    out[:, diag, diag] += (2 * s * (c * th2 - a))[:, None]
    out += (0.5 - b * th2)[:, None, None] * hat(v) + (s * (2 * b - a))[:, None, None] * hat(w)
    return out


def se3_right_jacobian_inv(xi: np.ndarray) -> np.ndarray:
    """Inverse right Jacobians (m, 6, 6) of SE(3) in (w, v) order: d Log(X Exp(d)) / d d."""
    w, v = -xi[:, :3], -xi[:, 3:]  # J_r(xi) = J_l(-xi)
    jinv = so3_left_jacobian_inv(w)
    out = np.zeros((xi.shape[0], 6, 6))
    out[:, :3, :3] = jinv
    out[:, 3:, 3:] = jinv
    out[:, 3:, :3] = -jinv @ _q_matrix(w, v) @ jinv
    return out


def se3_adjoint(r: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Adjoint matrices (m, 6, 6) of poses (r, t) in (w, v) order."""
    out = np.zeros((r.shape[0], 6, 6))
    out[:, :3, :3] = r
    out[:, 3:, 3:] = r
    out[:, 3:, :3] = hat(t) @ r
    return out


def project_to_so3(m: np.ndarray) -> np.ndarray:
    """The nearest rotation matrices (Frobenius norm) to 3x3 matrices (m, 3, 3)."""
    u, _, vt = np.linalg.svd(m)
    d = np.sign(np.linalg.det(u @ vt))
    u[:, :, 2] *= d[:, None]
    return u @ vt
