"""Trajectory files: read and write the TUM and KITTI pose formats.

A :class:`Trajectory` is a list of timestamped 4x4 poses. Two text formats are supported:

* TUM: one pose per row, ``t x y z qx qy qz qw`` (8 entries, quaternion scalar last).
* KITTI: one pose per row, the 12 numbers of the row-major 3x4 matrix ``[R|t]``. The format has
  no times; they come from a separate file with one time per row (e.g. ``KITTI_00_gt_times.txt``)
  or, without one, are the row index.

Readers raise :class:`~slamrt.errors.DataError` naming the file and line and saying what the
row should have been. Lines that are blank or start with ``#`` are skipped.

:func:`hold_at_times` gives a pose for every time of a list (one per scan) from a trajectory
that may lack some: a time without a pose of its own holds the latest earlier pose (before the
first, the first one), so a KITTI file can have one row per scan as evo expects.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from slamrt.errors import DataError

TUM_COLUMNS = 8
KITTI_COLUMNS = 12


class TrajectoryFormat(StrEnum):
    """The text formats a trajectory can be stored in."""

    TUM = "tum"
    KITTI = "kitti"


@dataclass(frozen=True)
class Trajectory:
    """Timestamped poses.

    Attributes:
        timestamps: (N,) times in seconds (or frame indices for KITTI files without times).
        poses: (N, 4, 4) homogeneous poses of the body in the world frame.
    """

    timestamps: np.ndarray
    poses: np.ndarray

    def __post_init__(self) -> None:
        timestamps = np.asarray(self.timestamps, dtype=float).reshape(-1)
        poses = np.asarray(self.poses, dtype=float).reshape(-1, 4, 4)
        if len(timestamps) != len(poses):
            raise DataError(
                f"a trajectory needs one timestamp per pose: {len(timestamps)} timestamps, "
                f"{len(poses)} poses"
            )
        object.__setattr__(self, "timestamps", timestamps)
        object.__setattr__(self, "poses", poses)

    def __len__(self) -> int:
        return len(self.timestamps)

    @property
    def positions(self) -> np.ndarray:
        """(N, 3) translation parts of the poses."""
        return self.poses[:, :3, 3]

    @classmethod
    def from_samples(cls, samples: Iterable[tuple[float, np.ndarray]]) -> Trajectory:
        """Build a trajectory from ``(timestamp, 4x4 pose)`` pairs."""
        pairs = list(samples)
        timestamps = np.array([t for t, _ in pairs], dtype=float)
        poses = np.array([np.asarray(p, dtype=float) for _, p in pairs]).reshape(-1, 4, 4)
        return cls(timestamps, poses)

    def subset(self, indices: np.ndarray) -> Trajectory:
        """The trajectory made of the poses at ``indices`` (in that order)."""
        return Trajectory(self.timestamps[indices], self.poses[indices])


def _rows(path: Path, expected: int, what: str) -> Iterator[tuple[int, np.ndarray]]:
    """Yield ``(line number, values)`` for every data row, checking its entry count."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"cannot read {what}: {exc}", path=path) from exc
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        entries = stripped.replace(",", " ").split()
        if len(entries) != expected:
            raise DataError(
                f"{what} files must have {expected} entries per row, found {len(entries)}",
                path=path,
                line=number,
            )
        try:
            values = np.array([float(e) for e in entries])
        except ValueError as exc:
            raise DataError(
                f"{what} rows must hold numbers: {exc}", path=path, line=number
            ) from exc
        if not np.all(np.isfinite(values)):
            raise DataError(f"{what} rows must hold finite numbers", path=path, line=number)
        yield number, values


def read_tum(path: str | Path) -> Trajectory:
    """Read a TUM trajectory (``t x y z qx qy qz qw`` per row)."""
    path = Path(path)
    rows = list(_rows(path, TUM_COLUMNS, "TUM trajectory"))
    poses = np.tile(np.eye(4), (len(rows), 1, 1))
    timestamps = np.empty(len(rows))
    for i, (number, values) in enumerate(rows):
        quaternion = values[4:8]
        norm = np.linalg.norm(quaternion)
        if norm < 1e-9:
            raise DataError(
                "TUM trajectory rows need a non-zero quaternion qx qy qz qw", path=path, line=number
            )
        timestamps[i] = values[0]
        poses[i, :3, 3] = values[1:4]
        poses[i, :3, :3] = Rotation.from_quat(quaternion / norm).as_matrix()
    return Trajectory(timestamps, poses)


def read_times(path: str | Path) -> np.ndarray:
    """Read a times file: one timestamp (seconds) per row."""
    path = Path(path)
    return np.array([values[0] for _, values in _rows(path, 1, "times")], dtype=float)


def read_kitti(path: str | Path, times: str | Path | np.ndarray | None = None) -> Trajectory:
    """Read a KITTI pose file (12 numbers of the row-major 3x4 ``[R|t]`` per row).

    Args:
        path: the pose file.
        times: a times file (one per row), an array of times, or None for the row index.
    """
    path = Path(path)
    rows = list(_rows(path, KITTI_COLUMNS, "KITTI pose"))
    poses = np.tile(np.eye(4), (len(rows), 1, 1))
    for i, (_, values) in enumerate(rows):
        poses[i, :3, :] = values.reshape(3, 4)
    if times is None:
        timestamps = np.arange(len(rows), dtype=float)
    else:
        timestamps = times if isinstance(times, np.ndarray) else read_times(times)
        if len(timestamps) != len(rows):
            where = times if not isinstance(times, np.ndarray) else None
            raise DataError(
                f"a KITTI times file needs one time per pose: {len(timestamps)} times for "
                f"{len(rows)} poses in {path}",
                path=where,
            )
    return Trajectory(timestamps, poses)


def detect_format(path: str | Path) -> TrajectoryFormat:
    """Tell the format by suffix (``.tum``, ``.kitti``), else by the entries in the first row."""
    path = Path(path)
    suffix = path.suffix.lower().lstrip(".")
    for fmt in TrajectoryFormat:
        if suffix == fmt.value:
            return fmt
    try:
        with path.open(encoding="utf-8") as handle:
            for number, line in enumerate(handle, start=1):
                stripped = line.strip()
                if not stripped or stripped.startswith("#"):
                    continue
                count = len(stripped.replace(",", " ").split())
                if count == TUM_COLUMNS:
                    return TrajectoryFormat.TUM
                if count == KITTI_COLUMNS:
                    return TrajectoryFormat.KITTI
                raise DataError(
                    f"trajectory files must have 8 entries per row (TUM) or 12 (KITTI), "
                    f"found {count}",
                    path=path,
                    line=number,
                )
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"cannot read trajectory: {exc}", path=path) from exc
    raise DataError("trajectory file holds no poses", path=path)


def read_trajectory(
    path: str | Path,
    fmt: TrajectoryFormat | None = None,
    times: str | Path | None = None,
) -> Trajectory:
    """Read a TUM or KITTI trajectory; the format is detected when ``fmt`` is None."""
    fmt = detect_format(path) if fmt is None else fmt
    if fmt is TrajectoryFormat.TUM:
        if times is not None:
            raise DataError("a times file only applies to KITTI trajectories", path=path)
        return read_tum(path)
    return read_kitti(path, times)


def _as_trajectory(trajectory: Trajectory | Iterable[tuple[float, np.ndarray]]) -> Trajectory:
    if isinstance(trajectory, Trajectory):
        return trajectory
    return Trajectory.from_samples(trajectory)


def write_tum(
    path: str | Path, trajectory: Trajectory | Iterable[tuple[float, np.ndarray]]
) -> None:
    """Write a trajectory (or ``(timestamp, 4x4)`` pairs) as a TUM file."""
    traj = _as_trajectory(trajectory)
    quats = Rotation.from_matrix(traj.poses[:, :3, :3]).as_quat() if len(traj) else []
    lines = []
    for t, pose, q in zip(traj.timestamps, traj.poses, quats, strict=True):
        x, y, z = pose[:3, 3]
        lines.append(
            f"{t:.6f} {x:.9g} {y:.9g} {z:.9g} {q[0]:.9g} {q[1]:.9g} {q[2]:.9g} {q[3]:.9g}\n"
        )
    Path(path).write_text("".join(lines), encoding="utf-8")


def write_kitti(
    path: str | Path,
    trajectory: Trajectory | Iterable[tuple[float, np.ndarray]],
    times_path: str | Path | None = None,
) -> None:
    """Write a trajectory as a KITTI pose file, and its times to ``times_path`` if given."""
    traj = _as_trajectory(trajectory)
    lines = [" ".join(f"{v:.9e}" for v in pose[:3, :].reshape(-1)) + "\n" for pose in traj.poses]
    Path(path).write_text("".join(lines), encoding="utf-8")
    if times_path is not None:
        Path(times_path).write_text(
            "".join(f"{t:.6f}\n" for t in traj.timestamps), encoding="utf-8"
        )


def hold_at_times(trajectory: Trajectory, times: np.ndarray) -> tuple[Trajectory, np.ndarray]:
    """One pose per time of ``times``: its own, else the latest earlier one held.

    A time matches a pose whose timestamp is within 1 microsecond. Times before the first pose
    take the first pose. An empty ``trajectory`` gives an empty result.

    Returns:
        The trajectory at ``times`` (in their order) and a boolean mask of the times that had a
        pose of their own.
    """
    times = np.asarray(times, dtype=float).reshape(-1)
    if len(trajectory) == 0:
        return Trajectory(np.zeros(0), np.zeros((0, 4, 4))), np.zeros(0, dtype=bool)
    order = np.argsort(trajectory.timestamps, kind="stable")
    stamps, poses = trajectory.timestamps[order], trajectory.poses[order]
    # the last pose at or before each time (within the tolerance); -1 before the first
    index = np.searchsorted(stamps, times + 1e-6, side="right") - 1
    own = (index >= 0) & (np.abs(stamps[np.clip(index, 0, None)] - times) <= 1e-6)
    return Trajectory(times, poses[np.clip(index, 0, None)]), own
