"""The 2D relocalizer's global search: a query placed over the whole of every earlier map.

A session started on mapped ground (power on in a known room, a robot carried and put down)
has one local map, and a standing robot has no second one to come: the place ranking and the
consensus of independent query nodes (:mod:`slamrt_plugins.relocalizer.planar`) never get
their second source. :class:`GlobalSearch` places the query itself everywhere instead:

* :func:`tiles` cuts each earlier map into squares ``2 * half`` metres wide, kept where
  the map's robot passed within ``reach`` metres (a session on known ground stands where the
  earlier one could see from); each tile is one branch-and-bound correlative search
  (:func:`~slamrt_plugins.geometry.scan_matching.correlative_match`) over every rotation and
  a window ``OVERLAP`` times the square (so that a placement on the border of two squares lies
  inside one window). The search is counted in tiles (one tile one unit of the relocalizer's global
  budget), so it spreads over frames the same way on every machine.
* :meth:`GlobalSearch.peaks` are the tiles' best placements, those on a tile's edge dropped
  (a best pose on the window's border is not a local maximum: the true one lies in the next
  tile), best first.
* :func:`unique_peak` is the look-alike refusal: the best peak stands only when every peak
  more than ``distinct`` metres or ``distinct_deg`` degrees from it, in any earlier map, scores
  at least ``margin`` below it. A corridor or two rooms alike score within the margin, and
  the search gives nothing (the consensus over moving query nodes still may).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from slamrt.atlas import Atlas
from slamrt_plugins.geometry.lie import se2, se2_params
from slamrt_plugins.geometry.scan_matching import LikelihoodGrid, correlative_match

#: A tile's search window over its half-width: neighbouring windows overlap by a fifth.
OVERLAP = 1.2


@dataclass(frozen=True)
class Tile:
    """One window of the search: map ``map_id``, centre (x, y) in its frame."""

    map_id: int
    x: float
    y: float


@dataclass
class Peak:
    """A tile's best placement: the query's pose in map ``map_id``'s frame, its score."""

    map_id: int
    pose: np.ndarray
    score: float


def tiles(atlas: Atlas, map_id: int, half: float, reach: float) -> list[Tile]:
    """The windows of map ``map_id`` (see the module docstring), row by row."""
    graph = atlas.graph
    nodes = {k for k, n in graph.nodes.items() if n.map_id == map_id}
    if not nodes:
        return []
    seen = [graph.nodes[k].pose[:2, 3] for k in sorted(nodes)]
    for sample in atlas.trajectory:
        if sample.node_id in nodes:
            seen.append((graph.nodes[sample.node_id].pose @ sample.relative_pose)[:2, 3])
    robot = np.asarray(seen, dtype=float)
    lo, hi = robot.min(axis=0) - reach, robot.max(axis=0) + reach
    xs = np.arange(lo[0] + half, hi[0] + half, 2 * half)
    ys = np.arange(lo[1] + half, hi[1] + half, 2 * half)
    out = []
    near = reach + half * math.sqrt(2.0)
    for x in xs:
        for y in ys:
            if np.min(np.linalg.norm(robot - (x, y), axis=1)) <= near:
                out.append(Tile(map_id, float(x), float(y)))
    return out


@dataclass
class GlobalSearch:
    """The global search of one query: the tiles left and the peaks found so far."""

    source: int
    points: np.ndarray  # the thinned query, in the source node's frame
    left: list[Tile]
    half: float
    found: list[Peak] = field(default_factory=list)
    searched: int = 0

    def step(self, grid: LikelihoodGrid, step: float, min_score: float) -> None:
        """Search the next tile over every rotation, on its map's ``grid``."""
        tile = self.left.pop(0)
        self.searched += 1
        guess = se2(tile.x, tile.y, 0.0)
        window = OVERLAP * self.half  # windows overlap: a peak on a tiles' border is inside one
        match = correlative_match(grid, self.points, guess, window, math.pi, step, min_score)
        if match is None:
            return
        x, y, _ = se2_params(match.pose)
        edge = window - grid.resolution
        if abs(x - tile.x) >= edge or abs(y - tile.y) >= edge:
            return  # on the window's border: the local maximum lies in the next tile
        self.found.append(Peak(tile.map_id, match.pose, match.score))

    @property
    def done(self) -> bool:
        """Whether every tile was searched."""
        return not self.left

    def peaks(self) -> list[Peak]:
        """The peaks, best first."""
        return sorted(self.found, key=lambda p: -p.score)


def distinct(a: Peak, b: Peak, distance: float, angle_deg: float) -> bool:
    """Whether two placements are distinct: in other maps, or ``distance`` metres or
    ``angle_deg`` degrees apart."""
    angle = math.radians(angle_deg)
    if a.map_id != b.map_id:
        return True
    xa, ya, ta = se2_params(a.pose)
    xb, yb, tb = se2_params(b.pose)
    turned = abs(math.remainder(ta - tb, 2 * math.pi))
    return math.hypot(xa - xb, ya - yb) > distance or turned > angle


def unique_peak(peaks: list[Peak], margin: float, apart: float, apart_deg: float) -> Peak | None:
    """The best peak when every distinct one scores ``margin`` below it (see the module
    docstring), else None."""
    if not peaks:
        return None
    best = peaks[0]
    for other in peaks[1:]:
        if distinct(best, other, apart, apart_deg) and other.score > best.score - margin:
            return None
    return best
