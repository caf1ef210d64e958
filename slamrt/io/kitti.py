"""KITTI-style LiDAR folder reader: ``velodyne/*.bin`` scans, optional ``times.txt`` and poses.

A sequence folder holds ``velodyne/NNNNNN.bin`` (or the ``.bin`` files directly), each a flat
array of float32 ``x y z intensity`` records in the sensor frame; ``times.txt`` gives one time
per scan (else ``index * period``). ``poses.txt`` (or the ``poses`` parameter) is ground truth:
it is read only by :meth:`KittiFolder.ground_truth`, for evaluation, never into a measurement.

A scan file whose size is not a multiple of 16 bytes, that is not a regular file (a FIFO, a
link to a device) or is over ``MAX_SCAN_BYTES`` is reported in ``skipped`` with its file name
and left out; the following scans keep their own times.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pydantic

from slamrt.errors import DataError
from slamrt.io.limits import regular_size
from slamrt.io.sources import DataSourceBase, SourceParams
from slamrt.io.trajectory import Trajectory, read_kitti
from slamrt.measurement import Measurement

RECORD_BYTES = 16  # float32 x, y, z, intensity
#: Largest scan file read (a 128-ring scan is a few MB).
MAX_SCAN_BYTES = 1 << 30


class KittiParams(SourceParams):
    """Options of the KITTI folder reader."""

    period: float = pydantic.Field(
        0.1, gt=0, description="Seconds between scans when the folder has no times.txt."
    )
    poses: str | None = pydantic.Field(
        None, description="Ground-truth poses file (KITTI format); default: poses.txt beside."
    )


def _scan_folder(path: Path) -> Path:
    velodyne = path / "velodyne"
    return velodyne if velodyne.is_dir() else path


class KittiFolder(DataSourceBase):
    """A folder of KITTI ``.bin`` scans as a stream of 3D measurements."""

    name = "kitti"
    dimension = 3
    Params = KittiParams
    params: KittiParams
    suffixes = (".bin",)

    def __init__(self, path: str | Path, params: dict | None = None) -> None:
        super().__init__(path, params)
        if not self.path.is_dir():
            raise DataError("a KITTI sequence must be a folder of .bin scans", path=self.path)
        self.scan_dir = _scan_folder(self.path)
        self.files = sorted(self.scan_dir.glob("*.bin"))
        if not self.files:
            raise DataError("no .bin scans (expected velodyne/*.bin or *.bin)", path=self.path)
        self.times = self._read_times()

    @classmethod
    def sniff(cls, path: Path) -> bool:
        return path.is_dir() and any(_scan_folder(path).glob("*.bin"))

    def __len__(self) -> int:
        return len(self.files)

    def _sequence_file(self, name: str) -> Path | None:
        for folder in (self.path, self.scan_dir.parent):
            if (folder / name).is_file():
                return folder / name
        return None

    def _read_times(self) -> np.ndarray:
        times_path = self._sequence_file("times.txt")
        if times_path is None:
            return np.arange(len(self.files)) * self.params.period
        regular_size(times_path, error=DataError, what="times.txt", limit=MAX_SCAN_BYTES)
        try:
            times = np.loadtxt(times_path, ndmin=1, dtype=float)
        except ValueError as e:
            raise DataError(
                f"times.txt must hold one number per line ({e})", path=times_path
            ) from e
        if times.ndim != 1 or len(times) != len(self.files):
            raise DataError(
                f"times.txt has {len(times)} times for {len(self.files)} scans", path=times_path
            )
        return times

    def __iter__(self) -> Iterator[Measurement]:
        self.skipped, self._last_time = [], None
        index = 0
        for k, file in enumerate(self.files):
            points = self._read_bin(file)
            if points is None or not self._in_order(float(self.times[k]), path=file):
                continue
            yield Measurement(
                index=index,
                timestamp=float(self.times[k]),
                points=points,
                dimension=3,
                source=str(file),
            )
            index += 1

    def _read_bin(self, file: Path) -> np.ndarray | None:
        try:
            size = regular_size(file, error=DataError, what="scan", limit=MAX_SCAN_BYTES)
        except DataError as e:
            self._skip(f"{e.message}; scan left out", path=file)
            return None
        try:
            if size % RECORD_BYTES:
                self._skip(
                    f"size {size} bytes is not a multiple of {RECORD_BYTES} "
                    "(float32 x y z intensity records); scan left out",
                    path=file,
                )
                return None
            data = np.fromfile(file, dtype="<f4", count=size // 4).reshape(-1, 4)
        except OSError as e:
            self._skip(f"cannot read scan ({e}); scan left out", path=file)
            return None
        return data[:, :3].astype(np.float64)

    def _given_poses(self) -> Path:
        """The ``poses`` option as a file of the dataset: inside the sequence folder or the
        dataset folder that holds it (KITTI's ``dataset/poses/00.txt`` beside
        ``dataset/sequences/00``), a regular file; a path anywhere else is refused, so an option
        cannot read a file outside the data it names."""
        given = Path(str(self.params.poses))
        poses = (given if given.is_absolute() else self.path / given).resolve()
        sequence = self.path.resolve()
        roots = (sequence, sequence.parent.parent)
        if not any(poses.is_relative_to(root) for root in roots) or poses.suffix != ".txt":
            raise DataError(
                f"poses: {given} is not a .txt file inside the dataset ({roots[-1]})",
                path=self.path,
            )
        regular_size(poses, error=DataError, what="poses file", limit=MAX_SCAN_BYTES)
        return poses

    def ground_truth(self) -> Trajectory | None:
        """Ground-truth poses for evaluation (timed like the scans), or None without a file."""
        poses = self._given_poses() if self.params.poses else self._sequence_file("poses.txt")
        if poses is None:
            return None
        trajectory = read_kitti(poses)
        if len(trajectory) != len(self.files):
            raise DataError(
                f"{len(trajectory)} poses for {len(self.files)} scans (one pose per scan expected)",
                path=poses,
            )
        return read_kitti(poses, times=self.times)
