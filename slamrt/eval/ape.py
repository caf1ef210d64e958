"""Absolute trajectory error (ATE, evo's APE w.r.t. the translation part).

The estimate is first aligned to the reference on the matched positions (Umeyama: ``se3``
without scale, ``sim3`` with scale, or ``none``), then each error is the distance between an
aligned estimated position and its reference position. These are evo's ``evo_ape`` conventions
(``-a`` for se3, ``-as`` for sim3, translation part by default).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from slamrt.eval.association import DEFAULT_MAX_DIFF, Association, associate
from slamrt.eval.geometry import Similarity, umeyama
from slamrt.eval.stats import ErrorStats
from slamrt.io.trajectory import Trajectory


class Alignment(StrEnum):
    """How the estimate is aligned to the reference before the absolute error is taken."""

    SE3 = "se3"
    SIM3 = "sim3"
    NONE = "none"


@dataclass(frozen=True)
class ApeResult:
    """The outcome of :func:`ape`.

    Attributes:
        stats: statistics of ``errors``.
        errors: (K,) position error of each matched pose, metres.
        timestamps: (K,) estimate times of the matched poses.
        alignment: the alignment mode used.
        transform: the similarity applied to the estimate (identity for ``none``).
    """

    stats: ErrorStats
    errors: np.ndarray
    timestamps: np.ndarray
    alignment: Alignment
    transform: Similarity

    def to_dict(self) -> dict[str, float | int]:
        """The JSON form: ``rmse``, ``mean``, ``median``, ``std``, ``max``, ``min``, ``count``."""
        return self.stats.to_dict()


def align(estimate: Trajectory, reference: Trajectory, alignment: Alignment) -> Similarity:
    """The similarity that best maps matched estimated positions onto reference positions."""
    if alignment is Alignment.NONE:
        return Similarity.identity()
    return umeyama(estimate.positions, reference.positions, with_scale=alignment is Alignment.SIM3)


def ape(
    estimate: Trajectory,
    reference: Trajectory,
    *,
    alignment: Alignment = Alignment.SE3,
    association: Association = Association.TIME,
    max_diff: float = DEFAULT_MAX_DIFF,
) -> ApeResult:
    """Absolute trajectory error of ``estimate`` against ``reference`` (translation part).

    Args:
        estimate: the trajectory under test.
        reference: the ground truth.
        alignment: se3 (Umeyama, no scale), sim3 (with scale) or none.
        association: pair poses by timestamp or by index.
        max_diff: largest time difference (s) of a pair when associating by time.

    Raises:
        DataError: the poses cannot be paired or aligned.
    """
    matched = associate(estimate, reference, association, max_diff)
    transform = align(matched.estimate, matched.reference, alignment)
    aligned = transform.apply(matched.estimate.poses)
    errors = np.linalg.norm(aligned[:, :3, 3] - matched.reference.positions, axis=1)
    return ApeResult(
        stats=ErrorStats.from_errors(errors),
        errors=errors,
        timestamps=matched.estimate.timestamps,
        alignment=alignment,
        transform=transform,
    )
