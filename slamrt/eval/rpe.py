"""Relative pose error (RPE w.r.t. the translation part), with evo's conventions.

Pose pairs (i, j) are picked on one trajectory (the estimate by default, as ``evo_rpe`` does):

* ``frames``: consecutive pairs ``(0, d), (d, 2d), ...`` for a delta of ``d`` frames;
* ``meters``: walking along the path, a pose is kept each time the distance travelled since the
  last kept pose reaches ``delta`` metres; pairs are consecutive kept poses.

For a pair, ``E = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j)`` with Q the reference and P the estimate, and the
error is the norm of the translation of ``E`` (TUM RGB-D notation, Sturm et al. 2012).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from slamrt.errors import DataError
from slamrt.eval.ape import Alignment, align
from slamrt.eval.association import DEFAULT_MAX_DIFF, Association, associate
from slamrt.eval.geometry import relative
from slamrt.eval.stats import ErrorStats
from slamrt.io.trajectory import Trajectory


class DeltaUnit(StrEnum):
    """The unit of the RPE pair spacing."""

    FRAMES = "frames"
    METERS = "meters"


@dataclass(frozen=True)
class RpeResult:
    """The outcome of :func:`rpe`.

    Attributes:
        stats: statistics of ``errors``.
        errors: (K,) translation error of each pair, metres.
        pairs: (K, 2) indices of the pairs in the matched trajectories.
        delta: the pair spacing.
        unit: the unit of ``delta``.
    """

    stats: ErrorStats
    errors: np.ndarray
    pairs: np.ndarray
    delta: float
    unit: DeltaUnit

    def to_dict(self) -> dict[str, float | int]:
        """The JSON form: ``rmse``, ``mean``, ``median``, ``std``, ``max``, ``min``, ``count``."""
        return self.stats.to_dict()


def pairs_by_frames(count: int, delta: int) -> np.ndarray:
    """Consecutive index pairs ``delta`` frames apart among ``count`` poses."""
    kept = np.arange(0, count, delta)
    return np.stack([kept[:-1], kept[1:]], axis=1) if len(kept) > 1 else np.empty((0, 2), int)


def pairs_by_path(positions: np.ndarray, delta: float) -> np.ndarray:
    """Consecutive index pairs about ``delta`` metres of travelled path apart."""
    steps = np.linalg.norm(np.diff(positions, axis=0), axis=1)
    kept: list[int] = []
    travelled = 0.0
    for index, step in enumerate(steps, start=1):
        travelled += float(step)
        if travelled >= delta:
            kept.append(index)
            travelled = 0.0
    if len(kept) < 2:
        return np.empty((0, 2), dtype=int)
    return np.stack([kept[:-1], kept[1:]], axis=1)


def rpe(
    estimate: Trajectory,
    reference: Trajectory,
    *,
    delta: float = 1,
    unit: DeltaUnit = DeltaUnit.FRAMES,
    alignment: Alignment = Alignment.NONE,
    association: Association = Association.TIME,
    max_diff: float = DEFAULT_MAX_DIFF,
    pairs_from_reference: bool = False,
) -> RpeResult:
    """Relative pose error of ``estimate`` against ``reference`` (translation part).

    Args:
        estimate: the trajectory under test.
        reference: the ground truth.
        delta: the pair spacing (a positive whole number for frames).
        unit: frames or metres of travelled path.
        alignment: optional alignment of the estimate first (only ``sim3`` changes the result:
            it rescales the estimate).
        association: pair poses by timestamp or by index.
        max_diff: largest time difference (s) of a pair when associating by time.
        pairs_from_reference: pick the pairs on the reference path instead of the estimate.

    Raises:
        DataError: bad delta, the poses cannot be paired, or no pair results.
    """
    if delta <= 0 or (unit is DeltaUnit.FRAMES and float(delta) != int(delta)):
        raise DataError(f"RPE delta must be a positive number (whole for frames), got {delta}")
    matched = associate(estimate, reference, association, max_diff)
    est_poses = align(matched.estimate, matched.reference, alignment).apply(matched.estimate.poses)
    ref_poses = matched.reference.poses
    picker = ref_poses if pairs_from_reference else est_poses
    if unit is DeltaUnit.FRAMES:
        pairs = pairs_by_frames(len(picker), int(delta))
    else:
        pairs = pairs_by_path(picker[:, :3, 3], float(delta))
    if len(pairs) == 0:
        raise DataError(
            f"RPE delta {delta} {unit.value} yields no pose pairs among {len(matched)} matched "
            "poses: use a smaller delta"
        )
    first, second = pairs[:, 0], pairs[:, 1]
    ref_rel = relative(ref_poses[first], ref_poses[second])
    est_rel = relative(est_poses[first], est_poses[second])
    error_poses = relative(ref_rel, est_rel)
    errors = np.linalg.norm(error_poses[:, :3, 3], axis=1)
    return RpeResult(
        stats=ErrorStats.from_errors(errors),
        errors=errors,
        pairs=pairs,
        delta=float(delta),
        unit=unit,
    )
