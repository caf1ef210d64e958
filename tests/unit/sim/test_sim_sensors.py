"""Simulated sensors: ray geometry, the aliased corridor of the flat, dark regions."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from slamrt.io.lidar3d import LidarModel
from slamrt.sim import geometry
from slamrt.sim.scenario import load_scenario
from slamrt.sim.sensors import Laser2D, Lidar3D, Odometry, directions_from
from slamrt.sim.world import World, load_world

BOX = "walls:\n  - rect: [0, 0, 10, 6]\n  - {box: [6, 2.5, 7, 3.5], height: 0.5}\n"


@pytest.fixture(scope="module")
def flat() -> World:
    return load_scenario("case_study").world


@pytest.fixture()
def box(tmp_path: Path) -> World:
    path = tmp_path / "box.yaml"
    path.write_text(BOX, encoding="utf-8")
    return load_world(path)


def _beam(laser: Laser2D, degrees: float) -> int:
    return int(np.argmin(np.abs(np.degrees(laser.angles()) - degrees)))


def test_beam_hits_known_walls(box: World) -> None:
    laser = Laser2D(max_range=10.0, range_noise=0.0, dropout=0.0)
    r = laser.true_ranges(box, 2.0, 1.0, 0.0)
    assert r[_beam(laser, 0)] == pytest.approx(8.0)  # east wall x = 10
    assert r[_beam(laser, 90)] == pytest.approx(5.0)  # north wall y = 6
    assert r[_beam(laser, -180)] == pytest.approx(2.0)  # west wall
    r = laser.true_ranges(box, 2.0, 3.0, math.pi / 2)  # facing north: beam 0 looks up
    assert r[_beam(laser, 0)] == pytest.approx(3.0)
    assert r[_beam(laser, -90)] == pytest.approx(4.0)  # east, the box at x = 6
    short = Laser2D(max_range=3.5, range_noise=0.0, dropout=0.0).true_ranges(box, 2, 1, 0)
    assert np.isinf(short[_beam(laser, 0)])  # beyond max_range: no return
    noisy = Laser2D(max_range=10.0, range_noise=0.01, dropout=0.0)
    scan = noisy.scan(box, (2.0, 1.0, 0.0), np.random.default_rng(1))
    assert abs(scan[_beam(laser, 0)] - 8.0) < 0.05 and scan.dtype == np.float32


def test_fan_matches_brute_force(flat: World) -> None:
    rng = np.random.default_rng(3)
    for fov in (360.0, 270.0):
        laser = Laser2D(beams=361 if fov < 360 else 360, fov=fov)
        for _ in range(30):
            x, y, h = rng.uniform(-1, 46), rng.uniform(0, 10), rng.uniform(-4, 4)
            fast = laser.true_ranges(flat, x, y, h)
            slow, _ = geometry.cast_rays(np.array([x, y]), laser.angles() + h, flat.a, flat.b)
            slow = np.where(slow <= laser.max_range, slow, np.inf)
            assert np.array_equal(np.isinf(fast), np.isinf(slow))
            assert np.allclose(fast[np.isfinite(fast)], slow[np.isfinite(slow)], atol=1e-9)


def _same(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.isclose(a, b, atol=1e-9) | (np.isinf(a) & np.isinf(b))


def test_corridor_by_c_looks_like_corridor_by_b(flat: World) -> None:
    laser = Laser2D()
    worst = 0
    for y in (0.7, 1.2):
        for x in np.arange(27.5, 34.01, 0.25):
            for heading in (0.0, 1.0, math.pi, -2.0):
                c = laser.true_ranges(flat, x, y, heading)
                b = laser.true_ranges(flat, x - 20.0, y, heading)
                differ = ~_same(c, b)
                worst = max(worst, int(differ.sum()))
                # the only differing beams pass through the door opening into the room
                for k in np.flatnonzero(differ):
                    phi = laser.angles()[k] + heading
                    dy = math.sin(phi)
                    assert dy > 0, "a differing beam must point at the rooms"
                    x_at_wall = x + (2.4 - y) * math.cos(phi) / dy
                    assert 31.55 <= x_at_wall <= 32.45
    assert worst <= 4  # of 360 beams
    # right by the door, and between door views, the scans are identical
    for x in (27.5, 32.0):
        assert _same(
            laser.true_ranges(flat, x, 0.7, 0.0), laser.true_ranges(flat, x - 20, 0.7, 0.0)
        ).all()
    # with the same noise draws, identical scans up to noise
    c = laser.scan(flat, (32.0, 0.7, 0.3), np.random.default_rng(5))
    b = laser.scan(flat, (12.0, 0.7, 0.3), np.random.default_rng(5))
    assert np.array_equal(np.isnan(c), np.isnan(b))
    assert np.allclose(c[~np.isnan(c)], b[~np.isnan(b)], atol=1e-5)


def test_room_2_does_not_look_like_room_1(flat: World) -> None:
    laser = Laser2D()
    for dy in (2.0, 3.0, 4.5):
        r1 = laser.true_ranges(flat, 12.0 + 2.2, 2.4 + dy, 0.0)
        r2 = laser.true_ranges(flat, 32.0 + 2.2, 2.4 + dy, 0.0)
        assert (~_same(r1, r2)).mean() > 0.3


def test_dark_region_fails_the_sensor(box: World) -> None:
    rng = np.random.default_rng(0)
    empty = Laser2D(dark="empty").scan(box, (2, 1, 0), rng, failed=True)
    assert np.isnan(empty).all()
    junk = Laser2D(dark="garbage").scan(box, (2, 1, 0), rng, failed=True)
    finite = junk[np.isfinite(junk)]
    assert 60 < len(finite) < 180 and (finite <= 1.0).all()
    dropped = Laser2D(dropout=0.1).scan(box, (2, 1, 0), rng)
    assert 15 < np.isnan(dropped).sum() < 60


def test_lidar3d_walls_floor_and_low_boxes(box: World) -> None:
    model = LidarModel(rings=8, vertical_fov=30.0, azimuth_step=1.0, max_range=30.0, height=0.4)
    lidar = Lidar3D(model)
    r = lidar.true_ranges(box, 2.0, 3.0, 0.0).reshape(8, 360)
    elev = np.radians(np.linspace(-15, 15, 8))
    # looking west (azimuth 180): wall at 2 m horizontally, or the floor for steep rays
    for ring, e in enumerate(elev):
        wall = 2.0 / math.cos(e) if 0 <= 0.4 + 2.0 * math.tan(e) <= 2.5 else math.inf
        floor = 0.4 / math.sin(-e) if e < 0 else math.inf
        assert r[ring, 180] == pytest.approx(min(wall, floor))
    # looking east at the 0.5 m box (4 m away): low rings hit it, high rings pass over to x = 10
    top = r[6, 0] * math.cos(elev[6])  # +10.7 degrees: 1.9 m high at the wall (the top ring
    assert np.isinf(r[7, 0])  # at +15 degrees passes over the 2.5 m wall: no return)
    assert top == pytest.approx(8.0)
    level = r[4, 0] * math.cos(elev[4])  # +2.1 degrees: 0.55 m high at 4 m -> over the box
    assert level == pytest.approx(8.0)
    low = r[3, 0] * math.cos(elev[3])  # -2.1 degrees: hits the box face at x = 6
    assert low == pytest.approx(4.0)
    dirs = directions_from(lidar.describe())
    assert dirs.shape == (8 * 360, 3) and np.allclose(dirs, model.directions())
    assert lidar.scan(box, (2, 3, 0), np.random.default_rng(0), failed=True).size == 8 * 360


def test_odometry_noise_grows_with_motion() -> None:
    odo = Odometry()
    rng = np.random.default_rng(0)
    assert np.array_equal(odo.measure(np.zeros(3), rng), np.zeros(3))
    draws = np.array([odo.measure(np.array([1.0, 0.0, 0.0]), rng) for _ in range(2000)])
    assert draws[:, 0].std() == pytest.approx(0.02, rel=0.1)
    assert draws[:, 2].std() == pytest.approx(0.01, rel=0.1)
