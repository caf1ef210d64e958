"""Pairing the poses of an estimate with those of a reference before comparing them.

Two modes: by timestamp (TUM files; each estimated pose is matched to the closest reference
pose within ``max_diff`` seconds, one-to-one) and by index (KITTI files, which carry no times:
pose i with pose i).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from slamrt.errors import DataError
from slamrt.io.trajectory import Trajectory

DEFAULT_MAX_DIFF = 0.01


class Association(StrEnum):
    """How estimated and reference poses are paired."""

    TIME = "time"
    INDEX = "index"


@dataclass(frozen=True)
class Matched:
    """Two trajectories of equal length whose poses correspond one to one."""

    estimate: Trajectory
    reference: Trajectory

    def __len__(self) -> int:
        return len(self.estimate)


def associate_by_index(estimate: Trajectory, reference: Trajectory) -> Matched:
    """Pair pose i of ``estimate`` with pose i of ``reference``.

    Raises:
        DataError: the trajectories do not have the same number of poses.
    """
    if len(estimate) != len(reference):
        raise DataError(
            "trajectories matched by index must have the same number of poses: "
            f"estimate has {len(estimate)}, reference {len(reference)}"
        )
    return Matched(estimate, reference)


def associate_by_time(
    estimate: Trajectory, reference: Trajectory, max_diff: float = DEFAULT_MAX_DIFF
) -> Matched:
    """Pair each estimated pose with the closest reference pose in time.

    Pairs further apart than ``max_diff`` seconds are dropped; when two estimated poses want the
    same reference pose, the closer one keeps it. The result is in estimate time order.

    Raises:
        DataError: no pair lies within ``max_diff``.
    """
    if len(reference) == 0 or len(estimate) == 0:
        raise DataError("cannot associate an empty trajectory")
    order = np.argsort(reference.timestamps, kind="stable")
    ref_times = reference.timestamps[order]
    est_times = estimate.timestamps
    right = np.clip(np.searchsorted(ref_times, est_times), 0, len(ref_times) - 1)
    left = np.clip(right - 1, 0, len(ref_times) - 1)
    pick_left = np.abs(est_times - ref_times[left]) <= np.abs(est_times - ref_times[right])
    nearest = np.where(pick_left, left, right)
    diffs = np.abs(est_times - ref_times[nearest])

    taken: set[int] = set()
    keep_est: list[int] = []
    keep_ref: list[int] = []
    for est_index in np.argsort(diffs, kind="stable"):
        if diffs[est_index] > max_diff:
            break
        ref_index = int(nearest[est_index])
        if ref_index in taken:
            continue
        taken.add(ref_index)
        keep_est.append(int(est_index))
        keep_ref.append(int(order[ref_index]))
    if not keep_est:
        raise DataError(
            f"no estimated pose lies within {max_diff} s of a reference pose: check that both "
            "trajectories use the same clock (or raise --max-diff)"
        )
    est_indices = np.array(keep_est)
    ref_indices = np.array(keep_ref)
    in_time_order = np.argsort(est_times[est_indices], kind="stable")
    return Matched(
        estimate.subset(est_indices[in_time_order]),
        reference.subset(ref_indices[in_time_order]),
    )


def associate(
    estimate: Trajectory,
    reference: Trajectory,
    mode: Association,
    max_diff: float = DEFAULT_MAX_DIFF,
) -> Matched:
    """Pair the poses of ``estimate`` and ``reference`` by ``mode``."""
    if mode is Association.INDEX:
        return associate_by_index(estimate, reference)
    return associate_by_time(estimate, reference, max_diff)
