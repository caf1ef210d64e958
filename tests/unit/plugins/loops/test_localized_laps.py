"""Localized mode on a simulated loop driven lap after lap (issue 4, "Localized mode").

The ``laps`` scenario drives one closed loop (a 32 m ring corridor with irregular pillars and
niches) again and again. It runs through the real pipeline (:class:`slamrt.session.Session`,
the default chart, the ``sim`` data source, which reads only scans and odometry) with the loop
components selected: ``grid2d`` detector, ``consensus`` validator, ``global2d`` relocalizer.
Lap boundaries are the scenario's own step spans (``steps.json``, one step per lap); the state
of each frame is replayed from the run's ``trace.jsonl``. Ground truth is read here only, to
judge the Localized poses.

Done when (issue 4): node count after the last lap at most 1.1x the count after lap 1, and
Localized on every lap after the first. The default test drives 3 laps; the slow one 10. A
slow ``laps_detour`` test leaves the ring for a side room (new ground: Localized ends, Mapping
maps it) and comes back (Localized again, the graph stops growing again).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest

from slamrt.eval.association import associate_by_time
from slamrt.io.trajectory import Trajectory
from slamrt.posegraph import se2
from slamrt.posegraph.graph import EdgeKind
from slamrt.posegraph.problem import graph_chi2
from slamrt.session import Session
from slamrt.sim.dataset import write_dataset
from slamrt.sim.reader import SimSession
from slamrt.sim.scenario import load_scenario

CONFIG = """\
chart = "slam"
[components.loop_detector]
plugin = "grid2d"
[components.loop_validator]
plugin = "consensus"
[components.relocalizer]
plugin = "global2d"
"""


@dataclass
class LapsRun:
    """What the test reads back from one run."""

    laps: list[tuple[int, int]]  # first and last frame of each lap (the scenario's steps)
    nodes: list[int]  # graph nodes at the end of each lap
    states: list[frozenset[str]]  # active states after each frame, replayed from the trace
    chi2_before_final: float
    chi2_after_final: float
    closures: int
    errors: np.ndarray  # position error (m) of each frame tracked in Localized (evaluation)
    validator: object
    session: Session
    truth: np.ndarray  # (frames, 4, 4) true poses (evaluation only)
    world: object


def active_states(trace: Path) -> list[frozenset[str]]:
    """The active states after each measurement, from the entries and exits of the trace."""
    active: set[str] = set()
    out = []
    for line in trace.read_text(encoding="utf-8").splitlines():
        record = json.loads(line)
        active -= set(record.get("exited", ()))
        active |= set(record.get("entered", ()))
        if record.get("event") == "measurement":
            out.append(frozenset(active))
    return out


def drive(tmp: Path, laps: int, name: str = "laps") -> LapsRun:
    scenario = load_scenario(name)
    steps = scenario.steps[: laps + 1]  # "Robot turns on", then one step per lap
    scenario = replace(scenario, steps=(*steps[:-1], replace(steps[-1], stop=True)))
    (folder,) = write_dataset(scenario, tmp / "data")
    spans = json.loads((folder / "steps.json").read_text(encoding="utf-8"))["steps"]
    lap_spans = [tuple(s["frames"]) for s in spans if s["label"].startswith("Lap ")]
    assert len(lap_spans) == laps
    (tmp / "run.toml").write_text(CONFIG, encoding="utf-8")
    ends = {last: k for k, (_, last) in enumerate(lap_spans)}
    nodes = [0] * laps
    session = Session.open(folder, output_dir=tmp / "slam", config=tmp / "run.toml")
    frame = 0
    while session.step() is not None:
        if frame in ends:
            nodes[ends[frame]] = len(session.context.atlas.graph.nodes)
        frame += 1
    atlas = session.context.atlas
    before = graph_chi2(atlas.graph)
    session.close()  # interrupt: Final refines the graph and saves the atlas
    after = graph_chi2(atlas.graph)
    states = active_states(tmp / "slam" / "trace.jsonl")
    assert len(states) == frame
    # evaluation only: the Localized samples against the truth, in the frame of the first pose
    truth = SimSession(folder).ground_truth()
    times, poses = atlas.trajectory_poses()
    localized = np.array([s.state.startswith("Localized") for s in atlas.trajectory])
    first = np.argmin(np.abs(truth.timestamps - times[0]))
    origin = truth.poses[first] @ np.linalg.inv(poses[0])
    matched = associate_by_time(Trajectory(times[localized], poses[localized]), truth, 1e-3)
    est, ref = matched.estimate.poses, matched.reference.poses
    errors = np.linalg.norm((origin @ est)[:, :2, 3] - ref[:, :2, 3], axis=1)
    closures = sum(e.kind != EdgeKind.ODOMETRY for e in atlas.graph.edges)
    validator = session.components.component("loop_validator")
    return LapsRun(lap_spans, nodes, states, before, after, closures, errors, validator, session,
                   truth.poses, scenario.world)  # fmt: skip


def check(run: LapsRun) -> None:
    laps = len(run.laps)
    localized = []
    for first, last in run.laps:
        lap = run.states[first : last + 1]
        localized.append(sum("Localized" in s for s in lap) / len(lap))
    print("nodes per lap", run.nodes, "Localized share per lap", np.round(localized, 3))
    print("left Localized", run.validator.left)
    assert localized[0] == 0.0  # lap 1 is new ground: Mapping throughout
    assert all(share > 0.0 for share in localized[1:])  # Localized on laps 2 .. N
    assert all(share >= 0.9 for share in localized[2:])  # and staying there
    assert run.nodes[-1] <= 1.1 * run.nodes[0], run.nodes
    assert run.nodes[-1] >= run.nodes[0] >= 8  # the loop was mapped
    # Localized means localized: the poses are right (no stale tracker frame)
    assert len(run.errors) > 0.5 * (run.laps[-1][1] - run.laps[0][1])
    rmse = float(np.sqrt(np.mean(run.errors**2)))
    print(f"Localized position error: rmse {rmse:.3f} m, max {run.errors.max():.3f} m")
    assert rmse < 0.1 and run.errors.max() < 0.25
    # Final's batch refinement: on a graph with closures it never ends worse
    print(f"chi2 before Final {run.chi2_before_final:.4g}, after {run.chi2_after_final:.4g}")
    assert run.closures >= 3
    assert run.chi2_after_final <= run.chi2_before_final * (1 + 1e-9) + 1e-9
    assert laps == len(run.nodes)


@pytest.fixture(scope="module")
def three_laps(tmp_path_factory) -> LapsRun:
    return drive(tmp_path_factory.mktemp("laps3"), 3)


def test_three_laps_stay_localized_and_the_graph_stops_growing(three_laps: LapsRun) -> None:
    check(three_laps)


def test_localized_ends_where_the_known_area_ends(three_laps: LapsRun) -> None:
    # the loop is known ground from lap 2 on: Localized is never left for lack of overlap
    assert not [x for x in three_laps.validator.left if x["reason"] == "low_overlap"]


def test_refine_brings_a_disturbed_graph_back_to_its_optimum(three_laps: LapsRun) -> None:
    """``global_optimizer.refine`` really solves: the run's graph (closures included), its
    poses disturbed by a few cm and a degree, returns to the chi2 it had after Final."""
    session = three_laps.session
    graph = session.context.atlas.graph
    rng = np.random.default_rng(1)
    for node in graph.nodes.values():
        if node.id != min(graph.nodes):
            node.pose = node.pose @ se2.to_matrix(*rng.normal(0.0, [0.02, 0.05, 0.05]))
    disturbed = graph_chi2(graph)
    assert disturbed > 10 * three_laps.chi2_after_final
    optimizer = session.components.component("global_optimizer")
    assert optimizer.refine(session.context) == {"consistent_map": True}
    refined = graph_chi2(graph)
    print(
        f"chi2 optimum {three_laps.chi2_after_final:.4g}, disturbed {disturbed:.4g}, "
        f"refined {refined:.4g}"
    )
    assert refined <= three_laps.chi2_after_final * 1.01 + 1e-6


@pytest.mark.slow
def test_ten_laps_stay_localized_and_the_graph_stops_growing(tmp_path: Path) -> None:
    check(drive(tmp_path, 10))


@pytest.mark.slow
def test_a_detour_into_new_ground_returns_to_mapping_and_back_to_localized(tmp_path: Path) -> None:
    """Two laps of the ring, a third through the side room (new ground), a fourth of the ring."""
    run = drive(tmp_path, 4, "laps_detour")
    share = [
        sum("Localized" in s for s in run.states[a : b + 1]) / (b - a + 1) for a, b in run.laps
    ]
    print("nodes per lap", run.nodes, "Localized share per lap", np.round(share, 3))
    print("left Localized", run.validator.left)
    assert share[0] == 0.0 and share[1] > 0.9 and run.nodes[1] <= run.nodes[0] + 1
    room = run.world.regions["side_room"]
    first, last = run.laps[2]
    inside = [f for f in range(first, last + 1) if room.contains(*run.truth[f][:2, 3])]
    assert len(inside) > 200
    localized_inside = sum("Localized" in run.states[f] for f in inside) / len(inside)
    assert localized_inside < 0.2  # new ground: Mapping there
    assert run.nodes[2] >= run.nodes[1] + 3  # the side room was mapped
    left = [x for x in run.validator.left if first <= x["frame"] <= inside[0] + 20]
    assert left and left[0]["reason"] in ("low_overlap", "far_from_known_nodes")
    back = range(inside[-1] + 1, run.laps[3][1] + 1)  # the way back, and lap 4
    assert any("Localized" in run.states[f] for f in back)  # known ground again
    assert share[3] > 0.9 and run.nodes[3] <= run.nodes[2] + 1  # lap 4: the ring, known
