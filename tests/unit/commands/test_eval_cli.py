"""``slamrt eval ate|rpe|relations|carmen-reference`` through the CLI's own runner."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from typer.testing import CliRunner

from slamrt.cli import app, main
from slamrt.io.trajectory import write_kitti, write_tum
from tests.unit.eval.test_eval_helpers import fake_trajectory, moved, perturbed
from tests.unit.eval.test_eval_relations import relations_from, write_relations

runner = CliRunner()
STATS_KEYS = {"rmse", "mean", "median", "std", "max", "min", "count"}
RELATION_KEYS = {
    "trans_mean",
    "trans_std",
    "rot_mean_deg",
    "rot_std_deg",
    "count",
    "exact_trans_mean",
    "exact_rot_mean_deg",
    "exact_count",
    "local_trans_mean",
    "local_count",
    "loop_trans_mean",
    "loop_count",
    "skipped",
}


def _json(args: list[str]) -> dict:
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


@pytest.fixture
def tum_pair(tmp_path: Path) -> tuple[Path, Path]:
    gt = fake_trajectory(80)
    write_tum(tmp_path / "gt.tum", gt)
    write_tum(tmp_path / "est.tum", moved(perturbed(gt, 0.02), 0.4, (2.0, 1.0, 0.0)))
    return tmp_path / "est.tum", tmp_path / "gt.tum"


def test_ate_json_and_alignment_modes(tum_pair: tuple[Path, Path]) -> None:
    est, gt = tum_pair
    aligned = _json(["eval", "ate", str(est), str(gt), "--json"])
    assert set(aligned) == STATS_KEYS
    assert aligned["count"] == 80
    assert 0.01 < aligned["rmse"] < 0.06
    raw = _json(["eval", "ate", str(est), str(gt), "--align", "none", "--json"])
    assert raw["rmse"] > 1.0
    sim3 = _json(["eval", "ate", str(est), str(gt), "--align", "sim3", "--json"])
    assert sim3["rmse"] <= aligned["rmse"] + 1e-9


def test_ate_human_output_is_a_table(tum_pair: tuple[Path, Path]) -> None:
    est, gt = tum_pair
    result = runner.invoke(app, ["eval", "ate", str(est), str(gt)])
    assert result.exit_code == 0
    assert "ATE (m), se3 alignment" in result.stdout
    assert "rmse" in result.stdout and "count" in result.stdout


def test_rpe_json_with_delta(tum_pair: tuple[Path, Path]) -> None:
    est, gt = tum_pair
    one = _json(["eval", "rpe", str(est), str(gt), "--json"])
    assert set(one) == STATS_KEYS
    assert one["count"] == 79
    five = _json(["eval", "rpe", str(est), str(gt), "--delta", "5", "--json"])
    assert five["count"] == 15
    metres = _json(
        ["eval", "rpe", str(est), str(gt), "--delta", "5", "--delta-unit", "meters", "--json"]
    )
    assert metres["count"] >= 5


def test_kitti_files_pair_by_index_and_take_times(tmp_path: Path) -> None:
    gt = fake_trajectory(30)
    write_kitti(tmp_path / "gt.txt", gt, times_path=tmp_path / "times.txt")
    write_kitti(tmp_path / "est.kitti", moved(gt, 1.0, (1.0, 1.0, 1.0)))
    out = _json(["eval", "ate", str(tmp_path / "est.kitti"), str(tmp_path / "gt.txt"), "--json"])
    assert out["count"] == 30
    assert out["rmse"] == pytest.approx(0.0, abs=1e-6)
    write_tum(tmp_path / "est.tum", gt)
    mixed = [str(tmp_path / "est.tum"), str(tmp_path / "gt.txt")]
    out = _json(["eval", "ate", *mixed, "--gt-times", str(tmp_path / "times.txt"), "--json"])
    assert out["count"] == 30


def test_errors_are_one_line_and_exit_1(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    bad = tmp_path / "bad.tum"
    bad.write_text("1 2 3\n")
    gt = tmp_path / "gt.tum"
    write_tum(gt, fake_trajectory(5))
    with pytest.raises(SystemExit) as info:
        main(["eval", "ate", str(bad), str(gt)])
    assert info.value.code == 1
    err = capsys.readouterr().err
    assert f"{bad}:1: TUM trajectory files must have 8 entries per row, found 3" in err
    kitti = tmp_path / "gt.txt"
    write_kitti(kitti, fake_trajectory(5))
    with pytest.raises(SystemExit) as info:
        main(["eval", "ate", str(gt), str(kitti)])
    assert info.value.code == 1
    assert "--est-times/--gt-times" in capsys.readouterr().err


def test_relations_and_carmen_reference(tmp_path: Path) -> None:
    gt = fake_trajectory(50, dt=2.0, start_time=0.0, planar=True)
    write_relations(tmp_path / "r.relations", relations_from(gt, [(0, 1), (2, 9), (3, 45)]))
    log = tmp_path / "x.log"
    lines = []
    for t, pose in zip(gt.timestamps, gt.poses, strict=True):
        x, y = pose[:2, 3]
        theta = math.atan2(pose[1, 0], pose[0, 0])
        lines.append(f"FLASER 2 1.0 2.0 {x} {y} {theta} {x} {y} {theta} {t} host {t}\n")
    log.write_text("".join(lines))
    result = runner.invoke(
        app, ["eval", "carmen-reference", str(log), "-o", str(tmp_path / "g.tum")]
    )
    assert result.exit_code == 0, result.output
    out = _json(
        ["eval", "relations", str(tmp_path / "g.tum"), str(tmp_path / "r.relations")]
        + ["--time-offset", "1000", "--json"]
    )
    assert set(out) == RELATION_KEYS
    assert (out["count"], out["exact_count"], out["local_count"], out["loop_count"]) == (3, 3, 2, 1)
    assert out["trans_mean"] == pytest.approx(0.0, abs=1e-5)
    table = runner.invoke(
        app, ["eval", "relations", str(tmp_path / "g.tum"), str(tmp_path / "r.relations")]
    )
    assert table.exit_code == 0
    assert "skipped" in table.stdout


def test_real_kitti_ape_and_rpe(shared_data: Path) -> None:
    kitti = shared_data / "kitti00-trajectories"
    est, gt = str(kitti / "KITTI_00_ORB.txt"), str(kitti / "KITTI_00_gt.txt")
    ape = _json(["eval", "ate", est, gt, "--align", "se3", "--json"])
    assert ape["rmse"] == pytest.approx(1.3035, abs=1e-3)
    rpe = _json(["eval", "rpe", est, gt, "--delta", "10", "--delta-unit", "meters", "--json"])
    assert rpe["rmse"] == pytest.approx(0.22626, abs=1e-5)


def test_real_intel_gmapping_with_the_same_command(shared_data: Path, tmp_path: Path) -> None:
    intel = shared_data / "intel"
    tum = tmp_path / "gmapping.tum"
    written = runner.invoke(
        app, ["eval", "carmen-reference", str(intel / "intel-corrected.log.gz"), "-o", str(tum)]
    )
    assert written.exit_code == 0, written.output
    out = _json(
        ["eval", "relations", str(tum), str(intel / "intel.relations")]
        + ["--time-offset", "976052857.337530", "--json"]
    )
    assert out["exact_count"] == 127
    assert out["exact_trans_mean"] == pytest.approx(0.072, abs=0.0015)
    assert out["exact_rot_mean_deg"] == pytest.approx(1.28, abs=0.02)
    assert (out["local_count"], out["loop_count"]) == (95, 32)
    assert out["local_trans_mean"] == pytest.approx(0.075, abs=0.0015)


def test_relations_with_odometry_and_format_override(tmp_path: Path) -> None:
    dense = fake_trajectory(101, dt=0.1, start_time=0.0, planar=True)
    write_relations(tmp_path / "r.relations", relations_from(dense, [(13, 27), (44, 58)]))
    sparse = dense.subset(list(range(0, 101, 10)))
    write_tum(tmp_path / "est.dat", sparse)
    write_tum(tmp_path / "odo.tum", moved(dense, 0.3, (1.0, 2.0, 0.0)))
    common = ["eval", "relations", str(tmp_path / "est.dat"), str(tmp_path / "r.relations")]
    common += ["--time-offset", "1000", "--format", "tum", "--json"]
    interpolated = _json(common)
    composed = _json([*common, "--odometry", str(tmp_path / "odo.tum")])
    assert interpolated["count"] == composed["count"] == 2
    assert interpolated["exact_count"] == 0
    assert composed["trans_mean"] == pytest.approx(0.0, abs=1e-6)
    assert interpolated["trans_mean"] > composed["trans_mean"]
