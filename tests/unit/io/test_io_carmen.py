"""CARMEN reader: small logs written here, bad inputs, and the real corrected logs."""

from __future__ import annotations

import gzip
import math
from pathlib import Path

import numpy as np
import pytest

from slamrt.errors import DataError
from slamrt.io.carmen import CarmenLog
from slamrt.io.sources import detect_format, open_source


def flaser(ranges: list[float], pose: tuple[float, float, float], t: float) -> str:
    rs = " ".join(str(r) for r in ranges)
    p = " ".join(str(v) for v in pose)
    return f"FLASER {len(ranges)} {rs} {p} {p} {t} host {t}\n"


def odom(x: float, y: float, th: float, t: float) -> str:
    return f"ODOM {x} {y} {th} 0 0 0 {t} host {t}\n"


def corrected_log(path: Path, *, gz: bool = False) -> Path:
    """Two scans as a corrected log: the scan poses are a 'reference' far from odometry."""
    text = "PARAM robot_frontlaser_offset 0.0 nohost 0\n"
    text += odom(0, 0, 0, 0.1) + odom(0, 0, 0, 0.2)
    text += flaser([1.0] * 180, (5.0, 5.0, 1.0), 1.0)
    text += odom(5.0, 5.0, 1.0, 0)  # re-anchors on the scan's corrected pose
    text += odom(5.0 + 0.5 * math.cos(1.0), 5.0 + 0.5 * math.sin(1.0), 1.1, 1.1)
    text += flaser([2.0] * 180, (9.0, -3.0, 0.0), 2.0)  # GMapping jumped: must not leak
    text += odom(9.0, -3.0, 0.0, 0)
    text += odom(9.2, -3.0, 0.0, 2.5)
    text += flaser([float("nan")] + [3.0] * 179, (9.0, -3.0, 0.0), 3.0)
    if gz:
        with gzip.open(path, "wt") as f:
            f.write(text)
    else:
        path.write_text(text)
    return path


def test_points_odometry_and_no_reference_pose(tmp_path: Path) -> None:
    log = CarmenLog(corrected_log(tmp_path / "a.log"))
    ms = list(log)
    assert [m.index for m in ms] == [0, 1, 2]
    assert [m.timestamp for m in ms] == [1.0, 2.0, 3.0]
    assert all(m.dimension == 2 for m in ms)
    assert ms[0].odometry is None
    np.testing.assert_allclose(ms[1].odometry[:2, 3], [0.5, 0.0], atol=1e-9)
    assert math.isclose(math.atan2(ms[1].odometry[1, 0], ms[1].odometry[0, 0]), 0.1)
    np.testing.assert_allclose(ms[2].odometry[:2, 3], [0.2, 0.0], atol=1e-9)
    # beams from -90 to +90 degrees, all at range 1, z = 0
    p = ms[0].points
    assert p.shape == (180, 3)
    np.testing.assert_allclose(np.linalg.norm(p[:, :2], axis=1), 1.0)
    np.testing.assert_allclose(p[0], [0.0, -1.0, 0.0], atol=1e-12)
    assert not np.any(p[:, 2])
    # the NaN beam is left out and reported with file:line
    assert ms[2].points.shape == (179, 3)
    assert len(log.skipped) == 1 and log.skipped[0].where.endswith("a.log:10")
    assert "not finite" in log.skipped[0].reason


def test_gz_and_sniffing(tmp_path: Path) -> None:
    path = corrected_log(tmp_path / "a.log.gz", gz=True)
    assert detect_format(path) == "carmen"
    assert len(list(open_source(path))) == 3
    plain = corrected_log(tmp_path / "noext")
    assert detect_format(plain) == "carmen"


def test_truncated_and_malformed_lines_are_skipped(tmp_path: Path) -> None:
    good = corrected_log(tmp_path / "a.log").read_text()
    lines = good.splitlines(keepends=True)
    lines.insert(5, "ODOM 1 2 banana 0 0 0 1.05 host 1.05\n")
    text = "".join(lines)
    path = tmp_path / "cut.log"
    path.write_text(text[:-300])  # last FLASER cut in the middle
    log = CarmenLog(path)
    ms = list(log)
    assert len(ms) == 2
    wheres = [s.where for s in log.skipped]
    assert wheres == [f"{path}:6", f"{path}:11"]
    assert "malformed ODOM" in log.skipped[0].reason
    assert "malformed FLASER" in log.skipped[1].reason
    with pytest.raises(DataError, match=r"cut\.log:6: malformed ODOM"):
        list(CarmenLog(path, {"strict": True}))


def test_truncated_gzip_is_reported(tmp_path: Path) -> None:
    full = corrected_log(tmp_path / "a.log.gz", gz=True).read_bytes()
    cut = tmp_path / "cut.log.gz"
    cut.write_bytes(full[: len(full) - 40])
    log = CarmenLog(cut)
    list(log)
    assert log.skipped and "ends early" in log.skipped[-1].reason


def test_out_of_order_scan_skipped_and_odometry_carried(tmp_path: Path) -> None:
    times = [float(k) for k in range(12)]
    times[5] = 3.5  # goes backwards
    text = ""
    for k, t in enumerate(times):
        text += flaser([1.0] * 180, (10.0 * k, 0, 0), t)  # reference poses: far apart
        text += odom(10.0 * k, 0, 0, 0) + odom(10.0 * k + 1, 0, 0, t + 0.5)
    path = tmp_path / "o.log"
    path.write_text(text)
    log = CarmenLog(path)
    ms = list(log)
    assert [m.timestamp for m in ms] == [t for k, t in enumerate(times) if k != 5]
    np.testing.assert_allclose(ms[4].odometry[:2, 3], [1.0, 0.0])
    np.testing.assert_allclose(ms[5].odometry[:2, 3], [2.0, 0.0])  # across the skipped scan
    assert "precedes" in log.skipped[0].reason and log.skipped[0].where.endswith("o.log:16")


def test_unusable_clock_falls_back_to_index(tmp_path: Path) -> None:
    text = "".join(flaser([1.0] * 181, (0, 0, 0), 0.0) for _ in range(5))
    path = tmp_path / "z.log"
    path.write_text(text)
    log = CarmenLog(path)
    ms = list(log)
    assert log.clock == "index" and [m.timestamp for m in ms] == [0, 1, 2, 3, 4]
    assert ms[1].odometry is None  # no ODOM lines: no odometry
    np.testing.assert_allclose(ms[0].points[[0, -1], :2], [[0, -1], [0, 1]], atol=1e-12)


def test_robotlaser1(tmp_path: Path) -> None:
    ranges = "1.0 1.0 1.0"
    # laser 0.2 m ahead of the robot, robot at (1, 1, pi/2)
    line = (
        f"ROBOTLASER1 0 -0.1 0.2 0.1 30.0 0.01 0 3 {ranges} 0 "
        f"1.0 1.2 {math.pi / 2} 1.0 1.0 {math.pi / 2} 0 0 0 0 0 5.0 host 5.0\n"
    )
    path = tmp_path / "r.log"
    path.write_text(line)
    log = CarmenLog(path)
    (m,) = list(log)
    assert log.max_range == 30.0
    np.testing.assert_allclose(m.points[1], [1.2, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(m.points[2], [0.2 + math.cos(0.1), math.sin(0.1), 0.0], atol=1e-9)


def test_intel_real_log(shared_data: Path) -> None:
    log = CarmenLog(shared_data / "intel" / "intel-corrected.log.gz")
    ms = list(log)
    assert len(log) == 910  # FLASER lines
    assert len(ms) + len(log.skipped) == 910  # 4 scans whose ipc_timestamp goes backwards
    assert all("precedes" in s.reason for s in log.skipped)
    assert log.clock == "ipc_timestamp"
    first = ms[0]
    line = next(x for x in gzip.open(log.path, "rt") if x.startswith("FLASER")).split()
    ranges = np.array(line[2:182], dtype=float)
    assert first.points.shape == (int(np.isfinite(ranges).sum()), 3)
    assert first.odometry is None and ms[1].odometry is not None
    steps = np.array([np.linalg.norm(m.odometry[:2, 3]) for m in ms[1:]])
    assert steps.max() < 1.5  # subsampled log: scans about 0.7 m apart
    # dead reckoning from the increments is not GMapping's trajectory
    dead = np.eye(4)
    for m in ms[1:]:
        dead = dead @ m.odometry
    ref = dict(log.reference_poses())
    gm = np.linalg.inv(ref[ms[0].timestamp]) @ ref[ms[-1].timestamp]
    assert np.linalg.norm(dead[:2, 3] - gm[:2, 3]) > 5.0
    # but each increment is close to GMapping's relative motion (odometry error only)
    errs = []
    for a, b in zip(ms[:-1], ms[1:], strict=True):
        g = np.linalg.inv(ref[a.timestamp]) @ ref[b.timestamp]
        errs.append(np.linalg.norm((np.linalg.inv(g) @ b.odometry)[:2, 3]))
    assert 0.001 < float(np.median(errs)) < 0.15


CORRECTED_LOGS = [
    "intel/intel-corrected.log.gz",
    "fr079/freiburg-079-corrected.log.gz",
    "mit-csail/csail-corrected.log.gz",
    "aces/aces-corrected.log.gz",
    *(
        f"radish-gfs-corrected/{name}-corrected.log.gz"
        for name in (
            "acapulco belgioioso edmonton fhw freiburg-101 freiburg-campus "
            "infinite-corridor orebro seattle"
        ).split()
    ),
]


@pytest.mark.parametrize("rel", CORRECTED_LOGS)
def test_every_corrected_log_reads(shared_data: Path, rel: str) -> None:
    log = open_source(shared_data / rel)
    ms = list(log)
    assert len(ms) == len(log) - len(log.skipped) and len(ms) > 200
    times = np.array([m.timestamp for m in ms])
    assert np.all(np.diff(times) > 0)  # a clock, or the scan index where the log has none
    assert ms[0].odometry is None
    assert all(m.points.shape[1] == 3 and not m.points[:, 2].any() for m in ms)
