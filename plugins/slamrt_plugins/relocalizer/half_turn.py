"""The half-turn check of the 2D relocalizer: a placement must fit better than its half turn.

:func:`against_half_turn` judges a verified place match against the query turned half round
about its centre (a corridor seen from the other end looks the same).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from slamrt.posegraph.graph import PoseGraph
from slamrt_plugins.geometry.scan_matching import Match
from slamrt_plugins.loops.validator import ConsensusLoopValidator

Candidate = dict[str, Any]


def against_half_turn(
    validator: ConsensusLoopValidator,
    graph: PoseGraph,
    verified: Candidate,
    make: Callable[[Match], Candidate],
    rival_match: Callable[[], Match | None],
    margin: float,
    fine_share: float | None,
    stats: dict[str, int],
) -> Candidate | None:
    """The verified candidate, its half-turned rival, or None when neither fits better.

    A corridor seen from the other end looks the same: the query fits placed facing
    either way, and the candidates of one placement agree with each other whichever it
    is (each placement is one rigid move of the map), so the consensus cannot tell them
    apart. The query turned half round about its centre is matched around the turned
    pose, in a window twice as wide (along a corridor the first placement is loose), and
    fitted by the validator's ICP. The placement whose overlap is ``half_turn_margin``
    above the other's stays (the turned one only if it passes verification). A tie is
    judged again with the overlap counted at ``half_turn_fine`` of the inlier distance
    (the right placement fits the walls at the sensor's noise, a look-alike only
    roughly), and a tie there too drops the place (Intel, a second session from scan
    450: node 70's right places tied with their half turns at 0.76 against 0.73 and
    0.78 against 0.74, and at half the distance fitted 0.57 against 0.51 and 0.59
    against 0.53; kept, the session relocalizes at step 21 instead of 25). In the
    simulated flat, driving back through the corridor, wrong
    half-turned placements verified at 0.80 to 0.86 overlap where the right ones reached
    0.91 to 1.0 (the correlative scores of the two tie there).

    ``margin`` and ``fine_share`` are the relocalizer's ``half_turn_margin`` and
    ``half_turn_fine``; ``stats`` counts ``half_turns`` and ``fine_half_turns``. The returned
    candidate carries ``half_turn_lead``: its ICP overlap minus its rival's (its whole overlap
    when no half-turned placement scored ``min_score``).
    """
    rival = rival_match()
    if rival is None:
        return dict(verified, half_turn_lead=float(verified["overlap"]))
    candidate = make(rival)
    overlap = float(validator.fit(candidate).overlap)
    if verified["overlap"] >= overlap + margin:
        return dict(verified, half_turn_lead=float(verified["overlap"]) - overlap)
    stats["half_turns"] += 1
    if overlap >= verified["overlap"] + margin:  # the turned placement fits clearly better
        return _led(validator.verify(graph, candidate), float(verified["overlap"]))
    if fine_share is None:
        return None
    # a tie at the inlier distance of verification: the right placement fits the walls
    # at the scale of the sensor's noise, a symmetric look-alike only roughly
    fine = validator.params.inlier_distance * fine_share
    placed = validator.fit(dict(candidate, measurement=verified["measurement"]), fine)
    turned = validator.fit(candidate, fine)
    stats["fine_half_turns"] += 1
    if placed.overlap >= turned.overlap + margin:
        return dict(verified, half_turn_lead=float(verified["overlap"]) - overlap)
    if turned.overlap >= placed.overlap + margin:
        return _led(validator.verify(graph, candidate), float(verified["overlap"]))
    return None


def _led(candidate: Candidate | None, rival_overlap: float) -> Candidate | None:
    """The turned candidate with its lead over the placement it replaced."""
    if candidate is None:
        return None
    return dict(candidate, half_turn_lead=float(candidate["overlap"]) - rival_overlap)
