"""``slamrt bench tracker`` runs both loops on the same frames and reports comparable figures."""

from __future__ import annotations

import json
import statistics
import tempfile

import pytest
from typer.testing import CliRunner

from slamrt.bench.tracker import VARIANTS, bench_sequence, lockstep_once
from slamrt.cli import app
from slamrt.config import TRACKING_ONLY_TOML, parse_config
from slamrt.io.lidar3d import generate_sequence
from slamrt.io.sources import open_source


def generate_frames(count: int):
    with tempfile.TemporaryDirectory() as tmp:
        generate_sequence(tmp, frames=count, seed=0)
        return list(open_source(tmp, "kitti"))


def test_bench_tracker_json_has_figures_per_sequence(tmp_path):
    result = CliRunner().invoke(
        app,
        [
            "bench",
            "tracker",
            "--intel",
            str(tmp_path / "absent.log"),
            "--frames-3d",
            "20",
            "--repeats",
            "1",
            "--json",
        ],
    )
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    assert set(data["sequences"]) == {"synthetic_3d"}
    seq = data["sequences"]["synthetic_3d"]
    assert seq["frames"] == 20
    assert seq["slamrt_fps"] > 0 and seq["bare_fps"] > 0
    assert data["ratio"] == seq["ratio"] == seq["runs_ratio"][0]
    # one run: the ratio is that run's slamrt fps over its bare fps
    assert seq["ratio"] == pytest.approx(seq["slamrt_fps"] / seq["bare_fps"], rel=1e-12)


def test_lockstep_times_both_loops_on_every_frame():
    frames = generate_frames(12)
    ours, bare = lockstep_once(frames, 3)
    assert ours > 0.0 and bare > 0.0
    result = bench_sequence("s", frames, repeats=3)
    assert len(result["runs_ratio"]) == 3
    assert result["ratio"] == statistics.median(result["runs_ratio"])


def test_breakdown_benches_the_tracker_with_its_checks_off():
    """``--breakdown``: a variant's config really switches the checks off, and the checks'
    cost follows from the two ratios."""
    frames = generate_frames(12)
    result = bench_sequence("s", frames, repeats=1, breakdown=True)
    assert set(result["variants"]) == {"checks_off"}  # 3D: no line refinement to switch off
    off = result["variants"]["checks_off"]
    assert off["frames"] == 12 and off["ratio"] > 0.0
    assert result["check_cost"] == pytest.approx(1.0 - result["ratio"] / off["ratio"])
    text = TRACKING_ONLY_TOML + '\n[components.tracker]\nplugin = "kiss_icp"\n'
    config = parse_config(text + VARIANTS["checks_off"][0], path="<t>")
    assert config.components.tracker.params.checks.enabled is False
