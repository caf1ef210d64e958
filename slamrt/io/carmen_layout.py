"""Reading the odometry layout and clock of a CARMEN log: ODOM and scan pose fields, corrupt
stamps, and the odometry pose interpolated at each scan's time (raw layout)."""

from __future__ import annotations

import bisect
import math

import numpy as np


def number(word: str) -> float:
    try:
        return float(word)
    except ValueError:
        return math.nan


def odom_pose(parts: list[str]) -> tuple[float, float, float] | None:
    """The finite pose of a well-formed ODOM line's words, else None."""
    if len(parts) != 10:
        return None
    x, y, th = (number(v) for v in parts[1:4])
    return (x, y, th) if all(math.isfinite(v) for v in (x, y, th)) else None


def scan_pose(parts: list[str]) -> tuple[float, float, float] | None:
    """The robot pose fields of a scan line's words (FLASER or ROBOTLASER1), else None."""
    try:
        if parts[0] == "FLASER":
            k = 2 + int(parts[1]) + 3  # after the ranges and the laser pose: the robot pose
        else:
            n = int(parts[8])
            k = 10 + n + int(parts[9 + n]) + 3
        x, y, th = (float(v) for v in parts[k : k + 3])
    except (ValueError, IndexError):
        return None
    return (x, y, th) if all(math.isfinite(v) for v in (x, y, th)) else None


def same_pose(a: tuple[float, float, float], b: tuple[float, float, float]) -> bool:
    """Equal up to the printed digits (CARMEN prints about 6 significant digits)."""
    return all(abs(u - v) <= 1e-5 * max(1.0, abs(u), abs(v)) for u, v in zip(a, b, strict=True))


def stamp_spikes(stamps: np.ndarray, spike: float) -> set[int]:
    """Scans whose stamp jumps far ahead of the next scans' (a single corrupt stamp).

    Scan k is one when its stamp exceeds the next scan's by more than ``spike`` median scan
    periods while the scans around it are in order (the previous one precedes the next one).
    """
    finite = stamps[np.isfinite(stamps)]
    steps = np.diff(finite)
    steps = steps[steps > 0]
    if len(stamps) < 2 or not len(steps):
        return set()
    limit = spike * float(np.median(steps))
    out = set()
    for k in range(len(stamps) - 1):
        t, nxt = stamps[k], stamps[k + 1]
        if not (math.isfinite(t) and math.isfinite(nxt)) or t - nxt <= limit:
            continue
        if k == 0 or not math.isfinite(stamps[k - 1]) or stamps[k - 1] < nxt:
            out.add(k)
    return out


def interpolate_odometry(
    odoms: list[tuple[int, float, float, tuple[float, float, float]]],
    stamps: np.ndarray,
    column: int | None,
) -> list[tuple[float, float, float] | None]:
    """The odometry pose at each scan's time (raw layout).

    ``odoms`` are (scans before it, ipc time, logger time, pose) in file order. Each scan takes
    the last ODOM before it and the first after it; when the clock column is usable and the
    scan's time lies between theirs, the pose is interpolated (linear in x, y and the wrapped
    heading), else it is the last ODOM before the scan (or the first after, at the start).
    """
    order = [o[0] for o in odoms]
    out: list[tuple[float, float, float] | None] = []
    for k, t in enumerate(stamps):
        i = bisect.bisect_right(order, k)  # odoms[:i] come before scan k in the file
        before = odoms[i - 1] if i > 0 else None
        after = odoms[i] if i < len(odoms) else None
        if before is None:
            out.append(after[3] if after is not None else None)
            continue
        pose = before[3]
        if after is not None and column is not None and math.isfinite(t):
            t0, t1 = (before[1], after[1]) if column == 1 else (before[2], after[2])
            if math.isfinite(t0) and math.isfinite(t1) and t0 <= t <= t1 and t1 > t0:
                w = (t - t0) / (t1 - t0)
                b = after[3]
                dth = math.atan2(math.sin(b[2] - pose[2]), math.cos(b[2] - pose[2]))
                pose = (
                    pose[0] + w * (b[0] - pose[0]),
                    pose[1] + w * (b[1] - pose[1]),
                    pose[2] + w * dth,
                )
        out.append(pose)
    return out
