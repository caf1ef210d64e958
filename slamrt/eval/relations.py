"""The relations metric of Kümmerle et al. 2009 ("On measuring the accuracy of SLAM algorithms").

For each relation ``(t1, t2, delta_rel)`` the estimated relative pose is
``delta_est = P(t1)^-1 P(t2)`` and the error pose is ``E = delta_rel^-1 delta_est``; the
translational error is ``|translation(E)|`` (m), the rotational one ``|angle(E)|`` (deg).
Means and (population) standard deviations are reported over the relations used.

Looking up the estimated pose at a relation time ``t`` (after subtracting the time offset):

* exact: an estimated pose lies within ``tolerance`` seconds of ``t``; that pose is used.
* between two estimated poses, with an odometry trajectory given: the nearest estimated pose
  composed with the odometry increment from its time to ``t`` ("poses composed with odometry").
* between two estimated poses otherwise (or where the odometry does not cover the times): the
  neighbouring poses interpolated, linear in translation and slerp in rotation.
* outside the estimated time span (beyond ``tolerance``): the relation is skipped and counted.

Exactly matched relations (both ends exact) are split into local (``|t2 - t1| <`` 60 s) and loop
(the rest) ones, the split used to compare incremental accuracy with loop closing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from slamrt.eval.geometry import interpolate, invert, relative, rotation_angle
from slamrt.eval.stats import mean_or_nan, std_or_nan
from slamrt.io.relations import Relations
from slamrt.io.trajectory import Trajectory

DEFAULT_TOLERANCE = 0.006
DEFAULT_LOCAL_SECONDS = 60.0
INTEL_TIME_OFFSET = 976052857.337530


class Lookup(StrEnum):
    """How an estimated pose at a relation time was found."""

    EXACT = "exact"
    ODOMETRY = "odometry"
    INTERPOLATED = "interpolated"


class PoseLookup:
    """Estimated poses at arbitrary times of a trajectory (see the module docstring)."""

    def __init__(
        self,
        estimate: Trajectory,
        tolerance: float = DEFAULT_TOLERANCE,
        odometry: Trajectory | None = None,
    ) -> None:
        order = np.argsort(estimate.timestamps, kind="stable")
        self._times = estimate.timestamps[order]
        self._poses = estimate.poses[order]
        self._tolerance = tolerance
        self._odometry = None
        if odometry is not None and len(odometry) > 1:
            odo_order = np.argsort(odometry.timestamps, kind="stable")
            self._odometry = (odometry.timestamps[odo_order], odometry.poses[odo_order])

    def at(self, t: float) -> tuple[np.ndarray, Lookup] | None:
        """The estimated pose at time ``t`` and how it was found, or None outside the span."""
        times = self._times
        if len(times) == 0 or t < times[0] - self._tolerance or t > times[-1] + self._tolerance:
            return None
        right = int(np.clip(np.searchsorted(times, t), 0, len(times) - 1))
        left = max(right - 1, 0)
        nearest = left if abs(t - times[left]) <= abs(t - times[right]) else right
        if abs(t - times[nearest]) <= self._tolerance:
            return self._poses[nearest], Lookup.EXACT
        if self._odometry is not None:
            start = _pose_at(*self._odometry, float(times[nearest]))
            end = _pose_at(*self._odometry, t)
            if start is not None and end is not None:
                return self._poses[nearest] @ relative(start, end), Lookup.ODOMETRY
        fraction = (t - times[left]) / (times[right] - times[left])
        return interpolate(self._poses[left], self._poses[right], fraction), Lookup.INTERPOLATED


def _pose_at(times: np.ndarray, poses: np.ndarray, t: float) -> np.ndarray | None:
    """Pose interpolated at ``t`` in a sorted trajectory, None outside its span."""
    if t < times[0] or t > times[-1]:
        return None
    right = int(np.clip(np.searchsorted(times, t), 1, len(times) - 1))
    left = right - 1
    span = times[right] - times[left]
    fraction = 0.0 if span <= 0 else (t - times[left]) / span
    return interpolate(poses[left], poses[right], fraction)


@dataclass(frozen=True)
class RelationsResult:
    """Scores of an estimate on a relations file (means in m and deg; NaN when empty).

    The per-relation arrays cover the used relations only, in file order.
    """

    trans_mean: float
    trans_std: float
    rot_mean_deg: float
    rot_std_deg: float
    count: int
    exact_trans_mean: float
    exact_rot_mean_deg: float
    exact_count: int
    local_trans_mean: float
    local_count: int
    loop_trans_mean: float
    loop_count: int
    skipped: int
    trans_errors: np.ndarray
    rot_errors_deg: np.ndarray
    exact: np.ndarray
    lines: np.ndarray

    def to_dict(self) -> dict[str, float | int | None]:
        """The JSON form: the summary keys, NaN written as null."""
        keys = (
            "trans_mean trans_std rot_mean_deg rot_std_deg count exact_trans_mean "
            "exact_rot_mean_deg exact_count local_trans_mean local_count loop_trans_mean "
            "loop_count skipped"
        ).split()
        out: dict[str, float | int | None] = {}
        for key in keys:
            value = getattr(self, key)
            out[key] = None if isinstance(value, float) and math.isnan(value) else value
        return out


def score_relations(
    estimate: Trajectory,
    relations: Relations,
    *,
    time_offset: float = 0.0,
    tolerance: float = DEFAULT_TOLERANCE,
    odometry: Trajectory | None = None,
    local_seconds: float = DEFAULT_LOCAL_SECONDS,
) -> RelationsResult:
    """Score ``estimate`` on ``relations`` with the Kümmerle metric.

    Args:
        estimate: the estimated trajectory (times in log time).
        relations: the relations (times in their own clock).
        time_offset: subtracted from relation times to get log times (Intel: 976052857.337530).
        tolerance: largest time difference (s) for a relation end to match a pose exactly.
        odometry: optional odometry trajectory to compose with between estimated poses.
        local_seconds: exact relations spanning less than this are "local", the rest "loop".
    """
    lookup = PoseLookup(estimate, tolerance, odometry)
    shifted = relations.shifted(time_offset)
    trans: list[float] = []
    rot: list[float] = []
    exact: list[bool] = []
    spans: list[float] = []
    lines: list[int] = []
    skipped = 0
    for t1, t2, delta_rel, line in zip(
        shifted.t1, shifted.t2, shifted.deltas, shifted.lines, strict=True
    ):
        first, second = lookup.at(float(t1)), lookup.at(float(t2))
        if first is None or second is None:
            skipped += 1
            continue
        error = invert(delta_rel) @ relative(first[0], second[0])
        trans.append(float(np.linalg.norm(error[:3, 3])))
        rot.append(math.degrees(float(rotation_angle(error[:3, :3]))))
        exact.append(first[1] is Lookup.EXACT and second[1] is Lookup.EXACT)
        spans.append(abs(float(t2 - t1)))
        lines.append(int(line))
    trans_a, rot_a = np.array(trans, dtype=float), np.array(rot, dtype=float)
    exact_a, spans_a = np.array(exact, dtype=bool), np.array(spans, dtype=float)
    local = exact_a & (spans_a < local_seconds)
    loop = exact_a & ~(spans_a < local_seconds)
    return RelationsResult(
        trans_mean=mean_or_nan(trans_a),
        trans_std=std_or_nan(trans_a),
        rot_mean_deg=mean_or_nan(rot_a),
        rot_std_deg=std_or_nan(rot_a),
        count=len(trans),
        exact_trans_mean=mean_or_nan(trans_a[exact_a]),
        exact_rot_mean_deg=mean_or_nan(rot_a[exact_a]),
        exact_count=int(exact_a.sum()),
        local_trans_mean=mean_or_nan(trans_a[local]),
        local_count=int(local.sum()),
        loop_trans_mean=mean_or_nan(trans_a[loop]),
        loop_count=int(loop.sum()),
        skipped=skipped,
        trans_errors=trans_a,
        rot_errors_deg=rot_a,
        exact=exact_a,
        lines=np.array(lines, dtype=int),
    )
