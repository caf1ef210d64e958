"""The ``sim`` data source: a simulated session folder as a stream of measurements.

Reads ``sim.json`` (beam geometry), ``scans.npy`` (ranges, ``nan`` = no return) and
``odometry.txt`` (increments) written by :mod:`slamrt.sim.dataset`. Points are the finite ranges
along the stored beam directions, in the sensor frame. ``ground_truth.tum`` and ``steps.json``
in the same folder are never read into a measurement; :meth:`SimSession.ground_truth` returns
the truth for evaluation only.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from slamrt.errors import DataError
from slamrt.io.carmen import se2_matrix
from slamrt.io.sources import DataSourceBase
from slamrt.io.trajectory import Trajectory, read_tum
from slamrt.measurement import Measurement
from slamrt.sim.dataset import FORMAT
from slamrt.sim.sensors import directions_from


def _folder(path: Path) -> Path:
    return path.parent if path.name == "sim.json" else path


class SimSession(DataSourceBase):
    """One simulated session (``DIR/session-K``, or its ``sim.json``)."""

    name = "sim"
    dimension = 2

    def __init__(self, path: str | Path, params: dict | None = None) -> None:
        super().__init__(path, params)
        self.folder = _folder(self.path)
        meta_path = self.folder / "sim.json"
        try:
            self.meta = json.loads(meta_path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as e:
            raise DataError(f"not a simulated session ({e})", path=meta_path) from e
        if self.meta.get("format") != FORMAT:
            raise DataError(f"sim.json is not a {FORMAT} file", path=meta_path)
        self.dimension = int(self.meta["dimension"])
        self.directions = directions_from(self.meta["sensor"])
        try:
            self.scans = np.load(self.folder / "scans.npy", mmap_mode="r")
            odo = np.loadtxt(self.folder / "odometry.txt", ndmin=2)
        except (OSError, ValueError) as e:
            raise DataError(f"simulated session unreadable ({e})", path=self.folder) from e
        if self.scans.ndim != 2 or self.scans.shape[1] != len(self.directions):
            raise DataError(
                f"scans.npy has shape {self.scans.shape}, expected (frames, "
                f"{len(self.directions)})",
                path=self.folder / "scans.npy",
            )
        if odo.shape != (len(self.scans), 4):
            raise DataError(
                f"odometry.txt has {len(odo)} rows for {len(self.scans)} scans",
                path=self.folder / "odometry.txt",
            )
        self.times, self.increments = odo[:, 0], odo[:, 1:]

    @classmethod
    def sniff(cls, path: Path) -> bool:
        """A folder with a ``sim.json`` of our format (or that file itself)."""
        meta = _folder(path) / "sim.json"
        if not meta.is_file():
            return False
        try:
            return json.loads(meta.read_text(encoding="utf-8")).get("format") == FORMAT
        except (OSError, ValueError):
            return False

    def __len__(self) -> int:
        return len(self.scans)

    def __iter__(self) -> Iterator[Measurement]:
        self.skipped, self._last_time = [], None
        index = 0
        scans = self.folder / "scans.npy"
        for k in range(len(self.scans)):
            stamp = float(self.times[k])
            if not self._in_order(stamp, path=scans, line=k + 1):
                continue
            r = np.asarray(self.scans[k], dtype=np.float64)
            ok = np.isfinite(r)
            points = self.directions[ok] * r[ok][:, None]
            d = self.increments[k]
            odometry = se2_matrix(*d) if index > 0 and np.isfinite(d).all() else None
            yield Measurement(
                index=index,
                timestamp=stamp,
                points=points,
                odometry=odometry,
                dimension=self.dimension,
                source=f"{scans}#{k}",
            )
            index += 1

    def ground_truth(self) -> Trajectory | None:
        """The true poses (evaluation only), or None when the file is absent."""
        path = self.folder / "ground_truth.tum"
        return read_tum(path) if path.is_file() else None
