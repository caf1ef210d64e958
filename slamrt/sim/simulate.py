"""Running a scenario: the true robot moves, the sensors fire, sessions and steps are recorded.

The robot drives each waypoint in turn like a vacuum robot: it turns on the spot while the
heading error is large, then drives forward while steering. A scan fires every ``1 / rate`` s;
the odometry of a frame is the noisy wheel motion since the previous frame (a kidnapping moves
the true robot between two frames while the wheels report nothing). Power off ends a session
and power on starts the next one; each session is its own dataset. One seeded generator draws
all the noise in a fixed order, so a seed fixes every number.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from slamrt.sim.scenario import Scenario, Target

POWER_OFF_GAP = 60.0  # seconds between a power-off and the next power-on


@dataclass
class Frame:
    """One scan: its time, ranges, odometry increment (None for a session's first frame)."""

    time: float
    ranges: np.ndarray
    odometry: np.ndarray | None
    truth: tuple[float, float, float]  # evaluation only
    failed: bool  # evaluation only


@dataclass
class StepSpan:
    """Which frames and times of a session belong to a labelled step, and its world events.

    A step without scans (a power-off step) has ``first_frame == last_frame + 1`` and
    ``start == end ==`` the time of the session's last scan: the run's end follows it.
    """

    index: int
    label: str
    start: float
    end: float
    first_frame: int
    last_frame: int
    events: list[dict] = field(default_factory=list)


@dataclass
class Session:
    """One power-on to power-off run: the frames and the steps that happened in it."""

    index: int
    frames: list[Frame] = field(default_factory=list)
    steps: list[StepSpan] = field(default_factory=list)


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


def _relative(p: tuple[float, float, float], q: tuple[float, float, float]) -> np.ndarray:
    """q in p's frame, as (dx, dy, dth)."""
    c, s = math.cos(p[2]), math.sin(p[2])
    dx, dy = q[0] - p[0], q[1] - p[1]
    return np.array([c * dx + s * dy, -s * dx + c * dy, _wrap(q[2] - p[2])])


class _Run:
    def __init__(self, scenario: Scenario, sensor: str) -> None:
        self.sc = scenario
        self.sensor = scenario.laser2d if sensor == "laser2d" else scenario.lidar3d
        self.rng = np.random.default_rng(scenario.seed)
        self.dt = 1.0 / scenario.rate
        h = scenario.start.heading
        self.pose = (scenario.start.x, scenario.start.y, 0.0 if h is None else h)
        self.time = 0.0
        self.sessions = [Session(0)]
        self.fail_until = -1.0
        self.fail_region: str | None = None

    def failed(self) -> bool:
        x, y, _ = self.pose
        if self.world_dark(x, y) or self.time < self.fail_until:
            return True
        region = self.sc.world.regions.get(self.fail_region or "")
        return region is not None and region.contains(x, y)

    def world_dark(self, x: float, y: float) -> bool:
        return bool(self.sc.world.dark_at(x, y))

    def fire(self, motion: np.ndarray | None) -> None:
        """Take one scan at the current pose; ``motion`` is the true wheel motion since the last."""
        session = self.sessions[-1]
        failed = self.failed()
        ranges = self.sensor.scan(self.sc.world, self.pose, self.rng, failed)
        odo = None
        if session.frames and motion is not None:  # a session's first frame has no odometry
            odo = self.sc.odometry.measure(motion, self.rng)
        session.frames.append(Frame(self.time, ranges, odo, self.pose, failed))
        self.time += self.dt

    def tick(self, new_pose: tuple[float, float, float]) -> None:
        motion = _relative(self.pose, new_pose)
        self.pose = new_pose
        self.fire(motion)

    def wait(self, seconds: float) -> None:
        for _ in range(int(round(seconds / self.dt))):
            self.tick(self.pose)

    def drive(self, target: Target) -> None:
        speed, turn = self.sc.robot.speed * self.dt, self.sc.robot.turn_rate * self.dt
        for _ in range(100000):
            x, y, th = self.pose
            dist = math.hypot(target.x - x, target.y - y)
            if dist < 1e-6:
                break
            err = _wrap(math.atan2(target.y - y, target.x - x) - th)
            if abs(err) > 0.25:
                self.tick((x, y, th + math.copysign(min(abs(err), turn), err)))
                continue
            th += max(-turn, min(turn, err))
            if dist <= speed:
                self.tick((target.x, target.y, th))
                break
            self.tick((x + speed * math.cos(th), y + speed * math.sin(th), th))
        if target.heading is not None:
            self.turn_to(target.heading)

    def turn_to(self, heading: float) -> None:
        turn = self.sc.robot.turn_rate * self.dt
        while abs(err := _wrap(heading - self.pose[2])) > 1e-9:
            x, y, th = self.pose
            self.tick((x, y, th + math.copysign(min(abs(err), turn), err)))

    def teleport(self, t: Target) -> None:
        self.pose = (t.x, t.y, self.pose[2] if t.heading is None else t.heading)

    def run(self) -> list[Session]:
        for i, step in enumerate(self.sc.steps):
            events: list[dict] = []
            if step.power_on is not None:
                if self.sessions[-1].frames:
                    self.sessions.append(Session(len(self.sessions)))
                    self.time += POWER_OFF_GAP
                self.teleport(step.power_on)
                events.append({"power_on": [step.power_on.x, step.power_on.y]})
            if step.kidnap is not None:
                events.append({"kidnap": {"from": list(self.pose[:2]),
                                          "to": [step.kidnap.x, step.kidnap.y]}})  # fmt: skip
                self.teleport(step.kidnap)  # the next frame's odometry shows no motion
            self.fail_region = step.failure_region
            if step.failure_duration is not None:
                self.fail_until = self.time + step.failure_duration
                events.append({"sensor_failure": {"duration": step.failure_duration}})
            if step.failure_region is not None:
                events.append({"sensor_failure": {"region": step.failure_region}})
            session = self.sessions[-1]
            first = len(session.frames)
            if not session.frames:
                self.fire(None)  # power on: the first scan, no odometry yet
            self.wait(step.wait)
            for target in step.path:
                self.drive(target)
            last = len(session.frames) - 1
            if first <= last:
                t0, t1 = session.frames[first].time, session.frames[last].time
            else:  # no scan (e.g. power off): the moment of the session's last scan
                t0 = t1 = session.frames[-1].time if session.frames else self.time
            if step.power_off:
                events.append({"power_off": True})
            if step.stop:
                events.append({"stop": True})
            session.steps.append(StepSpan(i, step.label, t0, t1, first, last, events))
            if step.power_off:
                self.time += POWER_OFF_GAP
                self.sessions.append(Session(len(self.sessions)))
            if step.stop:
                break
        return [s for s in self.sessions if s.frames]


def simulate(scenario: Scenario, sensor: str = "laser2d") -> list[Session]:
    """Run ``scenario`` with the named sensor (``laser2d`` or ``lidar3d``): its sessions."""
    return _Run(scenario, sensor).run()
