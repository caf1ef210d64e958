"""``slamrt experiment logs``: a tiny synthetic CARMEN log end to end, and the scoring parts."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from slamrt.atlas import Atlas
from slamrt.cli import app
from slamrt.errors import ConfigError, DataError
from slamrt.eval.carmen_reference import planar_pose
from slamrt.experiments.log_scoring import (
    Reference,
    choose_clock,
    closure_errors,
    read_reference,
    score,
    trace_counts,
    wrong_merges,
)
from slamrt.experiments.log_worker import BENCH_DIR
from slamrt.experiments.logs import log_name, markdown, run_logs, score_run
from slamrt.io.trajectory import Trajectory, write_tum
from slamrt.mapstore import MapStore
from slamrt.posegraph.graph import Edge, EdgeKind, PoseGraph
from tests.unit.experiments.carmen_room import write_room_log

SCANS = 12


@pytest.fixture(scope="module")
def bench(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, Path]:
    """The command run once on the synthetic room (one child process, a few seconds)."""
    folder = tmp_path_factory.mktemp("logs-bench")
    log = write_room_log(folder / "room-corrected.log", scans=SCANS)
    out = folder / "out"
    result = CliRunner().invoke(app, ["experiment", "logs", str(log), "--json", "-o", str(out)])
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout), out


def test_command_prints_one_json_document_with_the_row(bench: tuple[dict, Path]) -> None:
    doc, out = bench
    (row,) = doc["logs"]
    assert row["log"] == "room"
    assert row["scans"] == SCANS  # every FLASER line of the log
    assert row["status"] == "ok" and row["exit_code"] == 0 and row["final"]
    assert row["maps"] == 1 and row["scored"] == "all"
    assert row["losses"] == 0 and row["corrupted_map"] == 0
    assert row["wrong_merges"] in (0, None)  # a room this small may close no loop
    assert row["clock"] == "ipc_timestamp"
    # the room is noiseless and the odometry exact: the fit is within a few centimetres
    assert row["posed"] >= SCANS // 2 and row["matched"] == row["posed"]
    assert row["ape_rmse"] < 0.05 and row["rpe_rmse"] < 0.05
    assert row["peak_mb"] > 0 and row["cpu_s"] > 0
    assert json.loads((out / "logs.json").read_text())["logs"][0]["scans"] == SCANS
    assert (out / "room" / "trajectory.tum").is_file()
    assert (out / "room" / BENCH_DIR / "map_0.tum").is_file()
    assert "| room | 12 |" in (out / "logs.md").read_text()


def test_reference_gives_every_clock(tmp_path: Path) -> None:
    log = write_room_log(tmp_path / "r.log", scans=4)
    ref = read_reference(log)
    assert len(ref) == 4
    assert list(ref.stamps["index"]) == [0, 1, 2, 3]
    assert ref.stamps["ipc_timestamp"][1] == pytest.approx(1.75)
    assert ref.poses[0][0, 3] == pytest.approx(0.2)
    # a run stamped by scan index pairs on the index clock
    assert choose_clock(ref, np.array([1.0, 2.0, 3.0])) == "index"
    assert choose_clock(ref, ref.stamps["ipc_timestamp"][1:]) == "ipc_timestamp"


def test_reference_names_the_malformed_line(tmp_path: Path) -> None:
    log = tmp_path / "bad.log"
    log.write_text("ODOM 0 0 0 0 0 0 1 host 1\nFLASER 3 1 1\n")
    with pytest.raises(DataError, match=r"bad.log:2: malformed FLASER"):
        read_reference(log)


def _trajectory(xy_theta: np.ndarray) -> Trajectory:
    return Trajectory(np.arange(len(xy_theta), dtype=float), [planar_pose(*p) for p in xy_theta])


def test_ape_fits_rotation_and_translation_in_the_plane() -> None:
    rng = np.random.default_rng(0)
    truth = np.column_stack([rng.uniform(-5, 5, 30), rng.uniform(-5, 5, 30), np.zeros(30)])
    angle = math.radians(40.0)
    c, s = math.cos(angle), math.sin(angle)
    moved = truth.copy()
    moved[:, 0] = c * truth[:, 0] - s * truth[:, 1] + 3.0
    moved[:, 1] = s * truth[:, 0] + c * truth[:, 1] - 1.0
    moved[:, 2] = angle
    result = score(_trajectory(moved), _trajectory(truth))
    assert result["matched"] == 30
    assert result["ape"]["rmse"] == pytest.approx(0.0, abs=1e-9)
    assert result["rpe"]["rmse"] == pytest.approx(0.0, abs=1e-9)
    # a mirrored estimate is not fitted away (the 2D fit has no reflection)
    mirrored = truth * np.array([1.0, -1.0, 1.0])
    assert score(_trajectory(mirrored), _trajectory(truth))["ape"]["rmse"] > 1.0


def test_trace_counts_losses_and_corrupted_map(tmp_path: Path) -> None:
    flags = [False, True, True, False, True, False, False, True]
    records = []
    for k, track in enumerate(flags):
        entered = ["CorruptedMap", "Repairing"] if k == 5 else []
        records.append({"step": k, "entered": entered, "flags": {"able_to_track": track}})
    records.append({"step": 8, "entered": ["Final"], "flags": {"able_to_track": True}})
    path = tmp_path / "trace.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in records))
    counts = trace_counts(path)
    assert counts["losses"] == 2  # true -> false at steps 3 and 5
    assert counts["corrupted_map"] == 1 and counts["final"]
    path.write_text('{"step": 0}\nnot json\n')
    with pytest.raises(DataError, match=r"trace.jsonl:2"):
        trace_counts(path)


def test_a_multi_map_run_scores_its_largest_map(tmp_path: Path) -> None:
    log = write_room_log(tmp_path / "room.log", scans=8)
    ref = read_reference(log)
    out = tmp_path / "run"
    (out / BENCH_DIR).mkdir(parents=True)
    stamps = ref.stamps["ipc_timestamp"]
    write_tum(out / BENCH_DIR / "map_0.tum", list(zip(stamps[:2], ref.poses[:2], strict=True)))
    shifted = ref.poses[2:].copy()
    shifted[:, 0, 3] += 10.0  # another frame: scoring it with map 0 would be wrong
    write_tum(out / BENCH_DIR / "map_3.tum", list(zip(stamps[2:], shifted, strict=True)))
    worker = {"error": None, "maps": {"0": 2, "3": 6}}
    (out / BENCH_DIR / "worker.json").write_text(json.dumps(worker))
    run = {"exit_code": 0, "cpu_s": 1.0, "peak_mb": 10.0, "wall_s": 1.0}
    row = score_run(log, out, run)
    assert row["scored"] == "largest map (id 3) of 2"
    assert row["maps"] == 2 and row["posed"] == 8 and row["matched"] == 6
    assert row["ape_rmse"] == pytest.approx(0.0, abs=1e-6)
    assert row["status"] == "no Final"  # no trace.jsonl


def test_a_dead_worker_still_gives_its_row(tmp_path: Path) -> None:
    log = write_room_log(tmp_path / "room.log", scans=3)
    out = tmp_path / "run"
    out.mkdir()
    (out / "worker.err").write_text("Traceback ...\nMemoryError\n")
    row = score_run(log, out, {"exit_code": -9, "cpu_s": 5.0, "peak_mb": 900.0, "wall_s": 6.0})
    assert row["status"] == "exit -9 (signal)"
    assert row["error"] == "MemoryError"
    assert row["scans"] == 3 and row["maps"] is None
    assert "| room | 3 | - |" in markdown({"logs": [row]})


def test_bad_arguments_are_config_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not a file"):
        run_logs([tmp_path / "missing.log"], tmp_path / "out")
    with pytest.raises(ConfigError, match="--jobs"):
        run_logs([write_room_log(tmp_path / "r.log", scans=2)], tmp_path / "out", jobs=0)


def test_log_names() -> None:
    assert log_name(Path("a/intel-corrected.log.gz")) == "intel"
    assert log_name(Path("csail-corrected.log")) == "csail"


def _reference(xy_theta: list[tuple[float, float, float]]) -> Reference:
    stamps = np.arange(len(xy_theta), dtype=float) + 100.0
    return Reference(
        np.array([planar_pose(*p) for p in xy_theta]),
        {"ipc_timestamp": stamps, "logger_timestamp": stamps + 0.5, "index": stamps - 100.0},
    )


def _closures_atlas(reference: Reference) -> Atlas:
    """Three nodes at the reference poses (stamped by the reference's ipc clock), their
    odometry, a right loop closure 2 -> 0 and a relocalization 2 -> 1 that is 3 m and 90
    degrees off."""
    atlas = Atlas(dimension=2)
    graph = atlas.graph
    stamps = reference.stamps["ipc_timestamp"]
    for k, pose in enumerate(reference.poses):
        atlas.new_local_map(pose, np.zeros((0, 3)), timestamp=float(stamps[k]))
    poses = reference.poses
    for k in range(len(poses) - 1):
        graph.add_edge(Edge(k, k + 1, np.linalg.inv(poses[k]) @ poses[k + 1], np.eye(3)))
    right = np.linalg.inv(poses[2]) @ poses[0]
    wrong = np.linalg.inv(poses[2]) @ poses[1] @ planar_pose(3.0, 0.0, math.pi / 2)
    graph.add_edge(Edge(2, 0, right, np.eye(3), EdgeKind.LOOP, pool=0))
    graph.add_edge(Edge(2, 1, wrong, np.eye(3), EdgeKind.RELOCALIZATION, pool=1))
    return atlas


def test_closures_are_judged_by_the_reference_relative_pose() -> None:
    reference = _reference([(0.0, 0.0, 0.0), (4.0, 1.0, 0.5), (2.0, 5.0, -1.0)])
    errors = closure_errors(_closures_atlas(reference).graph, reference)
    assert [(e.source, e.target, e.kind, e.pool) for e in errors] == [
        (2, 0, "loop", 0),
        (2, 1, "relocalization", 1),
    ]
    assert errors[0].metres == pytest.approx(0.0, abs=1e-9)
    assert errors[1].metres == pytest.approx(3.0, abs=1e-9)
    assert errors[1].degrees == pytest.approx(90.0, abs=1e-6)
    (wrong,) = wrong_merges(errors)
    assert wrong.target == 1 and wrong.source_stamp == 102.0
    assert wrong_merges(errors, limit=5.0) == []
    # a graph of odometry only, or stamps no reference scan has: nothing to judge
    assert closure_errors(PoseGraph(2), reference) == []
    far = _closures_atlas(_reference([(0.0, 0.0, 0.0), (4.0, 1.0, 0.5), (2.0, 5.0, -1.0)]))
    for node in far.graph.nodes.values():
        node.timestamp += 1000.0
    assert closure_errors(far.graph, reference) == []


def test_a_run_row_counts_the_wrong_merges_of_its_saved_atlas(tmp_path: Path) -> None:
    log = write_room_log(tmp_path / "room.log", scans=3)
    reference = read_reference(log)
    out = tmp_path / "run"
    MapStore(out / "atlas").save(_closures_atlas(reference))
    row = score_run(log, out, {"exit_code": 0, "cpu_s": 1.0, "peak_mb": 10.0, "wall_s": 1.0})
    assert row["closures"] == 2 and row["wrong_merges"] == 1
    assert row["wrong_merge_max_m"] == pytest.approx(3.0, abs=1e-6)
    table = markdown({"logs": [row]})
    assert "wrong merges" in table and "| 1 | 3.000 |" in table
