"""TUM and KITTI trajectory files, and Kümmerle relations files: round trips and errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from slamrt.errors import DataError
from slamrt.io.relations import read_relations
from slamrt.io.trajectory import (
    Trajectory,
    TrajectoryFormat,
    detect_format,
    hold_at_times,
    read_kitti,
    read_trajectory,
    read_tum,
    write_kitti,
    write_tum,
)
from tests.unit.eval.test_eval_helpers import fake_trajectory


def test_tum_round_trip(tmp_path: Path) -> None:
    traj = fake_trajectory(25)
    path = tmp_path / "est.tum"
    write_tum(path, traj)
    back = read_tum(path)
    assert np.allclose(back.timestamps, traj.timestamps)
    assert np.allclose(back.poses, traj.poses, atol=1e-7)


def test_writers_take_timestamp_pose_pairs(tmp_path: Path) -> None:
    traj = fake_trajectory(5)
    samples = list(zip(traj.timestamps, traj.poses, strict=True))
    write_tum(tmp_path / "a.tum", samples)
    write_kitti(tmp_path / "a.kitti", samples, times_path=tmp_path / "times.txt")
    assert np.allclose(read_tum(tmp_path / "a.tum").poses, traj.poses, atol=1e-7)
    back = read_kitti(tmp_path / "a.kitti", tmp_path / "times.txt")
    assert np.allclose(back.timestamps, traj.timestamps)
    assert np.allclose(back.poses, traj.poses, atol=1e-7)


def test_kitti_without_times_uses_the_index(tmp_path: Path) -> None:
    traj = fake_trajectory(7)
    write_kitti(tmp_path / "a.txt", traj)
    back = read_kitti(tmp_path / "a.txt")
    assert np.array_equal(back.timestamps, np.arange(7.0))


def test_tum_skips_comments_and_blank_lines(tmp_path: Path) -> None:
    path = tmp_path / "t.tum"
    path.write_text("# t x y z qx qy qz qw\n\n1.0 1 2 3 0 0 0 1\n2.0,4,5,6,0,0,0,2\n")
    traj = read_tum(path)
    assert len(traj) == 2
    assert np.allclose(traj.positions[1], (4, 5, 6))
    assert np.allclose(traj.poses[1, :3, :3], np.eye(3))


def test_tum_quaternion_is_scalar_last(tmp_path: Path) -> None:
    path = tmp_path / "t.tum"
    half = np.sqrt(0.5)
    path.write_text(f"0 0 0 0 0 0 {half} {half}\n")
    rotation = read_tum(path).poses[0, :3, :3]
    assert np.allclose(rotation, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)


@pytest.mark.parametrize(
    ("text", "message", "line"),
    [
        (
            "0 0 0 0 0 0 0 1\n1 2 3\n",
            "TUM trajectory files must have 8 entries per row, found 3",
            2,
        ),
        ("0 0 0 0 0 0 0 x\n", "TUM trajectory rows must hold numbers", 1),
        ("0 0 0 0 0 0 0 0\n", "non-zero quaternion", 1),
        ("0 0 0 nan 0 0 0 1\n", "finite numbers", 1),
    ],
)
def test_tum_errors_name_file_and_line(tmp_path: Path, text: str, message: str, line: int) -> None:
    path = tmp_path / "bad.tum"
    path.write_text(text)
    with pytest.raises(DataError, match=message) as info:
        read_tum(path)
    assert info.value.path == str(path)
    assert info.value.line == line
    assert str(info.value).startswith(f"{path}:{line}: ")


def test_kitti_errors(tmp_path: Path) -> None:
    path = tmp_path / "bad.txt"
    path.write_text(" ".join(["0"] * 11) + "\n")
    with pytest.raises(DataError, match="KITTI pose files must have 12 entries per row, found 11"):
        read_kitti(path)
    good = tmp_path / "good.txt"
    write_kitti(good, fake_trajectory(3))
    times = tmp_path / "times.txt"
    times.write_text("0\n1\n")
    with pytest.raises(DataError, match="2 times for 3 poses"):
        read_kitti(good, times)


def test_missing_file_is_a_data_error(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="cannot read TUM trajectory"):
        read_tum(tmp_path / "nope.tum")


def test_detect_format_by_suffix_then_content(tmp_path: Path) -> None:
    traj = fake_trajectory(3)
    write_tum(tmp_path / "a.txt", traj)
    write_kitti(tmp_path / "b.txt", traj)
    assert detect_format(tmp_path / "a.txt") is TrajectoryFormat.TUM
    assert detect_format(tmp_path / "b.txt") is TrajectoryFormat.KITTI
    assert detect_format(tmp_path / "whatever.kitti") is TrajectoryFormat.KITTI
    (tmp_path / "c.txt").write_text("1 2 3 4 5\n")
    with pytest.raises(DataError, match=r"8 entries per row \(TUM\) or 12 \(KITTI\), found 5"):
        detect_format(tmp_path / "c.txt")
    (tmp_path / "empty.txt").write_text("# nothing\n")
    with pytest.raises(DataError, match="no poses"):
        detect_format(tmp_path / "empty.txt")
    assert len(read_trajectory(tmp_path / "b.txt")) == 3


def test_times_only_apply_to_kitti(tmp_path: Path) -> None:
    write_tum(tmp_path / "a.tum", fake_trajectory(3))
    with pytest.raises(DataError, match="only applies to KITTI"):
        read_trajectory(tmp_path / "a.tum", times=tmp_path / "a.tum")


def test_trajectory_checks_lengths() -> None:
    with pytest.raises(DataError, match="one timestamp per pose"):
        Trajectory(np.zeros(3), np.tile(np.eye(4), (2, 1, 1)))


def test_relations_reader(tmp_path: Path) -> None:
    path = tmp_path / "r.relations"
    path.write_text("10.0 12.5 1.0 -0.5 0 0 0 1.5707963267948966\n\n11 13 0 0 0 0 0 0\n")
    relations = read_relations(path)
    assert len(relations) == 2
    assert np.allclose(relations.t2, (12.5, 13.0))
    assert np.allclose(relations.deltas[0, :3, 3], (1.0, -0.5, 0.0))
    assert np.allclose(relations.deltas[0, :2, :2], [[0, -1], [1, 0]], atol=1e-12)
    assert list(relations.lines) == [1, 3]
    assert np.allclose(relations.shifted(10.0).t1, (0.0, 1.0))


def test_relations_reader_errors(tmp_path: Path) -> None:
    path = tmp_path / "r.relations"
    path.write_text("1 2 3 4 5 6 7 8\n1 2 3\n")
    with pytest.raises(DataError, match="relations files must have 8 entries per row") as info:
        read_relations(path)
    assert info.value.line == 2


def test_hold_at_times_fills_missing_times_with_the_latest_earlier_pose() -> None:
    poses = np.tile(np.eye(4), (3, 1, 1))
    poses[:, 0, 3] = [1.0, 2.0, 3.0]
    trajectory = Trajectory(np.array([1.0, 2.0, 4.0]), poses)
    held, own = hold_at_times(trajectory, np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0]))
    np.testing.assert_allclose(held.timestamps, [0.0, 1.0, 2.0, 3.0, 4.0, 5.0])
    np.testing.assert_allclose(held.positions[:, 0], [1.0, 1.0, 2.0, 2.0, 3.0, 3.0])
    assert own.tolist() == [False, True, True, False, True, False]
    empty, none = hold_at_times(Trajectory(np.zeros(0), np.zeros((0, 4, 4))), np.array([1.0]))
    assert len(empty) == 0 and len(none) == 0
