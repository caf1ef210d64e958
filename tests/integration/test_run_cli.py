"""``slamrt run``: end-to-end runs on generated 3D LiDAR data and on the real Intel log.

These run the default chart with the default (real) components and assert on outcomes: the
states the trace shows, the trajectory against ground truth, the relations error against the
GMapping reference, and that a run stopped by SIGINT or killed by SIGKILL leaves a loadable
atlas.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from slamrt.cli import main
from slamrt.config import TRACKING_ONLY_TOML
from slamrt.eval.ape import Alignment, ape
from slamrt.eval.carmen_reference import read_carmen_reference
from slamrt.eval.relations import score_relations
from slamrt.io.lidar3d import LidarModel, generate_sequence
from slamrt.io.relations import read_relations
from slamrt.io.trajectory import read_kitti, read_tum
from slamrt.mapstore import MapStore
from slamrt.posegraph.graph import EdgeKind

INTEL_OFFSET = 976052857.337530

# The exact-relations error of the default Intel run is chaotic in the BLAS kernel: over the four
# OpenBLAS kernels of docs/results.md ("Stability across BLAS kernels") it is 0.0695 (Haswell),
# 0.102 (SkylakeX), 0.0872 (Sandybridge) and 0.0713 m (Prescott), against GMapping's 0.0721 m.
# The bounds leave a margin of about 27% above the worst kernel (0.102 m, 1.41x GMapping) and
# stay below what a wrong run gives: 0.15-0.20 m with corridor closures slid 0.5-0.9 m along the
# corridor, 0.192 m with the loop at the end of a long corridor missed.
EXACT_RELATIONS_BOUND = 0.13  # m
EXACT_RELATIONS_GMAPPING_FACTOR = 1.8  # x GMapping's 0.0721 m = 0.130 m


def _cli(*args: str) -> int:
    try:
        main(list(args))
    except SystemExit as exc:
        return int(exc.code or 0)
    return 0


def _entered(trace: Path) -> list[str]:
    out: list[str] = []
    for line in trace.read_text(encoding="utf-8").splitlines():
        record = json.loads(line)
        out.extend(record.get("entered", []))
    return out


@pytest.fixture(scope="module")
def sequence_3d(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("seq3d")
    generate_sequence(folder, frames=100, seed=3, lidar=LidarModel(rings=32, azimuth_step=0.35))
    return folder


def test_run_on_generated_3d_lidar_writes_outputs_and_tracks(sequence_3d: Path, tmp_path: Path):
    out = tmp_path / "out"
    assert _cli("run", str(sequence_3d), "-o", str(out), "-q") == 0
    for name in (
        "trajectory.tum",
        "trajectory.kitti",
        "trace.jsonl",
        "graph.g2o",
        "map.ply",
        "map.png",
        "summary.json",
        "config.toml",
    ):
        assert (out / name).is_file(), name
    assert not (out / "map.pgm").exists()  # occupancy grids are for 2D data
    assert "SE3:QUAT" in (out / "graph.g2o").read_text()
    entered = _entered(out / "trace.jsonl")
    assert entered[:3] == ["Interruptible", "Init", "Idle"]
    assert "Mapping" in entered and entered[-1] == "Final"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == 100 and summary["maps"] == 1
    est = read_tum(out / "trajectory.tum")
    gt = read_kitti(sequence_3d / "poses.txt", sequence_3d / "times.txt")
    stats = ape(est, gt, alignment=Alignment.SE3).stats
    assert stats.count >= 95
    assert stats.rmse < 0.2, stats.rmse
    atlas = MapStore(out / "atlas").load()
    assert atlas.dimension == 3 and atlas.sensor == "lidar3d"


def test_run_reports_a_missing_input_in_one_line(tmp_path: Path, capsys):
    assert _cli("run", str(tmp_path / "nope.log"), "-o", str(tmp_path / "o"), "-q") == 1
    err = capsys.readouterr().err
    assert "nope.log" in err and "Traceback" not in err


def test_run_reports_a_config_typo_by_key(tmp_path: Path, capsys, sequence_3d: Path):
    config = tmp_path / "run.toml"
    config.write_text('[components.tracker]\nplugin = "kiss_icp"\nvoxl_size = 1.0\n')
    code = _cli("run", str(sequence_3d), "--config", str(config), "-o", str(tmp_path / "o"), "-q")
    assert code == 1
    err = capsys.readouterr().err
    assert "run.toml:3" in err and "voxl_size" in err and "voxel_size" in err


@pytest.fixture(scope="module")
def intel_run(intel_default_run: Path) -> Path:
    return intel_default_run


@pytest.fixture(scope="module")
def intel_tracking_run(shared_data: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Tracking and mapping only: the default config with the loop roles switched off."""
    out = tmp_path_factory.mktemp("intel-tracking")
    (out / "tracking.toml").write_text(TRACKING_ONLY_TOML)
    log = shared_data / "intel" / "intel-corrected.log.gz"
    config = str(out / "tracking.toml")
    assert _cli("run", str(log), "-o", str(out / "run"), "-q", "--no-plot", "--config", config) == 0
    return out / "run"


def _local_relations(run: Path, shared_data: Path) -> tuple[float, float, int]:
    relations = read_relations(shared_data / "intel" / "intel.relations")
    ours = score_relations(read_tum(run / "trajectory.tum"), relations, time_offset=INTEL_OFFSET)
    reference = read_carmen_reference(shared_data / "intel" / "intel-corrected.log.gz")
    gmapping = score_relations(reference, relations, time_offset=INTEL_OFFSET)
    return ours.local_trans_mean, gmapping.local_trans_mean, ours.local_count


def test_intel_tracking_local_relations_at_or_below_gmapping(
    intel_tracking_run: Path, shared_data: Path
):
    """The tracker's own accuracy (measured 0.0626 m against GMapping's 0.0746 m)."""
    ours, gmapping, count = _local_relations(intel_tracking_run, shared_data)
    assert count >= 90
    assert ours <= gmapping, (ours, gmapping)


def test_intel_local_relations_at_or_below_gmapping(intel_run: Path, shared_data: Path):
    """Issue 3's criterion on the default run (loop closing on): measured 0.0640 m (SuperLU,
    the default install) against GMapping's 0.0746 m; 0.065-0.071 m over nine kernel and
    tracker noise variants."""
    ours, gmapping, count = _local_relations(intel_run, shared_data)
    assert count >= 90
    assert ours <= gmapping, (ours, gmapping)


def _exact_relations(run: Path, shared_data: Path) -> tuple[Any, Any]:
    relations = read_relations(shared_data / "intel" / "intel.relations")
    ours = score_relations(read_tum(run / "trajectory.tum"), relations, time_offset=INTEL_OFFSET)
    reference = read_carmen_reference(shared_data / "intel" / "intel-corrected.log.gz")
    return ours, score_relations(reference, relations, time_offset=INTEL_OFFSET)


def test_intel_default_run_closes_loops_into_one_consistent_map(intel_run: Path, shared_data: Path):
    """Loop closing under the default chart: one map, Localized visited, relations near GMapping.

    Measured on all 127 exactly matched relations (SuperLU, the default install): 0.0720 m
    against GMapping's 0.0721 m, loop relations 0.096 m (GMapping 0.065; 14 m without loop
    closing); over tracker noise settings 0.10-0.14: 0.070, 0.067, 0.072, 0.073, 0.073 m, all
    one map (CHOLMOD: see docs/results.md, section "Intel Research Lab").
    """
    ours, _ = _exact_relations(intel_run, shared_data)
    assert ours.exact_count >= 120
    assert ours.exact_trans_mean <= EXACT_RELATIONS_BOUND, ours.exact_trans_mean
    assert ours.loop_trans_mean <= 0.15, ours.loop_trans_mean
    entered = _entered(intel_run / "trace.jsonl")
    assert "Localized" in entered and "CorruptedMap" not in entered
    atlas = MapStore(intel_run / "atlas").load()
    assert len(atlas.map_ids()) == 1
    assert sum(e.kind == EdgeKind.LOOP for e in atlas.graph.edges) >= 20


def test_intel_exact_relations_near_gmapping(intel_run: Path, shared_data: Path):
    """The default run against GMapping on the exact relations: level with it on the default
    kernel (0.0720 m with SuperLU, 0.0763 m with CHOLMOD, against 0.0721 m), up to 1.41x on
    other BLAS kernels; the bound is 1.8x (see ``EXACT_RELATIONS_BOUND`` for the margin)."""
    ours, gmapping = _exact_relations(intel_run, shared_data)
    print(
        f"exact relations {ours.exact_trans_mean:.4f} m, GMapping {gmapping.exact_trans_mean:.4f}"
    )
    bound = EXACT_RELATIONS_GMAPPING_FACTOR * gmapping.exact_trans_mean
    assert ours.exact_trans_mean <= bound, (ours, gmapping)


def test_intel_run_tracks_nearly_every_frame(intel_run: Path):
    records = [json.loads(x) for x in (intel_run / "trace.jsonl").read_text().splitlines()]
    frames = [r for r in records if r.get("event") == "measurement" and "flags" in r]
    lost = [r for r in frames[2:] if not r["flags"]["able_to_track"]]
    assert len(frames) == 906
    assert len(lost) / len(frames) < 0.01
    yaml_text = (intel_run / "map.yaml").read_text()
    assert "resolution:" in yaml_text and "origin:" in yaml_text
    assert (intel_run / "map.pgm").read_bytes()[:2] == b"P5"


def _start_run(log: Path, out: Path) -> subprocess.Popen:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen(
        [sys.executable, "-m", "slamrt.cli", "run", str(log), "-o", str(out), "-q", "--no-plot"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=env,
    )


def _wait_for_checkpoint(out: Path, proc: subprocess.Popen, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while not (out / "atlas" / "manifest.json").is_file():
        if proc.poll() is not None or time.monotonic() > deadline:
            pytest.fail("the run made no checkpoint")
        time.sleep(0.05)


def test_sigint_delivers_interrupt_and_saves_the_map(shared_data: Path, tmp_path: Path):
    out = tmp_path / "out"
    proc = _start_run(shared_data / "intel" / "intel-corrected.log.gz", out)
    _wait_for_checkpoint(out, proc)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err.decode()
    assert "stopped by the user" in err.decode()
    summary = json.loads((out / "summary.json").read_text())
    assert 0 < summary["frames"] < 906
    assert _entered(out / "trace.jsonl")[-1] == "Final"
    atlas = MapStore(out / "atlas").load()
    assert len(atlas.trajectory) >= summary["frames"] - 5


def test_sigkill_leaves_a_loadable_atlas(shared_data: Path, tmp_path: Path):
    out = tmp_path / "out"
    proc = _start_run(shared_data / "intel" / "intel-corrected.log.gz", out)
    _wait_for_checkpoint(out, proc)
    time.sleep(0.7)
    proc.kill()
    proc.communicate(timeout=30)
    atlas = MapStore(out / "atlas").load()
    assert atlas.local_maps and atlas.graph.nodes
    poses = np.array([atlas.global_pose(s)[:3, 3] for s in atlas.trajectory])
    assert np.isfinite(poses).all()
