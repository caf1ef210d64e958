"""CARMEN log reader (plain or gzipped): FLASER / ROBOTLASER1 scans with ODOM odometry.

Each scan becomes a 2D :class:`~slamrt.measurement.Measurement`: every range that is a return is
a point ``(x, y, 0)`` in the robot frame. Ranges of 0 or below (many lasers' "no return", Hokuyo
among them) and ranges that are not finite are left out and noted (``notes``); a scan with no
return left is skipped. Far ranges are kept (range limits are the preprocessor's job). FLASER
beams span 180 degrees from -90 to +90 (``n`` odd: both ends included, step 180/(n-1); ``n``
even: step 180/n), shifted by the ``robot_frontlaser_offset`` PARAM; ROBOTLASER1 uses its own
start angle, resolution and laser pose relative to the robot pose.

Odometry has two layouts, told apart from the log (``layout``; ``odometry="auto"``, the
default): in a *corrected* log (GMapping's corrected logs) the first ODOM after each scan equals
that scan's pose fields, re-anchoring the odometry on the corrected pose, and the increment from
scan k to k+1 is inverse(first ODOM after scan k) composed with (last ODOM before scan k+1)
(``"anchored"``; a segment without an ODOM line after the anchor gives no odometry). In a *raw*
log the ODOM lines are one continuous odometry: its pose is interpolated at each scan's time
(``"interpolated"``; the last ODOM before the scan when the clock is unusable) and the increment
is inverse(pose_k) composed with pose_k+1. ``"none"`` drops odometry. The pose fields of scan
lines are never read into a Measurement: they are a reference trajectory (see
``reference_poses``), not a sensor. An ODOM line that is malformed or not finite is left out
and noted.

Timestamps are the scans' ipc_timestamp. A scan whose timestamp is not finite, repeats or
precedes the previous scan's, or jumps far ahead of the scans after it (a single corrupt
stamp), is skipped with its reason (its odometry carries over to the next scan). If the log's
clock is unusable (mostly non-increasing, e.g. all zero or printed as 1.13486e+09), the reader
uses the logger timestamp, or else the scan index, instead, and says so in ``describe()``.
"""

from __future__ import annotations

import gzip
import math
import zlib
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any, Literal

import numpy as np
import pydantic

from slamrt.errors import DataError
from slamrt.io.carmen_layout import (
    interpolate_odometry,
    number,
    odom_pose,
    same_pose,
    scan_pose,
    stamp_spikes,
)
from slamrt.io.sources import DataSourceBase, SourceParams
from slamrt.measurement import Measurement

SCAN_KINDS = ("FLASER", "ROBOTLASER1")
_KINDS = ("ODOM", "PARAM", *SCAN_KINDS)
_USABLE_CLOCK = 0.9  # share of strictly increasing scan times a usable clock has
_SPIKE = 10.0  # a stamp this many median scan periods ahead of the next scans' is corrupt


class CarmenParams(SourceParams):
    """Options of the CARMEN reader."""

    odometry: Literal["auto", "anchored", "interpolated", "none"] = pydantic.Field(
        "auto",
        description="How ODOM lines become increments: 'auto' (the log's layout decides), "
        "'anchored' (corrected logs, re-anchored after each scan), 'interpolated' (raw logs: "
        "the odometry pose at each scan's time) or 'none'.",
    )


def _open_text(path: Path) -> IO[str]:
    with open(path, "rb") as f:
        magic = f.read(2)
    if magic == b"\x1f\x8b":
        return gzip.open(path, "rt", encoding="utf-8", errors="replace")
    return open(path, encoding="utf-8", errors="replace")


def _three_floats(words: list[str]) -> tuple[float, float, float]:
    """Three words as (x, y, theta); ValueError unless there are exactly three numbers."""
    x, y, theta = (float(v) for v in words)
    return x, y, theta


def _compose_inverse(a: tuple[float, float, float], b: tuple[float, float, float]) -> np.ndarray:
    """inverse(a) composed with b, as (dx, dy, dtheta)."""
    c, s = math.cos(a[2]), math.sin(a[2])
    dx, dy = b[0] - a[0], b[1] - a[1]
    dth = math.atan2(math.sin(b[2] - a[2]), math.cos(b[2] - a[2]))
    return np.array([c * dx + s * dy, -s * dx + c * dy, dth])


def se2_matrix(x: float, y: float, theta: float) -> np.ndarray:
    """A planar pose as a 4x4 homogeneous matrix."""
    m = np.eye(4)
    c, s = math.cos(theta), math.sin(theta)
    m[:2, :2] = [[c, -s], [s, c]]
    m[:2, 3] = [x, y]
    return m


def _usable(times: list[float]) -> bool:
    """Whether most steps between the finite stamps go forward (a clock worth using)."""
    t = np.asarray(times, dtype=float)
    t = t[np.isfinite(t)]
    return len(times) < 2 or (len(t) >= 2 and bool(np.mean(np.diff(t) > 0) >= _USABLE_CLOCK))


class CarmenLog(DataSourceBase):
    """A CARMEN log as a stream of 2D measurements.

    Attributes:
        clock: "ipc_timestamp", "logger_timestamp" or "index": where timestamps come from.
        layout: "corrected", "raw" or "no odometry": the ODOM layout found in the log.
        max_range: the laser's maximum range when the log says it (PARAM or ROBOTLASER1).
    """

    name = "carmen"
    dimension = 2
    Params = CarmenParams
    params: CarmenParams
    suffixes = (".log", ".log.gz", ".clf", ".clf.gz", ".carmen")

    def __init__(self, path: str | Path, params: dict | None = None) -> None:
        super().__init__(path, params)
        self.clock = "ipc_timestamp"
        self.layout = "no odometry"
        self.max_range: float | None = None
        self._scan_lines: int | None = None
        self._anchored = (0, 0)  # (scans whose first ODOM after equals their pose, scans checked)
        self._spikes: set[int] = set()
        self._odom_at: list[tuple[float, float, float] | None] = []  # per scan, raw layout

    @classmethod
    def sniff(cls, path: Path) -> bool:
        """CARMEN message lines in the first 200 lines, or a CARMEN suffix."""
        if not path.is_file():
            return False
        try:
            with _open_text(path) as f:
                head = [f.readline() for _ in range(200)]
            if {line.split(maxsplit=1)[0] for line in head if line.strip()} & set(_KINDS):
                return True
        except (OSError, EOFError, zlib.error):
            pass
        return path.name.lower().endswith(cls.suffixes)

    def __len__(self) -> int:  # scan lines in the log, before any is skipped
        if self._scan_lines is None:
            self._prepass()
        return self._scan_lines or 0

    @property
    def odometry_mode(self) -> str:
        """The odometry used: the ``odometry`` option, or the layout's under ``"auto"``."""
        mode = self.params.odometry
        if mode != "auto":
            return mode
        return {"corrected": "anchored", "raw": "interpolated"}.get(self.layout, "none")

    def describe(self) -> dict[str, Any]:
        """Reader, clock, odometry layout and mode, and warnings about the clock."""
        if self._scan_lines is None:
            self._prepass()
        matched, checked = self._anchored
        info: dict[str, Any] = {
            "reader": self.name,
            "path": str(self.path),
            "scans": self._scan_lines,
            "clock": self.clock,
            "layout": self.layout,
            "layout_evidence": f"{matched} of {checked} scans followed by an ODOM line equal "
            "to the scan's pose (re-anchored)",
            "odometry": self.odometry_mode,
            "max_range": self.max_range,
            "warnings": [],
        }
        if self.clock != "ipc_timestamp":
            used = (
                "the logger timestamps"
                if self.clock == "logger_timestamp"
                else ("the scan index (0, 1, 2, ...: one second per scan)")
            )
            info["warnings"].append(
                f"the scans' ipc_timestamp is not increasing (fewer than {_USABLE_CLOCK:.0%} of "
                f"steps go forward; printed without sub-second digits?): timestamps are {used}"
            )
        if self.layout == "no odometry" and self.params.odometry == "auto":
            info["warnings"].append("the log has no ODOM line: the run has no odometry")
        return info

    def _lines(self) -> Iterator[tuple[int, str]]:
        """(line number, text); a broken compressed stream ends the log with a skip note."""
        lineno = 0
        try:
            with _open_text(self.path) as f:
                for lineno, line in enumerate(f, 1):  # noqa: B007
                    yield lineno, line
        except (EOFError, zlib.error, OSError) as e:
            self._skip(f"log ends early (compressed stream broken: {e})", line=lineno + 1)

    def _prepass(self) -> None:
        """One read of the log: the clock, the odometry layout, corrupt stamps, raw odometry."""
        ipc, logger, poses = [], [], []  # per scan line
        odoms: list[tuple[int, float, float, tuple[float, float, float]]] = []
        matched = checked = 0
        after_scan = False  # the next ODOM is the first after a scan
        for _, line in self._lines():
            kind = line.split(maxsplit=1)[0] if line.strip() else ""
            if kind in SCAN_KINDS:
                tail = line.rsplit(maxsplit=3)
                ipc.append(number(tail[-3]) if len(tail) == 4 else math.nan)
                logger.append(number(tail[-1]) if len(tail) == 4 else math.nan)
                poses.append(scan_pose(line.split()))
                after_scan = True
            elif kind == "ODOM":
                parts = line.split()
                pose = odom_pose(parts)
                if pose is None:
                    continue
                if after_scan and poses and poses[-1] is not None:
                    checked += 1
                    matched += same_pose(pose, poses[-1])
                after_scan = False
                odoms.append((len(ipc), number(parts[7]), number(parts[9]), pose))
        self.skipped.clear()  # the real pass reports problems with their reasons
        self._scan_lines = len(ipc)
        self._anchored = (matched, checked)
        self.layout = (
            "no odometry" if not odoms else "corrected" if 2 * matched > checked else "raw"
        )
        usable = [_usable(t) for t in (ipc, logger)]
        self.clock = "ipc_timestamp" if usable[0] else "logger_timestamp" if usable[1] else "index"
        column = {"ipc_timestamp": 1, "logger_timestamp": 2}.get(self.clock)
        stamps = np.asarray(
            ipc if column == 1 else logger if column == 2 else range(len(ipc)), dtype=float
        )
        self._spikes = stamp_spikes(stamps, _SPIKE)
        raw = self.odometry_mode == "interpolated"
        self._odom_at = interpolate_odometry(odoms, stamps, column) if raw else []

    def __iter__(self) -> Iterator[Measurement]:
        if self._scan_lines is None:
            self._prepass()
        if not self._scan_lines:
            raise DataError("no FLASER or ROBOTLASER1 line: not a laser log", path=self.path)
        self.skipped, self.notes, self._last_time = [], [], None
        mode = self.odometry_mode
        laser_x = 0.0
        first: tuple[float, float, float] | None = None  # first ODOM after the last scan
        last: tuple[float, float, float] | None = None  # last ODOM so far
        odoms_in_segment = 0
        carried: np.ndarray | None = np.eye(4)  # motion since the last emitted scan
        index = 0
        scans_seen = 0
        for lineno, line in self._lines():
            kind = line.split(maxsplit=1)[0] if line.strip() else ""
            if kind == "ODOM":
                pose = self._odom(line, lineno)
                if pose is None:
                    continue
                if odoms_in_segment == 0:
                    first = pose
                last = pose
                odoms_in_segment += 1
            elif kind == "PARAM":
                laser_x = self._param(line, laser_x)
            elif kind in SCAN_KINDS:
                # the segment of ODOM lines since the previous scan ends here, valid scan or not
                seg = self._segment(mode, scans_seen, first, last, odoms_in_segment)
                odoms_in_segment = 0
                if scans_seen > 0:
                    carried = None if carried is None or seg is None else carried @ seg
                scans_seen += 1
                scan = self._scan(kind, line, lineno, laser_x)
                if scan is None:
                    continue
                points, ipc, logger = scan
                stamp = {"ipc_timestamp": ipc, "logger_timestamp": logger}.get(
                    self.clock, float(scans_seen - 1)
                )
                if scans_seen - 1 in self._spikes:
                    self._skip(
                        f"timestamp {stamp!r} jumps ahead of the next scans'; frame left out",
                        line=lineno,
                        kind="timestamp jumps ahead of the next scans'",
                    )
                    continue
                if not self._in_order(stamp, path=self.path, line=lineno):
                    continue
                odometry = None if index == 0 or mode == "none" else carried
                yield Measurement(
                    index=index,
                    timestamp=stamp,
                    points=points,
                    odometry=odometry,
                    dimension=2,
                    source=f"{self.path}:{lineno}",
                )
                index += 1
                carried = np.eye(4)

    def _segment(
        self,
        mode: str,
        scan: int,
        first: tuple[float, float, float] | None,
        last: tuple[float, float, float] | None,
        count: int,
    ) -> np.ndarray | None:
        """The odometry from scan ``scan - 1`` to scan ``scan``, or None."""
        if mode == "anchored":
            if count >= 2 and first is not None and last is not None:
                return se2_matrix(*_compose_inverse(first, last))
            return None
        if mode == "interpolated" and 0 < scan < len(self._odom_at):
            a, b = self._odom_at[scan - 1], self._odom_at[scan]
            return None if a is None or b is None else se2_matrix(*_compose_inverse(a, b))
        return None

    def _odom(self, line: str, lineno: int) -> tuple[float, float, float] | None:
        parts = line.split()
        try:
            if len(parts) != 10:
                raise ValueError(f"expected 10 fields, found {len(parts)}")
            x, y, th = (float(v) for v in parts[1:4])
            if not all(math.isfinite(v) for v in (x, y, th)):
                raise ValueError("pose is not finite")
        except ValueError as e:
            self._note(
                f"malformed ODOM line left out ({e}); expected 'ODOM x y theta tv rv accel "
                "ipc_timestamp host logger_timestamp'",
                line=lineno,
                kind="malformed ODOM line left out",
            )
            return None
        return (x, y, th)

    def _param(self, line: str, laser_x: float) -> float:
        parts = line.split()
        try:
            if len(parts) >= 3 and parts[1] == "robot_frontlaser_offset":
                return float(parts[2])
            if len(parts) >= 3 and parts[1] == "robot_front_laser_max":
                self.max_range = float(parts[2])
        except ValueError:
            pass
        return laser_x

    def _scan(
        self, kind: str, line: str, lineno: int, laser_x: float
    ) -> tuple[np.ndarray, float, float] | None:
        parts = line.split()
        try:
            if kind == "FLASER":
                n = int(parts[1])
                if n <= 0 or len(parts) != n + 11:
                    raise ValueError(f"expected {n + 11} fields for {n} beams, found {len(parts)}")
                ranges = np.array(parts[2 : 2 + n], dtype=float)
                step = math.pi / (n - 1) if n % 2 == 1 else math.pi / n
                angles = -math.pi / 2 + step * np.arange(n)
                offset = (laser_x, 0.0, 0.0)
            else:
                n = int(parts[8])
                m = int(parts[9 + n])
                if n <= 0 or m < 0 or len(parts) != n + m + 24:
                    raise ValueError(f"expected {n + m + 24} fields, found {len(parts)}")
                start, res, self.max_range = float(parts[2]), float(parts[4]), float(parts[5])
                ranges = np.array(parts[9 : 9 + n], dtype=float)
                angles = start + res * np.arange(n)
                k = 10 + n + m
                laser = _three_floats(parts[k : k + 3])
                robot = _three_floats(parts[k + 3 : k + 6])
                offset = tuple(_compose_inverse(robot, laser))
            ipc, logger = float(parts[-3]), float(parts[-1])
        except (ValueError, IndexError) as e:
            self._skip(
                f"malformed {kind} line, scan left out ({e})",
                line=lineno,
                kind=f"malformed {kind} line",
            )
            return None
        finite = np.isfinite(ranges)
        positive = finite & (ranges > 0)
        if not finite.all():
            self._note(
                f"{int((~finite).sum())} of {n} ranges not finite (no return), left out",
                line=lineno,
                kind="ranges not finite (no return), left out",
            )
        if (finite & ~positive).any():
            self._note(
                f"{int((finite & ~positive).sum())} of {n} ranges 0 or negative (no return), "
                "left out",
                line=lineno,
                kind="ranges 0 or negative (no return), left out",
            )
        if not positive.any():
            self._skip(
                f"{kind} line without a valid range (all {n} are 0, negative or not finite); "
                "scan left out",
                line=lineno,
                kind=f"{kind} line without a valid range",
            )
            return None
        ranges, angles = ranges[positive], angles[positive]
        a = angles + offset[2]
        points = np.zeros((len(ranges), 3))
        points[:, 0] = ranges * np.cos(a) + offset[0]
        points[:, 1] = ranges * np.sin(a) + offset[1]
        return points, ipc, logger

    def reference_poses(self) -> list[tuple[float, np.ndarray]]:
        """The scan lines' pose fields (GMapping's corrected trajectory): evaluation only.

        Returns (ipc_timestamp, 4x4 pose) per well-formed scan line, in file order. These are a
        SLAM result to score as a peer, never an input to a component.
        """
        out = []
        for _, line in self._lines():
            parts = line.split()
            if not parts or parts[0] not in SCAN_KINDS:
                continue
            try:
                if parts[0] == "FLASER":
                    k = 2 + int(parts[1])
                else:
                    n = int(parts[8])
                    k = 10 + n + int(parts[9 + n]) + 3
                x, y, th = (float(v) for v in parts[k : k + 3])
                out.append((float(parts[-3]), se2_matrix(x, y, th)))
            except (ValueError, IndexError):
                continue
        return out
