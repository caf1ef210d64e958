"""Bag reader: ROS 1 and ROS 2 bags written here with rosbags' own writers."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from slamrt.errors import DataError
from slamrt.io.rosbag import RosBag
from slamrt.io.sources import detect_format, open_source

SCAN, CLOUD, ODOM = (
    "sensor_msgs/msg/LaserScan",
    "sensor_msgs/msg/PointCloud2",
    "nav_msgs/msg/Odometry",
)


class Msgs:
    """Builds messages for one typestore (ROS 1 headers carry a ``seq``)."""

    def __init__(self, store: Stores) -> None:
        self.ts = get_typestore(store)
        if "tf2_msgs/msg/TFMessage" not in self.ts.types:  # ROS 1 stores lack tf2_msgs
            tf = "geometry_msgs/TransformStamped[] transforms"
            self.ts.register(get_types_from_msg(tf, "tf2_msgs/msg/TFMessage"))
        self.ros1 = store == Stores.ROS1_NOETIC
        self.T = self.ts.types

    def header(self, t: float, frame: str = "base") -> object:
        stamp = self.T["builtin_interfaces/msg/Time"](sec=int(t), nanosec=int(round(t % 1 * 1e9)))
        if self.ros1:
            return self.T["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id=frame)
        return self.T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

    def scan(self, t: float, ranges: list[float]) -> object:
        return self.T[SCAN](
            header=self.header(t), angle_min=-math.pi / 2, angle_max=math.pi / 2,
            angle_increment=math.pi / (len(ranges) - 1), time_increment=0.001, scan_time=0.1,
            range_min=0.1, range_max=20.0, ranges=np.array(ranges, dtype=np.float32),
            intensities=np.zeros(0, dtype=np.float32),
        )  # fmt: skip

    def cloud(self, t: float, pts: np.ndarray) -> object:
        field = self.T["sensor_msgs/msg/PointField"]
        fields = [field(name=n, offset=4 * k, datatype=7, count=1) for k, n in enumerate("xyz")]
        data = np.zeros((len(pts), 4), dtype="<f4")  # 16-byte points: x y z padding
        data[:, :3] = pts
        return self.T[CLOUD](
            header=self.header(t), height=1, width=len(pts), fields=fields, is_bigendian=False,
            point_step=16, row_step=16 * len(pts), data=data.view(np.uint8).reshape(-1),
            is_dense=False,
        )  # fmt: skip

    def odom(self, t: float, x: float, yaw: float) -> object:
        geo = "geometry_msgs/msg/"
        quat = self.T[geo + "Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))
        pose = self.T[geo + "Pose"](
            position=self.T[geo + "Point"](x=x, y=0.0, z=0.0), orientation=quat
        )
        cov = np.zeros(36)
        twist = self.T[geo + "Twist"](
            linear=self.T[geo + "Vector3"](x=0.0, y=0.0, z=0.0),
            angular=self.T[geo + "Vector3"](x=0.0, y=0.0, z=0.0),
        )
        return self.T[ODOM](
            header=self.header(t, "odom"), child_frame_id="base",
            pose=self.T[geo + "PoseWithCovariance"](pose=pose, covariance=cov),
            twist=self.T[geo + "TwistWithCovariance"](twist=twist, covariance=cov),
        )  # fmt: skip

    def raw(self, msg: object, msgtype: str) -> bytes:
        if self.ros1:
            return self.ts.serialize_ros1(msg, msgtype)
        return self.ts.serialize_cdr(msg, msgtype)


def write_bag(
    path: Path, ros1: bool, topics: dict[str, list[tuple[float, str, object]]], mcap: bool = False
) -> Path:
    m = Msgs(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    storage = StoragePlugin.MCAP if mcap else StoragePlugin.SQLITE3
    writer = Writer1(path) if ros1 else Writer2(path, version=9, storage_plugin=storage)
    with writer:
        for topic, items in topics.items():
            if not items:
                continue
            conn = writer.add_connection(topic, items[0][1], typestore=m.ts)
            for t, msgtype, msg in items:
                data = msg if isinstance(msg, bytes) else m.raw(msg, msgtype)
                writer.write(conn, int(t * 1e9), data)
    return path


def scans_and_odom(ros1: bool, n: int = 5) -> dict[str, list]:
    m = Msgs(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    ranges = [1.0, float("nan"), 2.0, 50.0, 3.0]  # NaN and beyond range_max: no return
    return {
        "/scan": [(10 + 0.1 * k, SCAN, m.scan(10 + 0.1 * k, ranges)) for k in range(n)],
        "/odom": [(9.95 + 0.05 * k, ODOM, m.odom(9.95 + 0.05 * k, 0.05 * k, 0.01 * k))
                  for k in range(2 * n + 2)],
    }  # fmt: skip


@pytest.mark.parametrize("ros1", [True, False], ids=["ros1", "ros2"])
def test_laserscan_with_odometry(tmp_path: Path, ros1: bool) -> None:
    path = write_bag(tmp_path / ("a.bag" if ros1 else "a"), ros1, scans_and_odom(ros1))
    assert detect_format(path) == "rosbag"
    src = open_source(path)
    assert (src.scan_topic, src.odom_topic, src.dimension) == ("/scan", "/odom", 2)
    ms = list(src)
    assert len(ms) == 5 and not src.skipped
    assert ms[0].timestamp == pytest.approx(10.0)
    np.testing.assert_allclose(ms[0].points, [[0, -1, 0], [2, 0, 0], [0, 3, 0]], atol=1e-6)
    # beams 0.001 s apart, scans 0.1 s apart: beam times are fractions of the frame interval,
    # centred on 0.5 (the deskew reference), not the sweep stretched over [0, 1]
    np.testing.assert_allclose(ms[0].point_times, [0.48, 0.5, 0.52])
    np.testing.assert_allclose(ms[1].point_times, [0.48, 0.5, 0.52], atol=1e-6)
    assert ms[0].odometry is None
    for m in ms[1:]:  # 0.1 s apart: 0.1 m forward (odom x = t - 9.95), 0.02 rad
        assert math.atan2(m.odometry[1, 0], m.odometry[0, 0]) == pytest.approx(0.02, abs=1e-6)
        assert np.linalg.norm(m.odometry[:3, 3]) == pytest.approx(0.1, abs=1e-6)


@pytest.mark.parametrize("ros1", [True, False], ids=["ros1", "ros2"])
def test_pointcloud2_skips_nan(tmp_path: Path, ros1: bool) -> None:
    m = Msgs(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    pts = np.array([[1, 2, 3], [np.nan, 0, 0], [4, 5, 6]], dtype=float)
    topics = {
        "/points": [(1.0 + k, CLOUD, m.cloud(1.0 + k, pts)) for k in range(3)],
        "/scan": scans_and_odom(ros1)["/scan"],
    }
    path = write_bag(tmp_path / ("c.bag" if ros1 else "c"), ros1, topics)
    src = RosBag(path)
    assert (src.scan_topic, src.dimension, src.odom_topic) == ("/points", 3, None)
    ms = list(src)
    assert len(ms) == 3
    np.testing.assert_allclose(ms[1].points, [[1, 2, 3], [4, 5, 6]])
    assert all(m.odometry is None for m in ms)
    assert len(list(RosBag(path, {"scan_topic": "/scan"}))) == 5
    assert RosBag(path, {"topic": "/scan"}).dimension == 2
    with pytest.raises(DataError, match="topic '/nope'; the bag has topics: /points"):
        RosBag(path, {"topic": "/nope"})


@pytest.mark.parametrize("ros1", [True, False], ids=["ros1", "ros2"])
def test_bag_without_expected_topics(tmp_path: Path, ros1: bool) -> None:
    odom_only = {"/odom": scans_and_odom(ros1)["/odom"]}
    path = write_bag(tmp_path / ("o.bag" if ros1 else "o"), ros1, odom_only)
    expected = (
        r"no sensor_msgs/msg/PointCloud2 or sensor_msgs/msg/LaserScan topic; "
        r"the bag has topics: /odom \(nav_msgs/msg/Odometry\)"
    )
    with pytest.raises(DataError, match=expected):
        RosBag(path)
    with pytest.raises(DataError, match="no sensor_msgs/msg/LaserScan topic '/laser'"):
        RosBag(path, {"scan_topic": "/laser"})


def test_ros2_mcap_storage(tmp_path: Path) -> None:
    path = write_bag(tmp_path / "m", False, scans_and_odom(False), mcap=True)
    assert any(path.glob("*.mcap")) and detect_format(path) == "rosbag"
    assert len(list(open_source(path))) == 5
    (mcap,) = path.glob("*.mcap")
    assert len(list(open_source(mcap))) == 5  # the storage file itself opens its folder


def test_corrupt_message_reported_with_frame(tmp_path: Path) -> None:
    topics = scans_and_odom(False, n=3)
    topics["/scan"][1] = (topics["/scan"][1][0], SCAN, b"\x00\x01\x00\x00garbage")
    src = RosBag(write_bag(tmp_path / "bad", False, topics))
    ms = list(src)
    assert len(ms) == 2
    (skip,) = src.skipped
    assert skip.where.endswith("bad:/scan#1") and "frame left out" in skip.reason
    assert ms[1].odometry is not None  # the increment spans the lost frame
    assert np.linalg.norm(ms[1].odometry[:3, 3]) == pytest.approx(0.2, abs=1e-6)


def test_unreadable_bags(tmp_path: Path) -> None:
    (tmp_path / "bad.bag").write_bytes(b"#ROSBAG V2.0\ngarbage")
    with pytest.raises(DataError, match=r"bad\.bag: cannot open the bag"):
        open_source(tmp_path / "bad.bag")
    (tmp_path / "b2").mkdir()
    (tmp_path / "b2" / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    with pytest.raises(DataError, match="b2: cannot open the bag"):
        open_source(tmp_path / "b2")


def test_truncated_ros1_bag_is_a_clear_error(tmp_path: Path) -> None:
    path = write_bag(tmp_path / "t.bag", True, scans_and_odom(True, n=40))
    data = path.read_bytes()
    cut = tmp_path / "cut.bag"
    cut.write_bytes(data[: len(data) // 2])  # a ROS 1 bag's index is at its end
    with pytest.raises(DataError, match=r"cut\.bag: cannot open the bag \(Bag index"):
        RosBag(cut)


def tf_message(m: Msgs, t: float, parent: str, child: str, x: float, yaw: float) -> object:
    geo = "geometry_msgs/msg/"
    quat = m.T[geo + "Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))
    tr = m.T[geo + "Transform"](translation=m.T[geo + "Vector3"](x=x, y=0.0, z=0.0), rotation=quat)
    stamped = m.T[geo + "TransformStamped"](
        header=m.header(t, parent), child_frame_id=child, transform=tr
    )
    return m.T["tf2_msgs/msg/TFMessage"](transforms=[stamped])


def scans_and_tf(ros1: bool, n: int = 5, mount_x: float = 0.2) -> dict[str, list]:
    """The scans of ``scans_and_odom`` in frame 'laser', 0.2 m ahead of base_link (/tf_static),
    and the same odometry as odom -> base_link on /tf (with a map -> odom beside it)."""
    m = Msgs(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    tfm = "tf2_msgs/msg/TFMessage"
    ranges = [1.0, float("nan"), 2.0, 50.0, 3.0]
    scans = []
    for k in range(n):
        msg = m.scan(10 + 0.1 * k, ranges)
        msg.header.frame_id = "laser"
        scans.append((10 + 0.1 * k, SCAN, msg))
    tf = [
        (t, tfm, tf_message(m, t, "odom", "base_link", 0.05 * k, 0.01 * k))
        for k, t in ((k, 9.95 + 0.05 * k) for k in range(2 * n + 2))
    ]
    tf += [(9.9, tfm, tf_message(m, 9.9, "map", "odom", 3.0, 1.0))]
    static = [(9.9, tfm, tf_message(m, 9.9, "base_link", "laser", mount_x, 0.0))]
    return {"/scan": scans, "/tf": sorted(tf, key=lambda x: x[0]), "/tf_static": static}


@pytest.mark.parametrize("ros1", [True, False], ids=["ros1", "ros2"])
def test_odometry_from_tf_and_mount_from_tf_static(tmp_path: Path, ros1: bool) -> None:
    path = write_bag(tmp_path / ("tf.bag" if ros1 else "tf"), ros1, scans_and_tf(ros1))
    src = open_source(path)
    info = src.describe()
    assert src.odom_topic is None
    assert info["odometry"].startswith("/tf odom -> base_link")
    assert info["scan_frame"] == "laser" and info["base_frame"] == "base_link"
    assert "0.2" in info["laser_mount"] and "/tf_static" in info["laser_mount"]
    ms = list(src)
    assert len(ms) == 5 and not src.skipped
    # points moved into base_link: the laser is 0.2 m ahead of it
    np.testing.assert_allclose(ms[0].points, [[0.2, -1, 0], [2.2, 0, 0], [0.2, 3, 0]], atol=1e-6)
    for m in ms[1:]:  # the motion of the /odom case: 0.1 m and 0.02 rad per scan
        assert math.atan2(m.odometry[1, 0], m.odometry[0, 0]) == pytest.approx(0.02, abs=1e-6)
        assert np.linalg.norm(m.odometry[:3, 3]) == pytest.approx(0.1, abs=1e-6)
    # the mounting from the options wins over /tf_static
    moved = list(RosBag(path, {"laser_mount": (0.0, 0.0, math.pi / 2)}))
    np.testing.assert_allclose(moved[0].points[0], [1.0, 0.0, 0.0], atol=1e-6)


def test_no_odometry_and_no_mount_is_said(tmp_path: Path) -> None:
    topics = scans_and_tf(False)
    path = write_bag(tmp_path / "s", False, {"/scan": topics["/scan"]})
    info = open_source(path).describe()
    assert info["odometry"] == "none"
    assert any("no odometry on /tf" in w for w in info["warnings"])
    # odometry of base 'base' and scans in 'laser' without /tf_static: said, identity used
    both = {"/scan": topics["/scan"], "/odom": scans_and_odom(False)["/odom"]}
    info = open_source(write_bag(tmp_path / "o", False, both)).describe()
    assert info["base_frame"] == "base" and info["laser_mount"] == "identity"
    assert any("no transform base -> laser" in w and "laser_mount" in w for w in info["warnings"])


def test_two_scan_topics_runs_on_the_named_one(tmp_path: Path) -> None:
    topics = scans_and_odom(False)
    m = Msgs(Stores.ROS2_HUMBLE)
    topics["/scan_rear"] = [(10 + 0.1 * k, SCAN, m.scan(10 + 0.1 * k, [4.0] * 5)) for k in range(3)]
    path = write_bag(tmp_path / "two", False, topics)
    assert len(list(open_source(path, params={"topic": "/scan_rear"}))) == 3
    assert open_source(path).scan_topic == "/scan"  # the busiest by default
