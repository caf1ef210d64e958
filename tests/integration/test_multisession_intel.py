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

from slamrt.errors import SlamrtError
from slamrt.eval.relations import INTEL_TIME_OFFSET, score_relations
from slamrt.io.carmen import CarmenLog
from slamrt.io.relations import read_relations
from slamrt.io.trajectory import read_tum
from slamrt.mapstore import MapStore
from slamrt.pipeline import run
from slamrt.posegraph.graph import EdgeKind
from tests.unit.plugins.relocalizer.test_reloc_helpers import (
    config_text,
    entered_sequence,
    split_log,
)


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
    for closure, off in _closure_errors(out / "atlas", reference).items():
        assert off < 0.3, (closure, off)


def _closure_errors(atlas_dir, reference) -> dict[tuple[int, int], float]:
    """Each relocalization closure of the saved atlas: how far (m) its measured relative pose
    is from the reference poses' (evaluation only)."""
    atlas = MapStore(atlas_dir).load()
    by_time = {round(t, 4): pose for t, pose in reference}

    def truth(node: int) -> np.ndarray:
        stamp = atlas.graph.nodes[node].timestamp
        return by_time[min(by_time, key=lambda t: abs(t - stamp))]

    errors = {}
    for edge in atlas.graph.edges:
        if edge.kind == EdgeKind.RELOCALIZATION:
            expected = np.linalg.inv(truth(edge.source)) @ truth(edge.target)
            off = np.linalg.norm(expected[:2, 3] - edge.measurement[:2, 3])
            errors[(edge.source, edge.target)] = float(off)
    return errors


@pytest.fixture(scope="module")
def first_600(shared_data, tmp_path_factory):
    """Session 1 on scans 0-599 (default configuration) and the rest of the log as session 2."""
    log = shared_data / "intel" / "intel-corrected.log.gz"
    if not log.is_file():
        pytest.skip(f"{log} not found")
    folder = tmp_path_factory.mktemp("split600")
    first = split_log(log, folder / "s1.log", 0, 600)
    split_log(log, folder / "s2.log", 600, 10**6)
    run(first, output_dir=folder / "one", plot=False)
    return log, folder


@pytest.mark.parametrize("independent", [True, False])
def test_a_session_that_starts_among_look_alike_places_merges_right(
    first_600, tmp_path, independent: bool
) -> None:
    """Session 2 starts at scan 600, where its first local maps fit an earlier place turned 90
    degrees. The relocalizer's consensus needs two query nodes: counted as distinct only when
    their queries share no local map (``independent_sources``, the default), the session
    merges later (step 47 when measured) and right (closures 0.01-0.06 m off); counted by node
    id, it merged at step 8 on the candidates of nodes 87 and 88, 25-28 m off, turned 90
    degrees, and left Localized at step 9: the sensor test after a merge, run in Mapping too,
    took it to CorruptedMap at step 18, the repair removed the pool and the session merged
    right at step 52 (closures 0.01-0.04 m off; SuperLU and CHOLMOD). The search's
    work is counted (matches, tiles), not timed, so the outcome does not depend on the
    machine's load."""
    log, folder = first_600
    config = tmp_path / "reloc.toml"
    flag = "true" if independent else "false"
    config.write_text(f"[components.relocalizer.planar]\nindependent_sources = {flag}\n")
    out = tmp_path / "two"
    run(
        folder / "s2.log",
        output_dir=out,
        config=config,
        plot=False,
        atlas_dir=folder / "one" / "atlas",
    )
    errors = _closure_errors(out / "atlas", CarmenLog(log).reference_poses())
    print(f"relocalization closures, metres off: {sorted(errors.values())}")
    assert len(errors) >= 3, "session 2 never merged with session 1's map"
    assert max(errors.values()) < 0.3, errors


def test_second_session_relocalizes_in_the_saved_map_and_merges(sessions) -> None:
    folder, relations, _ = sessions
    entered = entered_sequence(folder / "two" / "trace.jsonl")
    localized = [s for s, states in entered if "Localized" in states]
    assert localized, "session 2 never relocalized in session 1's map"
    summary = json.loads((folder / "two" / "summary.json").read_text())
    assert summary["maps"] <= 1 + _losses_after(entered, localized[0]), "the sessions never merged"
    assert summary["edges_by_kind"]["relocalization"] >= 3
    # measured with the default config: step 21 with OpenBLAS's Haswell (the default on an
    # AMD EPYC), SkylakeX, Sandybridge and Prescott kernels. Query nodes 71 and 72, whose
    # queries share local map 71, are one source (independent_sources): 25 with Haswell while
    # a tie with the half turn dropped node 70's right places (kept since the tie is judged
    # again at half the inlier distance, half_turn_fine); counted by node id, 21 (16 with
    # SkylakeX), and the same count merged a session from scan 600 25-28 m off; 29 before the
    # relocalizer followed its pool's hypotheses, 53 with the relocalizer alone, 145 before
    # the point-to-line tracker. The bound allows one query node more than measured: the pool
    # waiting for the next independent query node (node 73, step 25, as when the half-turn tie
    # dropped node 70's places) is still a right relocalization; the regressions above (29,
    # 53, 145) are not. A margin of 4 steps over the 21 of all four kernels in docs/results.md.
    assert localized[0] <= 25


@pytest.mark.xfail(
    strict=True,
    reason="issue target not met: the first query nodes hold a few scans of a corridor "
    "(flat place scores; the right places rank 4th and 5th), the first right matches come "
    "from the session's fourth local map (frame 11) and the consensus needs a second one "
    "whose query shares no local map with it (frame 20; with independent evidence step 12 "
    "is the earliest possible)",
)
def test_second_session_relocalizes_within_a_few_frames(sessions) -> None:
    folder, _, _ = sessions
    entered = entered_sequence(folder / "two" / "trace.jsonl")
    localized = [s for s, states in entered if "Localized" in states]
    assert localized and localized[0] <= 6  # tracking starts at step 2: four frames later


def test_two_sessions_are_as_accurate_as_one(sessions) -> None:
    folder, relations, single_run = sessions

    def error(run_dir) -> float:
        estimate = read_tum(run_dir / "trajectory.tum")
        return score_relations(estimate, relations, time_offset=INTEL_TIME_OFFSET).trans_mean

    # measured with the default config and SuperLU: 0.132 m vs 0.128 m (1.03x) with a match
    # budget of 1.0 a frame (Haswell kernel); with 0.5: 0.154 m vs the single run's 0.130 m (1.19x;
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


def test_a_pool_over_long_chains_holds_no_closure_metres_off(
    shared_data, tmp_path, intel_default_run
) -> None:
    """Session 1 on scans 0-749, session 2 from scan 750. A pool of two right candidates and a
    third 6.5 m off, 20 m along both maps from them, was accepted while the cycle model
    lumped both chains' spans together (chi2 9.3 against 11.34; relations 0.477 m, 3.7x the
    single run); with each chain's heading drift on its own lever it is rejected (chi2 36).
    Metres off is the failure: a closure 0.4 m off among right ones (OpenBLAS's SkylakeX
    kernel: one of seven) is within the consensus's tolerance, as on other start points."""
    log = shared_data / "intel" / "intel-corrected.log.gz"
    relations = shared_data / "intel" / "intel.relations"
    if not log.is_file() or not relations.is_file():
        pytest.skip(f"{log} or {relations} not found")
    first = split_log(log, tmp_path / "s1.log", 0, 750)
    second = split_log(log, tmp_path / "s2.log", 750, 10**6)
    run(first, output_dir=tmp_path / "one", plot=False)
    out = tmp_path / "two"
    run(second, output_dir=out, plot=False, atlas_dir=tmp_path / "one" / "atlas")
    errors = _closure_errors(out / "atlas", CarmenLog(log).reference_poses())
    print(f"relocalization closures, metres off: {sorted(errors.values())}")
    assert len(errors) >= 3, "session 2 never merged with session 1's map"
    assert max(errors.values()) < 1.0, errors

    def error(run_dir) -> float:
        estimate = read_tum(run_dir / "trajectory.tum")
        reference = read_relations(relations)
        return score_relations(estimate, reference, time_offset=INTEL_TIME_OFFSET).trans_mean

    assert error(out) <= 1.2 * error(intel_default_run)


def test_a_session_starting_while_turning_on_the_spot_merges_right_with_sources_apart(
    shared_data, tmp_path
) -> None:
    """Session 1 on scans 0-649, session 2 from scan 650: session 2 begins turning on the spot
    in a corridor (a local map every 60 degrees, its first query nodes 0.2 m apart) where
    session 1 anchored no local map within 2.8 m. Counted as independent evidence (the
    default), those query nodes placed the corridor half a turn wrong with CHOLMOD (5.7 m off,
    step 10, 20.86x the single run; with SuperLU the right pool happened to come first). With
    ``sources_apart`` they wait for a query node from ``linear_window`` away, and the merge is
    right with either solver (measured: step 59 with CHOLMOD, 32 with SuperLU; closures within
    0.19 m): each relocalization closure within 0.3 m of the reference (evaluation only)."""
    log = shared_data / "intel" / "intel-corrected.log.gz"
    if not log.is_file():
        pytest.skip(f"{log} not found")
    config = tmp_path / "apart.toml"
    config.write_text("[components.relocalizer.planar]\nsources_apart = true\n")
    first = split_log(log, tmp_path / "s1.log", 0, 650)
    second = split_log(log, tmp_path / "s2.log", 650, 10**6)
    run(first, output_dir=tmp_path / "one", config=config, plot=False)
    atlas = tmp_path / "one" / "atlas"
    run(second, output_dir=tmp_path / "two", config=config, plot=False, atlas_dir=atlas)
    summary = json.loads((tmp_path / "two" / "summary.json").read_text())
    assert summary["maps"] == 1
    errors = _closure_errors(tmp_path / "two" / "atlas", CarmenLog(log).reference_poses())
    print(f"relocalization closures, metres off: {sorted(errors.values())}")
    assert len(errors) >= 3 and max(errors.values()) < 0.3, errors
