"""ROS 1 and ROS 2 bags (through ``rosbags``): LaserScan or PointCloud2 scans, Odometry increments.

The scan topic is ``topic`` (either type), ``scan_topic`` (a ``sensor_msgs/LaserScan``, 2D) or
``cloud_topic`` (a ``sensor_msgs/PointCloud2``, 3D); without any, the busiest PointCloud2
topic is used, else the busiest LaserScan topic. LaserScan ranges outside the message's own
``[range_min, range_max]`` or not finite are no return; beam times (``time_increment``) become
point times.
PointCloud2 points with a NaN coordinate are dropped; a ``t``/``time``/``timestamp`` field
becomes point times. Timestamps are the header stamps (the bag time when a stamp is zero).

Odometry (``odom_topic``, default the busiest ``nav_msgs/Odometry`` topic, ``""`` for none):
the odometry pose is interpolated at each scan time (linear position, spherical rotation; a scan
more than ``odom_tolerance`` seconds outside the odometry gets none) and the increment between
consecutive scans is ``inverse(pose_k) @ pose_k+1``, in the odometry's body frame. A message
that cannot be decoded is reported in ``skipped`` as ``bag:topic#n``.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pydantic
from scipy.spatial.transform import Rotation, Slerp

from slamrt.errors import DataError
from slamrt.io.sources import DataSourceBase, SourceParams
from slamrt.measurement import Measurement

SCAN = "sensor_msgs/msg/LaserScan"
CLOUD = "sensor_msgs/msg/PointCloud2"
ODOM = "nav_msgs/msg/Odometry"
_FIELD_TYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
_TIME_FIELDS = ("t", "time", "timestamp")


class RosbagParams(SourceParams):
    """Options of the bag reader."""

    topic: str | None = pydantic.Field(
        None, description="Scan topic of either type (LaserScan or PointCloud2): --topic."
    )
    scan_topic: str | None = pydantic.Field(None, description="LaserScan topic to read.")
    cloud_topic: str | None = pydantic.Field(None, description="PointCloud2 topic to read.")
    odom_topic: str | None = pydantic.Field(
        None, description="Odometry topic; None picks one, '' reads no odometry."
    )
    odom_tolerance: float = pydantic.Field(
        0.1, ge=0, description="How far (s) outside the odometry a scan may be and still get it."
    )


def _bag_paths(path: Path) -> Path:
    """The path rosbags opens: a .bag file or a rosbag2 folder (a .db3/.mcap file's folder)."""
    if path.is_file() and path.suffix in (".db3", ".mcap"):
        if (path.parent / "metadata.yaml").is_file():
            return path.parent
        raise DataError("a rosbag2 file needs the metadata.yaml beside it", path=path)
    return path


def _stamp(msg: Any, bag_ns: int) -> float:
    s = msg.header.stamp
    t = s.sec + s.nanosec * 1e-9
    return t if t > 0 else bag_ns * 1e-9


def scan_points(msg: Any) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) points and (N,) times in [0, 1] (or empty) of a LaserScan message."""
    r = np.asarray(msg.ranges, dtype=np.float64)
    a = msg.angle_min + msg.angle_increment * np.arange(len(r))
    ok = np.isfinite(r) & (r >= msg.range_min) & (r <= msg.range_max)
    pts = np.zeros((int(ok.sum()), 3))
    pts[:, 0], pts[:, 1] = r[ok] * np.cos(a[ok]), r[ok] * np.sin(a[ok])
    times = np.zeros(0)
    if msg.time_increment > 0 and len(r) > 1:
        times = (np.arange(len(r)) / (len(r) - 1))[ok]
    return pts, times


def cloud_points(msg: Any) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) finite points and (N,) times in [0, 1] (or empty) of a PointCloud2 message."""
    fields = {f.name: f for f in msg.fields}
    if not {"x", "y", "z"} <= set(fields):
        raise DataError(f"PointCloud2 without x, y, z fields (has {', '.join(fields)})")
    order = ">" if msg.is_bigendian else "<"
    wanted = ["x", "y", "z"] + [n for n in _TIME_FIELDS if n in fields][:1]
    for n in wanted:
        if fields[n].datatype not in _FIELD_TYPES:
            raise DataError(f"PointCloud2 field {n!r} has unknown datatype {fields[n].datatype}")
    dtype = np.dtype(
        {
            "names": wanted,
            "formats": [order + _FIELD_TYPES[fields[n].datatype] for n in wanted],
            "offsets": [fields[n].offset for n in wanted],
            "itemsize": msg.point_step,
        }
    )
    n = msg.width * msg.height
    data = np.asarray(msg.data, dtype=np.uint8).tobytes()
    if msg.height > 1 and msg.row_step != msg.width * msg.point_step:
        rows = np.frombuffer(data, np.uint8).reshape(msg.height, msg.row_step)
        data = rows[:, : msg.width * msg.point_step].tobytes()
    if len(data) < n * msg.point_step:
        raise DataError(f"PointCloud2 data holds {len(data)} B for {n} points")
    rec = np.frombuffer(data, dtype=dtype, count=n)
    pts = np.stack([rec[c].astype(np.float64) for c in "xyz"], axis=1)
    keep = ~np.isnan(pts).any(axis=1)
    times = np.zeros(0)
    if len(wanted) == 4:
        t = rec[wanted[3]].astype(np.float64)[keep]
        span = t.max() - t.min() if len(t) else 0.0
        times = (t - t.min()) / span if span > 0 else np.zeros(len(t))
    return pts[keep], times


class OdometryTrack:
    """Odometry poses in time order, interpolated at query times."""

    def __init__(self, times: list[float], poses: list[tuple[np.ndarray, np.ndarray]]) -> None:
        order = np.argsort(times, kind="stable")
        t = np.asarray(times)[order]
        keep = np.concatenate([[True], np.diff(t) > 0]) if len(t) else np.zeros(0, bool)
        self.times = t[keep]
        self.positions = (
            np.array([poses[i][0] for i in order])[keep] if len(t) else np.zeros((0, 3))
        )
        quats = np.array([poses[i][1] for i in order])[keep] if len(t) else None
        self.rotations = Rotation.from_quat(quats) if quats is not None else None

    def pose(self, t: float, tolerance: float) -> np.ndarray | None:
        """4x4 odometry pose at time ``t``, or None outside the track (beyond ``tolerance``)."""
        if self.rotations is None or t < self.times[0] - tolerance:
            return None
        if t > self.times[-1] + tolerance:
            return None
        tc = float(np.clip(t, self.times[0], self.times[-1]))
        m = np.eye(4)
        if len(self.times) == 1:
            m[:3, :3], m[:3, 3] = self.rotations[0].as_matrix(), self.positions[0]
            return m
        m[:3, :3] = Slerp(self.times, self.rotations)([tc]).as_matrix()[0]
        m[:3, 3] = [np.interp(tc, self.times, self.positions[:, k]) for k in range(3)]
        return m


class RosBag(DataSourceBase):
    """A ROS 1 ``.bag`` or a ROS 2 bag folder as a stream of measurements."""

    name = "rosbag"
    Params = RosbagParams
    params: RosbagParams
    suffixes = (".bag", ".db3", ".mcap")

    def __init__(self, path: str | Path, params: dict | None = None) -> None:
        super().__init__(path, params)
        self.bag = _bag_paths(self.path)
        with self._reader() as reader:
            self.topics: dict[str, str] = {c.topic: c.msgtype for c in reader.connections}
            counts: dict[str, int] = {}
            for c in reader.connections:
                counts[c.topic] = counts.get(c.topic, 0) + (c.msgcount or 0)
        self.scan_topic, self.scan_type = self._pick_scan(counts)
        self.dimension = 2 if self.scan_type == SCAN else 3
        p = self.params
        odoms = [t for t, m in self.topics.items() if m == ODOM]
        if p.odom_topic:
            if self.topics.get(p.odom_topic) != ODOM:
                raise self._missing(f"no {ODOM} topic {p.odom_topic!r}")
            self.odom_topic: str | None = p.odom_topic
        else:
            self.odom_topic = (
                None if p.odom_topic == "" or not odoms else max(odoms, key=counts.__getitem__)
            )

    @contextmanager
    def _reader(self) -> Iterator[Any]:
        """An open ``AnyReader``; a bag rosbags cannot open is a DataError naming it."""
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore

        try:
            reader = AnyReader([self.bag], default_typestore=get_typestore(Stores.LATEST))
            reader.open()
        except Exception as e:  # rosbags raises its own error types for unreadable bags
            raise DataError(f"cannot open the bag ({e})", path=self.path) from e
        try:
            yield reader
        finally:
            reader.close()

    def _missing(self, what: str) -> DataError:
        listed = ", ".join(f"{t} ({m})" for t, m in sorted(self.topics.items())) or "none"
        return DataError(f"{what}; the bag has topics: {listed}", path=self.path)

    def _pick_scan(self, counts: dict[str, int]) -> tuple[str, str]:
        p = self.params
        if p.topic is not None:
            if self.topics.get(p.topic) not in (CLOUD, SCAN):
                raise self._missing(f"no {CLOUD} or {SCAN} topic {p.topic!r}")
            return p.topic, self.topics[p.topic]
        for topic, msgtype in ((p.cloud_topic, CLOUD), (p.scan_topic, SCAN)):
            if topic is not None:
                if self.topics.get(topic) != msgtype:
                    raise self._missing(f"no {msgtype} topic {topic!r}")
                return topic, msgtype
        for msgtype in (CLOUD, SCAN):
            found = [t for t, m in self.topics.items() if m == msgtype]
            if found:
                return max(found, key=counts.__getitem__), msgtype
        raise self._missing(f"no {CLOUD} or {SCAN} topic")

    @classmethod
    def sniff(cls, path: Path) -> bool:
        if path.is_dir():
            return (path / "metadata.yaml").is_file()
        if path.suffix == ".bag":
            with open(path, "rb") as f:
                return f.read(13) == b"#ROSBAG V2.0\n"
        return path.suffix in (".db3", ".mcap")

    def _odometry(self, reader: Any) -> OdometryTrack | None:
        if self.odom_topic is None:
            return None
        times, poses = [], []
        for k, conn, ns, raw in self._messages(reader, self.odom_topic):
            try:
                msg = reader.deserialize(raw, conn.msgtype)
            except Exception as e:  # a corrupt message must not stop the run
                self._skip(f"cannot decode odometry ({e})", path=f"{self.path}:{conn.topic}#{k}")
                continue
            p, q = msg.pose.pose.position, msg.pose.pose.orientation
            times.append(_stamp(msg, ns))
            poses.append((np.array([p.x, p.y, p.z]), np.array([q.x, q.y, q.z, q.w])))
        return OdometryTrack(times, poses)

    def _messages(self, reader: Any, topic: str) -> Iterator[tuple[int, Any, int, bytes]]:
        """(n, connection, bag time, raw) of ``topic``; a bag that breaks off ends with a note."""
        conns = [c for c in reader.connections if c.topic == topic]
        k = -1
        try:
            for k, (conn, ns, raw) in enumerate(reader.messages(connections=conns)):  # noqa: B007
                yield k, conn, ns, raw
        except Exception as e:  # rosbags' read errors: keep what was read, say where it broke
            self._skip(f"bag cannot be read further ({e})", path=f"{self.path}:{topic}#{k + 1}")

    def __iter__(self) -> Iterator[Measurement]:
        self.skipped, self._last_time = [], None
        with self._reader() as reader:
            track = self._odometry(reader)
            convert = scan_points if self.scan_type == SCAN else cloud_points
            index, prev_pose = 0, None
            for k, conn, ns, raw in self._messages(reader, self.scan_topic):
                where = f"{self.path}:{conn.topic}#{k}"
                try:
                    msg = reader.deserialize(raw, conn.msgtype)
                    points, times = convert(msg)
                except Exception as e:  # corrupt message or cloud layout: skip the frame
                    reason = e.message if isinstance(e, DataError) else str(e)
                    self._skip(f"cannot decode the scan ({reason}); frame left out", path=where)
                    continue
                stamp = _stamp(msg, ns)
                if not self._in_order(stamp, path=where):
                    continue
                pose = track.pose(stamp, self.params.odom_tolerance) if track else None
                odometry = None
                if index > 0 and pose is not None and prev_pose is not None:
                    odometry = np.linalg.inv(prev_pose) @ pose
                prev_pose = pose
                yield Measurement(
                    index, stamp, points, times, odometry, self.dimension, source=where
                )
                index += 1
