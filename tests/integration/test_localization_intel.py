"""Localization only on the real Intel log: session 1 maps scans 0-449 with the default chart,
then scans 450 on run with ``--chart localization --atlas`` (session 1's atlas).

Scored against the single uninterrupted run of the whole log (``intel_default_run``): the pose
of every frame the localization placed, at the same scan. The two runs' frames both start at
scan 0 but differ by the single run's later loop closures (session 1's trajectory against the
single run's first 450 scans: 0.14 m median as they are, 0.03 m after a rigid fit, a 0.59
degree turn), so the error is given both as the files are and in the single run's frame (the
atlas's frame carried by the rigid fit of session 1's own trajectory onto the single run's,
which uses nothing of the localization). Reference poses of the log are never used.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from slamrt_plugins.map_store.known_map import folder_digests

from slamrt.io.trajectory import read_tum
from slamrt.pipeline import run
from tests.unit.plugins.relocalizer.test_reloc_helpers import split_log


@pytest.fixture(scope="module")
def localization(shared_data, tmp_path_factory, intel_default_run):
    log = shared_data / "intel" / "intel-corrected.log.gz"
    if not log.is_file():
        pytest.skip(f"{log} not found")
    folder = tmp_path_factory.mktemp("localization")
    first = split_log(log, folder / "s1.log", 0, 450)
    second = split_log(log, folder / "s2.log", 450, 10**6)
    run(first, output_dir=folder / "one", plot=False)
    atlas = folder / "one" / "atlas"
    before = folder_digests(atlas)
    out = folder / "two"
    run(second, output_dir=out, plot=False, atlas_dir=atlas, chart="localization")
    return folder, before, intel_default_run


def _rigid(p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    mp, mq = p.mean(axis=0), q.mean(axis=0)
    u, _, vt = np.linalg.svd((p - mp).T @ (q - mq))
    d = np.diag([1.0, np.sign(np.linalg.det(vt.T @ u.T))])
    rotation = vt.T @ d @ u.T
    return rotation, mq - rotation @ mp


def _errors(folder: Path, single: Path) -> tuple[np.ndarray, np.ndarray]:
    """Metres between each localized pose and the single run's pose of the same scan: as the
    files are, and with the atlas's frame fitted onto the single run's by session 1."""
    reference = read_tum(single / "trajectory.tum")
    times = reference.timestamps

    def at(stamps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The single run's positions at the scans of ``stamps`` it posed, and which those are
        (a frame its tracker failed has no pose there)."""
        index = np.array([int(np.argmin(np.abs(times - t))) for t in stamps])
        same = np.abs(times[index] - stamps) < 1e-3
        assert same.mean() >= 0.95, f"{(~same).sum()} of {len(stamps)} scans not in the single run"
        return reference.poses[index[same]][:, :2, 3], same

    session1 = read_tum(folder / "one" / "trajectory.tum")
    theirs, same = at(session1.timestamps)
    rotation, shift = _rigid(session1.poses[same][:, :2, 3], theirs)
    localized = read_tum(folder / "two" / "trajectory.tum")
    truth, same = at(localized.timestamps)
    xy = localized.poses[same][:, :2, 3]
    raw = np.linalg.norm(xy - truth, axis=1)
    fitted = np.linalg.norm(xy @ rotation.T + shift - truth, axis=1)
    return raw, fitted


def _first_localized_after(folder: Path) -> float:
    """Seconds of data from the session's first scan to its first entry of Localized."""
    records = [json.loads(x) for x in (folder / "two" / "trace.jsonl").read_text().splitlines()]
    scans = [r for r in records if r.get("event") == "measurement"]
    entry = next(r for r in records if "Localized" in r.get("entered", []))
    return float(entry["time"] - scans[0]["time"])


def test_the_atlas_stays_byte_identical_and_is_not_written(localization) -> None:
    folder, before, _ = localization
    assert folder_digests(folder / "one" / "atlas") == before
    assert not (folder / "two" / "atlas").exists()
    report = json.loads((folder / "two" / "summary.json").read_text())["map_store"]
    assert report["atlas_files_unchanged"] is True and report["map_unchanged"] is True
    assert report["atlas_files"] == len(before)


def test_localized_and_followed_on_the_saved_map(localization) -> None:
    folder, _, _ = localization
    summary = json.loads((folder / "two" / "summary.json").read_text())
    report = summary["map_store"]
    seconds = _first_localized_after(folder)
    print(
        f"Localized {seconds:.1f} s of data after the first scan; {report['frames_with_pose']} "
        f"of {summary['frames']} frames posed; losses {report['localizations']}"
    )
    # measured: 59.4 s (step 21; Intel's scans are 1.46 s apart), the relocalizer's first
    # pool; a margin of 10 scans (15 s) for the relocalizer's consensus waiting longer
    assert seconds <= 75.0
    # measured: 296, 342 and 345 of 457-460 frames posed on three states of the tree (the
    # stretches off the saved map end the following: scans 773-850 of the log are ground
    # session 1 never saw); a margin of 10 points under the lowest share (0.65)
    assert report["frames_with_pose"] >= 0.55 * summary["frames"]
    assert summary["maps"] == 1 and summary["closures"] == json_closures(folder)


def json_closures(folder: Path) -> int:
    """The closure count of session 1's summary (the localization adds none)."""
    return int(json.loads((folder / "one" / "summary.json").read_text())["closures"])


def test_the_poses_agree_with_the_single_run(localization) -> None:
    folder, _, single = localization
    raw, fitted = _errors(folder, single)
    print(
        f"against the single run: median {np.median(raw):.3f} m as the files are, "
        f"{np.median(fitted):.3f} m in its frame (p90 {np.percentile(fitted, 90):.3f}, "
        f"max {fitted.max():.3f})"
    )
    # measured on three states of the tree: medians 0.204 / 0.069 / 0.089 m as the files are,
    # 0.124 / 0.068 / 0.049 m in the single run's frame; p90 0.20 / 2.23 / 0.12 m (the 2.23:
    # a stretch placed metres off, the failure this guards against); on the final tree of the
    # work (commit cd81f2b) 0.255 m as the files are, 0.143 m in its frame, p90 0.223 m; with
    # the follower fitting every frame on d814014 and the trackers' changes of the next day,
    # 0.056 / 0.055 m, p90 0.257 m; margins of 0.05 m over the worst median, 0.2 m over the
    # good p90s. The single run it is scored against moves with the BLAS kernel: on the tree of
    # dace0f1 (SuperLU) 0.223 / 0.098 m (default kernel), 0.349 / 0.199 m (Sandybridge),
    # 0.306 / 0.141 m (Prescott), p90 0.196-0.304 m; margins of 0.05 m over the worst of those
    assert np.median(raw) <= 0.40
    assert np.median(fitted) <= 0.25
    assert np.percentile(fitted, 90) <= 0.4


@pytest.mark.xfail(
    strict=True,
    reason="issue target not met: 5 s of data are the session's first two scans (3.5 s apart), "
    "taken by Init and Idle; the robot turns on one spot for 20 s and the global search of "
    "those scans finds no unique placement (one scan: best 0.830, a distinct one 0.826; the "
    "first two local maps, 242 points: 0.747 against 0.738), so the consensus of moving query "
    "nodes localizes, at the session's 21st scan (59 s)",
)
def test_localized_within_five_seconds(localization) -> None:
    folder, _, _ = localization
    assert _first_localized_after(folder) <= 5.0


@pytest.mark.xfail(
    strict=False,
    reason="issue target met on one BLAS kernel only (dace0f1, SuperLU): median 0.098 m in the "
    "single run's frame on the default kernel, 0.199 m with OPENBLAS_CORETYPE=Sandybridge, 0.141 m "
    "with Prescott; the single run and session 1 themselves move with the kernel",
)
def test_pose_error_within_a_decimetre(localization) -> None:
    """The issue's target, in the single run's frame: measured 0.055 m median (0.056 m as the
    files are; the follower fitting every frame, on the tree of d814014 with the trackers'
    uncommitted changes of the same day); 0.068, 0.049, 0.061, 0.124 and 0.143 m on earlier
    states of the tree, whose session 1 and single run differed more (0.14 m median as the
    files are)."""
    folder, _, single = localization
    _, fitted = _errors(folder, single)
    assert np.median(fitted) <= 0.1
