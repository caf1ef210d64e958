"""CARMEN reader: small logs written here, bad inputs, and the real corrected logs."""

from __future__ import annotations

import gzip
import math
from pathlib import Path

import numpy as np
import pytest

from slamrt.errors import DataError
from slamrt.io.carmen import CarmenLog, se2_matrix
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
    # the NaN beam is left out and noted with file:line; the scan is used, not skipped
    assert ms[2].points.shape == (179, 3)
    assert not log.skipped
    assert len(log.notes) == 1 and log.notes[0].where.endswith("a.log:10")
    assert "not finite" in log.notes[0].reason
    assert log.layout == "corrected" and log.describe()["odometry"] == "anchored"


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
    assert [s.where for s in log.skipped] == [f"{path}:11"]
    assert "malformed FLASER" in log.skipped[0].reason
    assert [n.where for n in log.notes] == [f"{path}:6"]  # an ODOM line is not a frame
    assert "malformed ODOM" in log.notes[0].reason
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
    info = log.describe()
    assert info["clock"] == "index" and info["layout"] == "no odometry"
    assert any("scan index" in w for w in info["warnings"])  # said, not silent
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
    assert log.layout == "corrected" and log.odometry_mode == "anchored"
    times = np.array([m.timestamp for m in ms])
    assert np.all(np.diff(times) > 0)  # a clock, or the scan index where the log has none
    assert ms[0].odometry is None
    assert all(m.points.shape[1] == 3 and not m.points[:, 2].any() for m in ms)


def raw_log(path: Path, times: list[float], *, zero_beams: int = 0) -> Path:
    """A raw log: one ODOM line between scans, the robot driving 0.5 m per second along x
    and turning 0.1 rad per second; each ODOM line is written half-way between two scans."""
    text = ""
    for k, t in enumerate(times):
        ranges = [0.0] * zero_beams + [2.0] * (181 - zero_beams)
        text += flaser(ranges, (100.0, 100.0, 0.0), t)  # pose fields: not the odometry
        tm = t + 0.5 if k + 1 == len(times) else (t + times[k + 1]) / 2
        text += odom(0.5 * tm, 0.0, 0.1 * tm, tm)
    path.write_text(text)
    return path


def test_raw_layout_is_detected_and_interpolated(tmp_path: Path) -> None:
    times = [1.0, 2.0, 4.0, 5.0, 6.0]
    log = CarmenLog(raw_log(tmp_path / "raw.log", times))
    ms = list(log)
    assert log.layout == "raw" and log.odometry_mode == "interpolated"
    assert "0 of 5 scans" in log.describe()["layout_evidence"]
    # the odometry pose at each scan's time, interpolated between the ODOM lines around it
    # (the first scan has none before it: the first after it)
    for a, b, m in zip(times[1:-1], times[2:], ms[2:], strict=False):
        want = se2_matrix(0.5 * a, 0, 0.1 * a).T  # inverse of a rotation about z...
        want[:3, 3] = 0
        want = want @ (se2_matrix(0.5 * b, 0, 0.1 * b) - se2_matrix(0.5 * a, 0, 0))
        np.testing.assert_allclose(m.odometry[:2, 3], want[:2, 3], atol=1e-9)
        angle = math.atan2(m.odometry[1, 0], m.odometry[0, 0])
        assert math.isclose(angle, 0.1 * (b - a), abs_tol=1e-9)
    # the same log read as a corrected one gets no odometry: one ODOM line per gap
    anchored = list(CarmenLog(tmp_path / "raw.log", {"odometry": "anchored"}))
    assert all(m.odometry is None for m in anchored)


def test_zero_ranges_are_no_return_and_not_a_frame_skip(tmp_path: Path) -> None:
    log = CarmenLog(raw_log(tmp_path / "z.log", [1.0, 2.0], zero_beams=30))
    ms = list(log)
    assert [len(m.points) for m in ms] == [151, 151]  # no point at the sensor
    assert np.linalg.norm(ms[0].points[:, :2], axis=1).min() > 1.9
    assert not log.skipped and len(log.notes) == 2
    assert "0 or negative" in log.notes[0].reason


def test_bad_values_are_skipped_with_their_reason(tmp_path: Path) -> None:
    times = [float(k) for k in range(20)]
    lines = raw_log(tmp_path / "b.log", times).read_text().splitlines(keepends=True)
    nan_scan = lines[4].split()
    nan_scan[-3] = "nan"  # scan 2: ipc_timestamp NaN
    lines[4] = " ".join(nan_scan) + "\n"
    spike = lines[8].split()
    spike[-3] = "1e308"  # scan 4: one corrupt stamp far ahead
    lines[8] = " ".join(spike) + "\n"
    lines[11] = "ODOM nan 0 0 0 0 0 5.5 host 5.5\n"  # after scan 5: not finite
    lines[12] = lines[12].replace(" 2.0 ", " -1.0 ", 1)  # scan 6: a negative range
    allnan = lines[14].split()
    allnan[2:183] = ["nan"] * 181  # scan 7: no valid range
    lines[14] = " ".join(allnan) + "\n"
    path = tmp_path / "b.log"
    path.write_text("".join(lines))
    log = CarmenLog(path)
    ms = list(log)
    assert [m.timestamp for m in ms] == [0.0, 1.0, 3.0, 5.0, 6.0, *times[8:]]
    kinds = {s.where.rsplit(":", 1)[1]: s.kind for s in log.skipped}
    assert kinds == {
        "5": "timestamp not finite",
        "9": "timestamp jumps ahead of the next scans'",
        "15": "FLASER line without a valid range",
    }
    notes = {n.where.rsplit(":", 1)[1]: n.kind for n in log.notes}
    assert notes["12"] == "malformed ODOM line left out"
    assert notes["13"] == "ranges 0 or negative (no return), left out"
    assert all(np.isfinite(m.odometry).all() for m in ms[1:] if m.odometry is not None)
    assert len(ms[4].points) == 180
