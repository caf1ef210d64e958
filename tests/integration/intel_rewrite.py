"""Intel's corrected log rewritten as users record it: a cut of the first scans, the raw CARMEN
layout (one integrated ODOM line between scans, no re-anchoring line), and ROS bags with the
odometry on a topic or on /tf. Test helpers: they read the log's own ODOM stream; the scan
lines' pose fields (GMapping's) stay in the CARMEN rewrites as the reference, never as input."""

from __future__ import annotations

import gzip
import math
from pathlib import Path

import numpy as np

Pose = tuple[float, float, float]


def _compose(a: Pose, b: Pose) -> Pose:
    c, s = math.cos(a[2]), math.sin(a[2])
    th = math.atan2(math.sin(a[2] + b[2]), math.cos(a[2] + b[2]))
    return (a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], th)


def _inverse(a: Pose) -> Pose:
    c, s = math.cos(a[2]), math.sin(a[2])
    return (-c * a[0] - s * a[1], s * a[0] - c * a[1], -a[2])


def first_lines(log: Path, scans: int) -> list[str]:
    """The log's lines up to (not including) its scan line number ``scans + 1``."""
    out, seen = [], 0
    with gzip.open(log, "rt") as f:
        for line in f:
            if line.startswith(("FLASER", "ROBOTLASER1")):
                if seen == scans:
                    break
                seen += 1
            out.append(line)
    return out


def write_cut(log: Path, scans: int, target: Path) -> Path:
    """The corrected log's first ``scans`` scans, as they are."""
    target.write_text("".join(first_lines(log, scans)))
    return target


def continuous_odometry(lines: list[str]) -> list[tuple[float, Pose, int]]:
    """The ODOM stream of a corrected log made continuous: ``(time, pose, scans before)`` of
    every ODOM line but the re-anchoring ones, each segment composed onto the previous one."""
    out: list[tuple[float, Pose, int]] = []
    here: Pose = (0.0, 0.0, 0.0)  # continuous pose at the segment's anchor
    anchor: Pose | None = None
    scans = 0
    after_scan = False
    for line in lines:
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "FLASER":
            scans += 1
            after_scan = True
            if out:
                here = out[-1][1]
        elif parts[0] == "ODOM":
            pose = (float(parts[1]), float(parts[2]), float(parts[3]))
            if after_scan:  # the re-anchoring line
                anchor, after_scan = pose, False
                continue
            rel = pose if anchor is None else _compose(_inverse(anchor), pose)
            out.append((float(parts[7]), _compose(here, rel), scans))
    return out


def write_raw(log: Path, scans: int, target: Path) -> Path:
    """The first ``scans`` scans in the raw layout: between two scans, one ODOM line holding the
    continuous odometry of the last ODOM before the later scan (at that line's time)."""
    lines = first_lines(log, scans)
    odom = continuous_odometry(lines)
    last_in_gap = {}
    for t, pose, before in odom:
        last_in_gap[before] = (t, pose)
    out, seen = [], 0
    for line in lines:
        kind = line.split(maxsplit=1)[0] if line.strip() else ""
        if kind == "ODOM":
            continue
        if kind == "FLASER":
            if seen in last_in_gap:
                t, (x, y, th) = last_in_gap[seen]
                out.append(f"ODOM {x:.9f} {y:.9f} {th:.9f} 0 0 0 {t} host {t}\n")
            seen += 1
        out.append(line)
    target.write_text("".join(out))
    return target


def scans_of(lines: list[str]) -> list[tuple[float, np.ndarray]]:
    """(ipc_timestamp, ranges) of every FLASER line."""
    out = []
    for line in lines:
        parts = line.split()
        if parts and parts[0] == "FLASER":
            n = int(parts[1])
            out.append((float(parts[-3]), np.array(parts[2 : 2 + n], dtype=np.float32)))
    return out


def write_bag(
    log: Path,
    scans: int,
    target: Path,
    *,
    ros1: bool = False,
    odometry: str = "odom",
    scan_topics: tuple[str, ...] = ("/scan",),
    laser_frame: str = "base_link",
    time_increment: float = 0.0,
) -> Path:
    """The first ``scans`` scans as a bag: LaserScan on ``scan_topics`` (the same scans on each),
    the continuous odometry of every ODOM line on ``/odom`` (``odometry="odom"``) or as
    odom -> base_link on ``/tf`` (``"tf"``); a ``laser_frame`` other than base_link gets an
    identity base_link -> laser_frame on ``/tf_static``. Message times are the log's stamps;
    ``time_increment`` is the LaserScan field (s between beams; 0: no beam times)."""
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import Writer as Writer2
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if "tf2_msgs/msg/TFMessage" not in ts.types:  # ROS 1 stores lack tf2_msgs
        tf_def = "geometry_msgs/TransformStamped[] transforms"
        ts.register(get_types_from_msg(tf_def, "tf2_msgs/msg/TFMessage"))
    T = ts.types
    geo = "geometry_msgs/msg/"

    def header(t: float, frame: str) -> object:
        stamp = T["builtin_interfaces/msg/Time"](sec=int(t), nanosec=int(round(t % 1 * 1e9)))
        if ros1:
            return T["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id=frame)
        return T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

    def quat(yaw: float) -> object:
        return T[geo + "Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))

    def transform(t: float, parent: str, child: str, pose: Pose) -> object:
        tr = T[geo + "Transform"](
            translation=T[geo + "Vector3"](x=pose[0], y=pose[1], z=0.0), rotation=quat(pose[2])
        )
        return T[geo + "TransformStamped"](
            header=header(t, parent), child_frame_id=child, transform=tr
        )

    def odom_msg(t: float, pose: Pose) -> object:
        p = T[geo + "Pose"](position=T[geo + "Point"](x=pose[0], y=pose[1], z=0.0),
                            orientation=quat(pose[2]))  # fmt: skip
        zero = T[geo + "Vector3"](x=0.0, y=0.0, z=0.0)
        cov = np.zeros(36)
        return T["nav_msgs/msg/Odometry"](
            header=header(t, "odom"), child_frame_id="base_link",
            pose=T[geo + "PoseWithCovariance"](pose=p, covariance=cov),
            twist=T[geo + "TwistWithCovariance"](
                twist=T[geo + "Twist"](linear=zero, angular=zero), covariance=cov),
        )  # fmt: skip

    def scan_msg(t: float, ranges: np.ndarray) -> object:
        n = len(ranges)
        step = math.pi / (n - 1) if n % 2 else math.pi / n  # the CARMEN reader's beam angles
        return T["sensor_msgs/msg/LaserScan"](
            header=header(t, laser_frame), angle_min=-math.pi / 2,
            angle_max=-math.pi / 2 + step * (n - 1), angle_increment=step,
            time_increment=time_increment, scan_time=0.0, range_min=0.0,
            range_max=float(np.nanmax(ranges)) + 1.0,
            ranges=ranges, intensities=np.zeros(0, dtype=np.float32),
        )  # fmt: skip

    def raw(msg: object, msgtype: str) -> bytes:
        return ts.serialize_ros1(msg, msgtype) if ros1 else ts.serialize_cdr(msg, msgtype)

    lines = first_lines(log, scans)
    messages: list[tuple[str, str, float, object]] = []
    for topic in scan_topics:
        for t, ranges in scans_of(lines):
            messages.append((topic, "sensor_msgs/msg/LaserScan", t, scan_msg(t, ranges)))
    for t, pose, _ in continuous_odometry(lines):
        if odometry == "odom":
            messages.append(("/odom", "nav_msgs/msg/Odometry", t, odom_msg(t, pose)))
        else:
            tf = T["tf2_msgs/msg/TFMessage"](transforms=[transform(t, "odom", "base_link", pose)])
            messages.append(("/tf", "tf2_msgs/msg/TFMessage", t, tf))
    if laser_frame != "base_link":
        t0 = messages[0][2]
        static = transform(t0, "base_link", laser_frame, (0.0, 0.0, 0.0))
        tf = T["tf2_msgs/msg/TFMessage"](transforms=[static])
        messages.append(("/tf_static", "tf2_msgs/msg/TFMessage", t0, tf))
    writer = Writer1(target) if ros1 else Writer2(target, version=9)
    with writer:
        conns = {}
        for topic, msgtype, _, _ in messages:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=ts)
        for topic, msgtype, t, msg in sorted(messages, key=lambda m: m[2]):
            writer.write(conns[topic], int(t * 1e9), raw(msg, msgtype))
    return target
