"""Robust kernels for loop-closure edges, applied by iteratively reweighted least squares.

A kernel maps an edge's chi2 ``s = e^T Omega e`` to a cost ``rho(s)`` and a weight
``w(s) = rho'(s)``; each Gauss-Newton step uses ``w * Omega`` as the edge's information.

- ``none``: rho(s) = s.
- ``huber`` (threshold ``k``, on the Mahalanobis distance): rho(s) = s for s <= k^2, else
  2 k sqrt(s) - k^2.
- ``dcs`` (Dynamic Covariance Scaling, Agarwal et al. 2013, ``phi``): the information is scaled
  by ``min(1, 2 phi / (phi + s))^2``, the weight of rho(s) = s for s <= phi, else
  3 phi - 4 phi^2 / (phi + s).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np


class KernelName(StrEnum):
    """Robust kernels the optimizer knows."""

    NONE = "none"
    HUBER = "huber"
    DCS = "dcs"


DEFAULT_PARAMETER = {KernelName.NONE: 0.0, KernelName.HUBER: 1.345, KernelName.DCS: 10.0}


@dataclass(frozen=True)
class Kernel:
    """A robust kernel with its parameter (Huber's ``k`` or DCS's ``phi``)."""

    name: KernelName = KernelName.NONE
    parameter: float = 0.0

    @classmethod
    def make(cls, name: str | KernelName, parameter: float | None = None) -> Kernel:
        """A kernel by name; ``parameter`` defaults to Huber 1.345, DCS 10."""
        try:
            kn = KernelName(name)
        except ValueError:
            known = ", ".join(k.value for k in KernelName)
            raise ValueError(f"unknown kernel {name!r}; known: {known}") from None
        p = DEFAULT_PARAMETER[kn] if parameter is None else float(parameter)
        if kn != KernelName.NONE and p <= 0:
            raise ValueError(f"{kn.value} kernel parameter must be positive, got {p}")
        return cls(kn, p)

    def cost(self, s: np.ndarray) -> np.ndarray:
        """rho(s) for chi2 values ``s``."""
        if self.name == KernelName.HUBER:
            k = self.parameter
            return np.where(s <= k * k, s, 2 * k * np.sqrt(np.maximum(s, 0)) - k * k)
        if self.name == KernelName.DCS:
            phi = self.parameter
            return np.where(s <= phi, s, 3 * phi - 4 * phi * phi / (phi + s))
        return s

    def weight(self, s: np.ndarray) -> np.ndarray:
        """rho'(s): the factor on each edge's information."""
        if self.name == KernelName.HUBER:
            k = self.parameter
            return np.where(s <= k * k, 1.0, k / np.sqrt(np.maximum(s, k * k)))
        if self.name == KernelName.DCS:
            phi = self.parameter
            return np.minimum(1.0, 2 * phi / (phi + s)) ** 2
        return np.ones_like(s)


def robust_costs(kernel: Kernel, s: np.ndarray, loop: np.ndarray) -> np.ndarray:
    """Per-edge cost: the kernel on loop edges, plain chi2 on the others."""
    if kernel.name == KernelName.NONE:
        return s
    return np.where(loop, kernel.cost(s), s)


def robust_weights(kernel: Kernel, s: np.ndarray, loop: np.ndarray) -> np.ndarray:
    """Per-edge IRLS weights: the kernel's on loop edges, 1 on the others."""
    if kernel.name == KernelName.NONE:
        return np.ones_like(s)
    return np.where(loop, kernel.weight(s), 1.0)
