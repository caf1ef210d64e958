"""Relations files (Kümmerle et al. 2009, "On measuring the accuracy of SLAM algorithms").

One relation per row: ``t1 t2 x y z roll pitch yaw``: the pose of the robot at time ``t2``
expressed in the robot frame at time ``t1`` (metres, radians). The benchmark logs are 2D, so
``z``, ``roll`` and ``pitch`` are zero there, but the reader keeps the full 3D rotation
(``R = Rz(yaw) Ry(pitch) Rx(roll)``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from slamrt.errors import DataError

RELATION_COLUMNS = 8


@dataclass(frozen=True)
class Relations:
    """Relative-pose relations between two times of a log.

    Attributes:
        t1: (M,) times of the reference poses.
        t2: (M,) times of the related poses.
        deltas: (M, 4, 4) pose at ``t2`` in the frame of the pose at ``t1``.
        lines: (M,) 1-based line numbers in the file the relations came from.
    """

    t1: np.ndarray
    t2: np.ndarray
    deltas: np.ndarray
    lines: np.ndarray

    def __len__(self) -> int:
        return len(self.t1)

    def shifted(self, offset: float) -> Relations:
        """The same relations with ``offset`` subtracted from both times."""
        return Relations(self.t1 - offset, self.t2 - offset, self.deltas, self.lines)


def relation_pose(
    x: float, y: float, z: float, roll: float, pitch: float, yaw: float
) -> np.ndarray:
    """The 4x4 pose of a relation row (rotation ``Rz(yaw) Ry(pitch) Rx(roll)``)."""
    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
    pose[:3, 3] = (x, y, z)
    return pose


def read_relations(path: str | Path) -> Relations:
    """Read a Kümmerle relations file.

    Raises:
        DataError: the file cannot be read or a row is not 8 numbers.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"cannot read relations: {exc}", path=path) from exc
    t1: list[float] = []
    t2: list[float] = []
    deltas: list[np.ndarray] = []
    lines: list[int] = []
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        entries = stripped.split()
        if len(entries) != RELATION_COLUMNS:
            raise DataError(
                "relations files must have 8 entries per row (t1 t2 x y z roll pitch yaw), "
                f"found {len(entries)}",
                path=path,
                line=number,
            )
        try:
            values = [float(e) for e in entries]
        except ValueError as exc:
            raise DataError(
                f"relations rows must hold numbers: {exc}", path=path, line=number
            ) from exc
        t1.append(values[0])
        t2.append(values[1])
        deltas.append(relation_pose(*values[2:8]))
        lines.append(number)
    return Relations(
        np.array(t1, dtype=float),
        np.array(t2, dtype=float),
        np.array(deltas, dtype=float).reshape(-1, 4, 4),
        np.array(lines, dtype=int),
    )
