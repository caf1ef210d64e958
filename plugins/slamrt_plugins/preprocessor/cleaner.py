"""The built-in preprocessor: no-return and NaN removal, range limits, deskew, voxel downsampling,
2D normals.

``process`` replaces ``ctx.measurement`` with a cleaned copy (the raw one is not modified; when
nothing was removed or moved, ``ctx.measurement`` stays the raw measurement) and
leaves a :class:`~slamrt.components.board.PreprocessReport` in ``ctx.board.preprocess``
(``input`` and ``kept`` point counts, ``removed`` per cause, ``deskewed``, and ``normals``:
None unless ``normals`` is on). ``totals`` on the instance sums the removed counts of the run.

Deskewing needs per-point times (``Measurement.point_times`` in [0, 1]) and the previous
frame's motion, ``ctx.board.tracking.delta`` when that frame tracked (``ok``); it
assumes the same motion over this sweep (constant velocity) and moves every point to the pose
at mid-sweep. Without either it does nothing.

No-return readings (``no_return``, on by default): points at range 0 and points at the
sensor's ceiling, the maximum range a laser reports when a beam sees nothing, learnt from the
data (:class:`~slamrt_plugins.preprocessor.no_return.RangeCeiling`: the largest range of a frame,
repeated within 0.5% by at least 3 beams spread over at least 20 degrees of bearing, in 2
frames; every point within 0.5% of it is then dropped, counted as ``no_return``). The ceiling
is learnt on planar scans only: a 2D laser writes its code into the scan, while 3D drivers drop
beams without a return (NaN, or 0), and in a 3D cloud equal far ranges are ordinary (a ring on
flat ground is one range all the way round; indoors the corners of a room meet several rings at
one range), which the 2D test would take for a ceiling and delete. An explicit ``max_range``
still applies on top.

Apart from that the defaults only drop non-finite points: everything else is opt-in, because
the tracker voxelizes by itself and the run's frame rate counts every millisecond spent here.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import ClassVar, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from slamrt.components.board import PreprocessReport
from slamrt.components.context import SlamContext
from slamrt.config.types import ParamsModel
from slamrt_plugins.preprocessor.no_return import RangeCeiling


class PreprocessParams(ParamsModel):
    """Parameters of the preprocessor."""

    model_config = ConfigDict(extra="forbid")

    min_range: float = Field(0.0, ge=0, description="Drop points closer than this (m); 0 = off.")
    max_range: float = Field(0.0, ge=0, description="Drop points farther than this (m); 0 = off.")
    no_return: bool = Field(
        True, description="Drop no-return readings: range 0 and the sensor's ceiling (learnt)."
    )
    voxel_size: float = Field(0.0, ge=0, description="Voxel edge for downsampling (m); 0 = off.")
    voxel_point: Literal["first", "mean"] = Field(
        "first", description="Which point stands for a voxel: the first one in it, or the mean."
    )
    deskew: bool = Field(
        True, description="Deskew when points carry times and the previous motion is known."
    )
    normals: bool = Field(False, description="Estimate normals of 2D scans from beam neighbours.")
    normal_max_gap: float = Field(
        0.5, gt=0, description="Neighbouring beams farther apart than this (m) give no normal."
    )


def _deskew(points: np.ndarray, times: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """Move each point by Exp((t - 0.5) Log(delta)): constant velocity, mid-sweep reference."""
    s = times - 0.5
    r, t = delta[:3, :3], delta[:3, 3]
    angle = float(np.arccos(np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0)))
    if angle < 1e-9:
        return points + s[:, None] * t
    axis = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    axis /= np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    # rho = V(angle)^-1 t, the translational part of Log(delta)
    half = angle / 2.0
    v_inv = np.eye(3) - half * k + (1.0 - half / np.tan(half)) * (k @ k)
    rho = v_inv @ t
    phi = s * angle
    c, sn = np.cos(phi), np.sin(phi)
    with np.errstate(invalid="ignore", divide="ignore"):
        a = np.where(np.abs(phi) > 1e-12, (1.0 - c) / phi, 0.0)
        b = np.where(np.abs(phi) > 1e-12, (phi - sn) / phi, 0.0)
    k_rho, kk_rho = k @ rho, k @ (k @ rho)
    trans = s[:, None] * (rho + a[:, None] * k_rho + b[:, None] * kk_rho)
    cross = points @ k.T
    dot = points @ axis
    rotated = points * c[:, None] + cross * sn[:, None] + np.outer(dot * (1 - c), axis)
    return rotated + trans


def voxel_select(
    points: np.ndarray, size: float, mode: str = "first"
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """Downsample to one point per voxel of edge ``size``.

    Returns:
        (kept points, indices of the kept points in input order, None) for ``first``;
        (voxel means, None, voxel label of every input point) for ``mean``.
    """
    keys = np.floor(points / size).astype(np.int64)
    keys -= keys.min(axis=0)
    span = keys.max(axis=0) + 1
    flat = (keys[:, 0] * span[1] + keys[:, 1]) * span[2] + keys[:, 2]
    if mode == "first":
        _, first = np.unique(flat, return_index=True)
        order = np.sort(first)
        return points[order], order, None
    _, labels = np.unique(flat, return_inverse=True)
    counts = np.bincount(labels)
    mean = np.stack([np.bincount(labels, points[:, k]) for k in range(3)], axis=1)
    return mean / counts[:, None], None, labels


def scan_normals(points: np.ndarray, max_gap: float) -> np.ndarray:
    """Normals (N, 3) of a 2D scan in beam order, facing the sensor; NaN where undefined."""
    n = len(points)
    normals = np.full((n, 3), np.nan)
    if n < 3:
        return normals
    prev = np.vstack([points[:1], points[:-1]])
    nxt = np.vstack([points[1:], points[-1:]])
    tangent = nxt - prev
    gap = np.maximum(np.linalg.norm(points - prev, axis=1), np.linalg.norm(nxt - points, axis=1))
    length = np.linalg.norm(tangent[:, :2], axis=1)
    ok = (gap <= max_gap) & (length > 1e-9)
    ok[[0, -1]] = False
    nrm = np.zeros((n, 3))
    nrm[:, 0], nrm[:, 1] = -tangent[:, 1], tangent[:, 0]
    nrm[ok] /= length[ok, None]
    flip = np.einsum("ij,ij->i", nrm, points) > 0
    nrm[flip] *= -1
    normals[ok] = nrm[ok]
    return normals


class Preprocessor:
    """Cleans each raw measurement before the chart sees it (role ``preprocessor``)."""

    role: ClassVar[str] = "preprocessor"
    operations: ClassVar[tuple[str, ...]] = ("process",)
    flags: ClassVar[Mapping[str, bool]] = {}
    Params: ClassVar[type[BaseModel]] = PreprocessParams

    def __init__(self, params: PreprocessParams, context: SlamContext | None = None) -> None:
        self.params = params
        self.totals = {"non_finite": 0, "no_return": 0, "range": 0, "voxel": 0}
        self.ceiling = RangeCeiling()

    def process(self, ctx: SlamContext) -> None:
        """Replace ``ctx.measurement`` with its cleaned copy; report on the board."""
        m = ctx.measurement
        if m is None:
            return None
        p = self.params
        points = np.asarray(m.points, dtype=np.float64)
        times = m.point_times if len(m.point_times) == len(points) else None
        removed = {"non_finite": 0, "no_return": 0, "range": 0, "voxel": 0}
        if (
            not p.no_return
            and p.min_range == 0
            and p.max_range == 0
            and math.isfinite(float(points.sum()))
        ):
            pass  # every point finite (a sum is NaN/inf if any point is) and no range limits
        else:
            # one pass: squared ranges are NaN/inf exactly where a point is not finite
            r2 = np.einsum("ij,ij->i", points, points)
            keep = np.isfinite(r2)
            finite = int(np.count_nonzero(keep))
            removed["non_finite"] = len(points) - finite
            if p.no_return and finite:
                ranges = np.sqrt(np.where(keep, r2, 0.0))
                if m.dimension == 2:
                    bearings = np.arctan2(points[:, 1], points[:, 0])
                    self.ceiling.observe(ranges[keep], bearings[keep])
                    keep &= self.ceiling.valid(ranges)
                else:
                    keep &= ranges >= self.ceiling.min_valid
                removed["no_return"] = finite - int(np.count_nonzero(keep))
                finite -= removed["no_return"]
            if p.min_range > 0:
                keep &= r2 >= p.min_range**2
            if p.max_range > 0:
                keep &= r2 <= p.max_range**2
            kept = int(np.count_nonzero(keep))
            removed["range"] = finite - kept
            if kept < len(points):
                points = np.compress(keep, points, axis=0)  # much faster than points[keep]
                times = np.compress(keep, times) if times is not None else None
        deskewed = False
        motion = _previous_motion(ctx)
        if p.deskew and times is not None and motion is not None and len(points):
            points = _deskew(points, times, motion)
            deskewed = True
        normals = scan_normals(points, p.normal_max_gap) if p.normals and m.dimension == 2 else None
        if p.voxel_size > 0 and len(points):
            before = len(points)
            points, order, labels = voxel_select(points, p.voxel_size, p.voxel_point)
            if order is not None:
                times = times[order] if times is not None else None
                normals = normals[order] if normals is not None else None
            elif labels is not None:
                times = _mean_by(labels, times) if times is not None else None
                normals = _mean_normals(labels, normals) if normals is not None else None
            removed["voxel"] = before - len(points)
        for k, v in removed.items():
            self.totals[k] += v
        if points is not m.points or (times is not m.point_times and len(m.point_times)):
            ctx.measurement = dataclasses.replace(
                m, points=points, point_times=times if times is not None else m.point_times[:0]
            )
        ctx.board.preprocess = PreprocessReport(
            input=int(len(m.points)),
            kept=int(len(points)),
            removed=removed,
            deskewed=deskewed,
            normals=normals,
        )
        return None


def _previous_motion(ctx: SlamContext) -> np.ndarray | None:
    tracking = ctx.board.tracking
    if tracking is None or not tracking.ok or np.shape(tracking.delta) != (4, 4):
        return None
    return np.asarray(tracking.delta, dtype=np.float64)


def _mean_by(labels: np.ndarray, values: np.ndarray) -> np.ndarray:
    return np.bincount(labels, values) / np.bincount(labels)


def _mean_normals(labels: np.ndarray, normals: np.ndarray) -> np.ndarray:
    ok = np.isfinite(normals).all(axis=1)
    total = np.stack(
        [np.bincount(labels[ok], normals[ok, k], minlength=labels.max() + 1) for k in range(3)],
        axis=1,
    )
    length = np.linalg.norm(total, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = total / length[:, None]
    out[length < 1e-9] = np.nan
    return out
