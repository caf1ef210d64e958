"""The optimizer bench: one fast file here, every shared file behind ``-m slow``."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from slamrt.bench.optimizer import OptimizerBench, bench_file, format_table, run_bench
from slamrt.cli import app
from slamrt.errors import OptimizerError
from slamrt.posegraph.gtsam_bridge import gtsam_available

HAVE_GTSAM, WHY = gtsam_available()


def test_bench_on_intel_matches_gtsam(shared_data: Path) -> None:
    row = bench_file(shared_data / "pose-graph-g2o" / "intel.g2o", ("chordal",), HAVE_GTSAM)
    assert row.nodes == 1728 and row.ours[0].converged
    if not HAVE_GTSAM:
        pytest.skip(WHY)
    assert row.ratio() <= 1.001
    # our chi2 function and gtsam's own graph error agree on both estimates
    assert row.gtsam_error_chi2 == pytest.approx(row.gtsam_chi2, rel=1e-9)
    assert row.ours[0].gtsam_error_chi2 == pytest.approx(row.ours[0].chi2, rel=1e-9)


def test_bench_command_on_a_small_folder(shared_data: Path, tmp_path: Path) -> None:
    shutil.copy(shared_data / "pose-graph-g2o" / "MIT.g2o", tmp_path)
    result = CliRunner().invoke(app, ["bench", "optimizer", "--folder", str(tmp_path)])
    assert result.exit_code == 0, result.output
    assert "MIT.g2o" in result.stdout and "chordal" in result.stdout


def test_bench_repeats_give_the_same_estimate_and_a_median_time(shared_data: Path) -> None:
    path = shared_data / "pose-graph-g2o" / "CSAIL.g2o"
    once = bench_file(path, ("file",), HAVE_GTSAM, repeat=1)
    thrice = bench_file(path, ("file",), HAVE_GTSAM, repeat=3)
    assert thrice.ours[0].chi2 == once.ours[0].chi2  # deterministic: repeats change no estimate
    assert thrice.ours[0].solver in ("cholmod", "superlu")
    if HAVE_GTSAM:
        assert thrice.gtsam_chi2 == pytest.approx(once.gtsam_chi2, rel=1e-12)
        assert thrice.time_ratio() is not None and thrice.time_ratio() > 0
    with pytest.raises(OptimizerError, match="repeat"):
        bench_file(path, ("file",), HAVE_GTSAM, repeat=0)


@pytest.mark.slow
def test_bench_every_shared_file_within_a_thousandth_of_gtsam(shared_data: Path) -> None:
    rows, notes = run_bench(shared_data / "pose-graph-g2o", ("chordal",))
    print(format_table(OptimizerBench(rows, notes)))
    assert len(rows) == 10 and all(r.ours[0].converged for r in rows)
    if not HAVE_GTSAM:
        pytest.skip(WHY)
    worse = [(r.file, r.ratio()) for r in rows if r.ratio() > 1.001]
    assert not worse, worse


def test_3d_chi2_matches_gtsams_own_error_on_its_own_reading(tmp_path: Path) -> None:
    """Our (rot, trans) permutation of g2o's information is the one gtsam's readG2o makes."""
    if not HAVE_GTSAM:
        pytest.skip(WHY)
    import numpy as np

    from slamrt.posegraph import se3
    from slamrt.posegraph.g2o import read_g2o, write_g2o
    from slamrt.posegraph.graph import Edge, EdgeKind, PoseGraph
    from slamrt.posegraph.gtsam_bridge import gtsam_chi2, gtsam_factors
    from slamrt.posegraph.problem import Problem

    rng = np.random.default_rng(4)
    graph = PoseGraph(dimension=3)  # a noisy 3D walk, loops to nodes ten steps back
    graph.add_node(np.eye(4))
    for k in range(1, 60):
        step = np.eye(4)
        step[:3, :3] = se3.so3_exp(rng.normal(scale=0.2, size=(1, 3)))[0]
        step[:3, 3] = rng.normal(size=3)
        graph.add_node(graph.nodes[k - 1].pose @ step)
    for k in range(1, 60):
        for a in [k - 1, k - 10]:
            if a >= 0:
                noise = np.eye(4)
                noise[:3, :3] = se3.so3_exp(rng.normal(scale=0.05, size=(1, 3)))[0]
                noise[:3, 3] = rng.normal(scale=0.05, size=3)
                rel = np.linalg.inv(graph.nodes[a].pose) @ graph.nodes[k].pose @ noise
                kind = EdgeKind.ODOMETRY if a == k - 1 else EdgeKind.LOOP
                graph.add_edge(Edge(a, k, rel, np.eye(6), kind))
    for e in graph.edges:  # full, correlated information with distinct blocks
        r = rng.normal(size=(6, 6))
        e.information = r @ r.T + np.diag([50, 60, 70, 300, 400, 500.0])
    path = tmp_path / "walk.g2o"
    write_g2o(graph, path)
    problem = Problem(read_g2o(path).graph)
    mats = np.stack([graph.nodes[k].pose for k in problem.ids])
    ours = problem.chi2(problem.state_of(read_g2o(path).graph))
    theirs = gtsam_chi2(gtsam_factors(path, 3, problem, True), problem, mats)
    assert ours == pytest.approx(theirs, rel=1e-9)
