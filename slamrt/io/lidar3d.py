"""Synthetic 3D LiDAR sequences: a corridor loop, a multi-ring scanner, a KITTI-style folder.

The scene is a ring corridor (outer walls around a solid inner block, all 3 m high) on a floor,
with pillars and boxes along the walls; every solid is an axis-aligned box, so one vectorized
slab test casts all rays of a scan at once. The scanner has ``rings`` beams spread over
``+-vertical_fov/2`` and fires every ``azimuth_step`` degrees; ranges get Gaussian noise and
rays beyond ``max_range`` (or into the open sky) give no return. The sensor follows the
corridor's centre line, a rounded rectangle of about 50 m, once around: the last frame is back
near the first, so a loop can close.

``generate_sequence`` writes ``velodyne/NNNNNN.bin`` (float32 x y z intensity, sensor frame),
``poses.txt`` (sensor poses relative to the first, KITTI 3x4 rows: ground truth) and
``times.txt``, which the ``kitti`` reader opens. Same seed, same files.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

WALL_HEIGHT = 3.0


@dataclass(frozen=True)
class LidarModel:
    """A spinning multi-ring scanner (angles in degrees, lengths in metres)."""

    rings: int = 32
    vertical_fov: float = 30.0
    azimuth_step: float = 0.35
    max_range: float = 50.0
    range_noise: float = 0.02
    height: float = 1.8  # above the floor

    def directions(self) -> np.ndarray:
        """Unit ray directions (N, 3) in the sensor frame, ring by ring."""
        elev = np.radians(np.linspace(-self.vertical_fov / 2, self.vertical_fov / 2, self.rings))
        azim = np.radians(np.arange(0.0, 360.0, self.azimuth_step))
        e, a = np.meshgrid(elev, azim, indexing="ij")
        return np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], axis=-1).reshape(
            -1, 3
        )


@dataclass
class Scene:
    """Axis-aligned solid boxes: ``lo`` and ``hi`` corners, (M, 3) each."""

    lo: np.ndarray
    hi: np.ndarray
    path_corners: tuple[float, float, float, float] = (2.5, 2.5, 19.5, 12.5)
    corner_radius: float = 2.0
    reflectivity: np.ndarray = field(default_factory=lambda: np.zeros(0))


def corridor_scene(rng: np.random.Generator) -> Scene:
    """The ring corridor: 22 x 15 m outside, a 12 x 5 m inner block, 5 m wide corridors."""
    t, h = 0.3, WALL_HEIGHT
    boxes = [
        ((-60, -60, -0.2), (80, 80, 0.0)),  # floor
        ((-t, -t, 0), (22 + t, 0, h)),
        ((-t, 15, 0), (22 + t, 15 + t, h)),
        ((-t, 0, 0), (0, 15, h)),
        ((22, 0, 0), (22 + t, 15, h)),
        ((5, 5, 0), (17, 10, h)),  # inner block
    ]
    # pillars against the outer walls every ~4 m, with a random jitter
    for x in np.arange(2.0, 21.0, 4.0) + rng.uniform(-0.5, 0.5, 5):
        boxes.append(((x, 0, 0), (x + 0.4, 0.5, h)))
        boxes.append(((x + 1.0, 14.5, 0), (x + 1.4, 15, h)))
    for y in (4.0, 9.5):
        boxes.append(((0, y, 0), (0.5, y + 0.4, h)))
        boxes.append(((21.5, y + 1.0, 0), (22, y + 1.4, h)))
    # boxes of random size along the inner block's sides (the path keeps 1.5 m away)
    for _ in range(8):
        w, d, z = rng.uniform(0.5, 1.2), rng.uniform(0.4, 0.8), rng.uniform(0.4, 1.5)
        side = rng.integers(4)
        if side < 2:
            x = rng.uniform(5.5, 16.0 - w)
            y0 = 5 - d if side == 0 else 10
            boxes.append(((x, y0, 0), (x + w, y0 + d, z)))
        else:
            y = rng.uniform(5.5, 9.5 - w)
            x0 = 5 - d if side == 2 else 17
            boxes.append(((x0, y, 0), (x0 + d, y + w, z)))
    lo = np.array([b[0] for b in boxes], dtype=float)
    hi = np.array([b[1] for b in boxes], dtype=float)
    return Scene(lo=lo, hi=hi, reflectivity=rng.uniform(0.1, 0.9, len(boxes)))


def loop_length(scene: Scene) -> float:
    """Length of the rounded-rectangle path."""
    x0, y0, x1, y1 = scene.path_corners
    r = scene.corner_radius
    return 2 * (x1 - x0 - 2 * r) + 2 * (y1 - y0 - 2 * r) + 2 * math.pi * r


def path_pose(scene: Scene, s: float) -> tuple[float, float, float]:
    """(x, y, heading) at arc length ``s`` along the path, counter-clockwise from (x0+r, y0)."""
    x0, y0, x1, y1 = scene.path_corners
    r = scene.corner_radius
    legs = [x1 - x0 - 2 * r, y1 - y0 - 2 * r] * 2
    starts = [(x0 + r, y0), (x1, y0 + r), (x1 - r, y1), (x0, y1 - r)]
    centres = [(x1 - r, y0 + r), (x1 - r, y1 - r), (x0 + r, y1 - r), (x0 + r, y0 + r)]
    s = s % loop_length(scene)
    for k in range(4):
        heading = k * math.pi / 2
        if s <= legs[k]:
            return (
                starts[k][0] + s * math.cos(heading),
                starts[k][1] + s * math.sin(heading),
                heading,
            )
        s -= legs[k]
        arc = math.pi / 2 * r
        if s <= arc:
            a = heading - math.pi / 2 + s / r
            cx, cy = centres[k]
            return cx + r * math.cos(a), cy + r * math.sin(a), heading + s / r
        s -= arc
    return path_pose(scene, 0.0)


def cast(
    scene: Scene, lidar: LidarModel, x: float, y: float, yaw: float
) -> tuple[np.ndarray, np.ndarray]:
    """Ranges (rings * azimuths,) from a level sensor at (x, y, lidar.height) facing ``yaw``.

    The slab test is split: the x and y slabs depend on the azimuth only, the z slab on the
    ring only (rays rise linearly with horizontal distance), so each ring costs a few
    (azimuths, boxes) operations. Returns the ranges (inf: no return) and the hit box ids.
    """
    elev = np.radians(np.linspace(-lidar.vertical_fov / 2, lidar.vertical_fov / 2, lidar.rings))
    azim = np.radians(np.arange(0.0, 360.0, lidar.azimuth_step)) + yaw
    near = np.zeros((len(azim), len(scene.lo)))
    far = np.full_like(near, np.inf)
    for axis, (origin, d) in enumerate(((x, np.cos(azim)), (y, np.sin(azim)))):
        d = np.where(np.abs(d) < 1e-12, 1e-12, d)[:, None]
        a = (scene.lo[:, axis] - origin) / d
        b = (scene.hi[:, axis] - origin) / d
        near = np.maximum(near, np.minimum(a, b))
        far = np.minimum(far, np.maximum(a, b))
    ranges = np.empty((len(elev), len(azim)))
    ids = np.empty((len(elev), len(azim)), dtype=int)
    cols = np.arange(len(azim))
    for ring, e in enumerate(elev):
        slope = math.tan(e)
        lo = (scene.lo[:, 2] - lidar.height) / (slope if slope else 1e-12)
        hi = (scene.hi[:, 2] - lidar.height) / (slope if slope else 1e-12)
        n = np.maximum(near, np.minimum(lo, hi))
        f = np.minimum(far, np.maximum(lo, hi))
        n = np.where((f >= n) & (n > 1e-6), n, np.inf)
        ids[ring] = n.argmin(axis=1)
        ranges[ring] = n[cols, ids[ring]] / math.cos(e)
    return ranges.reshape(-1), ids.reshape(-1)


def _pose_matrix(x: float, y: float, z: float, yaw: float) -> np.ndarray:
    m = np.eye(4)
    c, s = math.cos(yaw), math.sin(yaw)
    m[:2, :2] = [[c, -s], [s, c]]
    m[:3, 3] = [x, y, z]
    return m


@dataclass
class SequenceInfo:
    """What ``generate_sequence`` wrote."""

    path: Path
    frames: int
    loop_length: float
    mean_points: float


def generate_sequence(
    out_dir: str | Path,
    frames: int = 200,
    seed: int = 0,
    lidar: LidarModel | None = None,
    period: float = 0.1,
) -> SequenceInfo:
    """Write a synthetic KITTI-style sequence: one lap of the corridor loop in ``frames`` scans.

    Args:
        out_dir: folder to create (``velodyne/``, ``poses.txt``, ``times.txt`` inside).
        frames: number of scans (the sensor moves ``loop_length / frames`` metres per scan).
        seed: fixes the scene's pillars and boxes and the range noise.
        lidar: the scanner; default 32 rings, 0.35 degree azimuth steps, +-15 degrees.
        period: seconds between scans.

    Returns:
        The folder, frame count, loop length and mean number of points per scan.
    """
    lidar = lidar or LidarModel()
    rng = np.random.default_rng(seed)
    scene = corridor_scene(rng)
    out = Path(out_dir)
    (out / "velodyne").mkdir(parents=True, exist_ok=True)
    dirs = lidar.directions()
    length = loop_length(scene)
    first_inv = None
    pose_rows, total = [], 0
    for k in range(frames):
        x, y, yaw = path_pose(scene, length * k / frames)
        pose = _pose_matrix(x, y, lidar.height, yaw)
        ranges, ids = cast(scene, lidar, x, y, yaw)
        hit = ranges <= lidar.max_range
        r = ranges[hit] + rng.normal(0.0, lidar.range_noise, int(hit.sum()))
        points = dirs[hit] * r[:, None]
        record = np.empty((len(points), 4), dtype="<f4")
        record[:, :3] = points
        record[:, 3] = scene.reflectivity[ids[hit]]
        record.tofile(out / "velodyne" / f"{k:06d}.bin")
        total += len(points)
        if first_inv is None:
            first_inv = np.linalg.inv(pose)
        pose_rows.append((first_inv @ pose)[:3, :].reshape(-1))
    np.savetxt(out / "poses.txt", np.array(pose_rows), fmt="%.9e")
    np.savetxt(out / "times.txt", np.arange(frames) * period, fmt="%.6f")
    return SequenceInfo(out, frames, length, total / max(frames, 1))
