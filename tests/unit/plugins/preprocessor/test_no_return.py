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


def process_points(pre: Preprocessor, points: np.ndarray) -> np.ndarray:
    """The points a 3D frame keeps."""
    ctx = SlamContext(measurement=Measurement(0, 0.0, points, dimension=3))
    pre.process(ctx)
    assert ctx.measurement is not None
    return np.asarray(ctx.measurement.points)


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


def _ring_points(ranges: np.ndarray, azimuths: np.ndarray, elevation: float) -> np.ndarray:
    flat = ranges * np.cos(elevation)
    return np.column_stack(
        [flat * np.cos(azimuths), flat * np.sin(azimuths), ranges * np.sin(elevation)]
    )


def test_a_ring_on_flat_ground_is_no_ceiling_in_3d() -> None:
    # a 16-ring scanner 0.5 m above a floor in a 10 m room: the -3 deg ring meets the floor at
    # 9.5 m all the way round, further than any wall return of the other rings
    az = np.radians(np.arange(0.0, 360.0, 1.0))
    floor_ring = _ring_points(np.full(len(az), 0.5 / np.sin(np.radians(3.0))), az, -np.radians(3.0))
    walls = [
        _ring_points(np.full(len(az), 4.0 + 0.1 * k), az, np.radians(2.0 * k)) for k in range(8)
    ]
    points = np.vstack([floor_ring, *walls])
    pre = Preprocessor(PreprocessParams(), SlamContext())
    for _ in range(5):
        kept = process_points(pre, points)
    assert pre.ceiling.ceiling is None
    assert len(kept) == len(points)


def test_equal_far_ranges_on_several_rings_are_kept_in_3d() -> None:
    # a room's far corner meets several rings at one range, over more than 20 deg of bearing
    az = np.radians(np.arange(0.0, 360.0, 1.0))
    near = [
        _ring_points(np.full(len(az), 3.0 + 0.1 * k), az, np.radians(2.0 * k)) for k in range(8)
    ]
    corner_az = np.radians([40.0, 50.0, 62.0, 70.0])
    corner = np.vstack(
        [_ring_points(np.full(4, 7.97), corner_az, np.radians(e)) for e in (9.0, 13.0)]
    )
    points = np.vstack([*near, corner])
    pre = Preprocessor(PreprocessParams(), SlamContext())
    for _ in range(5):
        kept = process_points(pre, points)
    assert pre.ceiling.ceiling is None
    assert len(kept) == len(points)
