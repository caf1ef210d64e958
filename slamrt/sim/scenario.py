"""Scenarios: a world, a robot, its sensors, and labelled steps with world events (YAML).

Format::

    name: case_study
    world: flat                 # a built-in world, or a path relative to this file
    seed: 0
    rate: 10                    # scans per second
    robot: {speed: 0.3, turn_rate: 60, radius: 0.17}      # m/s, deg/s, m
    laser2d: {beams: 360, fov: 360, max_range: 8, range_noise: 0.01, dropout: 0.01}
    lidar3d: {rings: 16, vertical_fov: 30, azimuth_step: 1, max_range: 20, height: 0.4}
    odometry: {trans: 0.02, rot: 0.02}
    start: room1_start          # a place, [x, y] or {at: [x, y], heading: deg}
    steps:
      - label: "Robot explores Room 1"
        path: [r1_a, [6, 8], door_a]      # waypoints: places or [x, y], driven in order
      - label: "User kidnaps robot to Room 3"
        kidnap: room3_drop                # teleport of the true robot at the step's start
        sensor_failure: {duration: 2}     # or {region: name}: the sensor fails (this step)
        wait: 1.0                         # stand still (s) before the path
      - label: "User turns robot off"
        power_off: true                   # the session ends after this step
      - label: "User turns robot on"
        power_on: room2_corner            # a new session (dataset) starts here
      - label: "done"
        stop: true                        # the scenario ends after this step

Nothing in a step reaches the data stream: the SLAM system sees only scans and odometry.
Checks before anything runs, each naming ``file:line``: unknown places, paths through (or too
close to) a wall, a kidnap or power-on into a wall.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

from slamrt.errors import ConfigError
from slamrt.io.lidar3d import LidarModel
from slamrt.sim.sensors import Laser2D, Lidar3D, Odometry
from slamrt.sim.world import World, load_world
from slamrt.sim.yamlio import Where, YDict, load_yaml

WORLDS = Path(__file__).resolve().parent / "worlds"
_TOP = {
    "name",
    "world",
    "seed",
    "rate",
    "robot",
    "laser2d",
    "lidar3d",
    "odometry",
    "start",
    "steps",
}
LIDAR_DEFAULT_MODEL = LidarModel(rings=16, azimuth_step=1.0, max_range=20.0, height=0.4)
_STEP = {"label", "path", "wait", "kidnap", "sensor_failure", "power_off", "power_on", "stop"}


@dataclass(frozen=True)
class Target:
    """A resolved point: where the robot goes or is put, and the line that said so."""

    x: float
    y: float
    heading: float | None = None
    name: str | None = None
    line: int | None = None


@dataclass(frozen=True)
class Step:
    """One labelled step: events at its start, then a wait, then a path."""

    label: str
    path: tuple[Target, ...] = ()
    wait: float = 0.0
    kidnap: Target | None = None
    failure_duration: float | None = None
    failure_region: str | None = None
    power_off: bool = False
    power_on: Target | None = None
    stop: bool = False
    line: int | None = None


@dataclass(frozen=True)
class Robot:
    """Motion limits (m/s, rad/s) and footprint radius (m)."""

    speed: float = 0.3
    turn_rate: float = math.radians(60)
    radius: float = 0.17


@dataclass(frozen=True)
class Scenario:
    """A parsed, checked scenario (see the module docstring for the file format)."""

    name: str
    path: Path
    world: World
    start: Target
    steps: tuple[Step, ...]
    seed: int = 0
    rate: float = 10.0
    robot: Robot = field(default_factory=Robot)
    laser2d: Laser2D = field(default_factory=Laser2D)
    lidar3d: Lidar3D = field(default_factory=lambda: Lidar3D(LIDAR_DEFAULT_MODEL))
    odometry: Odometry = field(default_factory=Odometry)

    def with_seed(self, seed: int) -> Scenario:
        """The same scenario with another seed."""
        return replace(self, seed=seed)


def find_builtin(name: str, kind: str = "scenario") -> Path:
    """A shipped world or scenario file by name (``case_study``), else ConfigError."""
    path = WORLDS / f"{name}.yaml"
    if not path.is_file():
        shipped = ", ".join(sorted(p.stem for p in WORLDS.glob("*.yaml")))
        raise ConfigError(f"no built-in {kind} named {name!r} (shipped: {shipped})")
    return path


_COUNTS = {"beams", "rings"}
_TEXTS = {"dark"}


@dataclass
class _Options:
    """The checked options of one section, by kind: numbers, whole numbers (counts), texts."""

    numbers: dict[str, float] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)
    texts: dict[str, str] = field(default_factory=dict)


def _options(w: Where, data: YDict, key: str, allowed: set[str]) -> _Options:
    """The options of one section: numbers (whole numbers for counts; text for ``dark``)."""
    spec = w.mapping(data, key, key) if key in data else YDict()
    w.unknown_keys(spec, allowed, key)
    out = _Options()
    for k in spec:
        if k in _TEXTS:
            if spec[k] not in ("empty", "garbage"):
                raise w.error(f"{key}.{k} must be empty or garbage, not {spec[k]!r}", spec, k)
            out.texts[k] = spec[k]
            continue
        value = w.number(spec, k, f"{key}.{k}", positive=k in _COUNTS)
        if k in _COUNTS and value != int(value):
            raise w.error(f"{key}.{k} must be a whole number, not {spec[k]!r}", spec, k)
        if k in _COUNTS:
            out.counts[k] = int(value)
        else:
            out.numbers[k] = value
    return out


def _laser2d(o: _Options) -> Laser2D:
    d, number = Laser2D(), o.numbers.get
    return Laser2D(
        beams=o.counts.get("beams", d.beams),
        fov=number("fov", d.fov),
        max_range=number("max_range", d.max_range),
        min_range=number("min_range", d.min_range),
        range_noise=number("range_noise", d.range_noise),
        dropout=number("dropout", d.dropout),
        dark=o.texts.get("dark", d.dark),
    )


def _lidar3d(o: _Options) -> Lidar3D:
    d, number = LIDAR_DEFAULT_MODEL, o.numbers.get
    model = LidarModel(
        rings=o.counts.get("rings", d.rings),
        vertical_fov=number("vertical_fov", d.vertical_fov),
        azimuth_step=number("azimuth_step", d.azimuth_step),
        max_range=number("max_range", d.max_range),
        range_noise=number("range_noise", d.range_noise),
        height=number("height", d.height),
    )
    return Lidar3D(model, number("dropout", 0.01))


def _odometry(o: _Options) -> Odometry:
    d, number = Odometry(), o.numbers.get
    return Odometry(
        trans=number("trans", d.trans),
        trans_per_rad=number("trans_per_rad", d.trans_per_rad),
        rot=number("rot", d.rot),
        rot_per_m=number("rot_per_m", d.rot_per_m),
    )


class _Parser:
    """Resolves places and checks targets and path legs against the world."""

    def __init__(self, path: Path, world: World, radius: float) -> None:
        self.w, self.world, self.radius = Where(path), world, radius

    def target(self, container: object, key: object, what: str) -> Target:
        """A place name, ``[x, y]`` or ``{at, heading}`` as a Target with its line."""
        value = container[key]  # type: ignore[index]
        line = self.w.line_of(container, key)
        if isinstance(value, str):
            place = self.world.places.get(value)
            if place is None:
                known = ", ".join(sorted(self.world.places)) or "none"
                raise self.w.error(
                    f"{what}: unknown place {value!r} (places: {known})", container, key
                )
            return Target(place.x, place.y, place.heading, value, line)
        if isinstance(value, YDict):
            self.w.unknown_keys(value, {"at", "heading"}, what)
            x, y = self.w.point(value, "at", what)
            h = self.w.number(value, "heading", "heading") if "heading" in value else None
            return Target(x, y, None if h is None else math.radians(h), None, line)
        x, y = self.w.point(container, key, what)
        return Target(x, y, None, None, line)

    def free(self, t: Target, what: str) -> Target:
        """``t`` if the robot fits there, else ConfigError at its line."""
        gap = self.world.clearance(t.x, t.y)
        if gap < self.radius:
            how = "inside a wall" if gap < 1e-9 else f"too close to a wall ({gap:.2f} m from one"
            raise ConfigError(
                f"{what} ({t.x:g}, {t.y:g}) is {how}"
                + ("" if gap < 1e-9 else f"; the robot's radius is {self.radius:g} m)"),
                path=self.w.path,
                line=t.line,
            )
        return t

    def leg(self, p: Target, q: Target) -> None:
        """ConfigError at ``q``'s line when the straight drive ``p -> q`` hits a wall."""
        gap = self.world.path_clearance((p.x, p.y), (q.x, q.y))
        if gap < self.radius:
            how = "crosses a wall" if gap == 0 else f"passes {gap:.2f} m from a wall"
            name = f" {q.name!r}" if q.name else ""
            raise ConfigError(
                f"path from ({p.x:g}, {p.y:g}) to{name} ({q.x:g}, {q.y:g}) {how} "
                f"(the robot's radius is {self.radius:g} m)",
                path=self.w.path,
                line=q.line,
            )

    def step(self, steps: list, i: int, here: Target) -> tuple[Step, Target]:
        """Step ``i`` parsed and checked from where the robot is; and where it ends."""
        w = self.w
        spec = steps[i]
        if not isinstance(spec, YDict):
            raise w.error("a step must be a mapping with a label", steps, i)
        w.unknown_keys(spec, _STEP, "a step")
        if not isinstance(spec.get("label"), str):
            raise w.error("a step needs label: a text", steps, i)
        kidnap = power_on = None
        if "kidnap" in spec:
            kidnap = here = self.free(self.target(spec, "kidnap", "kidnap"), "kidnap target")
        if "power_on" in spec:
            power_on = here = self.free(self.target(spec, "power_on", "power_on"), "power-on place")
        duration = region = None
        if "sensor_failure" in spec:
            fail = w.mapping(spec, "sensor_failure", "sensor_failure")
            w.unknown_keys(fail, {"duration", "region"}, "sensor_failure")
            if ("duration" in fail) == ("region" in fail):
                raise w.error(
                    "sensor_failure needs exactly one of duration, region", spec, "sensor_failure"
                )
            if "duration" in fail:
                duration = w.number(fail, "duration", "duration", positive=True)
            elif fail["region"] not in self.world.regions:
                known = ", ".join(sorted(self.world.regions)) or "none"
                raise w.error(
                    f"unknown region {fail['region']!r} (regions: {known})", fail, "region"
                )
            else:
                region = str(fail["region"])
        path: list[Target] = []
        if "path" in spec:
            items = spec["path"]
            if not isinstance(items, list):
                raise w.error("path must be a list of places or [x, y]", spec, "path")
            for k in range(len(items)):
                t = self.free(self.target(items, k, "path"), "waypoint")
                self.leg(here, t)
                path.append(t)
                here = t
        wait = w.number(spec, "wait", "wait") if "wait" in spec else 0.0
        flags = {k: bool(spec.get(k, False)) for k in ("power_off", "stop")}
        step = Step(spec["label"], tuple(path), wait, kidnap, duration, region,
                    flags["power_off"], power_on, flags["stop"], w.line_of(steps, i))  # fmt: skip
        return step, here


def load_scenario(source: str | Path) -> Scenario:
    """Read and check a scenario: a shipped name (``case_study``) or a YAML path."""
    path = Path(source)
    if not path.suffix and not path.exists():
        path = find_builtin(str(source))
    data = load_yaml(path)
    w = Where(path)
    w.unknown_keys(data, _TOP | {"note"}, "a scenario")
    if not isinstance(data.get("world"), str):
        raise w.error("a scenario needs world: a built-in world name or a path", data)
    world_ref = data["world"]
    world_path = (path.parent / world_ref) if world_ref.endswith((".yaml", ".yml")) else None
    world = load_world(world_path if world_path is not None else find_builtin(world_ref, "world"))
    r = _options(w, data, "robot", {"speed", "turn_rate", "radius"}).numbers
    robot = Robot(
        r.get("speed", 0.3), math.radians(r.get("turn_rate", 60.0)), r.get("radius", 0.17)
    )
    laser = _laser2d(_options(w, data, "laser2d", set(Laser2D.__dataclass_fields__)))
    lidar = _lidar3d(
        _options(w, data, "lidar3d", set(LidarModel.__dataclass_fields__) | {"dropout"})
    )
    odometry = _odometry(_options(w, data, "odometry", set(Odometry.__dataclass_fields__)))
    parser = _Parser(path, world, robot.radius)
    if "start" not in data:
        raise w.error("a scenario needs start: a place or [x, y]", data)
    start = parser.free(parser.target(data, "start", "start"), "start")
    steps_yaml = data.get("steps")
    if not isinstance(steps_yaml, list) or not steps_yaml:
        raise w.error(
            "a scenario needs steps: a non-empty list", data, "steps" if "steps" in data else None
        )
    steps, here = [], start
    for i in range(len(steps_yaml)):
        step, here = parser.step(steps_yaml, i, here)
        steps.append(step)
    seed = data.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise w.error(f"seed must be a whole number >= 0, not {seed!r}", data, "seed")
    rate = w.number(data, "rate", "rate", positive=True) if "rate" in data else 10.0
    return Scenario(str(data.get("name", path.stem)), path, world, start, tuple(steps),
                    int(seed), rate, robot, laser, lidar, odometry)  # fmt: skip
