"""The default tracker on 3D data (``gicp``) on the simulator's kidnap scenario, a 16-ring LiDAR.

``slamrt simulate kidnap --sensor lidar3d`` (2459 frames: a 75 s drive through the building,
a teleport back to the start, a drive, a teleport into the unseen east wing, a drive), tracked
with the default configuration, loop closing and relocalization off. Ground truth is read only
to score the run. Guards: ATE over the first 75 s (measured 0.014 m RMSE), each teleport
flagged within three frames, under 1% of the frames between teleports flagged.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from slamrt.eval.ape import ape
from slamrt.io.trajectory import Trajectory, read_trajectory
from slamrt.session import Session
from slamrt.sim.dataset import write_dataset
from slamrt.sim.scenario import load_scenario

CONFIG = """\
chart = "slam"
[components.loop_detector]
plugin = "fake"
[components.loop_validator]
plugin = "fake"
[components.relocalizer]
plugin = "fake"
"""


@pytest.fixture(scope="module")
def kidnap_run(tmp_path_factory: pytest.TempPathFactory):
    tmp = tmp_path_factory.mktemp("lidar3d_kidnap")
    (folder,) = write_dataset(load_scenario("kidnap"), tmp / "data", "lidar3d")
    steps = json.loads((Path(folder) / "steps.json").read_text(encoding="utf-8"))["steps"]
    teleports = [s["frames"][0] for s in steps if any("kidnap" in e for e in s["events"])]
    (tmp / "run.toml").write_text(CONFIG, encoding="utf-8")
    session = Session.open(folder, output_dir=tmp / "out", config=tmp / "run.toml")
    frames: dict[int, tuple[bool, str, float, np.ndarray]] = {}
    while session.step() is not None:
        t = session.context.board.tracking
        if t is not None and t.timestamp is not None:
            frames[t.frame] = (t.ok, t.reason, float(t.timestamp), t.pose.copy())
    session.close()
    truth = read_trajectory(Path(folder) / "ground_truth.tum")
    return frames, teleports, truth


def test_ate_before_the_first_kidnapping(kidnap_run) -> None:
    frames, teleports, truth = kidnap_run
    first = [frames[f] for f in sorted(frames) if f < teleports[0]]
    stamps = np.array([f[2] for f in first])
    poses = np.stack([f[3] for f in first])
    estimate = Trajectory(stamps, poses)
    result = ape(estimate, truth).stats
    # measured 0.014 m RMSE, 0.034 m max: margins of 3x
    assert result.rmse < 0.05 and result.max < 0.1, result


def test_each_teleport_is_flagged(kidnap_run) -> None:
    frames, teleports, _ = kidnap_run
    assert len(teleports) == 2
    for frame in teleports:
        near = [(f, frames[f][0], frames[f][1]) for f in range(frame - 1, frame + 3)]
        assert frames[frame - 1][0], near
        assert any(not frames[f][0] for f in range(frame, frame + 3)), near


def test_few_false_losses(kidnap_run) -> None:
    frames, teleports, _ = kidnap_run
    last = max(frames)
    stretches = [(30, teleports[0] - 1), (teleports[0] + 10, teleports[1] - 1)]
    stretches.append((teleports[1] + 10, last))
    clean = [f for a, b in stretches for f in range(a, b + 1) if f in frames]
    assert len(clean) > 2000
    flagged = [f for f in clean if not frames[f][0]]
    assert len(flagged) < len(clean) // 100, flagged
