"""PLY and PCD folder readers: files written here in each supported encoding, and bad files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from slamrt.errors import DataError
from slamrt.io.pointcloud_folder import PcdFolder, PlyFolder, read_pcd, read_ply
from slamrt.io.sources import detect_format, open_source

PTS = np.array([[1.0, 2.0, 3.0], [-1.5, 0.25, 7.0], [np.nan, 0.0, 1.0]])


def ply_binary(path: Path, order: str, fmt: str) -> None:
    dtype = np.dtype([("i", order + "u1"), ("x", order + "f8"), ("y", order + "f8"),
                      ("z", order + "f8"), ("red", order + "u1")])  # fmt: skip
    rec = np.zeros(3, dtype=dtype)
    rec["x"], rec["y"], rec["z"] = PTS.T
    header = (
        f"ply\nformat {fmt} 1.0\ncomment made in a test\nelement camera 1\n"
        "property float f\nelement vertex 3\nproperty uchar i\nproperty double x\n"
        "property double y\nproperty double z\nproperty uchar red\n"
        "element face 1\nproperty list uchar int vertex_indices\nend_header\n"
    )
    cam = np.zeros(1, dtype=order + "f4").tobytes()
    face = b"\x03" + np.array([0, 1, 2], dtype=order + "i4").tobytes()
    path.write_bytes(header.encode() + cam + rec.tobytes() + face)


def test_ply_encodings(tmp_path: Path) -> None:
    (tmp_path / "a.ply").write_text(
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
        "property float z\nproperty uchar red\nelement face 0\n"
        "property list uchar int vertex_indices\nend_header\n"
        "1 2 3 255\n-1.5 0.25 7 0\nnan 0 1 4\n"
    )
    ply_binary(tmp_path / "b.ply", "<", "binary_little_endian")
    ply_binary(tmp_path / "c.ply", ">", "binary_big_endian")
    for name in "abc":
        np.testing.assert_array_equal(read_ply(tmp_path / f"{name}.ply"), PTS)
    assert detect_format(tmp_path) == "ply"
    src = open_source(tmp_path)
    ms = list(src)
    assert [m.timestamp for m in ms] == pytest.approx([0.0, 0.1, 0.2])
    assert all(m.points.shape == (3, 3) and m.dimension == 3 for m in ms)


def test_bad_ply_files(tmp_path: Path) -> None:
    ply_binary(tmp_path / "a.ply", "<", "binary_little_endian")
    data = (tmp_path / "a.ply").read_bytes()
    (tmp_path / "b.ply").write_bytes(data[: len(data) - 40])  # vertices cut
    (tmp_path / "c.ply").write_text("ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n")
    (tmp_path / "d.ply").write_text("PLY?\n")
    (tmp_path / "e.ply").write_text(
        "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n"
        "1 2\n"
    )
    src = PlyFolder(tmp_path)
    assert len(list(src)) == 1
    reasons = {Path(s.where.split(":")[0]).name: s.reason for s in src.skipped}
    assert "file ends early" in reasons["b.ply"]
    assert "header ends before 'end_header'" in reasons["c.ply"]
    assert "not a PLY file" in reasons["d.ply"]
    assert "needs properties x, y, z" in reasons["e.ply"]
    assert any(s.where.endswith("e.ply:3") for s in src.skipped)
    with pytest.raises(DataError, match=r"b\.ply:6: file ends early"):
        list(PlyFolder(tmp_path, {"strict": True}))


def pcd_header(fields: str, size: str, typ: str, count: str, n: int, data: str) -> str:
    return (
        f"# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS {fields}\n"
        f"SIZE {size}\nTYPE {typ}\nCOUNT {count}\nWIDTH {n}\nHEIGHT 1\n"
        f"VIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {data}\n"
    )


def test_pcd_encodings(tmp_path: Path) -> None:
    text = pcd_header("rgb x y z", "4 4 4 4", "U F F F", "1 1 1 1", 3, "ascii")
    text += "".join(f"7 {x} {y} {z}\n" for x, y, z in PTS)
    (tmp_path / "a.pcd").write_text(text)
    dtype = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("h", "<f8", (2,))])
    rec = np.zeros(3, dtype=dtype)
    rec["x"], rec["y"], rec["z"] = PTS.T
    head = pcd_header("x y z hist", "4 4 4 8", "F F F F", "1 1 1 2", 3, "binary")
    (tmp_path / "b.pcd").write_bytes(head.encode() + rec.tobytes())
    for name in "ab":
        np.testing.assert_allclose(read_pcd(tmp_path / f"{name}.pcd"), PTS)
    assert detect_format(tmp_path) == "pcd"
    assert detect_format(tmp_path / "b.pcd") == "pcd"
    assert len(list(PcdFolder(tmp_path / "b.pcd"))) == 1


def test_bad_pcd_files(tmp_path: Path) -> None:
    (tmp_path / "a.pcd").write_text(pcd_header("x y z", "4 4 4", "F F F", "1 1 1", 2, "binary"))
    (tmp_path / "b.pcd").write_text(
        pcd_header("x y z", "4 4 4", "F F F", "1 1 1", 1, "binary_compressed")
    )
    (tmp_path / "c.pcd").write_text(pcd_header("x y", "4 4", "F F", "1 1", 1, "ascii") + "1 2\n")
    (tmp_path / "d.pcd").write_text(
        pcd_header("x y z", "4 4 4", "F F F", "1 1 1", 2, "ascii") + "1 2 3\n"
    )
    src = PcdFolder(tmp_path)
    assert list(src) == []
    reasons = [s.reason for s in src.skipped]
    assert "file ends early" in reasons[0]
    assert "binary_compressed data ends before its sizes" in reasons[1]
    assert "needs FIELDS x y z" in reasons[2]
    assert "file ends early: POINTS 2 needs at least 12 bytes" in reasons[3]
    (tmp_path / "empty").mkdir()
    with pytest.raises(DataError, match="no .pcd files"):
        PcdFolder(tmp_path / "empty")


def test_binary_compressed_pcd_read_with_pypcd4(tmp_path: Path) -> None:
    pypcd4 = pytest.importorskip("pypcd4")
    xyz = np.array([[1.0, 2.0, 3.0], [-1.5, 0.25, 7.0], [4.0, 5.0, 6.0]] * 50, dtype=np.float32)
    intensity = np.arange(len(xyz), dtype=np.float32)[:, None]
    cloud = pypcd4.PointCloud.from_xyzi_points(np.hstack([xyz, intensity]))
    cloud.save(tmp_path / "c.pcd", encoding=pypcd4.Encoding.BINARY_COMPRESSED)
    assert b"DATA binary_compressed" in (tmp_path / "c.pcd").read_bytes()
    np.testing.assert_allclose(read_pcd(tmp_path / "c.pcd"), xyz)
    assert [m.points.shape for m in PcdFolder(tmp_path)] == [(150, 3)]


def test_compressed_sizes_checked_before_decoding(tmp_path: Path) -> None:
    head = pcd_header("x y z", "4 4 4", "F F F", "1 1 1", 2, "binary_compressed").encode()
    import struct

    cases = {
        "big.pcd": struct.pack("<II", 10, 2**32 - 1) + b"\0" * 10,  # claims 4 GiB
        "long.pcd": struct.pack("<II", 1000, 24) + b"\0" * 10,  # more than the file holds
        "ratio.pcd": struct.pack("<II", 0, 24),  # 24 B from nothing
    }
    for name, body in cases.items():
        (tmp_path / name).write_bytes(head + body)
        with pytest.raises(DataError, match=rf"{name}:\d+: bad binary_compressed data"):
            read_pcd(tmp_path / name)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("ply\nformat ascii 1.0\nelement vertex 99999999999\nproperty float x\n"
         "property float y\nproperty float z\nend_header\n1 2 3\n", r"x\.ply:3: file ends early"),
        ("ply\nformat binary_little_endian 1.0\nelement vertex 99999999999\nproperty float x\n"
         "property float y\nproperty float z\nend_header\n", r"x\.ply:3: file ends early"),
        ("ply\nformat binary_little_endian 1.0\nelement face 99999999999999\nproperty int f\n"
         "element vertex 1\nproperty float x\nproperty float y\nproperty float z\n"
         "end_header\n", r"x\.ply:3: file ends early: element 'face'"),
    ],
)  # fmt: skip
def test_ply_counts_checked_against_file_size(tmp_path: Path, text: str, message: str) -> None:
    (tmp_path / "x.ply").write_text(text)
    with pytest.raises(DataError, match=message):
        read_ply(tmp_path / "x.ply")


@pytest.mark.parametrize(
    ("points", "mode", "message"),
    [
        ("16000000000000000000", "binary", r"y\.pcd:\d+: file ends early: POINTS"),
        ("16000000000000000000", "ascii", r"y\.pcd:\d+: file ends early: POINTS"),
        ("-5", "binary", r"y\.pcd:\d+: PCD POINTS must be a non-negative integer"),
        ("1e3", "binary", r"PCD POINTS must be a non-negative integer"),
    ],
)
def test_pcd_points_checked_against_file_size(
    tmp_path: Path, points: str, mode: str, message: str
) -> None:
    text = pcd_header("x y z", "4 4 4", "F F F", "1 1 1", 1, mode).replace(
        "POINTS 1", f"POINTS {points}"
    )
    (tmp_path / "y.pcd").write_bytes(text.encode() + b"\0" * 24)
    with pytest.raises(DataError, match=message):
        read_pcd(tmp_path / "y.pcd")


def test_pcd_bad_sizes_named(tmp_path: Path) -> None:
    for sizes in ("3 4 4", "4 4 99999999999999", "4 4 x"):
        (tmp_path / "z.pcd").write_text(pcd_header("x y z", sizes, "F F F", "1 1 1", 1, "ascii"))
        with pytest.raises(DataError, match=r"z\.pcd:\d+: PCD field .*bad TYPE/SIZE/COUNT"):
            read_pcd(tmp_path / "z.pcd")


def test_non_regular_files_refused(tmp_path: Path) -> None:
    import os

    os.mkfifo(tmp_path / "f.pcd")
    with pytest.raises(DataError, match=r"f\.pcd: PCD file is not a regular file"):
        read_pcd(tmp_path / "f.pcd")
    (tmp_path / "z.ply").symlink_to("/dev/zero")
    with pytest.raises(DataError, match=r"z\.ply: PLY file is not a regular file"):
        read_ply(tmp_path / "z.ply")
