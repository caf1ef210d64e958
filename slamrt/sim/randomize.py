"""Random variants of a scenario for robustness sweeps: ``randomize(scenario, seed)``.

A variant keeps the story (steps, labels, paths) and changes what a sweep should not depend on:
the start place and kidnap drop points move by up to ``JITTER`` metres (the robot is put down
at a random heading), scripted sensor failures last 0.5 to 1.5 times as long, the world's
dark regions shrink along their longer side to 0.7 to 1 times their length (about their centre,
so the steps that enter and leave them keep their meaning), and the range, dropout and
odometry noise are scaled by 0.5 to 2. A moved point is only used when it is free
and the path from it stays clear of the walls; otherwise the original point stays. The same
seed gives the same variant, and the variant's simulation uses that seed too.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from slamrt.sim.scenario import Scenario, Step, Target
from slamrt.sim.world import Region

JITTER = 0.5  # metres
TRIES = 20


def _free(sc: Scenario, t: Target, after: Target | None) -> bool:
    w, r = sc.world, sc.robot.radius
    if w.inside_solid(t.x, t.y) or w.clearance(t.x, t.y) < r + 0.05:
        return False
    return after is None or w.path_clearance((t.x, t.y), (after.x, after.y)) >= r


def _moved(sc: Scenario, t: Target, after: Target | None, rng: np.random.Generator) -> Target:
    """``t`` moved by up to JITTER m at a random heading, if that is free; else ``t``."""
    heading = float(rng.uniform(-math.pi, math.pi))
    for _ in range(TRIES):
        dx, dy = rng.uniform(-JITTER, JITTER, 2)
        cand = replace(t, x=t.x + float(dx), y=t.y + float(dy), heading=heading)
        if _free(sc, cand, after):
            return cand
    return replace(t, heading=heading)


def _first_target(steps: tuple[Step, ...], i: int) -> Target | None:
    """Where the robot drives first after the start of step ``i`` (None: nowhere)."""
    for step in steps[i:]:
        if step.kidnap is not None or step.power_on is not None:
            return None
        if step.path:
            return step.path[0]
    return None


def _shrunk_dark(sc: Scenario, rng: np.random.Generator) -> dict[str, Region]:
    """The world's regions with each dark one shrunk along its longer side."""
    out = {}
    for name, region in sc.world.regions.items():
        if region.kind == "dark":
            poly = region.polygon
            centre = (poly.min(axis=0) + poly.max(axis=0)) / 2
            factor = np.ones(2)
            factor[int(np.ptp(poly[:, 1]) > np.ptp(poly[:, 0]))] = rng.uniform(0.7, 1.0)
            region = replace(region, polygon=centre + (poly - centre) * factor)
        out[name] = region
    return out


def _scale(rng: np.random.Generator, lo: float = 0.5, hi: float = 2.0) -> float:
    return float(rng.uniform(lo, hi))


def randomize(scenario: Scenario, seed: int) -> Scenario:
    """A random variant of ``scenario`` (deterministic for ``seed``)."""
    rng = np.random.default_rng(seed)
    sc = scenario
    start = _moved(sc, sc.start, _first_target(sc.steps, 0), rng)
    steps = []
    for i, step in enumerate(sc.steps):
        changes: dict = {}
        after = step.path[0] if step.path else _first_target(sc.steps, i + 1)
        if step.kidnap is not None:
            changes["kidnap"] = _moved(sc, step.kidnap, after, rng)
        if step.power_on is not None:
            changes["power_on"] = _moved(sc, step.power_on, after, rng)
        if step.failure_duration is not None:
            changes["failure_duration"] = step.failure_duration * _scale(rng, 0.5, 1.5)
        steps.append(replace(step, **changes))
    laser = replace(
        sc.laser2d,
        range_noise=sc.laser2d.range_noise * _scale(rng),
        dropout=min(0.2, sc.laser2d.dropout * _scale(rng)),
    )
    model = sc.lidar3d.model
    lidar = replace(sc.lidar3d, model=replace(model, range_noise=model.range_noise * _scale(rng)))
    k = _scale(rng)
    odo = sc.odometry
    odometry = replace(odo, trans=odo.trans * k, rot=odo.rot * k)
    world = replace(sc.world, regions=_shrunk_dark(sc, rng))
    return replace(
        sc,
        world=world,
        start=start,
        steps=tuple(steps),
        seed=seed,
        laser2d=laser,
        lidar3d=lidar,
        odometry=odometry,
    )
