"""Multi-session on the real Intel log: session 2 starts from session 1's saved atlas.

The log is split in two copies here (``test_reloc_helpers.split_log``). Both sessions and the
single run use the default configuration (loop closing and relocalization on). Session 2 begins
where session 1 ended (ground it had seen), so it must relocalize in the loaded map and finish with
one connected map (apart from maps a later tracking loss starts near the end of the data),
as accurate (relations metric) as the single run. Bad atlases are refused
before any datum is read.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_reloc_helpers import config_text, entered_sequence, split_log

from slamrt.errors import SlamrtError
from slamrt.eval.relations import INTEL_TIME_OFFSET, score_relations
from slamrt.io.carmen import CarmenLog
from slamrt.io.relations import read_relations
from slamrt.io.trajectory import read_tum
from slamrt.mapstore import MapStore
from slamrt.pipeline import run
from slamrt.posegraph.graph import EdgeKind


def _losses_after(entered: list[tuple[int, list[str]]], step: int) -> int:
    """New maps started after ``step`` (tracking lost and found again), which may still be
    unmerged at the end of the data: the tracker's losses, not the relocalizer's."""
    return sum(1 for s, states in entered if s > step and "Core" in states)


@pytest.fixture(scope="module")
def sessions(shared_data, tmp_path_factory, intel_default_run):
    log = shared_data / "intel" / "intel-corrected.log.gz"
    relations = shared_data / "intel" / "intel.relations"
    if not log.is_file() or not relations.is_file():
        pytest.skip(f"{log} or {relations} not found")
    folder = tmp_path_factory.mktemp("multisession")
    (folder / "reloc.toml").write_text(config_text("global2d"))
    first = split_log(log, folder / "s1.log", 0, 450)
    second = split_log(log, folder / "s2.log", 450, 10**6)
    # the default configuration (loop closing and relocalization on), as a user runs it
    run(first, output_dir=folder / "one", plot=False)
    run(second, output_dir=folder / "two", plot=False, atlas_dir=folder / "one" / "atlas")
    return folder, read_relations(relations), intel_default_run


def test_a_start_outside_the_old_map_merges_only_on_known_ground(shared_data, tmp_path) -> None:
    """Session 1 drives scans 0-149; session 2 starts at scan 199, 3.4 m from anywhere session 1
    drove (a part of the building it never entered), and comes back to known ground later.
    The reference poses (evaluation only) say where the robot was when the maps merged, and
    whether the relocalization closures are right."""
    log = shared_data / "intel" / "intel-corrected.log.gz"
    if not log.is_file():
        pytest.skip(f"{log} not found")
    (tmp_path / "reloc.toml").write_text(config_text("global2d"))
    first = split_log(log, tmp_path / "s1.log", 0, 150)
    second = split_log(log, tmp_path / "s2.log", 199, 10**6)
    run(first, output_dir=tmp_path / "one", config=tmp_path / "reloc.toml", plot=False)
    out = tmp_path / "two"
    run(
        second,
        output_dir=out,
        config=tmp_path / "reloc.toml",
        plot=False,
        atlas_dir=tmp_path / "one" / "atlas",
    )
    reference = CarmenLog(log).reference_poses()
    times = np.array([t for t, _ in reference])
    xy = np.array([pose[:2, 3] for _, pose in reference])

    def from_known(stamp: float) -> float:
        here = xy[int(np.argmin(np.abs(times - stamp)))]
        return float(np.min(np.linalg.norm(xy[:150] - here, axis=1)))

    records = [json.loads(x) for x in (out / "trace.jsonl").read_text().splitlines()]
    frames = [r for r in records if r.get("time") is not None]
    start = next(r for r in records if "Core" in r["entered"])
    assert from_known(start["time"]) > 3.0  # the test's premise: it starts outside
    merges = [r for r in records if "Localized" in r["entered"]]
    assert merges, "never merged with the saved map"
    merge = merges[0]["step"]
    first_known = next(r["step"] for r in frames if from_known(r["time"]) < 1.5)
    # the query is the last two local maps (a few metres of path): the evidence of the merge
    before = [from_known(r["time"]) for r in frames if merge - 10 <= r["step"] <= merge]
    print(
        f"on known ground first at step {first_known}; merged at step {merge}, "
        f"{from_known(merges[0]['time']):.2f} m from known, {min(before):.2f} m in the query"
    )
    assert merge >= first_known  # no merge before the robot reaches known ground
    assert min(before) < 1.5  # the frames the merge rests on were on known ground
    summary = json.loads((out / "summary.json").read_text())
    entered = [(r["step"], r["entered"]) for r in records if r["entered"]]
    assert summary["maps"] <= 1 + _losses_after(entered, merge)
    assert summary["edges_by_kind"]["relocalization"] >= 3
    # and the merge is right: each relocalization closure against the reference (evaluation)
    atlas = MapStore(out / "atlas").load()
    by_time = {round(t, 4): pose for t, pose in reference}

    def truth(node: int) -> np.ndarray:
        stamp = atlas.graph.nodes[node].timestamp
        return by_time[min(by_time, key=lambda t: abs(t - stamp))]

    for edge in atlas.graph.edges:
        if edge.kind == EdgeKind.RELOCALIZATION:
            expected = np.linalg.inv(truth(edge.source)) @ truth(edge.target)
            off = np.linalg.norm(expected[:2, 3] - edge.measurement[:2, 3])
            assert off < 0.3, (edge.source, edge.target, off)


def test_second_session_relocalizes_in_the_saved_map_and_merges(sessions) -> None:
    folder, relations, _ = sessions
    entered = entered_sequence(folder / "two" / "trace.jsonl")
    localized = [s for s, states in entered if "Localized" in states]
    assert localized, "session 2 never relocalized in session 1's map"
    summary = json.loads((folder / "two" / "summary.json").read_text())
    assert summary["maps"] <= 1 + _losses_after(entered, localized[0]), "the sessions never merged"
    assert summary["edges_by_kind"]["relocalization"] >= 3
    # measured: step 16 with the default config, 16-17 over ten perturbed runs (tracker noise
    # 0.10-0.16, OpenBLAS kernels; 16-23 when places were verified on one local map each side,
    # 29 before the relocalizer followed its pool's hypotheses, 53 with the relocalizer alone,
    # 145 before the point-to-line tracker)
    assert localized[0] <= 20


def test_two_sessions_are_as_accurate_as_one(sessions) -> None:
    folder, relations, single_run = sessions

    def error(run_dir) -> float:
        estimate = read_tum(run_dir / "trajectory.tum")
        return score_relations(estimate, relations, time_offset=INTEL_TIME_OFFSET).trans_mean

    # measured with the default config and SuperLU: 0.154 m vs the single run's 0.130 m (1.19x;
    # the single run improved with the map merger's resume fix; before it 0.143 vs 0.140 m, 1.02x;
    # 1.24x with OpenBLAS's Prescott kernel, 1.16x before the relocalizer followed its pool's
    # hypotheses); with the relocalizer alone (no loop closing) it was 1.21 vs 0.93 m (1.30x)
    two, single = error(folder / "two"), error(single_run)
    print(f"relations {two:.3f} m vs single run {single:.3f} m")
    assert two <= 1.2 * single


def test_a_corrupt_atlas_is_refused_before_the_data(sessions, tmp_path) -> None:
    folder, _, _ = sessions
    broken = tmp_path / "atlas"
    broken.mkdir()
    (broken / "manifest.json").write_text("{not json")
    with pytest.raises(SlamrtError):
        run(
            folder / "s2.log",
            output_dir=tmp_path / "out",
            config=folder / "reloc.toml",
            plot=False,
            atlas_dir=broken,
        )
    assert not (tmp_path / "out" / "trace.jsonl").exists()
