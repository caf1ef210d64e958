"""A synthetic planar world for the loop-closure tests: wall segments and a ray-casting laser."""

from __future__ import annotations

import numpy as np
from slamrt_plugins.geometry.lie import se2

# An L-shaped room with a pillar and a box: asymmetric, so a scan fixes x, y and theta.
ROOM = np.array(
    [
        [[0.0, 0.0], [12.0, 0.0]],
        [[12.0, 0.0], [12.0, 6.0]],
        [[12.0, 6.0], [6.0, 6.0]],
        [[6.0, 6.0], [6.0, 10.0]],
        [[6.0, 10.0], [0.0, 10.0]],
        [[0.0, 10.0], [0.0, 0.0]],
        [[3.0, 3.0], [3.6, 3.0]],
        [[3.6, 3.0], [3.6, 3.6]],
        [[3.6, 3.6], [3.0, 3.6]],
        [[3.0, 3.6], [3.0, 3.0]],
        [[9.0, 2.0], [10.5, 2.5]],
        [[1.0, 7.5], [2.0, 8.5]],
    ]
)


def scan(
    pose: np.ndarray,
    walls: np.ndarray = ROOM,
    beams: int = 360,
    noise: float = 0.01,
    seed: int = 0,
    max_range: float = 30.0,
) -> np.ndarray:
    """Points (N, 3) in the sensor frame seen from the 4x4 ``pose`` (z = 0)."""
    rng = np.random.default_rng(seed)
    angles = np.linspace(-np.pi, np.pi, beams, endpoint=False)
    theta = np.arctan2(pose[1, 0], pose[0, 0])
    origin = pose[:2, 3]
    d = np.stack([np.cos(angles + theta), np.sin(angles + theta)], axis=1)  # (B, 2)
    a, b = walls[:, 0], walls[:, 1]  # (W, 2)
    e = b - a
    denom = d[:, None, 0] * e[None, :, 1] - d[:, None, 1] * e[None, :, 0]
    w = a[None] - origin
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[..., 0] * e[None, :, 1] - w[..., 1] * e[None, :, 0]) / denom
        u = (w[..., 0] * d[:, None, 1] - w[..., 1] * d[:, None, 0]) / denom
    hit = (np.abs(denom) > 1e-12) & (t > 0) & (u >= 0) & (u <= 1)
    t = np.where(hit, t, np.inf).min(axis=1)
    keep = np.isfinite(t) & (t < max_range)
    r = t[keep] + rng.normal(0.0, noise, keep.sum())
    local = np.column_stack(
        [r * np.cos(angles[keep]), r * np.sin(angles[keep]), np.zeros(keep.sum())]
    )
    return local


def scans_merged(
    poses: list[np.ndarray], frame: np.ndarray, walls: np.ndarray = ROOM
) -> np.ndarray:
    """Scans from ``poses`` merged into the frame of the 4x4 ``frame`` pose."""
    inv = np.linalg.inv(frame)
    chunks = []
    for k, pose in enumerate(poses):
        rel = inv @ pose
        pts = scan(pose, walls, seed=k)
        chunks.append(pts @ rel[:3, :3].T + rel[:3, 3])
    return np.concatenate(chunks)


def test_the_laser_sees_the_room_walls() -> None:
    pts = scan(se2(2.0, 2.0, 0.3))
    assert len(pts) > 300
    world = pts @ se2(2.0, 2.0, 0.3)[:3, :3].T + np.array([2.0, 2.0, 0.0])
    assert world[:, 0].min() > -0.1 and world[:, 0].max() < 12.1
