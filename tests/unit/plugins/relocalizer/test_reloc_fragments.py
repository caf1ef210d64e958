"""The 2D relocalizer with several earlier maps: held decisions end, and a hand-over keeps the
other maps' pools (a map started after a loss, on ground two earlier maps share)."""

from __future__ import annotations

import numpy as np
from slamrt_plugins.relocalizer.planar import GlobalRelocalizer2D, Relocalizer2DParams


def _job(source: int, target: int, map_id: int) -> tuple[int, int, float, int, np.ndarray]:
    return (source, target, 0.0, map_id, np.eye(4))


def test_the_jobs_a_held_decision_waits_for_run_first() -> None:
    """Map 1's pool (query nodes 7 and 8) waits for those nodes' matches against map 2; newer
    queries' jobs were planned in front of them. The awaited jobs move to the front, in their
    order, and the rest keep theirs."""
    reloc = GlobalRelocalizer2D(Relocalizer2DParams())
    reloc._validator(1).pool = [
        {"source_node": 7, "target_node": 3, "frame": 0},
        {"source_node": 8, "target_node": 4, "frame": 1},
    ]
    reloc._held = {1}
    jobs = [_job(9, 5, 1), _job(9, 6, 2), _job(7, 3, 2), _job(8, 4, 1), _job(8, 2, 2)]
    reloc.jobs = list(jobs)
    reloc._awaited_first()
    assert [j[:2] + (j[3],) for j in reloc.jobs] == [
        (7, 3, 2),
        (8, 2, 2),
        (9, 5, 1),
        (9, 6, 2),
        (8, 4, 1),
    ]
    reloc._held = set()
    reloc.jobs = list(jobs)
    reloc._awaited_first()
    assert reloc.jobs == jobs  # nothing held: the order is the planner's


def test_a_hand_over_keeps_the_other_maps_pools_and_drops_the_accepted_maps_search() -> None:
    reloc = GlobalRelocalizer2D(Relocalizer2DParams())
    kept = [{"source_node": 7, "target_node": 30, "target_map": 2, "frame": 0}]
    reloc._validator(2).pool = list(kept)
    reloc._validator(3).pool = []
    reloc.accepted.append(
        {"pool": [{"source_node": 8, "target_node": 4, "target_map": 1, "frame": 1}], "frame": 1}
    )
    reloc.jobs = [_job(9, 5, 1), _job(9, 31, 2)]
    reloc._held = {2}
    reloc._forget_pools()
    assert set(reloc.validators) == {2} and reloc.validators[2].pool == kept
    assert [j[3] for j in reloc.jobs] == [2]
    assert reloc._held == set()
