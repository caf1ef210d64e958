"""The consensus loop validator never holds a pool for time alone.

``validate`` decides on every call: a pool that meets the rules (size, distinct sources, no
disjoint rival of its size) is decided on the frame its last candidate arrives, and
``pool_frames`` only drops old candidates. So when the data ends no pool is waiting that the
same rules would decide, and the end of data needs no decision of its own: a pool still held
then lacks evidence. These tests check that after every frame of the synthetic two-room world
of :mod:`tests.unit.plugins.loops.test_loop_validator`.
"""

from __future__ import annotations

import copy

import pytest
from slamrt_plugins.loops.validator import (
    ConsensusLoopValidator,
    LoopValidatorParams,
    distinct_sources,
)

from slamrt.components.context import SlamContext
from tests.unit.plugins.loops.test_loop_validator import build, candidate

# (source, target, aliased) per frame; an empty frame has no candidate
RIGHT = [[(8, 0, False)], [(9, 1, False)], [(10, 2, False)]]
ONE_SOURCE = [[(10, 2, False)], [(10, 1, False)], [], [(10, 0, False)], []]
TWO_HYPOTHESES = [[(s, t, False), (s, t + 3, True)] for s, t in ((8, 0), (9, 1), (10, 2))]
TOO_FEW = [[(8, 0, False)], [], [], [(9, 1, False)], [], []]
WEAK_GATE = {"gate_sigma": 5.0, "gate_sigma_deg": 20.0}  # aliased candidates verify too


def decidable_now(validator: ConsensusLoopValidator, ctx: SlamContext) -> bool:
    """Whether the pool meets the acceptance rules now (checked here, not by ``decide``): a
    consistent set of ``min_consistent`` candidates from ``min_sources`` query nodes and no
    disjoint consistent set as large."""
    graph, p = ctx.require_atlas("test").graph, validator.params
    best = validator.best_set(graph)
    sources = distinct_sources([c["source_node"] for c in best], p.source_spacing)
    if len(best) < p.min_consistent or sources < p.min_sources:
        return False
    rest = copy.copy(validator)
    rest.pool = [c for c in validator.pool if all(c is not b for b in best)]
    return len(rest.best_set(graph)) < len(best)


def run(
    frames: list[list[tuple[int, int, bool]]], **params: float
) -> tuple[list[bool], list[bool]]:
    """``able_to_localize`` per frame, and whether a decidable pool was left after it."""
    ctx = build()
    validator = ConsensusLoopValidator(LoopValidatorParams.model_validate(params))
    flags, left = [], []
    for frame, batch in enumerate(frames):
        ctx.frame = frame
        ctx.board.closure_candidates = [candidate(ctx, s, t, a) for s, t, a in batch]
        flags.append(validator.validate(ctx)["able_to_localize"])
        left.append(decidable_now(validator, ctx))
    return flags, left


@pytest.mark.parametrize(
    ("frames", "params", "accepted_at"),
    [
        (RIGHT, {}, 2),
        (RIGHT, {"pool_frames": 10_000}, 2),  # a long pool life does not delay the decision
        (ONE_SOURCE, {"source_spacing": 2}, None),  # waits for a second query node
        (TWO_HYPOTHESES, WEAK_GATE, None),  # aliasing: rejected, not held
        (TOO_FEW, {}, None),  # two candidates of three
    ],
)
def test_no_pool_is_left_that_the_same_rules_would_accept(
    frames: list[list[tuple[int, int, bool]]], params: dict[str, float], accepted_at: int | None
) -> None:
    flags, left = run(frames, **params)
    assert not any(left)
    assert [k for k, f in enumerate(flags) if f] == ([] if accepted_at is None else [accepted_at])
