"""Simulated sensors: a 2D laser, a multi-ring 3D LiDAR over the extruded world, wheel odometry.

Every sensor returns *ranges* along fixed beam directions (``nan``: no return), so a dataset
stores one float32 row per scan and the reader turns it into points with the same directions.

- :class:`Laser2D`: ``beams`` over ``fov`` degrees (360: a full turn from -180), ``max_range``,
  Gaussian ``range_noise``, ``dropout`` (share of beams randomly missing). When the sensor has
  failed (a dark region, a scripted failure) it returns no points (``dark: empty``) or
  ``dark: garbage`` (a third of the beams report random short ranges).
- :class:`Lidar3D`: the rings and azimuths of :class:`slamrt.io.lidar3d.LidarModel` (reused, with
  its ring-major beam order) over walls extruded to their heights from a floor at z = 0. As in
  ``lidar3d.cast``, the horizontal hit distances depend on the azimuth only and the vertical
  test on the ring only, so each ring costs one (azimuths, segments) comparison.
- :class:`Odometry`: noisy increments, with a standard deviation proportional to the motion
  (no motion, no noise: a lifted robot's wheels report nothing).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from slamrt.io.lidar3d import LidarModel
from slamrt.sim import geometry
from slamrt.sim.world import World


@dataclass(frozen=True)
class Laser2D:
    """A planar laser scanner (angles in degrees, lengths in metres)."""

    beams: int = 360
    fov: float = 360.0
    max_range: float = 8.0
    min_range: float = 0.05
    range_noise: float = 0.01
    dropout: float = 0.01
    dark: str = "empty"  # or "garbage"

    dimension = 2
    kind = "laser2d"

    def angles(self) -> np.ndarray:
        """Beam angles (radians) in the robot frame, counter-clockwise."""
        if self.fov >= 360.0:
            return -math.pi + 2 * math.pi * np.arange(self.beams) / self.beams
        half = math.radians(self.fov) / 2
        return np.linspace(-half, half, self.beams)

    def directions(self) -> np.ndarray:
        """Unit beam directions (beams, 3) in the sensor frame, z = 0."""
        a = self.angles()
        return np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=1)

    def true_ranges(self, world: World, x: float, y: float, heading: float) -> np.ndarray:
        """Noise-free ranges (``inf`` beyond max_range or when nothing is hit)."""
        a = self.angles()
        step = float(a[1] - a[0]) if len(a) > 1 else 1.0
        r = geometry.fan_ranges(
            np.array([x, y]), heading + float(a[0]), step, self.beams, world.a, world.b,
            self.max_range,
        )  # fmt: skip
        return np.where(r <= self.max_range, r, np.inf)

    def scan(
        self,
        world: World,
        pose: tuple[float, float, float],
        rng: np.random.Generator,
        failed: bool = False,
    ) -> np.ndarray:
        """One scan's ranges (float32, ``nan`` = no return) from ``pose`` = (x, y, heading)."""
        r = self.true_ranges(world, *pose)
        noise = rng.normal(0.0, self.range_noise, self.beams)
        lost = rng.random(self.beams) < self.dropout
        out = np.where(np.isfinite(r) & ~lost, r + noise, np.nan)
        out = np.where(out >= self.min_range, out, np.nan)
        if failed:
            out = _failed(self.dark, self.beams, self.min_range, rng)
        return out.astype(np.float32)

    def describe(self) -> dict:
        """What a reader needs to rebuild the beams (no world, no poses)."""
        a = self.angles()
        return {
            "type": self.kind,
            "beams": self.beams,
            "angle_start": float(a[0]),
            "angle_step": float(a[1] - a[0]) if len(a) > 1 else 0.0,
            "max_range": self.max_range,
            "min_range": self.min_range,
        }


def _failed(mode: str, n: int, min_range: float, rng: np.random.Generator) -> np.ndarray:
    """A failed sensor's output: nothing, or garbage short ranges on a third of the beams."""
    if mode == "garbage":
        junk = rng.uniform(min_range, 1.0, n)
        return np.where(rng.random(n) < 1 / 3, junk, np.nan)
    return np.full(n, np.nan)


@dataclass(frozen=True)
class Lidar3D:
    """A spinning multi-ring LiDAR at ``model.height`` above the floor."""

    model: LidarModel
    dropout: float = 0.01
    dark: str = "empty"

    dimension = 3
    kind = "lidar3d"

    @property
    def beams(self) -> int:
        """Rays per scan (rings x azimuths)."""
        return self.model.rings * len(np.arange(0.0, 360.0, self.model.azimuth_step))

    def directions(self) -> np.ndarray:
        """Unit ray directions (N, 3), ring by ring (as ``LidarModel.directions``)."""
        return self.model.directions()

    def true_ranges(self, world: World, x: float, y: float, heading: float) -> np.ndarray:
        """Noise-free ranges, ring-major (``inf``: open sky or beyond max_range)."""
        m = self.model
        elev = np.radians(np.linspace(-m.vertical_fov / 2, m.vertical_fov / 2, m.rings))
        n_az = len(np.arange(0.0, 360.0, m.azimuth_step))
        k, seg, t = geometry.beam_hits(
            np.array([x, y]), heading, math.radians(m.azimuth_step), n_az, world.a, world.b,
            m.max_range,
        )  # fmt: skip
        top = world.heights[seg]
        out = np.empty((m.rings, n_az))
        for ring, e in enumerate(elev):
            z = m.height + t * math.tan(e)  # height of the ray where it meets each wall
            hit = (z >= 0.0) & (z <= top)
            wall = np.full(n_az, np.inf)
            np.minimum.at(wall, k[hit], t[hit])
            floor = m.height / math.tan(-e) if e < 0 else math.inf
            out[ring] = np.minimum(wall, floor) / math.cos(e)
        r = out.reshape(-1)
        return np.where(r <= m.max_range, r, np.inf)

    def scan(
        self,
        world: World,
        pose: tuple[float, float, float],
        rng: np.random.Generator,
        failed: bool = False,
    ) -> np.ndarray:
        """One scan's ranges (float32, ``nan`` = no return)."""
        r = self.true_ranges(world, *pose)
        n = len(r)
        noise = rng.normal(0.0, self.model.range_noise, n)
        lost = rng.random(n) < self.dropout
        out = np.where(np.isfinite(r) & ~lost, r + noise, np.nan)
        if failed:
            out = _failed(self.dark, n, 0.1, rng)
        return out.astype(np.float32)

    def describe(self) -> dict:
        """What a reader needs to rebuild the rays."""
        m = self.model
        return {
            "type": self.kind,
            "rings": m.rings,
            "vertical_fov": m.vertical_fov,
            "azimuth_step": m.azimuth_step,
            "max_range": m.max_range,
            "height": m.height,
        }


def directions_from(description: dict) -> np.ndarray:
    """Beam directions (N, 3) from a sensor ``describe()`` dict (what a reader stores)."""
    if description["type"] == Laser2D.kind:
        a = description["angle_start"] + description["angle_step"] * np.arange(
            int(description["beams"])
        )
        return np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=1)
    model = LidarModel(
        rings=int(description["rings"]),
        vertical_fov=float(description["vertical_fov"]),
        azimuth_step=float(description["azimuth_step"]),
        max_range=float(description["max_range"]),
        height=float(description["height"]),
    )
    return model.directions()


@dataclass(frozen=True)
class Odometry:
    """Wheel odometry: sigma_xy = trans * |d| + trans_per_rad * |dth|, sigma_th likewise."""

    trans: float = 0.02  # m per m
    trans_per_rad: float = 0.005  # m per rad
    rot: float = 0.02  # rad per rad
    rot_per_m: float = 0.01  # rad per m

    def measure(self, delta: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """A noisy copy of the increment ``delta`` = (dx, dy, dth) in the previous robot frame."""
        dist, turn = float(np.hypot(delta[0], delta[1])), abs(float(delta[2]))
        s_xy = self.trans * dist + self.trans_per_rad * turn
        s_th = self.rot * turn + self.rot_per_m * dist
        noise = rng.normal(0.0, 1.0, 3) * np.array([s_xy, s_xy, s_th])
        return delta + noise
