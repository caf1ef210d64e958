"""Output writers: PLY, map_server grid (PGM + YAML), the summary and the results folder."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from slamrt.atlas import Atlas
from slamrt.errors import DataError
from slamrt.io.occupancy import FREE, OCCUPIED, UNKNOWN, occupancy_grid
from slamrt.io.writers import (
    run_summary,
    state_visits,
    write_atlas_ply,
    write_occupancy_grid,
    write_ply,
    write_results,
)
from slamrt.posegraph.graph import Edge, EdgeKind


def read_ply(path: Path) -> tuple[list[str], np.ndarray]:
    """A minimal PLY reader for the tests: header lines and the vertex records."""
    data = path.read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode("ascii").splitlines()
    props = [line.split() for line in header if line.startswith("property")]
    dtype = [(name, {"float": "<f4", "int": "<i4"}[kind]) for _, kind, name in props]
    count = int(next(line for line in header if line.startswith("element vertex")).split()[-1])
    if "format ascii 1.0" in header:
        rows = np.loadtxt(data[end:].decode().splitlines(), ndmin=2).reshape(count, len(dtype))
        out = np.empty(count, dtype=dtype)
        for i, (name, _) in enumerate(dtype):
            out[name] = rows[:, i]
        return header, out
    return header, np.frombuffer(data[end:], dtype=dtype, count=count)


def _pose(x: float, y: float) -> np.ndarray:
    pose = np.eye(4)
    pose[:2, 3] = [x, y]
    return pose


def room_atlas() -> Atlas:
    """A 4 m x 4 m room around (5, 1) with an extra wall segment seen from a second map."""
    atlas = Atlas(dimension=2, sensor="laser2d")
    t = np.linspace(-2.0, 2.0, 200)
    side = np.full_like(t, 2.0)
    walls = np.concatenate(
        [np.c_[t, side], np.c_[t, -side], np.c_[side, t], np.c_[-side, t]], axis=0
    )
    first = atlas.new_local_map(_pose(5.0, 1.0), np.c_[walls, np.zeros(len(walls))])
    second = atlas.new_local_map(_pose(5.5, 1.0), np.c_[walls * 0.5, np.zeros(len(walls))])
    atlas.graph.add_edge(Edge(first.node_id, second.node_id, _pose(0.5, 0), np.eye(3)))
    atlas.graph.add_edge(Edge(0, 1, _pose(0.5, 0), np.eye(3), EdgeKind.LOOP, pool=0))
    for k in range(5):
        atlas.add_sample(k, first.node_id, _pose(0.1 * k, 0), "Mapping")
    atlas.add_sample(5, second.node_id, _pose(0, 0), "Localized")
    atlas.start_new_map()
    third = atlas.new_local_map(_pose(0.0, 0.0), np.c_[walls[:100], np.zeros(100)])
    atlas.add_sample(6, third.node_id, np.eye(4), "Mapping")
    return atlas


@pytest.mark.parametrize("binary", [True, False])
def test_ply_round_trip(tmp_path: Path, binary: bool) -> None:
    points = np.random.default_rng(0).normal(size=(50, 3))
    write_ply(tmp_path / "m.ply", points, np.arange(50) % 3, binary=binary)
    header, vertices = read_ply(tmp_path / "m.ply")
    assert header[1] == ("format binary_little_endian 1.0" if binary else "format ascii 1.0")
    assert "property int map" in header
    np.testing.assert_allclose(vertices["x"], points[:, 0], rtol=1e-6)
    np.testing.assert_array_equal(vertices["map"], np.arange(50) % 3)


def test_atlas_ply_leaves_out_non_finite_points(tmp_path: Path) -> None:
    atlas = Atlas(dimension=3)
    atlas.new_local_map(np.eye(4), np.array([[np.nan, 0.0, 0.0], [1.0, 2.0, 3.0]]))
    _, vertices = read_ply(write_atlas_ply(tmp_path / "m.ply", atlas))
    assert len(vertices) == 1 and vertices["z"][0] == 3.0


def test_ply_without_map_ids(tmp_path: Path) -> None:
    write_ply(tmp_path / "m.ply", np.zeros((2, 3)))
    header, vertices = read_ply(tmp_path / "m.ply")
    assert vertices.dtype.names == ("x", "y", "z") and len(vertices) == 2


def test_grid_marks_walls_free_space_and_unknown() -> None:
    grid = occupancy_grid(room_atlas(), 0, resolution=0.05, margin=0.5)
    res, (x0, y0, yaw) = grid.resolution, grid.origin
    rows = grid.image.shape[0]

    def at(x: float, y: float) -> int:
        return int(grid.image[rows - 1 - int((y - y0) / res), int((x - x0) / res)])

    assert yaw == 0.0
    assert at(5.0, 1.0) == FREE  # inside the room
    assert at(5.0, 3.0) == OCCUPIED  # top wall (y = 1 + 2)
    assert at(5.0, 3.3) == UNKNOWN  # behind the wall
    # row 0 is the top of the map: the top wall is near the first rows, not the last.
    wall_rows = np.flatnonzero((grid.image == OCCUPIED).any(axis=1))
    assert wall_rows[0] < 15 and wall_rows[-1] > rows - 15


def test_grid_rays_start_at_the_nearest_tracked_pose() -> None:
    atlas = Atlas(dimension=2)
    lm = atlas.new_local_map(np.eye(4), np.array([[6.0, 0.0, 0.0], [-1.0, 0.0, 0.0]]))
    atlas.add_sample(0.0, lm.node_id, _pose(5.0, 0.0))
    atlas.add_sample(1.0, lm.node_id, _pose(0.0, 0.0))
    grid = occupancy_grid(atlas, resolution=0.1, margin=0.5)
    x0, y0, _ = grid.origin

    def at(x: float, y: float) -> int:
        return int(grid.image[grid.image.shape[0] - 1 - int((y - y0) / 0.1), int((x - x0) / 0.1)])

    assert at(5.5, 0.05) == FREE and at(-0.5, 0.05) == FREE
    assert at(2.5, 0.05) == UNKNOWN  # no ray crosses it: the anchor did not see (6, 0)
    assert at(6.05, 0.05) == OCCUPIED


def test_grid_refuses_3d() -> None:
    with pytest.raises(DataError, match="needs a 2D atlas"):
        occupancy_grid(Atlas(dimension=3))


def test_map_server_files(tmp_path: Path) -> None:
    grid = occupancy_grid(room_atlas(), 0, resolution=0.1)
    pgm, yml = write_occupancy_grid(tmp_path / "map.pgm", grid)
    meta = yaml.safe_load(yml.read_text())
    assert meta == {
        "image": "map.pgm",
        "resolution": 0.1,
        "origin": list(grid.origin),
        "negate": 0,
        "occupied_thresh": 0.65,
        "free_thresh": 0.196,
        "mode": "trinary",
    }
    data = pgm.read_bytes()
    magic, _comment, size, maxval, pixels = data.split(b"\n", 4)
    cols, rows = map(int, size.split())
    assert (magic, maxval, (rows, cols)) == (b"P5", b"255", grid.image.shape)
    assert np.array_equal(np.frombuffer(pixels, np.uint8).reshape(rows, cols), grid.image)
    assert set(np.unique(grid.image)) <= {0, 205, 254}


def test_state_visits_from_trace() -> None:
    trace = [
        {"step": 0, "time": None, "wall": 0.0, "event": "start", "exited": [], "entered": ["A"]},
        {"step": 1, "time": 1.0, "wall": 0.5, "event": "measurement", "exited": [], "entered": []},
        {"step": 2, "time": 2.0, "wall": 1.0, "event": "measurement", "exited": ["A"],
         "entered": ["B"]},
        {"error": {"component": "tracker", "operation": "track", "frame": 3}},
        {"step": 3, "time": 5.0, "wall": 2.0, "event": "measurement", "exited": ["B"],
         "entered": ["A"]},
    ]  # fmt: skip
    visits = state_visits(trace)
    assert visits["A"] == {"visits": 2, "duration_s": 1.0, "wall_s": 1.0}  # data time from t = 1
    assert visits["B"] == {"visits": 1, "duration_s": 3.0, "wall_s": 1.0}
    summary = run_summary(room_atlas(), trace=trace, skipped=[(4, "no points"), (9, "no points")])
    assert summary["frames"] == 3 and summary["fps"] == pytest.approx(1.5)
    assert summary["skipped_frames"]["by_reason"] == {"no points": 2}
    assert summary["component_errors"] == {"tracker.track": 1}
    assert (summary["maps"], summary["nodes"], summary["closures"]) == (2, 3, 1)


def test_state_visits_pass_through_and_self_transition() -> None:
    # Step 1: Repairing -> RepairCheck -> Idle in one step (RepairCheck is passed through);
    # step 3: Idle is left and entered again (a self-transition).
    trace = [
        {"step": 0, "time": 0.0, "wall": 0.0, "exited": [], "entered": ["Repairing"]},
        {"step": 1, "time": 1.0, "wall": 1.0, "exited": ["Repairing", "RepairCheck"],
         "entered": ["RepairCheck", "Idle"]},
        {"step": 2, "time": 2.0, "wall": 2.0, "exited": [], "entered": []},
        {"step": 3, "time": 3.0, "wall": 3.0, "exited": ["Idle"], "entered": ["Idle"]},
        {"step": 4, "time": 9.0, "wall": 4.0, "exited": [], "entered": []},
    ]  # fmt: skip
    visits = state_visits(trace)
    assert visits["RepairCheck"] == {"visits": 1, "duration_s": 0.0, "wall_s": 0.0}
    assert visits["Repairing"]["duration_s"] == 1.0
    assert visits["Idle"] == {"visits": 2, "duration_s": 8.0, "wall_s": 3.0}


def test_write_results(tmp_path: Path) -> None:
    written = write_results(tmp_path / "out", room_atlas(), component_times={"tracker": 0.5})
    names = {p.name for p in (tmp_path / "out").iterdir()}
    # map 0 (two local maps) is the largest: map.pgm; map 1 (the current one) is map_1.pgm.
    expected = {"map.ply", "map.pgm", "map.yaml", "map_1.pgm", "map_1.yaml", "graph.g2o"}
    expected |= {"trajectory.tum", "trajectory_1.tum", "trajectory.kitti", "trajectory.times"}
    assert expected | {"summary.json", "map.png"} == names == set(written)
    # the main map's six poses in trajectory.tum, map 1's one in trajectory_1.tum
    assert len((tmp_path / "out" / "trajectory.tum").read_text().splitlines()) == 6
    assert len((tmp_path / "out" / "trajectory_1.tum").read_text().splitlines()) == 1
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["component_time_s"] == {"tracker": 0.5}
    assert summary["trajectories"]["main_map"] == 0
    assert summary["trajectories"]["maps"] == {
        "trajectory.tum": {"map": 0, "poses": 6},
        "trajectory_1.tum": {"map": 1, "poses": 1},
    }
    assert (tmp_path / "out" / "map.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _trace(times: list[float]) -> list[dict[str, object]]:
    steps: list[dict[str, object]] = [{"step": 0, "time": None, "event": "start"}]
    steps += [{"step": k + 1, "time": t, "event": "measurement"} for k, t in enumerate(times)]
    return steps


def test_kitti_has_one_row_per_scan_with_held_poses(tmp_path: Path) -> None:
    """Scans before the first pose hold the first; a scan of another map (or without a pose)
    holds the latest earlier pose of the main map; the times file lists every scan."""
    atlas = room_atlas()  # main map 0: poses at t=0..5; map 1: t=6
    scans = [-0.2, -0.1, 0.0, 1.0, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0]
    write_results(tmp_path, atlas, trace=_trace(scans), plot=False)
    rows = np.loadtxt(tmp_path / "trajectory.kitti", ndmin=2)
    times = np.loadtxt(tmp_path / "trajectory.times")
    assert rows.shape == (len(scans), 12)
    np.testing.assert_allclose(times, scans)
    x = rows[:, 3]  # the translation's x: 5.0 + 0.1 k for t = k < 5, then 5.5 for t = 5
    np.testing.assert_allclose(x, [5.0, 5.0, 5.0, 5.1, 5.2, 5.2, 5.3, 5.4, 5.5, 5.5])
    about = json.loads((tmp_path / "summary.json").read_text())["trajectories"]
    assert about["trajectory.kitti"]["rows"] == 10
    assert (about["trajectory.kitti"]["estimated"], about["trajectory.kitti"]["held"]) == (6, 4)


def test_kitti_output_compares_with_a_kitti_ground_truth_of_the_same_scans(
    tmp_path: Path,
) -> None:
    """evo's ``evo_ape kitti gt est`` pairs rows by index and needs equal counts: a ground
    truth with one row per scan compares with ``trajectory.kitti`` (slamrt eval ate)."""
    from typer.testing import CliRunner

    from slamrt.cli import app
    from slamrt.io.trajectory import write_kitti

    # the truth: an arc; the estimate: the same arc in another frame, from scan 1 on (scan 0
    # is the Init frame, at the place of scan 1)
    angles = np.r_[0.0, np.linspace(0.0, 1.5, 9)]
    truth = []
    for angle in angles:
        pose = _pose(3 * np.cos(angle), 3 * np.sin(angle))
        truth.append(pose)
    atlas = Atlas(dimension=2, sensor="laser2d")
    offset = _pose(-4.0, 2.0)
    anchor = atlas.new_local_map(offset, np.zeros((1, 3)))
    for k in range(1, 10):
        atlas.add_sample(float(k), anchor.node_id, truth[k], "Tracking")
    write_results(tmp_path, atlas, trace=_trace([float(k) for k in range(10)]), plot=False)
    write_kitti(tmp_path / "gt.kitti", list(zip(range(10), truth, strict=True)))
    args = ["eval", "ate", str(tmp_path / "trajectory.kitti"), str(tmp_path / "gt.kitti")]
    result = CliRunner().invoke(app, [*args, "--json"])
    assert result.exit_code == 0, result.output
    values = json.loads(result.output)
    assert values["count"] == 10
    assert values["rmse"] == pytest.approx(0.0, abs=1e-6)
