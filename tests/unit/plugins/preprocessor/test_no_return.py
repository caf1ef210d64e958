"""No-return readings: the sensor's ceiling learnt from the scans and dropped, and range 0."""

from __future__ import annotations

import numpy as np
from slamrt_plugins.preprocessor.cleaner import Preprocessor, PreprocessParams
from slamrt_plugins.preprocessor.no_return import RangeCeiling, bearing_spread

from slamrt.components.context import SlamContext
from slamrt.measurement import Measurement

CEILING = 81.91


def scan(ranges: np.ndarray) -> np.ndarray:
    """A 180-degree, len(ranges)-beam 2D scan (N, 3)."""
    angles = np.linspace(-np.pi / 2, np.pi / 2, len(ranges))
    return np.column_stack([ranges * np.cos(angles), ranges * np.sin(angles), 0 * ranges])


def room(rng: np.random.Generator, beams: int = 181) -> np.ndarray:
    """Ranges of a cluttered room (2-12 m) with no-return beams at the ceiling, some 1 cm
    under it (an error code) and a few at 0."""
    ranges = rng.uniform(2.0, 12.0, beams)
    escaped = rng.choice(beams, 40, replace=False)
    ranges[escaped[:30]] = CEILING
    ranges[escaped[30:36]] = CEILING - 0.08
    ranges[escaped[36:]] = 0.0
    return ranges


def process(pre: Preprocessor, points: np.ndarray) -> np.ndarray:
    ctx = SlamContext(measurement=Measurement(0, 0.0, points, dimension=2))
    pre.process(ctx)
    assert ctx.measurement is not None
    return np.linalg.norm(ctx.measurement.points, axis=1)


def test_ceiling_learnt_from_two_scans_and_dropped() -> None:
    rng = np.random.default_rng(1)
    pre = Preprocessor(PreprocessParams(), SlamContext())
    first = process(pre, scan(room(rng)))
    assert pre.ceiling.ceiling is None  # one vote is not enough: the first scan keeps them
    assert np.count_nonzero(first == 0.0) == 0  # range 0 goes at once
    kept = process(pre, scan(room(rng)))
    assert pre.ceiling.ceiling is not None and abs(pre.ceiling.ceiling - CEILING) < 1e-9
    assert len(kept) == 181 - 40 and kept.max() <= 12.0
    report = pre.ceiling
    assert np.allclose(report.votes, [CEILING, CEILING])
    assert pre.totals["no_return"] == 4 + 40


def test_a_far_wall_is_no_ceiling() -> None:
    # the same far wall in every scan (a robot standing still): its perpendicular foot gives
    # equal ranges over a few degrees only, which is no vote
    angles = np.linspace(-np.pi / 2, np.pi / 2, 361)
    ahead = 20.0 / np.maximum(np.cos(angles), 1e-9)  # a wall 20 m ahead, side walls at 8 and 11 m
    side = np.where(angles > 0, 8.0, 11.0) / np.maximum(np.abs(np.sin(angles)), 1e-9)
    ranges = np.minimum(ahead, side)
    ranges = np.round(ranges, 2)
    ceiling = RangeCeiling()
    for _ in range(10):
        ceiling.observe(ranges, angles)
    assert ceiling.ceiling is None
    assert ceiling.valid(ranges).all()


def test_without_no_return_everything_finite_stays() -> None:
    rng = np.random.default_rng(2)
    pre = Preprocessor(PreprocessParams(no_return=False), SlamContext())
    for _ in range(3):
        assert len(process(pre, scan(room(rng)))) == 181


def test_bearing_spread_wraps_around() -> None:
    assert abs(bearing_spread(np.radians([170.0, -170.0])) - np.radians(20.0)) < 1e-9
    assert bearing_spread(np.radians([5.0])) == 0.0
