"""Intel's first 300 scans as users record them map as the corrected log does: the raw CARMEN
layout (one ODOM line between scans) and ROS bags with odometry on /odom or on /tf.

Each run is the default ``slamrt run`` (about 30-60 s for 300 scans). The outcome compared is
the number of maps and the APE against the log's GMapping poses (SE(3)-aligned, by time).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from slamrt.cli import main
from slamrt.eval.ape import Alignment, ape
from slamrt.eval.carmen_reference import read_carmen_reference
from slamrt.io.carmen import CarmenLog
from slamrt.io.trajectory import read_tum
from tests.integration.intel_rewrite import write_bag, write_cut, write_raw

SCANS = 300


def run(data: Path, out: Path, *args: str) -> dict:
    try:
        main(["run", str(data), "-o", str(out), "-q", "--no-plot", *args])
    except SystemExit as exc:
        assert not exc.code, f"slamrt run {data} exited with {exc.code}"
    return json.loads((out / "summary.json").read_text())


def score(out: Path, reference: Path) -> float:
    return ape(
        read_tum(out / "trajectory.tum"), read_carmen_reference(reference), alignment=Alignment.SE3
    ).stats.rmse


@pytest.fixture(scope="module")
def intel_cut(shared_data: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """The corrected log's first 300 scans, and its run."""
    log = shared_data / "intel" / "intel-corrected.log.gz"
    if not log.is_file():
        pytest.skip(f"{log} not found")
    folder = tmp_path_factory.mktemp("intel-cut")
    cut = write_cut(log, SCANS, folder / "intel-300.log")
    run(cut, folder / "out")
    return cut, folder / "out"


def test_raw_layout_maps_as_the_corrected_log(
    intel_cut: tuple[Path, Path], shared_data: Path, tmp_path: Path
) -> None:
    cut, cut_out = intel_cut
    raw = write_raw(shared_data / "intel" / "intel-corrected.log.gz", SCANS, tmp_path / "raw.log")
    summary = run(raw, tmp_path / "out")
    assert summary["source"]["layout"] == "raw"
    assert summary["source"]["odometry"] == "interpolated"
    corrected = json.loads((cut_out / "summary.json").read_text())
    assert corrected["source"]["layout"] == "corrected"
    assert summary["maps"] == corrected["maps"] == 1
    # the odometry is recovered: the raw layout's increments are the corrected log's (the
    # rewrite prints 9 digits), where reading it as a corrected log gives none at all
    pairs = zip(list(CarmenLog(cut))[1:], list(CarmenLog(raw))[1:], strict=True)
    assert max(np.abs(a.odometry - b.odometry).max() for a, b in pairs) < 1e-6
    assert all(m.odometry is None for m in CarmenLog(raw, {"odometry": "anchored"}))
    # Yet the runs are not identical: ICP and the loop validator are that sensitive (a closure
    # at scan 273 accepted in one run and not in the other; 0.098 vs 0.163 m measured; without
    # any odometry Intel's first 300 scans give 0.082 m). The bound is issue 19's 0.3 m for a
    # healthy map, with one map.
    raw_ape, cut_ape = score(tmp_path / "out", raw), score(cut_out, cut)
    assert cut_ape < 0.15 and raw_ape < MAX_APE, (raw_ape, cut_ape)


MAX_APE = 0.3  # m: a healthy map of these 300 scans (0.086-0.163 m measured on the variants)


@pytest.mark.parametrize("ros1", [False, True], ids=["ros2", "ros1"])
def test_bag_with_tf_maps_like_the_bag_with_odom(
    intel_cut: tuple[Path, Path], shared_data: Path, tmp_path: Path, ros1: bool
) -> None:
    log = shared_data / "intel" / "intel-corrected.log.gz"
    cut, cut_out = intel_cut
    name = "b.bag" if ros1 else "b"
    # beam times as a SICK LMS at 75 Hz gives them: a 7 ms sweep, scans kept every ~0.4 s.
    # Stretched over the whole frame (the reader's former beam times) they made the deskew move
    # every point by up to half a frame's motion: 9 maps, APE 7.4 m; now 1 map, 0.082 m.
    beams = 1 / (75 * 360)
    with_odom = write_bag(log, SCANS, tmp_path / f"odom-{name}", ros1=ros1, time_increment=beams)
    # /tf only, the laser in its own frame (on /tf_static), and a second scan topic: the run
    # takes the one named by --topic
    with_tf = write_bag(
        log, SCANS, tmp_path / f"tf-{name}", ros1=ros1, odometry="tf",
        scan_topics=("/scan", "/scan_rear"), laser_frame="laser", time_increment=beams,
    )  # fmt: skip
    odom_summary = run(with_odom, tmp_path / "odom")
    tf_summary = run(with_tf, tmp_path / "tf", "--topic", "/scan_rear")
    assert odom_summary["source"]["odometry"].startswith("/odom")
    assert tf_summary["source"]["odometry"].startswith("/tf odom -> base_link")
    assert tf_summary["source"]["scan_topic"].startswith("/scan_rear")
    assert tf_summary["source"]["scan_frame"] == "laser"
    assert odom_summary["maps"] == tf_summary["maps"] == 1
    odom_ape, tf_ape = score(tmp_path / "odom", cut), score(tmp_path / "tf", cut)
    assert tf_ape <= 1.1 * odom_ape and odom_ape < MAX_APE, (tf_ape, odom_ape)
