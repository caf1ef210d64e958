"""Our ATE/RPE against evo's own results on KITTI 00 (ORB-SLAM2 and S-PTAM estimates).

The zip files beside the trajectories are evo result archives (info.json, stats.json,
error_array.npz); they are unpacked into a temporary folder and compared statistic by statistic.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from slamrt.eval.ape import Alignment, ape
from slamrt.eval.association import Association
from slamrt.eval.rpe import DeltaUnit, rpe
from slamrt.io.trajectory import read_kitti

KITTI = "kitti00-trajectories"
STATS = ("rmse", "mean", "median", "std", "max", "min")


def _evo_result(folder: Path, archive: str, tmp_path: Path) -> tuple[dict, dict, np.ndarray]:
    target = tmp_path / archive
    with zipfile.ZipFile(folder / f"{archive}.zip") as zipped:
        zipped.extractall(target)
    info = json.loads((target / "info.json").read_text())
    stats = json.loads((target / "stats.json").read_text())
    errors = np.load(target / "error_array.npz")
    return info, stats, np.asarray(errors)


@pytest.fixture(scope="module")
def kitti(shared_data: Path) -> Path:
    folder = shared_data / KITTI
    if not folder.is_dir():
        pytest.skip(f"{folder} not found")
    return folder


def test_orb_ape_rmse_is_evos_1_3035(kitti: Path) -> None:
    gt = read_kitti(kitti / "KITTI_00_gt.txt", kitti / "KITTI_00_gt_times.txt")
    est = read_kitti(kitti / "KITTI_00_ORB.txt")
    result = ape(est, gt, alignment=Alignment.SE3, association=Association.INDEX)
    assert abs(result.stats.rmse - 1.3035) < 1e-3


@pytest.mark.parametrize(("name", "archive"), [("ORB", "orb"), ("SPTAM", "sptam")])
def test_ape_matches_evo(kitti: Path, tmp_path: Path, name: str, archive: str) -> None:
    info, stats, errors = _evo_result(kitti, f"{archive}_ape", tmp_path)
    assert "SE(3) Umeyama alignment" in info["title"]
    gt = read_kitti(kitti / "KITTI_00_gt.txt")
    est = read_kitti(kitti / f"KITTI_00_{name}.txt")
    result = ape(est, gt, alignment=Alignment.SE3, association=Association.INDEX)
    for key in STATS:
        assert getattr(result.stats, key) == pytest.approx(stats[key], abs=1e-6), key
    assert result.stats.count == len(errors)
    assert np.allclose(result.errors, errors, atol=1e-6)


@pytest.mark.parametrize(("name", "archive"), [("ORB", "orb"), ("SPTAM", "sptam")])
def test_rpe_matches_evo(kitti: Path, tmp_path: Path, name: str, archive: str) -> None:
    info, stats, errors = _evo_result(kitti, f"{archive}_rpe", tmp_path)
    assert "delta = 10.0 (m) using consecutive pairs" in info["title"]
    assert "not aligned" in info["title"]
    gt = read_kitti(kitti / "KITTI_00_gt.txt")
    est = read_kitti(kitti / f"KITTI_00_{name}.txt")
    result = rpe(est, gt, delta=10.0, unit=DeltaUnit.METERS, association=Association.INDEX)
    for key in STATS:
        assert getattr(result.stats, key) == pytest.approx(stats[key], abs=1e-6), key
    assert result.stats.count == len(errors)
    assert np.allclose(result.errors, errors, atol=1e-6)


def test_default_rpe_is_one_frame(kitti: Path) -> None:
    gt = read_kitti(kitti / "KITTI_00_gt.txt")
    est = read_kitti(kitti / "KITTI_00_ORB.txt")
    result = rpe(est, gt, association=Association.INDEX)
    assert result.stats.count == len(gt) - 1
    assert 0.0 < result.stats.rmse < 0.1
