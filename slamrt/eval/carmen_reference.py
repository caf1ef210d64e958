"""The GMapping reference poses of a "corrected" CARMEN log, for evaluation only.

In the corrected logs (``*-corrected.log.gz``) the pose fields of each FLASER line hold the pose
GMapping estimated for that scan. That is a peer SLAM result worth scoring on the same relations
as ours, but it must never reach a component: only the evaluation code imports this module.

FLASER line: ``FLASER n r_1 .. r_n x y theta odom_x odom_y odom_theta ipc_timestamp host
logger_timestamp``. The reference pose is ``(x, y, theta)``, its time ``ipc_timestamp``.
"""

from __future__ import annotations

import gzip
from pathlib import Path

import numpy as np

from slamrt.errors import DataError
from slamrt.io.trajectory import Trajectory

# Fields after the ranges: x y theta odom_x odom_y odom_theta ipc_timestamp host logger_timestamp
_FIELDS_AFTER_RANGES = 9


def _open_text(path: Path) -> list[str]:
    try:
        if path.suffix == ".gz":
            with gzip.open(path, "rt", encoding="utf-8", errors="replace") as handle:
                return handle.read().splitlines()
        return path.read_text(encoding="utf-8", errors="replace").splitlines()
    except (OSError, EOFError, gzip.BadGzipFile) as exc:
        raise DataError(f"cannot read CARMEN log: {exc}", path=path) from exc


def planar_pose(x: float, y: float, theta: float) -> np.ndarray:
    """The 4x4 pose of a planar pose ``(x, y, theta)``."""
    pose = np.eye(4)
    c, s = np.cos(theta), np.sin(theta)
    pose[:2, :2] = ((c, -s), (s, c))
    pose[:2, 3] = (x, y)
    return pose


def read_carmen_reference(path: str | Path) -> Trajectory:
    """Read the FLASER pose fields of a CARMEN log as a trajectory (times: ipc_timestamp).

    Args:
        path: a CARMEN log, plain or gzip-compressed (``.gz``).

    Raises:
        DataError: a FLASER line is malformed, or the log has none.
    """
    path = Path(path)
    times: list[float] = []
    poses: list[np.ndarray] = []
    for number, line in enumerate(_open_text(path), start=1):
        if not line.startswith("FLASER"):
            continue
        fields = line.split()
        try:
            beams = int(fields[1])
            start = 2 + beams
            if len(fields) < start + _FIELDS_AFTER_RANGES:
                expected = start + _FIELDS_AFTER_RANGES
                raise ValueError(f"{len(fields)} fields, expected {expected} for {beams} beams")
            x, y, theta = (float(v) for v in fields[start : start + 3])
            stamp = float(fields[start + 6])
        except (IndexError, ValueError) as exc:
            raise DataError(
                "FLASER lines must be 'FLASER n r_1..r_n x y theta odom_x odom_y odom_theta "
                f"ipc_timestamp host logger_timestamp': {exc}",
                path=path,
                line=number,
            ) from exc
        times.append(stamp)
        poses.append(planar_pose(x, y, theta))
    if not poses:
        raise DataError("CARMEN log holds no FLASER lines", path=path)
    return Trajectory(np.array(times), np.array(poses))
