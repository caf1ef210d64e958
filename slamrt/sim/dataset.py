"""Writing a simulated run: one dataset folder per session, evaluation files kept apart.

``DIR/session-K/`` holds what a SLAM run may read (the ``sim`` data source):

- ``sim.json``: format marker, dimension, frame count and the beam geometry (no poses);
- ``scans.npy``: float32 ranges, one row per scan, ``nan`` where a beam gave no return;
- ``odometry.txt``: ``time dx dy dtheta`` per scan (the wheels' increment since the previous
  scan, in its frame; ``nan`` for the session's first scan).

and, for evaluation only (the reader never opens them for a Measurement):

- ``ground_truth.tum``: the true sensor pose per scan (TUM: ``t x y z qx qy qz qw``);
- ``steps.json``: the labelled steps with their time and frame spans (inclusive; a step
  without scans, such as a power-off, has an empty frame span ``[n, n - 1]`` and the time of
  the last scan) and world events, and the frames in which the sensor had failed.

``DIR/world.json`` (evaluation only) has the world's wall segments and regions, and
``DIR/scenario.json`` lists the sessions.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from slamrt.io.carmen import se2_matrix
from slamrt.io.trajectory import write_tum
from slamrt.sim.scenario import Scenario
from slamrt.sim.simulate import Session, simulate

FORMAT = "slamrt-sim"
VERSION = 1


def _spans(flags: list[bool]) -> list[list[int]]:
    """[first, last] frame index of each run of True."""
    out: list[list[int]] = []
    for i, f in enumerate(flags):
        if f and (not out or out[-1][1] != i - 1):
            out.append([i, i])
        elif f:
            out[-1][1] = i
    return out


def write_session(folder: Path, session: Session, scenario: Scenario, sensor_desc: dict) -> None:
    """Write one session's dataset and its evaluation files into ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    frames = session.frames
    dimension = 2 if sensor_desc["type"] == "laser2d" else 3
    meta = {"format": FORMAT, "version": VERSION, "dimension": dimension,
            "frames": len(frames), "sensor": sensor_desc}  # fmt: skip
    (folder / "sim.json").write_text(json.dumps(meta, indent=1) + "\n", encoding="utf-8")
    np.save(folder / "scans.npy", np.stack([f.ranges for f in frames]).astype(np.float32))
    rows = []
    for f in frames:
        d = (np.nan, np.nan, np.nan) if f.odometry is None else f.odometry
        rows.append(f"{f.time:.6f} {d[0]:.9g} {d[1]:.9g} {d[2]:.9g}\n")
    (folder / "odometry.txt").write_text("".join(rows), encoding="utf-8")
    height = 0.0 if dimension == 2 else float(scenario.lidar3d.model.height)
    poses = []
    for f in frames:
        pose = se2_matrix(*f.truth)
        pose[2, 3] = height
        poses.append((f.time, pose))
    write_tum(folder / "ground_truth.tum", poses)
    steps = {
        "scenario": scenario.name,
        "session": session.index,
        "seed": scenario.seed,
        "sensor": sensor_desc["type"],
        "steps": [
            {
                "index": s.index,
                "label": s.label,
                "start": s.start,
                "end": s.end,
                "frames": [s.first_frame, s.last_frame],
                "events": s.events,
            }  # fmt: skip
            for s in session.steps
        ],
        "failed_frames": _spans([f.failed for f in frames]),
    }
    (folder / "steps.json").write_text(json.dumps(steps, indent=1) + "\n", encoding="utf-8")


def write_world(path: Path, scenario: Scenario) -> None:
    """The world's geometry for evaluation: segments with heights, regions, places."""
    w = scenario.world
    data = {
        "name": w.name,
        "segments": [
            [*a, *b, h]
            for a, b, h in zip(w.a.tolist(), w.b.tolist(), w.heights.tolist(), strict=True)
        ],
        "regions": {
            n: {"kind": r.kind, "polygon": r.polygon.tolist()} for n, r in w.regions.items()
        },
        "places": {n: [p.x, p.y] for n, p in w.places.items()},
    }
    path.write_text(json.dumps(data) + "\n", encoding="utf-8")


def write_dataset(
    scenario: Scenario, out_dir: str | Path, sensor: str = "laser2d", plot: bool = False
) -> list[Path]:
    """Simulate ``scenario`` and write ``out_dir/session-K/`` per session; their folders.

    With ``plot``, ``out_dir/world.png`` shows the world and the true paths (evaluation only).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    sessions = simulate(scenario, sensor)
    if plot:
        from slamrt.sim.plot import plot_world

        plot_world(scenario.world, sessions, out / "world.png", title=scenario.name)
    model = scenario.laser2d if sensor == "laser2d" else scenario.lidar3d
    desc = model.describe()
    folders = []
    for session in sessions:
        folder = out / f"session-{session.index}"
        write_session(folder, session, scenario, desc)
        folders.append(folder)
    write_world(out / "world.json", scenario)
    index = {"scenario": scenario.name, "source": str(scenario.path), "seed": scenario.seed,
             "sensor": sensor, "sessions": [f.name for f in folders],
             "frames": [len(s.frames) for s in sessions]}  # fmt: skip
    (out / "scenario.json").write_text(json.dumps(index, indent=1) + "\n", encoding="utf-8")
    return folders
