"""A wrong closure pool on the real Intel log: detected, removed, map restored; and in the chart.

The Intel graph comes from the real tracker and map merger (``slamrt.pipeline.run``). Right
closures for the clean graph are made *in this test only* from the log's GMapping reference
poses (nodes within 1 m of each other in the reference, 15 or more local maps apart, in one
map; with an information that allows for the odometry's error against the reference), as a
validator would hand them over; ground truth never reaches a component otherwise. The wrong
pool claims that three consecutive old nodes lie 1.1 m and 17 degrees from three recent ones,
far from them in fact: consistent among themselves, plausible (short), wrong.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import pytest
from pydantic import BaseModel
from slamrt_plugins.fake import FakeMapStore, FakeParams
from slamrt_plugins.loops.graph import accepted_closures
from slamrt_plugins.map_repair.pool_removal import MapRepairParams, PoolRemovalRepair
from slamrt_plugins.optimizer.posegraph import GlobalOptimizerParams, PoseGraphOptimizer

from slamrt.atlas import Atlas
from slamrt.chart import load_chart
from slamrt.components.board import MapHandover
from slamrt.components.componentset import ComponentSet
from slamrt.components.context import SlamContext
from slamrt.config import TRACKING_ONLY_TOML, load_config
from slamrt.engine.engine import Engine
from slamrt.eval.relations import INTEL_TIME_OFFSET, score_relations
from slamrt.io.carmen import CarmenLog
from slamrt.io.relations import read_relations
from slamrt.io.trajectory import Trajectory
from slamrt.mapstore import MapStore
from slamrt.pipeline import run
from slamrt.posegraph import se2
from slamrt.posegraph.graph import EdgeKind

INFO = np.diag([1 / 0.05**2, 1 / 0.05**2, 1 / np.radians(1.0) ** 2])  # a confident matcher
#: Closures from the reference must allow for the front end's error against it: the tracker's
#: 3 m odometry steps differ from the GMapping reference by 2 degrees (median), 10 (90%), 20.
REFERENCE_INFO = np.diag([1 / 0.3**2, 1 / 0.3**2, 1 / np.radians(6.0) ** 2])
CONFIG = """
chart = "slam"
[components.tracker]
plugin = "kiss_icp"
[components.map_merger]
plugin = "local_maps"
[components.global_optimizer]
plugin = "posegraph"
[components.map_repair]
plugin = "pool_removal"
"""
# closures come from this test, not from the loop components of the default config
CONFIG += TRACKING_ONLY_TOML


def wrong_pool(graph, a: int, b: int) -> list[dict[str, Any]]:
    """Closures b+d -> a+d claiming the old place a lies 1.1 m and 17 degrees from b, rigidly."""
    claimed_a = graph.nodes[b].pose @ se2.to_matrix(0.3, 1.0, 0.5)
    out = []
    for d in range(3):
        claimed = claimed_a @ np.linalg.inv(graph.nodes[a].pose) @ graph.nodes[a + d].pose
        z = np.linalg.inv(graph.nodes[b + d].pose) @ claimed
        out.append(
            {
                "source_node": b + d,
                "target_node": a + d,
                "measurement": z,
                "score": 1.0,
                "information": INFO.copy(),
            }
        )
    return out


@pytest.fixture(scope="module")
def intel(shared_data, tmp_path_factory):
    log = shared_data / "intel" / "intel-corrected.log.gz"
    relations = shared_data / "intel" / "intel.relations"
    if not log.is_file() or not relations.is_file():
        pytest.skip(f"{log} or {relations} not found")
    folder = tmp_path_factory.mktemp("intel")
    (folder / "intel.log.gz").symlink_to(log)
    (folder / "run.toml").write_text(CONFIG)
    run(log, output_dir=folder / "out", config=folder / "run.toml", plot=False)
    reference = CarmenLog(log).reference_poses()
    return folder, MapStore(folder / "out" / "atlas").load(), reference, read_relations(relations)


def relations_error(atlas: Atlas, relations) -> float:
    """Relations error of the biggest map's frames (a tracking loss may leave a second map, whose
    frame is its own: relations across maps measure nothing the closures here could change)."""
    biggest = max(atlas.map_ids(), key=lambda m: len(atlas.local_maps_of(m)))
    times, poses = atlas.trajectory_poses(biggest)
    result = score_relations(Trajectory(times, poses), relations, time_offset=INTEL_TIME_OFFSET)
    return result.trans_mean


def right_pools(atlas: Atlas, reference) -> list[list[dict[str, Any]]]:
    times = np.array([t for t, _ in reference])
    poses = np.array([p for _, p in reference])
    graph = atlas.graph
    ref = {k: poses[int(np.argmin(np.abs(times - n.timestamp)))] for k, n in graph.nodes.items()}
    pairs = [
        (a, b)
        for a in sorted(ref)
        for b in sorted(ref)
        if b - a >= 15
        and graph.nodes[a].map_id == graph.nodes[b].map_id  # merges: see the synthetic tests
        and np.linalg.norm(ref[a][:2, 3] - ref[b][:2, 3]) < 1.0
    ]
    rng = np.random.default_rng(0)
    chosen = sorted(
        (pairs[i] for i in rng.choice(len(pairs), min(60, len(pairs)), replace=False)),
        key=lambda p: p[1],
    )
    closures = [
        {
            "source_node": a,
            "target_node": b,
            "measurement": np.linalg.inv(ref[a]) @ ref[b],
            "score": 1.0,
            "information": REFERENCE_INFO.copy(),
        }
        for a, b in chosen
    ]
    return [closures[n : n + 3] for n in range(0, len(closures), 3)]


def test_wrong_pool_on_intel_is_found_and_removed(intel) -> None:
    _, atlas, reference, relations = intel
    ctx = SlamContext(atlas=atlas)
    optimizer = PoseGraphOptimizer(GlobalOptimizerParams())
    odometry_only = relations_error(atlas, relations)
    pools = right_pools(atlas, reference)
    left_out = 0
    for pool in pools:
        ctx.board.accepted = accepted_closures(pool, EdgeKind.LOOP)
        if optimizer.optimize(ctx) != {"consistent_map": True}:
            # The reference and the front end disagree here (a node anchored on a frame the
            # tracker got several degrees wrong): not a closure this test can call right.
            atlas.graph.remove_pool(max(atlas.graph.pools()))
            assert optimizer.optimize(ctx) == {"consistent_map": True}
            left_out += 1
    assert len(pools) >= 10 and left_out <= 0.25 * len(pools)
    clean = relations_error(atlas, relations)
    # right closures improve the map (measured 0.177 -> 0.154 m with the point-to-line tracker;
    # with plain KISS-ICP, whose map bent far more, they halved it)
    assert clean < 0.9 * odometry_only, (clean, odometry_only)
    biggest = max(atlas.map_ids(), key=lambda m: len(atlas.local_maps_of(m)))
    ids = sorted(k for k, n in atlas.graph.nodes.items() if n.map_id == biggest)
    assert len(ids) >= 100
    a, b = ids[len(ids) // 6], ids[len(ids) * 2 // 3]  # far apart along the path
    ctx.board.accepted = accepted_closures(wrong_pool(atlas.graph, a, b), EdgeKind.LOOP)
    assert optimizer.optimize(ctx) == {"consistent_map": False}
    wrong = max(atlas.graph.pools())
    assert PoolRemovalRepair(MapRepairParams()).repair(ctx) == {"repaired": True}
    record = ctx.board.repair
    assert record is not None
    assert record.pool == wrong and record.edges == [(b, a), (b + 1, a + 1), (b + 2, a + 2)]
    assert optimizer.optimize(ctx) == {"consistent_map": True}
    repaired = relations_error(atlas, relations)
    assert repaired <= 1.1 * clean, (clean, repaired)


class WrongPoolValidator:
    """A fault: at frame ``AT`` it accepts a wrong pool against an old local map, and loads it."""

    role: ClassVar[str] = "loop_validator"
    operations: ClassVar[tuple[str, ...]] = ("validate", "reset")
    flags: ClassVar[dict[str, bool]] = {"able_to_localize": False}
    Params: ClassVar[type[BaseModel]] = BaseModel
    AT = 420
    HOLD = 15

    def __init__(self) -> None:
        self.injected: dict[str, Any] | None = None
        self.agreement: list[float | None] = []

    def validate(self, ctx: SlamContext) -> dict[str, bool]:
        graph = ctx.atlas.graph
        if self.injected is not None:  # it keeps believing in its pool for a while
            evidence = ctx.board.consistency
            self.agreement.append(evidence.agreement if evidence is not None else None)
            held = ctx.frame < self.injected["frame"] + self.HOLD
            return {"able_to_localize": held and self.injected["pool"] in graph.pools()}
        if ctx.frame < self.AT or len(graph.nodes) < 80:
            return {"able_to_localize": False}
        b = max(graph.nodes) - 2
        here = graph.nodes[b].pose[:2, 3]
        same = [  # an old node of this map, far from here: the place the pool wrongly claims
            k
            for k in range(b - 60, b - 19)
            if k >= 0
            and graph.nodes[k].map_id == graph.nodes[b].map_id
            and np.linalg.norm(graph.nodes[k].pose[:2, 3] - here) > 8.0
        ]
        if not same:  # the current map is young (tracking was lost lately): wait
            return {"able_to_localize": False}
        a = same[0]
        pool = wrong_pool(graph, a, b)
        self.injected = {"a": a, "b": b, "pool": graph.next_pool_id(), "frame": ctx.frame}
        assert ctx.board.tracking is not None
        tracked = ctx.board.tracking.pose
        in_b = np.linalg.inv(graph.nodes[b].pose) @ tracked
        local = next(lm for lm in ctx.atlas.local_maps.values() if lm.node_id == a)
        ctx.board.accepted = accepted_closures(pool, EdgeKind.LOOP)
        ctx.board.handover = MapHandover(
            points=local.points, pose=np.linalg.inv(pool[0]["measurement"]) @ in_b, node_id=a
        )
        return {"able_to_localize": True}

    def reset(self, ctx: SlamContext) -> dict[str, bool]:
        return {"able_to_localize": False}


def test_chart_goes_through_corrupted_map_back_to_idle(intel) -> None:
    folder, _, _, _ = intel
    config = load_config(folder / "run.toml")
    context = SlamContext(atlas=Atlas(dimension=2, sensor="laser2d"), config=config)
    built = ComponentSet.from_config(config, context)
    fault = WrongPoolValidator()
    parts = {role: built.component(role) for role in built.roles}
    parts["loop_validator"] = fault
    parts["map_store"] = FakeMapStore(FakeParams(), context)  # no checkpoints to disk
    components = ComponentSet(parts)
    chart = load_chart(config.chart_path(), bindings=components.bindings())
    engine = Engine(chart, components, context)
    engine.start()
    entered: list[tuple[int, str]] = []
    for measurement in CarmenLog(folder / "intel.log.gz"):
        record = engine.step(measurement)
        entered += [(measurement.index, s) for s in record.entered]
        if measurement.index > WrongPoolValidator.AT + 30:
            break
    assert fault.injected is not None
    after = [s for k, s in entered if k >= fault.injected["frame"]]
    assert after[:1] == ["Localized"]
    corrupted = after.index("CorruptedMap")
    assert "Idle" in after[corrupted:]
    assert after[corrupted : corrupted + 4] == ["CorruptedMap", "Repairing", "RepairCheck", "Idle"]
    assert "Final" not in after  # the run goes on after the repair
    record = context.board.repair
    assert record is not None
    assert record.repaired and record.pool == fault.injected["pool"]
    assert fault.injected["pool"] not in context.atlas.graph.pools()
