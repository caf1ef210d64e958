"""Robust kernels: costs are continuous, weights are their derivatives, odometry is untouched."""

from __future__ import annotations

import numpy as np
import pytest

from slamrt.posegraph.kernels import Kernel, robust_costs, robust_weights


@pytest.mark.parametrize("name", ["none", "huber", "dcs"])
def test_weight_is_the_derivative_of_the_cost(name: str) -> None:
    k = Kernel.make(name)
    s = np.linspace(0.01, 200.0, 2000)
    eps = 1e-6
    numeric = (k.cost(s + eps) - k.cost(s - eps)) / (2 * eps)
    np.testing.assert_allclose(k.weight(s), numeric, rtol=1e-5, atol=1e-7)


def test_dcs_weight_is_the_squared_scaling_and_bounded_cost() -> None:
    k = Kernel.make("dcs", 10.0)
    s = np.array([1.0, 10.0, 30.0, 1e6])
    np.testing.assert_allclose(k.weight(s), np.minimum(1, 20 / (10 + s)) ** 2)
    assert k.cost(np.array([1e12]))[0] < 30.0  # 3 phi bound: an outlier cannot dominate


def test_kernels_apply_to_loop_edges_only() -> None:
    k = Kernel.make("huber", 1.0)
    s = np.array([100.0, 100.0])
    loop = np.array([False, True])
    assert robust_weights(k, s, loop)[0] == 1.0 and robust_weights(k, s, loop)[1] < 1.0
    assert robust_costs(k, s, loop)[0] == 100.0 and robust_costs(k, s, loop)[1] < 100.0


def test_bad_kernel_names_and_parameters() -> None:
    with pytest.raises(ValueError, match="known: none, huber, dcs"):
        Kernel.make("tukey")
    with pytest.raises(ValueError, match="positive"):
        Kernel.make("dcs", -1.0)
