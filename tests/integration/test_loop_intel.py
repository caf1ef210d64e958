"""Loop closing on the real Intel Research Lab log: precision of the accepted closures.

A small harness plays the chart's Mapping / Localized logic with the real components (KISS-ICP
tracker, local-map merger, ``grid2d`` detector, ``consensus`` validator) and inserts accepted
pools into the graph and optimizes it (a stand-in for the global optimizer). The GMapping
reference poses of the corrected log (``slamrt.eval.carmen_reference``) are used here only, to
judge each accepted closure: right when within 0.3 m and 3 degrees of the reference relative
pose of its two anchor frames, roughly right within 1 m and 10 degrees. (Local maps hold
KISS-ICP's own errors, up to 12 degrees between two Intel frames, so even a perfect alignment
of two local maps can be a few degrees off the reference relation of their anchors.)

The tracker's inlier check is relaxed to 0.1 here (at its default 0.2 it loses track on a few
Intel frames, each loss starting a disconnected map that loop closing cannot join).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pytest
from slamrt_plugins.geometry.lie import pose_difference
from slamrt_plugins.loops.detector_2d import GridLoopDetector2D, LoopDetector2DParams
from slamrt_plugins.loops.validator import ConsensusLoopValidator, LoopValidatorParams
from slamrt_plugins.map_merger.local_maps import LocalMapMerger, MapMergerParams
from slamrt_plugins.tracker.checks import CheckParams
from slamrt_plugins.tracker.kiss_icp import KissIcpTracker, KissTrackerParams

from slamrt.atlas import Atlas
from slamrt.components.board import Closure
from slamrt.components.context import SlamContext
from slamrt.eval.carmen_reference import read_carmen_reference
from slamrt.io.carmen import CarmenLog
from slamrt.posegraph.graph import Edge, EdgeKind
from slamrt.posegraph.optimize import optimize


def insert(atlas: Atlas, pool: Sequence[Closure]) -> None:
    graph = atlas.graph
    pool_id = graph.next_pool_id()
    for c in pool:
        edge = Edge(
            c.source_node, c.target_node, c.measurement, c.information, EdgeKind.LOOP, pool_id
        )
        graph.add_edge(edge)
    optimize(graph, kernel="dcs")


def run(measurements: list) -> tuple[SlamContext, ConsensusLoopValidator, list[str]]:
    """Mapping / Localized as in the default chart; a tracking loss starts a new map."""
    ctx = SlamContext(atlas=Atlas(dimension=2))
    tracker = KissIcpTracker(KissTrackerParams(checks=CheckParams(min_inlier_ratio=0.1)))
    merger = LocalMapMerger(MapMergerParams())
    detector = GridLoopDetector2D(LoopDetector2DParams())
    validator = ConsensusLoopValidator(LoopValidatorParams())
    state, states = "Mapping", []
    for m in measurements:
        ctx.measurement, ctx.frame = m, m.index
        if not tracker.track(ctx)["able_to_track"]:
            state = "Idle"
            validator.reset(ctx)
            tracker.reset(ctx)
            merger.new_map(ctx)
            states.append(state)
            continue
        state = "Mapping" if state == "Idle" else state
        if state == "Mapping":
            merger.merge(ctx)
        detector.detect(ctx)
        localized = validator.validate(ctx)["able_to_localize"]
        if state == "Mapping" and localized:
            state = "Localized"
            tracker.load_local_map(ctx)
            accepted = ctx.board.take_accepted()
            assert accepted is not None
            insert(ctx.atlas, accepted.closures)
        elif state == "Localized" and not localized:
            state = "Mapping"
        states.append(state)
    return ctx, validator, states


@pytest.mark.slow
def test_accepted_closures_on_intel_are_right(shared_data, capsys) -> None:
    path = shared_data / "intel" / "intel-corrected.log.gz"
    if not path.is_file():
        pytest.skip(f"{path} not found")
    measurements = list(CarmenLog(path))
    reference = read_carmen_reference(path)
    poses = {round(t, 6): p for t, p in zip(reference.timestamps, reference.poses, strict=True)}
    ctx, validator, states = run(measurements)
    graph = ctx.atlas.graph
    verdicts, rough = [], []
    for pool in validator.accepted:
        for c in pool["pool"]:
            a = poses[round(graph.nodes[c["source_node"]].timestamp, 6)]
            b = poses[round(graph.nodes[c["target_node"]].timestamp, 6)]
            trans, rot = pose_difference(np.linalg.inv(a) @ b, c["measurement"])
            verdicts.append(trans < 0.3 and math.degrees(rot) < 3.0)
            rough.append(trans < 1.0 and math.degrees(rot) < 10.0)
    right = sum(verdicts)
    with capsys.disabled():
        print(
            f"\nIntel: {len(verdicts)} accepted closures in {len(validator.accepted)} pools, "
            f"{right} right ({right / max(len(verdicts), 1):.0%}), "
            f"{sum(rough)} within 1 m / 10 deg; "
            f"validator {validator.stats}; "
            f"{states.count('Localized')} Localized frames, {len(graph.nodes)} nodes"
        )
    assert len(validator.accepted) >= 3
    assert "Localized" in states
    assert right >= 0.7 * len(verdicts)
    assert sum(rough) >= 0.9 * len(verdicts)
