"""Simulated worlds: walls, named places and regions, read from a small YAML format.

Format (lengths in metres, headings in degrees)::

    name: flat
    wall_height: 2.5            # for the 3D LiDAR (walls extruded from a floor at z = 0)
    walls:                      # at least one item; each item is one of:
      - polyline: [[0, 0], [10, 0], [10, 5]]   # open chain of segments (closed: true closes it)
      - rect: [x0, y0, x1, y1]                 # outline of a rectangle (a room)
      - box: [x0, y0, x1, y1]                  # solid obstacle (furniture): inside is "in a wall"
        height: 0.8                            # optional, any item (default wall_height)
        offset: [20, 0]                        # optional shift; with repeat: n copies ...
        repeat: 2                              # ... at offset + k * step, k = 0 .. n-1
        step: [20, 0]
    places:
      start: [1.0, 2.0]                        # or {at: [1, 2], heading: 90}
    regions:
      dark_stretch: {kind: dark, rect: [19, 0, 25, 1.2]}   # or polygon: [[x, y], ...]

Any item may carry ``note:`` (a comment kept with it). Region kinds: ``room``, ``door``,
``area`` (labels for people and evaluation) and ``dark`` (the sensor fails while the robot is
inside). YAML anchors and merge keys repeat geometry exactly. Every error names ``file:line``:
no walls, an unknown key, a malformed point or rectangle, a zero-length segment, an unknown
region kind, a place inside (or within 5 cm of) a wall.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from slamrt.errors import ConfigError
from slamrt.sim import geometry
from slamrt.sim.yamlio import Where, YDict, load_yaml

REGION_KINDS = ("room", "door", "area", "dark")
_WALL_KEYS = {"polyline", "rect", "box", "closed", "height", "offset", "repeat", "step", "note"}


@dataclass(frozen=True)
class Place:
    """A named point (and optional heading in radians); ``line`` is where it is defined."""

    name: str
    x: float
    y: float
    heading: float | None = None
    line: int | None = None


@dataclass(frozen=True, eq=False)
class Region:
    """A named polygon with a kind (room, door, area, dark)."""

    name: str
    kind: str
    polygon: np.ndarray
    line: int | None = None

    def contains(self, x: float, y: float) -> bool:
        """Whether the point lies inside the polygon (even-odd rule; plain Python: one point)."""
        inside = False
        pts = self.polygon.tolist()
        for (x0, y0), (x1, y1) in zip(pts, pts[1:] + pts[:1], strict=True):
            if (y0 > y) != (y1 > y) and x < x0 + (y - y0) * (x1 - x0) / (y1 - y0):
                inside = not inside
        return inside


@dataclass(eq=False)
class World:
    """Walls as segments ``a -> b`` with heights, solid boxes, places and regions."""

    name: str
    path: Path
    a: np.ndarray
    b: np.ndarray
    heights: np.ndarray
    solids: list[np.ndarray] = field(default_factory=list)
    places: dict[str, Place] = field(default_factory=dict)
    regions: dict[str, Region] = field(default_factory=dict)
    wall_height: float = 2.5

    def clearance(self, x: float, y: float) -> float:
        """Distance from the point to the nearest wall (0 inside a solid box)."""
        if self.inside_solid(x, y):
            return 0.0
        return float(geometry.point_segment_distance(np.array([x, y]), self.a, self.b).min())

    def inside_solid(self, x: float, y: float) -> bool:
        """Whether the point lies inside a solid box."""
        p = np.array([[x, y]])
        return any(bool(geometry.in_polygon(p, poly)[0]) for poly in self.solids)

    def path_clearance(self, p: tuple[float, float], q: tuple[float, float]) -> float:
        """Smallest distance from the straight path ``p -> q`` to any wall (0 if it crosses)."""
        d = geometry.segment_distance(np.asarray(p, float), np.asarray(q, float), self.a, self.b)
        return float(d.min())

    def dark_at(self, x: float, y: float) -> list[str]:
        """Names of the dark regions containing the point."""
        return [r.name for r in self.regions.values() if r.kind == "dark" and r.contains(x, y)]

    def regions_at(self, x: float, y: float) -> list[str]:
        """Names of all regions containing the point."""
        return [r.name for r in self.regions.values() if r.contains(x, y)]


def _rect(w: Where, item: YDict, key: str) -> list[tuple[float, float]]:
    v = item[key]
    if not isinstance(v, list) or len(v) != 4:
        raise w.error(f"{key} must be [x0, y0, x1, y1], not {v!r}", item, key)
    x0, y0, x1, y1 = (w.number(v, i, f"{key} value {i + 1}") for i in range(4))
    if x1 <= x0 or y1 <= y0:
        raise w.error(f"{key} needs x0 < x1 and y0 < y1, not {v!r}", item, key)
    return [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]


def _wall_item(w: Where, item: object, walls: list, index: int, default_height: float):
    """Segments (list of (p, q, height)) and solid polygons of one ``walls`` item."""
    if not isinstance(item, YDict):
        raise w.error("a wall must be a mapping with polyline, rect or box", walls, index)
    w.unknown_keys(item, _WALL_KEYS, "a wall")
    shapes = [k for k in ("polyline", "rect", "box") if k in item]
    if len(shapes) != 1:
        raise w.error("a wall needs exactly one of polyline, rect, box", walls, index)
    kind = shapes[0]
    if kind == "polyline":
        pts = w.points(item, "polyline", "polyline", 2)
        closed = bool(item.get("closed", False))
    else:
        pts, closed = _rect(w, item, kind), True
    height = w.number(item, "height", "height", positive=True) if "height" in item else None
    offset = w.point(item, "offset", "offset") if "offset" in item else (0.0, 0.0)
    repeat = item.get("repeat", 1)
    if isinstance(repeat, bool) or not isinstance(repeat, int) or repeat < 1:
        raise w.error(f"repeat must be a whole number >= 1, not {repeat!r}", item, "repeat")
    step = w.point(item, "step", "step") if "step" in item else (0.0, 0.0)
    base = np.array(pts) + np.array(offset)
    for i in range(len(pts) - (0 if closed else 1)):
        if np.allclose(base[i], base[(i + 1) % len(pts)]):
            raise w.error(f"{kind} has a zero-length segment at point {i + 1}", item, kind)
    segments, solids = [], []
    for k in range(repeat):
        poly = base + k * np.array(step)
        ends = list(range(len(poly))) + ([0] if closed else [])
        for i, j in zip(ends[:-1], ends[1:], strict=True):
            segments.append((poly[i], poly[j], height or default_height))
        if kind == "box":
            solids.append(poly)
    return segments, solids


def _place(w: Where, places: YDict, name: object) -> Place:
    value = places[name]
    heading = None
    if isinstance(value, YDict):
        w.unknown_keys(value, {"at", "heading"}, f"place {name!r}")
        if "at" not in value:
            raise w.error(f"place {name!r} needs at: [x, y]", places, name)
        x, y = w.point(value, "at", f"place {name!r}")
        if "heading" in value:
            heading = math.radians(w.number(value, "heading", "heading"))
    else:
        x, y = w.point(places, name, f"place {name!r}")
    return Place(str(name), x, y, heading, w.line_of(places, name))


def _region(w: Where, regions: YDict, name: object) -> Region:
    spec = w.mapping(regions, name, f"region {name!r}")
    w.unknown_keys(spec, {"kind", "rect", "polygon"}, f"region {name!r}")
    kind = spec.get("kind", "area")
    if kind not in REGION_KINDS:
        raise w.error(f"region kind {kind!r} unknown (known: {', '.join(REGION_KINDS)})", spec)
    if ("rect" in spec) == ("polygon" in spec):
        raise w.error(f"region {name!r} needs exactly one of rect, polygon", regions, name)
    pts = _rect(w, spec, "rect") if "rect" in spec else w.points(spec, "polygon", "polygon", 3)
    return Region(str(name), kind, np.array(pts), w.line_of(regions, name))


def load_world(path: str | Path) -> World:
    """Read and check a world file; ConfigError with ``file:line`` on any problem."""
    w = Where(path)
    data = load_yaml(path)
    w.unknown_keys(data, {"name", "wall_height", "walls", "places", "regions", "note"}, "a world")
    height = 2.5
    if "wall_height" in data:
        height = w.number(data, "wall_height", "wall_height", positive=True)
    walls = data.get("walls")
    if not isinstance(walls, list) or not walls:
        line = w.line_of(data, "walls") if "walls" in data else 1
        msg = "a world needs walls: a non-empty list of polyline, rect or box items"
        raise ConfigError(msg, path=w.path, line=line)
    segments, solids = [], []
    for i, item in enumerate(walls):
        s, b = _wall_item(w, item, walls, i, height)
        segments += s
        solids += b
    places_yaml = data.get("places") or YDict()
    regions_yaml = data.get("regions") or YDict()
    if not isinstance(places_yaml, YDict) or not isinstance(regions_yaml, YDict):
        raise w.error("places and regions must be mappings", data)
    world = World(
        name=str(data.get("name", Path(path).stem)),
        path=Path(path),
        a=np.array([s[0] for s in segments], dtype=float),
        b=np.array([s[1] for s in segments], dtype=float),
        heights=np.array([s[2] for s in segments], dtype=float),
        solids=solids,
        places={str(n): _place(w, places_yaml, n) for n in places_yaml},
        regions={str(n): _region(w, regions_yaml, n) for n in regions_yaml},
        wall_height=height,
    )
    for place in world.places.values():
        if world.inside_solid(place.x, place.y) or world.clearance(place.x, place.y) < 0.05:
            raise w.error(f"place {place.name!r} is inside a wall", places_yaml, place.name)
    return world
