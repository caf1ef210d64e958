"""``slamrt run DATA --atlas DIR --chart localization`` on simulated data: session 0 maps with the
default chart, session 1 powers on inside the map, is relocalized, followed, kidnapped to
another mapped place (lost), relocalized again. The atlas stays byte-identical, the output holds
no atlas, and the trajectory is in the atlas's frame (the simulator's truth scores it only)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from slamrt_plugins.map_store.folder import FolderMapStore
from slamrt_plugins.map_store.known_map import folder_digests
from typer.testing import CliRunner

from slamrt.cli import app
from slamrt.components.context import SlamContext
from slamrt.errors import SlamrtError
from slamrt.io.trajectory import read_tum
from slamrt.pipeline import run

runner = CliRunner()

SCENARIO = """\
name: localization_check
world: building
seed: 0
rate: 4
robot: {speed: 0.6, turn_rate: 90, radius: 0.17}
laser2d: {beams: 360, fov: 360, max_range: 8, range_noise: 0.01, dropout: 0.01}
odometry: {trans: 0.02, rot: 0.02}
start: p0
steps:
  - {label: "map", path: [[5.5, 7.5], [4.5, 8.6], [4.5, 10], [16, 10], [16, 13]]}
  - {label: "off", power_off: true}
  - {label: "on", power_on: p0, wait: 0.5}
  - {label: "drive", path: [[5.5, 7.5], [4.5, 8.6], [4.5, 10], [9, 10]]}
  - {label: "kidnapped", kidnap: m2_door, wait: 0.5}
  - {label: "drive again", path: [[16, 10], [11, 10]], stop: true}
"""


def _invoke(*args: str) -> None:
    result = runner.invoke(app, list(args))
    assert result.exit_code == 0, result.output


def _truth(path: Path) -> tuple[np.ndarray, np.ndarray]:
    rows = np.loadtxt(path)
    return rows[:, 0], rows[:, 1:3]


def _at(times: np.ndarray, stamps: np.ndarray) -> np.ndarray:
    return np.array([int(np.argmin(np.abs(times - t))) for t in stamps])


def _rigid(p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The 2D rotation and translation that best map points ``p`` onto ``q``."""
    mp, mq = p.mean(axis=0), q.mean(axis=0)
    u, _, vt = np.linalg.svd((p - mp).T @ (q - mq))
    d = np.diag([1.0, np.sign(np.linalg.det(vt.T @ u.T))])
    rotation = vt.T @ d @ u.T
    return rotation, mq - rotation @ mp


@pytest.fixture(scope="module")
def mapped(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The simulated sessions, session 0 mapped with the default chart (its atlas in s0/)."""
    tmp_path = tmp_path_factory.mktemp("localization")
    (tmp_path / "loc.yaml").write_text(SCENARIO, encoding="utf-8")
    _invoke("simulate", str(tmp_path / "loc.yaml"), "-o", str(tmp_path / "data"))
    data = tmp_path / "data"
    _invoke("run", str(data / "session-0"), "-o", str(tmp_path / "s0"), "-q", "--no-plot")
    return tmp_path


def test_localization_leaves_the_atlas_untouched_and_poses_the_robot_on_it(
    mapped: Path, tmp_path: Path
) -> None:
    data, atlas = mapped / "data", mapped / "s0" / "atlas"
    before = folder_digests(atlas)
    out = tmp_path / "s1"
    _invoke(
        "run", str(data / "session-1"), "--atlas", str(atlas), "--chart", "localization",
        "-o", str(out), "-q", "--no-plot",
    )  # fmt: skip
    assert folder_digests(atlas) == before  # byte-identical, every file
    assert not (out / "atlas").exists()  # not written: its files would be the input's
    summary = json.loads((out / "summary.json").read_text())
    report = summary["map_store"]
    assert report["atlas_written"] is False and report["atlas_files_unchanged"] is True
    assert report["map_unchanged"] is True and report["map_changes"] == []
    assert summary["maps"] == 1 and summary["nodes"] == report_nodes(atlas)

    # the states: power-on, relocalized, lost at the kidnapping, relocalized again
    records = [json.loads(line) for line in (out / "trace.jsonl").read_text().splitlines()]
    entered = [s for r in records for s in r.get("entered", []) if s != "Interruptible"]
    assert entered[:4] == ["Init", "Idle", "Relocalize", "Localized"]
    assert entered[4:7] == ["Idle", "Relocalize", "Localized"] and entered[-1] == "Final"
    relocalized = [r["step"] for r in records if "Localized" in r.get("entered", [])]
    # measured: steps 14 and 86 (the kidnapping is at step 79); margins of 10 steps
    assert relocalized[0] <= 24 and relocalized[1] - 79 <= 17
    assert len(report["localizations"]) == len(relocalized)
    # a pose for every frame while localized; the frames without one are listed
    frames = summary["frames"]
    gaps = sum(b - a + 1 for a, b in report["frames_without_pose"])
    assert report["frames_with_pose"] + gaps == frames - report["first_pose_frame"]
    assert report["frames_with_pose"] >= 0.8 * frames  # measured 116 of 136

    # in the atlas's frame: session 0's estimate aligned on its truth carries session 1's
    # (evaluation only); measured on this scenario in the building world: median 0.02 m
    first = read_tum(mapped / "s0" / "trajectory.tum")
    t0, xy0 = _truth(data / "session-0" / "ground_truth.tum")
    rotation, shift = _rigid(first.poses[:, :2, 3], xy0[_at(t0, first.timestamps)])
    second = read_tum(out / "trajectory.tum")
    t1, xy1 = _truth(data / "session-1" / "ground_truth.tum")
    placed = second.poses[:, :2, 3] @ rotation.T + shift
    errors = np.linalg.norm(placed - xy1[_at(t1, second.timestamps)], axis=1)
    assert len(errors) == report["frames_with_pose"]
    assert float(np.median(errors)) < 0.1 and float(np.max(errors)) < 0.5


def test_a_failing_run_writes_no_atlas_either(
    mapped: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A component failing while localized: the session writes its outputs without the atlas
    (it would save the one in memory after a failure), and the report still checks the files."""
    atlas = mapped / "s0" / "atlas"
    before = folder_digests(atlas)

    def broken(self: FolderMapStore, ctx: SlamContext) -> None:
        raise RuntimeError("broken on purpose")

    monkeypatch.setattr(FolderMapStore, "follow", broken)
    out = tmp_path / "s1"
    with pytest.raises(SlamrtError, match="broken on purpose"):
        run(mapped / "data" / "session-1", output_dir=out, atlas_dir=atlas,
            chart="localization", plot=False)  # fmt: skip
    assert folder_digests(atlas) == before and not (out / "atlas").exists()
    report = json.loads((out / "summary.json").read_text())["map_store"]
    assert report["atlas_files_unchanged"] is True and report["map_unchanged"] is True


def report_nodes(atlas: Path) -> int:
    """The node count the saved atlas's manifest records."""
    return int(json.loads((atlas / "manifest.json").read_text())["counts"]["nodes"])
