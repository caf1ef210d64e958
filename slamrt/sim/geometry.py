"""Vectorized planar geometry for the simulator: rays against wall segments, distances, polygons.

Walls are segments ``a[m] -> b[m]`` ((M, 2) arrays). One call intersects every ray of a scan
with every segment (a (beams, segments) array of distances), so a 360-beam scan over ~100
segments costs a few numpy operations. The same kernel answers "does this path cross a wall".
"""

from __future__ import annotations

import numpy as np

EPS = 1e-9


def _cross(ax: np.ndarray, ay: np.ndarray, bx: np.ndarray, by: np.ndarray) -> np.ndarray:
    return ax * by - ay * bx


def ray_distances(
    origin: np.ndarray, directions: np.ndarray, a: np.ndarray, b: np.ndarray
) -> np.ndarray:
    """Distance along each ray to each segment: (B, M), ``inf`` where a ray misses a segment.

    Args:
        origin: (2,) ray origin.
        directions: (B, 2) unit directions.
        a, b: (M, 2) segment end points.
    """
    e = b - a
    w = a - origin
    num_t = (w[:, 0] * e[:, 1] - w[:, 1] * e[:, 0])[None, :]  # per segment only
    dx, dy = directions[:, 0][:, None], directions[:, 1][:, None]
    denom = dx * e[:, 1] - dy * e[:, 0]
    num_u = w[:, 0] * dy - w[:, 1] * dx
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / denom  # parallel rays: inf, then nan or inf below, never a hit
        t = num_t * inv
        u = num_u * inv
        hit = (t > EPS) & (u >= 0.0) & (u <= 1.0)
    return np.where(hit, t, np.inf)


def near_segments(origin: np.ndarray, a: np.ndarray, b: np.ndarray, reach: float) -> np.ndarray:
    """Indices of the segments closer than ``reach`` to ``origin`` (culling before a cast)."""
    return np.flatnonzero(point_segment_distance(origin, a, b) < reach)


def cast_rays(
    origin: np.ndarray,
    angles: np.ndarray,
    a: np.ndarray,
    b: np.ndarray,
    max_range: float = np.inf,
) -> tuple[np.ndarray, np.ndarray]:
    """Nearest hit per ray: (ranges (B,), segment ids (B,), -1 for no hit); ``inf`` range.

    Segments farther than ``max_range`` are culled first (they cannot be hit within range).
    """
    origin = np.asarray(origin, dtype=float)
    keep = near_segments(origin, a, b, max_range)
    if len(keep) == 0:
        return np.full(len(angles), np.inf), np.full(len(angles), -1)
    directions = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    t = ray_distances(origin, directions, a[keep], b[keep])
    ids = t.argmin(axis=1)
    ranges = t[np.arange(len(angles)), ids]
    return ranges, np.where(np.isfinite(ranges), keep[ids], -1)


def beam_hits(
    origin: np.ndarray,
    first: float,
    step: float,
    beams: int,
    a: np.ndarray,
    b: np.ndarray,
    max_range: float = np.inf,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every (beam, segment) hit of a fan of evenly spaced beams, found by angular intervals.

    Beam ``k`` points at ``first + k * step`` (radians, world frame); when ``beams * step`` is a
    full turn the indices wrap around. Instead of testing all beams against all segments, each
    segment (within ``max_range``) is tested only against the beams inside the angle it spans
    as seen from ``origin``, so the work grows with the hits, not with beams x segments.

    Returns:
        ``(beam index, segment index, distance)`` arrays, one entry per hit.
    """
    keep = near_segments(origin, a, b, max_range)
    a, b = a[keep], b[keep]
    wa, wb = a - origin, b - origin
    ang_a = np.arctan2(wa[:, 1], wa[:, 0])
    span = np.arctan2(wb[:, 1], wb[:, 0]) - ang_a
    span = (span + np.pi) % (2 * np.pi) - np.pi
    start = np.where(span >= 0, ang_a, ang_a + span)
    rel = (start - first) % (2 * np.pi)  # where each segment's interval starts in the fan
    full = abs(beams * step - 2 * np.pi) < 1e-6
    ks, segs = [], []
    for shift in (0.0,) if full else (0.0, -2 * np.pi):  # a partial fan: both branches
        k0 = np.ceil((rel + shift) / step - 1e-9).astype(np.int64)
        k1 = np.floor((rel + shift + np.abs(span)) / step + 1e-9).astype(np.int64)
        if not full:
            k0, k1 = np.maximum(k0, 0), np.minimum(k1, beams - 1)
        counts = np.maximum(k1 - k0 + 1, 0)
        seg = np.repeat(np.arange(len(a)), counts)
        offsets = np.cumsum(counts) - counts
        ks.append(k0[seg] + np.arange(int(counts.sum())) - offsets[seg])
        segs.append(seg)
    k, seg = np.concatenate(ks), np.concatenate(segs)
    if full:
        k %= beams
    phi = first + k * step
    dx, dy = np.cos(phi), np.sin(phi)
    e = b[seg] - a[seg]
    w = a[seg] - origin
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[:, 0] * e[:, 1] - w[:, 1] * e[:, 0]) / (dx * e[:, 1] - dy * e[:, 0])
    ok = np.isfinite(t) & (t > EPS)
    return k[ok], keep[seg[ok]], t[ok]


def fan_ranges(
    origin: np.ndarray,
    first: float,
    step: float,
    beams: int,
    a: np.ndarray,
    b: np.ndarray,
    max_range: float = np.inf,
) -> np.ndarray:
    """Nearest hit distance per beam of an even fan (``inf``: no hit); see :func:`beam_hits`."""
    k, _, t = beam_hits(np.asarray(origin, dtype=float), first, step, beams, a, b, max_range)
    out = np.full(beams, np.inf)
    np.minimum.at(out, k, t)
    return out


def point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from point ``p`` (2,) to each segment: (M,)."""
    e = b - a
    length2 = np.maximum((e * e).sum(axis=1), EPS)
    s = np.clip(((p - a) * e).sum(axis=1) / length2, 0.0, 1.0)
    closest = a + s[:, None] * e
    return np.linalg.norm(closest - p, axis=1)


def segments_intersect(p: np.ndarray, q: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Whether segment ``p -> q`` crosses each segment ``a[m] -> b[m]``: (M,) bool."""
    d = q - p
    e = b - a
    denom = d[0] * e[:, 1] - d[1] * e[:, 0]
    w = a - p
    safe = np.where(np.abs(denom) < EPS, np.nan, denom)
    with np.errstate(invalid="ignore"):
        t = (w[:, 0] * e[:, 1] - w[:, 1] * e[:, 0]) / safe
        u = (w[:, 0] * d[1] - w[:, 1] * d[0]) / safe
        return (t >= 0) & (t <= 1) & (u >= 0) & (u <= 1)


def segment_distance(p: np.ndarray, q: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest distance between segment ``p -> q`` and each wall segment: (M,)."""
    cross = segments_intersect(p, q, a, b)
    d = np.minimum(point_segment_distance(p, a, b), point_segment_distance(q, a, b))
    pq_a = point_segment_distance_many(a, p, q)
    pq_b = point_segment_distance_many(b, p, q)
    d = np.minimum(d, np.minimum(pq_a, pq_b))
    return np.where(cross, 0.0, d)


def point_segment_distance_many(points: np.ndarray, p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Distance from each of ``points`` (N, 2) to the one segment ``p -> q``: (N,)."""
    e = q - p
    s = np.clip(((points - p) @ e) / max(float(e @ e), EPS), 0.0, 1.0)
    return np.linalg.norm(p + s[:, None] * e - points, axis=1)


def in_polygon(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Even-odd rule: which of ``points`` (N, 2) lie inside ``polygon`` (K, 2): (N,) bool."""
    x, y = points[:, 0][:, None], points[:, 1][:, None]
    x0, y0 = polygon[:, 0][None, :], polygon[:, 1][None, :]
    x1, y1 = np.roll(polygon[:, 0], -1)[None, :], np.roll(polygon[:, 1], -1)[None, :]
    straddles = (y0 > y) != (y1 > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_at = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
    crossings = straddles & (x < x_at)
    return (crossings.sum(axis=1) % 2) == 1
