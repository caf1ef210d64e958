"""ROS 1 and ROS 2 bags (through ``rosbags``): LaserScan or PointCloud2 scans, Odometry increments.

The scan topic is ``topic`` (either type), ``scan_topic`` (a ``sensor_msgs/LaserScan``, 2D) or
``cloud_topic`` (a ``sensor_msgs/PointCloud2``, 3D); without any, the busiest PointCloud2
topic is used, else the busiest LaserScan topic. LaserScan ranges outside the message's own
``[range_min, range_max]`` or not finite are no return; beam times (``time_increment``) become
point times.
PointCloud2 points with a NaN coordinate are dropped; a ``t``/``time``/``timestamp`` field
becomes point times. Timestamps are the header stamps (the bag time when a stamp is zero).

Odometry (``odom_topic``, default the busiest ``nav_msgs/Odometry`` topic, ``""`` for none;
without such a topic, the ``odom`` -> base transform on ``/tf``, see :mod:`slamrt.io.rosbag_tf`):
the odometry pose is interpolated at each scan time (linear position, spherical rotation; a scan
more than ``odom_tolerance`` seconds outside the odometry gets none) and the increment between
consecutive scans is ``inverse(pose_k) @ pose_k+1``, in the base frame. Points are moved from
the scan's ``frame_id`` into the base frame by the laser's mounting: ``laser_mount`` when given,
else the static chain base -> scan frame on ``/tf_static`` (identity, with a warning, when the
bag has none). LaserScan beam times (``time_increment``) become point times as fractions of the
interval since the previous scan, centred on 0.5 (deskewing spreads a frame's motion over [0, 1]
around 0.5), not of the sweep. ``describe()``
says which topics, frames, odometry and mounting were used. A message that cannot be decoded is
reported in ``skipped`` as ``bag:topic#n``.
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
from slamrt.io.rosbag_tf import TF_MSG, FrameTree, planar_mount, transform_matrix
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
    odom_frame: str | None = pydantic.Field(
        None, description="Parent frame of the odometry on /tf (default: found from the tree)."
    )
    base_frame: str | None = pydantic.Field(
        None, description="The robot's base frame (default: the odometry's child frame)."
    )
    laser_mount: tuple[float, float, float] | None = pydantic.Field(
        None, description="The laser on the base as x (m), y (m), yaw (rad); default /tf_static."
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
    """(N, 3) points and (N,) beam times in seconds after the first beam (or empty) of a
    LaserScan message."""
    r = np.asarray(msg.ranges, dtype=np.float64)
    a = msg.angle_min + msg.angle_increment * np.arange(len(r))
    ok = np.isfinite(r) & (r >= msg.range_min) & (r <= msg.range_max)
    pts = np.zeros((int(ok.sum()), 3))
    pts[:, 0], pts[:, 1] = r[ok] * np.cos(a[ok]), r[ok] * np.sin(a[ok])
    times = np.zeros(0)
    if np.isfinite(msg.time_increment) and msg.time_increment > 0 and len(r) > 1:
        times = (msg.time_increment * np.arange(len(r)))[ok]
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
        self._frames: dict[str, Any] | None = None  # found on first use (see _setup)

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
            pos, quat, t = (
                np.array([p.x, p.y, p.z]),
                np.array([q.x, q.y, q.z, q.w]),
                _stamp(msg, ns),
            )
            if not (np.isfinite(pos).all() and np.isfinite(quat).all() and quat.any()):
                where = f"{self.path}:{conn.topic}#{k}"
                self._note("odometry pose not finite, left out", path=where)
                continue
            times.append(t)
            poses.append((pos, quat))
        return OdometryTrack(times, poses)

    def _tree(self, reader: Any, static_only: bool) -> FrameTree:
        """The bag's transforms (``/tf_static`` always; ``/tf`` unless ``static_only``)."""
        tree = FrameTree()
        for topic, msgtype in self.topics.items():
            static = "static" in topic
            if msgtype != TF_MSG or (static_only and not static):
                continue
            for k, conn, ns, raw in self._messages(reader, topic):
                try:
                    msg = reader.deserialize(raw, conn.msgtype)
                    for tf in msg.transforms:
                        m = transform_matrix(tf.transform)
                        tree.add(static, _stamp(tf, ns), tf.header.frame_id, tf.child_frame_id, m)
                except Exception as e:  # a corrupt transform must not stop the run
                    self._note(f"cannot decode a transform ({e})", path=f"{self.path}:{topic}#{k}")
        return tree

    def _first_frame(self, reader: Any, topic: str | None) -> tuple[str, str]:
        """(header.frame_id, child_frame_id or '') of the first readable message of ``topic``."""
        if topic is None:
            return "", ""
        for _, conn, _, raw in self._messages(reader, topic):
            try:
                msg = reader.deserialize(raw, conn.msgtype)
            except Exception:  # noqa: S112 - the iteration reports bad messages
                continue
            return msg.header.frame_id.lstrip("/"), getattr(msg, "child_frame_id", "").lstrip("/")
        return "", ""

    def _setup(self, reader: Any) -> dict[str, Any]:
        """The frames: scan frame, base frame, odometry (topic or /tf pair) and mounting."""
        if self._frames is not None:
            return self._frames
        p = self.params
        scan_frame = self._first_frame(reader, self.scan_topic)[0]
        has_tf = TF_MSG in self.topics.values()
        use_tf = self.odom_topic is None and p.odom_topic != "" and has_tf
        tree = self._tree(reader, static_only=not use_tf) if has_tf else FrameTree()
        info: dict[str, Any] = {"scan_frame": scan_frame, "warnings": []}
        pair = tree.odometry_pair(scan_frame, p.odom_frame, p.base_frame) if use_tf else None
        track = None
        if self.odom_topic is not None:
            base = p.base_frame or self._first_frame(reader, self.odom_topic)[1] or scan_frame
            info["odometry"] = f"{self.odom_topic} ({ODOM})"
        elif pair is not None:
            base = pair[1]
            times, mats = tree.dynamic[pair]
            track = OdometryTrack(
                times, [(m[:3, 3], Rotation.from_matrix(m[:3, :3]).as_quat()) for m in mats]
            )
            info["odometry"] = f"/tf {pair[0]} -> {pair[1]} ({len(times)} transforms)"
        else:
            base = p.base_frame or scan_frame
            info["odometry"] = "none"
            if p.odom_topic != "":
                info["warnings"].append(
                    f"the bag has no {ODOM} topic and no odometry on /tf: the run has none"
                )
        info["base_frame"] = base
        if p.laser_mount is not None:
            mount = planar_mount(*p.laser_mount)
            info["laser_mount"] = f"{list(p.laser_mount)} (x, y, yaw from the options)"
        else:
            chain = tree.static_chain(base, scan_frame) if base and scan_frame else None
            if chain is None and base != scan_frame:
                info["warnings"].append(
                    f"no transform {base} -> {scan_frame} on /tf_static: the laser is taken at "
                    "the base's origin (set the reader option laser_mount = [x, y, yaw])"
                )
            mount = np.eye(4) if chain is None else chain
            yaw = float(np.arctan2(mount[1, 0], mount[0, 0]))
            shown = [round(float(mount[0, 3]), 4), round(float(mount[1, 3]), 4), round(yaw, 4)]
            info["laser_mount"] = (
                "identity (the scans are in the base frame)"
                if base == scan_frame
                else "identity"
                if chain is None
                else f"{shown} (x, y, yaw from /tf_static)"
            )
        self._frames = {**info, "mount": mount, "track": track}
        return self._frames

    def describe(self) -> dict[str, Any]:
        """Reader, scan topic and type, frames, the odometry used and the laser's mounting."""
        with self._reader() as reader:
            frames = self._setup(reader)
        return {
            "reader": self.name,
            "path": str(self.path),
            "scan_topic": f"{self.scan_topic} ({self.scan_type})",
            **{k: v for k, v in frames.items() if k not in ("mount", "track")},
        }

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
        self.skipped, self.notes, self._last_time = [], [], None
        with self._reader() as reader:
            frames = self._setup(reader)
            track = frames["track"] or self._odometry(reader)
            mount = frames["mount"]
            moved = not np.allclose(mount, np.eye(4))
            convert = scan_points if self.scan_type == SCAN else cloud_points
            index, prev_pose, prev_stamp = 0, None, None
            for k, conn, ns, raw in self._messages(reader, self.scan_topic):
                where = f"{self.path}:{conn.topic}#{k}"
                try:
                    msg = reader.deserialize(raw, conn.msgtype)
                    points, times = convert(msg)
                except Exception as e:  # corrupt message or cloud layout: skip the frame
                    reason = e.message if isinstance(e, DataError) else str(e)
                    self._skip(
                        f"cannot decode the scan ({reason}); frame left out",
                        path=where,
                        kind="cannot decode the scan",
                    )
                    continue
                stamp = _stamp(msg, ns)
                if not self._in_order(stamp, path=where):
                    continue
                if self.scan_type == SCAN and len(times):
                    times = _beam_fractions(times, stamp, prev_stamp, msg)
                if moved and len(points):
                    points = points @ mount[:3, :3].T + mount[:3, 3]
                pose = track.pose(stamp, self.params.odom_tolerance) if track else None
                odometry = None
                if index > 0 and pose is not None and prev_pose is not None:
                    odometry = np.linalg.inv(prev_pose) @ pose
                prev_pose, prev_stamp = pose, stamp
                yield Measurement(
                    index, stamp, points, times, odometry, self.dimension, source=where
                )
                index += 1


def _beam_fractions(
    times: np.ndarray, stamp: float, prev_stamp: float | None, msg: Any
) -> np.ndarray:
    """Beam times (s after the first beam) as fractions of the interval since the previous
    scan, centred on 0.5.

    Deskewing spreads one frame interval's motion over [0, 1] and refers points to the pose at
    0.5: a sweep shorter than the interval (a 2D laser's few milliseconds against scans kept
    every 0.4 s) must span only its share of it, around 0.5, or every point would be moved by
    up to half a frame's motion.
    """
    period = stamp - prev_stamp if prev_stamp is not None else float(msg.scan_time)
    if not (np.isfinite(period) and period > 0):
        period = float(times.max()) if len(times) and times.max() > 0 else 1.0
    sweep = float(times.max() - times.min()) if len(times) else 0.0
    return np.clip(0.5 + (times - times.min() - sweep / 2) / period, 0.0, 1.0)
