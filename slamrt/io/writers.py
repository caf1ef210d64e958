"""Writers of the output formats: PLY point clouds, ROS map_server grids, the run summary.

The summary (``summary.json``) counts frames, skipped frames by reason, component failures,
the states the chart visited (visits, data time and wall time in each) and the atlas' size.

``write_results`` writes everything a results folder holds, calling the owners of the other
formats: ``graph.g2o`` through :mod:`slamrt.posegraph.g2o`, trajectories through
:mod:`slamrt.io.trajectory`, and ``map.png`` through :mod:`slamrt.io.plots`.

Trajectories follow the map files: ``trajectory.tum`` holds the estimated poses of the main map
(the one of ``map.pgm``; maps merged into it are in its frame), ``trajectory_<id>.tum`` those of
every other map, in that map's own frame. ``trajectory.kitti`` + ``trajectory.times`` have one
row per scan the run used (a measurement step of the trace; frames the reader skipped have
none), in the main map's frame: a scan without a pose there (``Init``, a loss, another map)
holds the latest earlier pose (before the first, the first one).
``summary.json`` says which file holds which map under ``trajectories``.
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from slamrt.atlas import Atlas
from slamrt.errors import DataError
from slamrt.io.occupancy import OccupancyGrid, main_map, occupancy_grid
from slamrt.io.trajectory import Trajectory, hold_at_times, write_kitti, write_tum
from slamrt.posegraph.g2o import write_g2o

#: map_server thresholds matching the trinary pixel values of ``slamrt.io.occupancy``.
OCCUPIED_THRESH, FREE_THRESH = 0.65, 0.196


def write_ply(
    path: str | Path,
    points: np.ndarray,
    map_ids: np.ndarray | None = None,
    *,
    binary: bool = True,
) -> Path:
    """Write points (N, 3) as a PLY point cloud of float32 ``x y z`` (and int32 ``map``).

    Args:
        path: the ``.ply`` file.
        points: the points.
        map_ids: (N,) map id of each point, written as the vertex property ``map``; optional.
        binary: binary little endian (default) or ascii.
    """
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if map_ids is not None:
        if len(map_ids) != len(points):
            raise DataError(f"{len(map_ids)} map ids for {len(points)} points", path=path)
        fields.append(("map", "<i4"))
    vertices = np.empty(len(points), dtype=fields)
    vertices["x"], vertices["y"], vertices["z"] = points.T
    if map_ids is not None:
        vertices["map"] = map_ids
    kinds = {"<f4": "float", "<i4": "int"}
    header = [
        "ply",
        f"format {'binary_little_endian' if binary else 'ascii'} 1.0",
        "comment written by slamrt",
        f"element vertex {len(points)}",
        *(f"property {kinds[kind]} {name}" for name, kind in fields),
        "end_header",
    ]
    path = Path(path)
    with open(path, "wb") as handle:
        handle.write(("\n".join(header) + "\n").encode("ascii"))
        if binary:
            handle.write(vertices.tobytes())
        else:
            fmt = " ".join(["%.7g"] * 3 + (["%d"] if map_ids is not None else []))
            rows = [vertices[name] for name, _ in fields]
            np.savetxt(handle, np.column_stack(rows), fmt=fmt)
    return path


def write_atlas_ply(path: str | Path, atlas: Atlas, *, binary: bool = True) -> Path:
    """Write every map's finite points (each in its own map's frame) with their map id."""
    chunks = [(m, atlas.map_points(m)) for m in atlas.map_ids()]
    chunks = [(m, p[np.isfinite(p).all(axis=1)]) for m, p in chunks]
    points = np.concatenate([p for _, p in chunks]) if chunks else np.zeros((0, 3))
    ids = np.concatenate([np.full(len(p), m) for m, p in chunks]) if chunks else np.zeros(0)
    return write_ply(path, points, ids.astype(np.int32), binary=binary)


def write_occupancy_grid(path: str | Path, grid: OccupancyGrid) -> tuple[Path, Path]:
    """Write ``grid`` as ``<stem>.pgm`` (binary P5) and ``<stem>.yaml`` for ROS map_server.

    Args:
        path: the ``.pgm`` file (its ``.yaml`` goes beside it, naming the image relatively).

    Returns:
        The PGM and YAML paths.
    """
    pgm = Path(path).with_suffix(".pgm")
    rows, cols = grid.image.shape
    header = f"P5\n# slamrt occupancy grid, {grid.resolution} m/cell\n{cols} {rows}\n255\n"
    pgm.write_bytes(header.encode("ascii") + np.ascontiguousarray(grid.image, np.uint8).tobytes())
    meta = {
        "image": pgm.name,
        "resolution": grid.resolution,
        "origin": [float(v) for v in grid.origin],
        "negate": 0,
        "occupied_thresh": OCCUPIED_THRESH,
        "free_thresh": FREE_THRESH,
        "mode": "trinary",
    }
    yml = pgm.with_suffix(".yaml")
    yml.write_text(yaml.safe_dump(meta, sort_keys=False, default_flow_style=None))
    return pgm, yml


def state_visits(trace: Iterable[Mapping[str, Any]]) -> dict[str, dict[str, float]]:
    """Per chart state: how often it was entered, and the data and wall time spent in it.

    ``duration_s`` uses the measurement clock (``time``; states entered before the first
    measurement count from it), ``wall_s`` the engine's (``wall``); states still active at the
    end of the trace are closed at its last step. A state both entered and exited in one step
    that was not active before it (a pass-through, such as ``RepairCheck`` on its way to
    ``Idle``) counts a visit with no time.
    """
    visits: dict[str, dict[str, float]] = {}
    active: dict[str, list[float | None]] = {}  # state -> [entry time, entry wall]
    now: list[float | None] = [None, None]

    def close(state: str) -> None:
        (t0, w0), entry = active.pop(state), visits[state]
        if t0 is not None and now[0] is not None:
            entry["duration_s"] += now[0] - t0
        if w0 is not None and now[1] is not None:
            entry["wall_s"] += now[1] - w0

    for record in trace:
        if "step" not in record:
            continue
        now = [record.get("time", now[0]), record.get("wall", now[1])]
        if now[0] is not None:
            for started in active.values():
                if started[0] is None:
                    started[0] = now[0]
        exited = record.get("exited", [])
        held = {state for state in exited if state in active}  # active when the step began
        for state in held:
            close(state)
        for state in record.get("entered", []):
            entry = visits.setdefault(state, {"visits": 0, "duration_s": 0.0, "wall_s": 0.0})
            entry["visits"] += 1
            if state in exited and state not in held:
                continue  # entered and left within the step's microsteps: no time in it
            active[state] = list(now)
    for state in list(active):
        close(state)
    return visits


def run_summary(
    atlas: Atlas,
    *,
    trace: Sequence[Mapping[str, Any]] | None = None,
    skipped: Iterable[tuple[int | str, str]] = (),
    component_times: Mapping[str, float] | None = None,
    wall_time: float | None = None,
) -> dict[str, Any]:
    """The run summary: frames, skips, speed, time per component, states visited, atlas size."""
    trace = list(trace or [])
    steps = [r for r in trace if "step" in r]
    frames = sum(1 for r in steps if r.get("event") == "measurement")
    walls = [r["wall"] for r in steps if isinstance(r.get("wall"), int | float)]
    if wall_time is None and len(walls) >= 2:
        wall_time = float(walls[-1] - walls[0])
    skipped = list(skipped)
    errors = [r["error"] for r in trace if isinstance(r.get("error"), Mapping)]
    counts = atlas.counts()
    return {
        "frames": frames,
        "skipped_frames": {
            "count": len(skipped),
            "by_reason": dict(Counter(reason for _, reason in skipped)),
            "where": [[str(where), reason] for where, reason in skipped],
        },
        "component_errors": dict(
            Counter(f"{e.get('component')}.{e.get('operation')}" for e in errors)
        ),
        "wall_time_s": wall_time,
        "fps": frames / wall_time if wall_time else None,
        "component_time_s": dict(component_times or {}),
        "states": state_visits(steps),
        "maps": counts["maps"],
        "local_maps": counts["local_maps"],
        "nodes": counts["nodes"],
        "edges": counts["edges"],
        "edges_by_kind": counts["edges_by_kind"],
        "closures": counts["closures"],
        "pools": counts["pools"],
        "trajectory_samples": counts["trajectory"],
        "map_points": counts["points"],
        "dimension": atlas.dimension,
    }


def write_summary(path: str | Path, summary: Mapping[str, Any]) -> Path:
    """Write the run summary as indented JSON."""
    path = Path(path)
    path.write_text(json.dumps(summary, indent=2, sort_keys=False) + "\n", encoding="utf-8")
    return path


def frame_times(trace: Iterable[Mapping[str, Any]]) -> np.ndarray:
    """The data time of every measurement step of a trace, in order (one per scan)."""
    return np.array(
        [
            float(r["time"])
            for r in trace
            if r.get("event") == "measurement" and isinstance(r.get("time"), int | float)
        ],
        dtype=float,
    )


def write_trajectories(
    folder: Path, atlas: Atlas, scan_times: np.ndarray | None = None
) -> tuple[dict[str, Path], dict[str, Any]]:
    """Write ``trajectory.tum`` (main map), ``trajectory_<id>.tum`` (every other map) and
    ``trajectory.kitti`` + ``trajectory.times`` (one row per scan, main map, poses held).

    Args:
        folder: the results folder.
        atlas: the atlas of the run.
        scan_times: the time of every scan of the run (default: every trajectory sample's).

    Returns:
        The files by name, and what each holds (for ``summary.json``).
    """
    first = main_map(atlas)
    written: dict[str, Path] = {}
    about: dict[str, Any] = {"main_map": first, "maps": {}}
    for map_id in atlas.map_ids() or [first]:
        name = "trajectory.tum" if map_id == first else f"trajectory_{map_id}.tum"
        times, poses = atlas.trajectory_poses(map_id)
        write_tum(folder / name, Trajectory(times, poses))
        written[name] = folder / name
        about["maps"][name] = {"map": map_id, "poses": len(times)}
    if scan_times is None:
        scan_times = np.unique(atlas.trajectory_poses()[0])
    held, own = hold_at_times(Trajectory(*atlas.trajectory_poses(first)), scan_times)
    write_kitti(folder / "trajectory.kitti", held, folder / "trajectory.times")
    written["trajectory.kitti"] = folder / "trajectory.kitti"
    written["trajectory.times"] = folder / "trajectory.times"
    about["trajectory.kitti"] = {
        "map": first,
        "rows": len(held),
        "estimated": int(own.sum()),
        "held": int(len(held) - own.sum()),
        "rule": "one row per scan the run used (times in trajectory.times; skipped frames have "
        "none); a scan without a pose in the main map holds the latest earlier pose, scans "
        "before the first pose hold the first",
    }
    return written, about


def write_results(
    folder: str | Path,
    atlas: Atlas,
    *,
    trace: Sequence[Mapping[str, Any]] | None = None,
    skipped: Iterable[tuple[int | str, str]] = (),
    component_times: Mapping[str, float] | None = None,
    wall_time: float | None = None,
    resolution: float = 0.05,
    plot: bool = True,
) -> dict[str, Path]:
    """Write the outputs of a run into ``folder`` and return them by name.

    Writes ``map.ply``; for 2D atlases ``map.pgm`` + ``map.yaml`` (the main map; other maps as
    ``map_<id>.pgm``); ``graph.g2o``; the trajectories (see :func:`write_trajectories`);
    ``summary.json``; ``map.png`` unless ``plot`` is False.

    Args:
        folder: the results folder (created).
        atlas: the atlas of the run.
        trace: the run's trace records (as read from the trace file), for the summary.
        skipped: ``(frame, reason)`` of every frame the run skipped.
        component_times: seconds spent in each component (or ``role.operation``).
        wall_time: seconds the run took (default: the trace's wall-clock span).
        resolution: occupancy grid cell size in metres.
        plot: draw ``map.png``.
    """
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    written = {"map.ply": write_atlas_ply(out / "map.ply", atlas)}
    if atlas.dimension == 2 and atlas.graph.nodes:
        first = main_map(atlas)
        for map_id in atlas.map_ids():
            stem = "map" if map_id == first else f"map_{map_id}"
            grid = occupancy_grid(atlas, map_id, resolution=resolution)
            pgm, yml = write_occupancy_grid(out / f"{stem}.pgm", grid)
            written[pgm.name], written[yml.name] = pgm, yml
    write_g2o(atlas.graph, out / "graph.g2o")
    written["graph.g2o"] = out / "graph.g2o"
    files, about = write_trajectories(out, atlas, frame_times(trace) if trace else None)
    written.update(files)
    summary = run_summary(
        atlas,
        trace=trace,
        skipped=skipped,
        component_times=component_times,
        wall_time=wall_time,
    )
    summary["trajectories"] = about
    written["summary.json"] = write_summary(out / "summary.json", summary)
    if plot:
        from slamrt.io.plots import plot_map  # matplotlib loads only when a plot is drawn

        written["map.png"] = plot_map(atlas, out / "map.png")
    return written
