"""The Kümmerle relations metric, the CARMEN reference reader, and the Intel GMapping check."""

from __future__ import annotations

import gzip
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from slamrt.errors import DataError
from slamrt.eval.carmen_reference import read_carmen_reference
from slamrt.eval.geometry import relative
from slamrt.eval.relations import INTEL_TIME_OFFSET, score_relations
from slamrt.io.relations import Relations, read_relations
from slamrt.io.trajectory import Trajectory
from tests.unit.eval.test_eval_helpers import fake_trajectory, moved

OFFSET = 1000.0


def relations_from(gt: Trajectory, pairs: list[tuple[int, int]], offset: float = OFFSET):
    """Relations between poses of ``gt`` (exact), with times shifted by ``offset``."""
    t1 = np.array([gt.timestamps[i] for i, _ in pairs]) + offset
    t2 = np.array([gt.timestamps[j] for _, j in pairs]) + offset
    deltas = np.array([relative(gt.poses[i], gt.poses[j]) for i, j in pairs])
    return Relations(t1, t2, deltas, np.arange(1, len(pairs) + 1))


def write_relations(path: Path, relations: Relations) -> None:
    rows = []
    for t1, t2, delta in zip(relations.t1, relations.t2, relations.deltas, strict=True):
        yaw = Rotation.from_matrix(delta[:3, :3]).as_euler("ZYX")[0]
        x, y, _ = delta[:3, 3]
        rows.append(f"{t1:.6f} {t2:.6f} {x:.9f} {y:.9f} 0 0 0 {yaw:.12f}\n")
    path.write_text("".join(rows))


def test_a_perfect_estimate_scores_zero_in_any_world_frame(tmp_path: Path) -> None:
    gt = fake_trajectory(100, dt=1.0, start_time=0.0, planar=True)
    relations = relations_from(gt, [(i, i + 1) for i in range(99)] + [(0, 70), (5, 90)])
    write_relations(tmp_path / "r.relations", relations)
    est = moved(gt, 1.2, (10.0, -4.0, 0.0))
    result = score_relations(est, read_relations(tmp_path / "r.relations"), time_offset=OFFSET)
    assert result.count == result.exact_count == 101
    assert result.trans_mean == pytest.approx(0.0, abs=1e-6)
    assert result.rot_mean_deg == pytest.approx(0.0, abs=1e-6)
    assert (result.local_count, result.loop_count, result.skipped) == (99, 2, 0)


def test_known_translation_and_rotation_errors() -> None:
    gt = fake_trajectory(10, dt=1.0, start_time=0.0, planar=True)
    poses = gt.poses.copy()
    poses[4, :3, 3] += (0.3, 0.4, 0.0)
    poses[7, :3, :3] = poses[7, :3, :3] @ Rotation.from_euler("z", 10, degrees=True).as_matrix()
    est = Trajectory(gt.timestamps, poses)
    result = score_relations(est, relations_from(gt, [(3, 4), (6, 7)]), time_offset=OFFSET)
    assert result.trans_errors == pytest.approx([0.5, 0.0], abs=1e-9)
    assert result.rot_errors_deg == pytest.approx([0.0, 10.0], abs=1e-9)
    assert result.trans_mean == pytest.approx(0.25)
    assert result.trans_std == pytest.approx(0.25)
    assert result.rot_mean_deg == pytest.approx(5.0)


def test_tolerance_decides_exact_matches_and_outside_is_skipped() -> None:
    gt = fake_trajectory(20, dt=1.0, start_time=0.0, planar=True)
    relations = relations_from(gt, [(1, 2), (3, 5), (10, 11)])
    jittered = Relations(
        relations.t1 + np.array([0.004, 0.5, 30.0]),
        relations.t2 + np.array([-0.005, 0.0, 30.0]),
        relations.deltas,
        relations.lines,
    )
    result = score_relations(gt, jittered, time_offset=OFFSET, tolerance=0.006)
    assert (result.count, result.exact_count, result.skipped) == (2, 1, 1)
    assert list(result.exact) == [True, False]
    tight = score_relations(gt, jittered, time_offset=OFFSET, tolerance=0.001)
    assert tight.exact_count == 0
    assert math.isnan(tight.exact_trans_mean)
    assert tight.to_dict()["exact_trans_mean"] is None
    nothing = score_relations(gt, jittered, time_offset=0.0)
    assert (nothing.count, nothing.skipped) == (0, 3)
    assert nothing.to_dict()["trans_mean"] is None


def test_interpolation_and_odometry_between_estimated_poses() -> None:
    dense = fake_trajectory(101, dt=0.1, start_time=0.0, planar=True)
    sparse = dense.subset(np.arange(0, 101, 10))
    pairs = [(13, 27), (44, 58), (61, 96)]
    relations = relations_from(dense, pairs)
    interpolated = score_relations(sparse, relations, time_offset=OFFSET)
    assert interpolated.count == 3
    assert interpolated.exact_count == 0
    assert interpolated.trans_mean > 1e-3
    odometry = moved(dense, -0.4, (2.0, 3.0, 0.0))
    composed = score_relations(sparse, relations, time_offset=OFFSET, odometry=odometry)
    assert composed.count == 3
    assert composed.trans_mean == pytest.approx(0.0, abs=1e-9)
    assert composed.rot_mean_deg == pytest.approx(0.0, abs=1e-6)


def _flaser(x: float, y: float, theta: float, stamp: float) -> str:
    return f"FLASER 3 1.0 2.0 3.0 {x} {y} {theta} {x} {y} {theta} {stamp} host {stamp}\n"


def test_carmen_reference_reader(tmp_path: Path) -> None:
    text = (
        "# comment\nPARAM a b\nODOM 0 0 0 0 0 0 0.1 host 0.1\n"
        + _flaser(1.0, 2.0, 0.5, 3.25)
        + "ODOM 9 9 9 0 0 0 3.3 host 3.3\n"
        + _flaser(-1.0, 0.5, -3.0, 4.75)
    )
    plain = tmp_path / "x.log"
    plain.write_text(text)
    packed = tmp_path / "x.log.gz"
    with gzip.open(packed, "wt") as handle:
        handle.write(text)
    for path in (plain, packed):
        traj = read_carmen_reference(path)
        assert np.allclose(traj.timestamps, (3.25, 4.75))
        assert np.allclose(traj.positions[0], (1.0, 2.0, 0.0))
        assert np.allclose(
            traj.poses[1, :2, :2], [[math.cos(-3), -math.sin(-3)], [math.sin(-3), math.cos(-3)]]
        )


def test_carmen_reference_errors(tmp_path: Path) -> None:
    bad = tmp_path / "bad.log"
    bad.write_text(_flaser(0, 0, 0, 1.0) + "FLASER 180 1 2 3\n")
    with pytest.raises(DataError, match="FLASER lines must be") as info:
        read_carmen_reference(bad)
    assert info.value.line == 2
    empty = tmp_path / "empty.log"
    empty.write_text("ODOM 0 0 0 0 0 0 0 h 0\n")
    with pytest.raises(DataError, match="no FLASER lines"):
        read_carmen_reference(empty)


def test_intel_gmapping_reference_on_the_kummerle_relations(shared_data: Path) -> None:
    intel = shared_data / "intel"
    gmapping = read_carmen_reference(intel / "intel-corrected.log.gz")
    assert len(gmapping) == 910
    result = score_relations(
        gmapping, read_relations(intel / "intel.relations"), time_offset=INTEL_TIME_OFFSET
    )
    assert result.exact_count == 127
    assert result.exact_trans_mean == pytest.approx(0.072, abs=0.0015)
    assert result.exact_rot_mean_deg == pytest.approx(1.28, abs=0.02)
    assert result.local_count == 95
    assert result.local_trans_mean == pytest.approx(0.075, abs=0.0015)
    assert result.loop_count == 32
    assert result.skipped == 0
    assert result.count == 2984
