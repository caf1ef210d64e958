"""The tracker's own checks notice a kidnapping on the simulator's 3D LiDAR (16 rings).

The floor lies under a scan wherever it is put, so the 3D inlier ratio counts only the points
off horizontal check voxels (:func:`slamrt_plugins.tracker.checks.structure_ratio`). A short
drive in the ``building`` world, a teleport into the unseen east wing, a short drive there and
a teleport back to the start (a place the tracker's current map never saw): each teleport is
flagged on its frame (or within two) by the inlier ratio, the frames between are not.
Tracking only (fake loop detector, validator and relocalizer); no ground truth is read.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from slamrt_plugins.tracker.checks import CheckParams, structure_ratio
from slamrt_plugins.tracker.voxel_stats import VoxelStats

from slamrt.session import Session
from slamrt.sim.dataset import write_dataset
from slamrt.sim.scenario import load_scenario

STEPS = """\
steps:
  - label: "Robot starts at (0)"
    wait: 1.0
  - label: "Robot explores from (0) into the hall"
    path: [[3.5, 4.5], [3.5, 3.0], [6.0, 3.0], [6.0, 7.0], [4.5, 7.5], w1_door, [4.5, 10.0]]
  - label: "Robot is kidnapped back to (0), inside the mapped area"
    kidnap: p0
    wait: 1.0
  - label: "Robot drives through the first room again"
    path: [[3.5, 4.5], [3.5, 3.0], [6.0, 3.0]]
  - label: "Robot is kidnapped to (2), outside the mapped area"
    kidnap: p2
    wait: 1.0
  - label: "Robot drives in the east wing"
    path: [[24.5, 7.5]]
    stop: true
"""
CONFIG = """\
chart = "slam"
[components.loop_detector]
plugin = "fake"
[components.loop_validator]
plugin = "fake"
[components.relocalizer]
plugin = "fake"
[components.map_merger]
plugin = "local_maps"
distance = 3.0
voxel_size = 0.1
"""


@pytest.fixture(scope="module")
def kidnap_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, list[int]]:
    tmp = tmp_path_factory.mktemp("kidnap3d")
    base = load_scenario("kidnap")
    text = base.path.read_text(encoding="utf-8")
    head = text[: text.index("steps:")]
    head = head.replace("world: building", f"world: {base.path.parent / 'building.yaml'}")
    (tmp / "scenario.yaml").write_text(head + STEPS, encoding="utf-8")
    (folder,) = write_dataset(load_scenario(tmp / "scenario.yaml"), tmp / "data", "lidar3d")
    steps = json.loads((Path(folder) / "steps.json").read_text(encoding="utf-8"))["steps"]
    teleports = [s["frames"][0] for s in steps if any("kidnap" in e for e in s["events"])]
    (tmp / "run.toml").write_text(CONFIG, encoding="utf-8")
    session = Session.open(folder, output_dir=tmp / "out", config=tmp / "run.toml")
    frames = {}
    while session.step() is not None:
        tracking = session.context.board.tracking
        if tracking is not None:
            frames[tracking.frame] = {
                "ok": tracking.ok,
                "reason": tracking.reason,
                "inlier_ratio": tracking.inlier_ratio,
            }
    session.close()
    return frames, teleports


def test_each_teleport_is_flagged(kidnap_run) -> None:
    frames, teleports = kidnap_run
    assert len(teleports) == 2
    for frame in teleports:
        near = [(f, frames[f]["ok"], frames[f]["reason"]) for f in range(frame - 1, frame + 3)]
        assert frames[frame - 1]["ok"], near
        flagged = [f for f in range(frame, frame + 3) if not frames[f]["ok"]]
        assert flagged, near
    unseen = [f for f in range(teleports[1], teleports[1] + 3) if not frames[f]["ok"]][0]
    assert frames[unseen]["reason"] == "low_inlier_ratio"
    assert frames[unseen]["inlier_ratio"] < CheckParams().min_inlier_ratio_3d


def test_the_frames_between_the_teleports_are_not_flagged(kidnap_run) -> None:
    frames, teleports = kidnap_run
    last = max(frames)
    stretches = [(30, teleports[0] - 1), (teleports[0] + 10, teleports[1] - 1)]
    stretches.append((teleports[1] + 10, last))
    clean = [f for a, b in stretches for f in range(a, b + 1)]
    assert len(clean) > 300
    flagged = [f for f in clean if not frames[f]["ok"]]
    assert len(flagged) <= len(clean) // 100, flagged
    ratios = [frames[f]["inlier_ratio"] for f in clean if frames[f]["reason"] == "ok"]
    assert np.median(ratios) > 0.8


def room(shift: np.ndarray, seed: int) -> np.ndarray:
    """Points of a 6 x 4 m room 2.5 m high over a 20 x 20 m floor, moved by ``shift``."""
    rng = np.random.default_rng(seed)
    floor = np.column_stack([rng.uniform(-10, 10, (4000, 2)), np.zeros(4000)])
    u, z = rng.uniform(0, 1, 2000), rng.uniform(0, 2.5, 2000)
    side = rng.integers(0, 4, 2000)
    x = np.where(side < 2, -3 + 6 * u, np.where(side == 2, -3.0, 3.0))
    y = np.where(side == 0, -2.0, np.where(side == 1, 2.0, -2 + 4 * u))
    walls = np.column_stack([x, y, z])
    return np.vstack([floor, walls]) + shift


def test_floor_points_are_left_out_of_the_3d_inlier_ratio() -> None:
    params = CheckParams()
    stats = VoxelStats(1.0, 3, 0.2**2, params.max_planarity)
    stats.push(room(np.zeros(3), 0))
    ratios = {}
    for name, shift in [("right", np.zeros(3)), ("elsewhere", np.array([1.5, 1.0, 0.0]))]:
        scan = room(shift, 1)
        hit, rows = stats.lookup(scan)
        close = stats.mahalanobis_squared(scan[hit] - rows[:, :3], rows) <= params.inlier_sigmas**2
        everything = int(np.count_nonzero(close)) / len(scan)
        ratios[name] = (everything, structure_ratio(rows, close, len(scan), everything, params))
    assert ratios["right"][0] > 0.9 and ratios["right"][1] > 0.9
    assert ratios["elsewhere"][0] > 0.6  # the floor: most points are inliers anywhere
    assert ratios["elsewhere"][1] < 0.2  # the walls are not
