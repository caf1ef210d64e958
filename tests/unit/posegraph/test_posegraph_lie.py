"""SE(2) and SE(3) helpers: exp/log round trips and analytic Jacobians vs finite differences."""

from __future__ import annotations

import numpy as np

from slamrt.posegraph import se2, se3


def test_se3_exp_log_round_trip() -> None:
    rng = np.random.default_rng(0)
    xi = rng.normal(size=(50, 6))
    xi[:5, :3] *= 1e-7
    xi[5:10, :3] = xi[5:10, :3] / np.linalg.norm(xi[5:10, :3], axis=1, keepdims=True) * 3.1
    r, t = se3.se3_exp(xi)
    np.testing.assert_allclose(se3.se3_log(r, t), xi, atol=1e-6)


def test_se3_quaternion_round_trip() -> None:
    rng = np.random.default_rng(1)
    q = rng.normal(size=(100, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q *= np.sign(q[:, 3:])
    np.testing.assert_allclose(se3.matrix_to_quat(se3.quat_to_matrix(q)), q, atol=1e-12)


def test_se3_right_jacobian_inverse_matches_finite_differences() -> None:
    rng = np.random.default_rng(2)
    xi = rng.normal(size=(8, 6))
    xi[0, :3] = 1e-8
    r, t = se3.se3_exp(xi)
    analytic = se3.se3_right_jacobian_inv(xi)
    eps = 1e-6
    for k in range(6):
        d = np.zeros((8, 6))
        d[:, k] = eps
        dr, dt = se3.se3_exp(d)
        r2 = r @ dr
        t2 = t + np.einsum("mij,mj->mi", r, dt)
        num = (se3.se3_log(r2, t2) - xi) / eps
        np.testing.assert_allclose(analytic[:, :, k], num, atol=1e-4)


def test_se2_exp_log_and_jacobian() -> None:
    rng = np.random.default_rng(3)
    xi = rng.normal(size=(8, 3))
    xi[0, 2] = 1e-9
    th, t = se2.exp(xi)
    np.testing.assert_allclose(se2.log(th, t), xi, atol=1e-9)
    analytic = se2.right_jacobian_inv(xi)
    eps = 1e-6
    for k in range(3):
        d = np.zeros((8, 3))
        d[:, k] = eps
        dth, dt = se2.exp(d)
        th2, t2 = se2.compose(th, t, dth, dt)
        num = (se2.log(th2, t2) - xi) / eps
        np.testing.assert_allclose(analytic[:, :, k], num, atol=1e-4)
