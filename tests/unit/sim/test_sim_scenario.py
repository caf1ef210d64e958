"""Running scenarios: determinism, steps and sessions, dark stretch, kidnapping, randomizing."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from slamrt.sim.randomize import randomize
from slamrt.sim.scenario import Scenario, load_scenario
from slamrt.sim.simulate import Session, simulate

WORLD = "walls:\n  - rect: [0, 0, 12, 6]\n  - {box: [5, 2, 6, 3]}\nplaces:\n  a: [1, 1]\n"
SCENARIO = """\
world: w.yaml
seed: 4
start: a
steps:
  - label: "on"
    wait: 0.5
  - label: "drive"
    path: [[1, 5], [10, 5]]
  - label: "lifted"
    kidnap: {at: [10, 1.5], heading: 180}
    sensor_failure: {duration: 0.3}
    wait: 0.5
    path: [[8, 1.5]]
  - label: "off"
    power_off: true
  - label: "on again"
    power_on: a
    wait: 0.3
    stop: true
  - label: "never"
    wait: 5
"""


@pytest.fixture(scope="module")
def case_study() -> Scenario:
    return load_scenario("case_study")


@pytest.fixture(scope="module")
def case_sessions(case_study: Scenario) -> list[Session]:
    return simulate(case_study)


@pytest.fixture()
def small(tmp_path: Path) -> Scenario:
    (tmp_path / "w.yaml").write_text(WORLD, encoding="utf-8")
    (tmp_path / "s.yaml").write_text(SCENARIO, encoding="utf-8")
    return load_scenario(tmp_path / "s.yaml")


def _stack(session: Session) -> np.ndarray:
    return np.stack([f.ranges for f in session.frames])


def test_same_seed_same_data_other_seed_other_noise(small: Scenario) -> None:
    a, b = simulate(small), simulate(small)
    c = simulate(small.with_seed(5))
    assert np.array_equal(_stack(a[0]), _stack(b[0]), equal_nan=True)
    assert [f.odometry is None or f.odometry.tolist() for f in a[0].frames] == [
        f.odometry is None or f.odometry.tolist() for f in b[0].frames
    ]
    assert not np.array_equal(_stack(a[0]), _stack(c[0]), equal_nan=True)
    assert [f.truth for f in a[0].frames] == [f.truth for f in c[0].frames]


def test_steps_sessions_and_events(small: Scenario) -> None:
    sessions = simulate(small)
    assert len(sessions) == 2  # power off, power on; "stop" ends before "never"
    s0, s1 = sessions
    assert [s.label for s in s0.steps] == ["on", "drive", "lifted", "off"]
    assert [s.label for s in s1.steps] == ["on again"]
    assert s0.steps[0].first_frame == 0 and s0.steps[0].last_frame == 5  # first scan + 0.5 s
    for prev, nxt in zip(s0.steps, s0.steps[1:3], strict=False):
        assert nxt.first_frame == prev.last_frame + 1
    assert s0.steps[3].events == [{"power_off": True}]
    assert s1.frames[0].time > s0.frames[-1].time + 30  # the robot was off for a while
    assert s1.frames[0].odometry is None and s1.frames[0].truth[:2] == (1.0, 1.0)
    times = [f.time for f in s0.frames]
    assert all(b > a for a, b in zip(times, times[1:], strict=False))


def test_kidnap_moves_truth_not_odometry(small: Scenario) -> None:
    s0 = simulate(small)[0]
    k = s0.steps[2].first_frame  # first frame after the teleport
    before, after = s0.frames[k - 1].truth, s0.frames[k].truth
    assert math.dist(before[:2], after[:2]) > 3.0
    assert after == (10.0, 1.5, math.pi)
    assert np.array_equal(s0.frames[k].odometry, np.zeros(3))  # the wheels did nothing
    # the scripted failure lasts 0.3 s from the teleport
    failed = [f.failed for f in s0.frames[k : k + 6]]
    assert failed[:2] == [True, True] and failed[4:] == [False, False]
    assert np.isnan(s0.frames[k].ranges).all()


def test_odometry_follows_the_motion(small: Scenario) -> None:
    quiet = replace(small, odometry=replace(small.odometry, trans=0, rot=0, trans_per_rad=0,
                                            rot_per_m=0))  # fmt: skip
    s0 = simulate(quiet)[0]
    kidnapped = s0.steps[2].first_frame
    for i, (prev, f) in enumerate(zip(s0.frames, s0.frames[1:], strict=False)):
        if i + 1 == kidnapped:
            continue
        c, s = math.cos(prev.truth[2]), math.sin(prev.truth[2])
        dx, dy = f.truth[0] - prev.truth[0], f.truth[1] - prev.truth[1]
        assert f.odometry[0] == pytest.approx(c * dx + s * dy, abs=1e-9)
        assert f.odometry[1] == pytest.approx(-s * dx + c * dy, abs=1e-9)


def test_case_study_steps_and_dark_stretch(case_study: Scenario, case_sessions) -> None:
    s0, s1 = case_sessions
    assert [s.index for s in s0.steps] == list(range(14))
    assert [s.index for s in s1.steps] == [14]
    assert s0.steps[13].events == [{"power_off": True}]
    failed = np.array([f.failed for f in s0.frames])
    region = case_study.world.regions["dark_stretch"]
    assert failed.tolist() == [region.contains(*f.truth[:2]) for f in s0.frames]
    dark = s0.steps[4]
    assert failed.sum() > 150
    assert failed.sum() == failed[dark.first_frame : dark.last_frame + 1].sum()  # only step 4
    assert failed[dark.first_frame : dark.last_frame + 1].all()  # step 4 is the dark stretch
    off = s0.steps[13]  # power off: no scan, the time of the last one
    assert off.first_frame == off.last_frame + 1 == len(s0.frames)
    assert off.start == off.end == s0.frames[-1].time
    assert s0.steps[10].first_frame == s0.steps[10].last_frame  # one scan after the teleport
    assert all(np.isnan(s0.frames[i].ranges).all() for i in np.flatnonzero(failed))
    enter = s0.steps[7]  # "Robot enters Room 2": ends inside, just past the entry wardrobe
    end = s0.frames[enter.last_frame].truth
    assert case_study.world.regions["room2"].contains(end[0], end[1]) and 33.8 < end[0] < 34.2
    kidnap = s0.steps[10]
    assert kidnap.events[0]["kidnap"]["to"] == [42.0, 6.0]
    assert s0.frames[kidnap.first_frame].odometry.tolist() == [0.0, 0.0, 0.0]
    assert case_study.world.regions["room3"].contains(*s0.frames[kidnap.first_frame].truth[:2])
    corner = s1.frames[0].truth
    assert case_study.world.regions["room2"].contains(corner[0], corner[1])
    # the robot never sees room 3 well before the kidnapping, nor enters it
    room3 = case_study.world.regions["room3"]
    assert not any(room3.contains(*f.truth[:2]) for f in s0.frames[: kidnap.first_frame])


def test_lidar3d_session(small: Scenario) -> None:
    s0 = simulate(small, "lidar3d")[0]
    assert s0.frames[0].ranges.shape == (small.lidar3d.beams,)
    assert np.isfinite(s0.frames[0].ranges).mean() > 0.5


def test_randomize_is_deterministic_and_valid(case_study: Scenario) -> None:
    a, b, c = randomize(case_study, 7), randomize(case_study, 7), randomize(case_study, 8)

    def key(v: Scenario) -> tuple:
        dark = v.world.regions["dark_stretch"].polygon.tolist()
        return (v.start, v.steps, v.laser2d, v.lidar3d, v.odometry, dark)

    assert key(a) == key(b) and key(a) != key(c)
    dark, orig = a.world.regions["dark_stretch"].polygon, case_study.world.regions["dark_stretch"]
    assert 0.7 * 6 <= np.ptp(dark[:, 0]) <= 6.0 and np.ptp(dark[:, 1]) == pytest.approx(1.2)
    assert orig.polygon[:, 0].min() <= dark[:, 0].min()
    assert a.seed == 7
    w, r = case_study.world, case_study.robot.radius
    moved = 0
    for orig, var in zip(case_study.steps, a.steps, strict=True):
        if orig.kidnap is not None:
            k = var.kidnap
            assert (
                w.clearance(k.x, k.y) >= r
                and math.dist((k.x, k.y), (orig.kidnap.x, orig.kidnap.y)) <= 0.75
            )
            moved += (k.x, k.y) != (orig.kidnap.x, orig.kidnap.y)
    assert moved == 1
    assert a.laser2d.range_noise != case_study.laser2d.range_noise
    sessions = simulate(replace(a, steps=a.steps[:3]))
    assert len(sessions[0].frames) > 100
