"""KITTI folder reader and the synthetic 3D sequence generator."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from slamrt.errors import DataError
from slamrt.io.kitti import KittiFolder
from slamrt.io.lidar3d import LidarModel, generate_sequence
from slamrt.io.sources import detect_format, open_source


def write_bin(path: Path, points: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    rec = np.zeros((len(points), 4), dtype="<f4")
    rec[:, :3] = points
    rec.tofile(path)


def test_folder_of_bins_with_times_and_bad_file(tmp_path: Path) -> None:
    seq = tmp_path / "seq"
    for k in range(3):
        write_bin(seq / "velodyne" / f"{k:06d}.bin", np.full((5 + k, 3), float(k)))
    (seq / "velodyne" / "000001.bin").write_bytes(b"\0" * 20)  # not a multiple of 16
    (seq / "times.txt").write_text("0.0\n0.1\n0.2\n")
    assert detect_format(seq) == "kitti"
    src = open_source(seq)
    ms = list(src)
    assert [m.timestamp for m in ms] == [0.0, 0.2]
    assert [m.index for m in ms] == [0, 1]
    assert ms[1].points.shape == (7, 3) and ms[1].points.dtype == np.float64
    assert all(m.odometry is None and m.dimension == 3 for m in ms)
    (skip,) = src.skipped
    assert skip.where.endswith("000001.bin") and "multiple of 16" in skip.reason
    assert src.ground_truth() is None
    with pytest.raises(DataError, match="000001.bin: size 20 bytes"):
        list(KittiFolder(seq, {"strict": True}))


def test_bare_bin_folder_and_errors(tmp_path: Path) -> None:
    write_bin(tmp_path / "a" / "x.bin", np.ones((2, 3)))
    src = KittiFolder(tmp_path / "a", {"period": 0.5})
    assert [m.timestamp for m in src] == [0.0]
    (tmp_path / "empty").mkdir()
    with pytest.raises(DataError, match="no .bin scans"):
        KittiFolder(tmp_path / "empty")
    (tmp_path / "a" / "times.txt").write_text("0\n1\n")
    with pytest.raises(DataError, match="2 times for 1 scans"):
        KittiFolder(tmp_path / "a")
    with pytest.raises(DataError, match="unknown data format 'kiti'; installed: carmen, kitti"):
        open_source(tmp_path / "a", format="kiti")
    with pytest.raises(DataError, match="bad kitti reader parameters"):
        KittiFolder(tmp_path / "a", {"perod": 1})


def test_synthetic_sequence_through_the_kitti_reader(tmp_path: Path) -> None:
    lidar = LidarModel(rings=16, azimuth_step=1.0)
    info = generate_sequence(tmp_path / "syn", frames=20, seed=3, lidar=lidar)
    assert 40 < info.loop_length < 60
    src = open_source(tmp_path / "syn")
    ms = list(src)
    assert len(ms) == 20 and not src.skipped
    assert all(len(m.points) > 0.5 * 16 * 360 for m in ms)
    r = np.linalg.norm(ms[0].points, axis=1)
    assert r.max() <= lidar.max_range + 0.2
    assert ms[0].points[:, 2].min() == pytest.approx(-lidar.height, abs=0.1)  # the floor
    gt = src.ground_truth()
    np.testing.assert_allclose(gt.poses[0], np.eye(4), atol=1e-9)
    steps = np.linalg.norm(np.diff(gt.positions, axis=0), axis=1)
    np.testing.assert_allclose(steps, info.loop_length / 20, rtol=0.1)
    assert np.linalg.norm(gt.positions[-1]) < 3.0  # one lap: back near the start
    again = generate_sequence(tmp_path / "again", frames=2, seed=3, lidar=lidar)
    first = (again.path / "velodyne" / "000000.bin").read_bytes()
    assert first == (tmp_path / "syn" / "velodyne" / "000000.bin").read_bytes()
    other = generate_sequence(tmp_path / "other", frames=2, seed=4, lidar=lidar)
    assert (other.path / "velodyne" / "000000.bin").read_bytes() != first


def test_synthetic_sequence_point_count(tmp_path: Path) -> None:
    """How much a frame holds (its generation time is a benchmark's business, not a test's)."""
    info = generate_sequence(tmp_path / "syn", frames=40, seed=0)
    assert 20_000 <= info.mean_points <= 35_000


def test_repeated_time_is_skipped(tmp_path: Path) -> None:
    for k in range(3):
        write_bin(tmp_path / f"{k}.bin", np.ones((1, 3)))
    (tmp_path / "times.txt").write_text("0.0\n0.1\n0.1\n")
    src = KittiFolder(tmp_path)
    assert [m.timestamp for m in src] == [0.0, 0.1]
    (skip,) = src.skipped
    assert skip.where.endswith("2.bin") and "repeats the previous frame's" in skip.reason


@pytest.mark.slow
def test_full_synthetic_sequence_is_trackable(tmp_path: Path) -> None:
    """Bare KISS-ICP follows 200 frames (the scene is not degenerate)."""
    kiss_icp = pytest.importorskip("kiss_icp.kiss_icp")
    from kiss_icp.config import load_config

    generate_sequence(tmp_path / "syn", frames=200, seed=0)
    config = load_config(None)
    config.data.max_range, config.data.min_range, config.data.deskew = 50.0, 0.5, False
    config.mapping.voxel_size = 0.5
    odometry = kiss_icp.KissICP(config)
    src = open_source(tmp_path / "syn")
    estimate = []
    for m in src:
        odometry.register_frame(m.points, np.zeros(0))
        estimate.append(odometry.last_pose[:3, 3].copy())
    error = np.linalg.norm(np.array(estimate) - src.ground_truth().positions, axis=1)
    assert error.max() < 0.5  # measured: mean 0.10 m, max 0.17 m over the 50 m loop


def test_non_regular_scans_are_left_out(tmp_path: Path) -> None:
    import os

    seq = tmp_path / "seq"
    write_bin(seq / "000000.bin", np.ones((3, 3)))
    os.mkfifo(seq / "000001.bin")
    (seq / "000002.bin").symlink_to("/dev/zero")
    src = KittiFolder(seq)
    assert [m.points.shape for m in src] == [(3, 3)]
    reasons = {Path(s.where).name: s.reason for s in src.skipped}
    assert set(reasons) == {"000001.bin", "000002.bin"}
    assert all("not a regular file" in r for r in reasons.values())
    with pytest.raises(DataError, match=r"000001\.bin: scan is not a regular file"):
        list(KittiFolder(seq, {"strict": True}))


def test_the_poses_option_reads_only_files_of_the_dataset(tmp_path: Path) -> None:
    """KITTI's layout keeps poses beside the sequences (dataset/poses/00.txt): that file is
    read; a path outside the dataset, or not a .txt file, is refused before it is opened."""
    seq = tmp_path / "dataset" / "sequences" / "00"
    for k in range(2):
        write_bin(seq / "velodyne" / f"{k:06d}.bin", np.full((5, 3), float(k)))
    poses = tmp_path / "dataset" / "poses" / "00.txt"
    poses.parent.mkdir(parents=True)
    poses.write_text("1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 1 0 1 0 0 0 0 1 0\n")
    gt = KittiFolder(seq, {"poses": str(poses)}).ground_truth()
    assert gt is not None and len(gt) == 2
    np.testing.assert_allclose(gt.poses[1][:3, 3], [1.0, 0.0, 0.0])
    outside = tmp_path / "elsewhere.txt"
    outside.write_text(poses.read_text())
    for bad in ("/etc/hostname", str(outside), "../../../elsewhere.txt"):
        with pytest.raises(DataError, match="is not a .txt file inside the dataset"):
            KittiFolder(seq, {"poses": bad}).ground_truth()
