"""A tiny synthetic CARMEN log: a robot crossing a rectangular room with a pillar (for tests)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

_ROOM = (-2.0, -2.5, 7.0, 3.0)  # x_min, y_min, x_max, y_max (m)
_PILLAR = (2.0, 1.0, 2.6, 1.6)  # an inner box, so the scans are not a symmetric rectangle


def _box_hits(ox: float, oy: float, angles: np.ndarray, box: tuple) -> np.ndarray:
    """Ray lengths from (ox, oy) to the sides of an axis-aligned box (inf where a ray misses)."""
    dx, dy = np.cos(angles), np.sin(angles)
    best = np.full(len(angles), np.inf)
    x0, y0, x1, y1 = box
    with np.errstate(divide="ignore", invalid="ignore"):
        for wall, lo, hi, d_wall, d_along, o_wall, o_along in (
            (x0, y0, y1, dx, dy, ox, oy),
            (x1, y0, y1, dx, dy, ox, oy),
            (y0, x0, x1, dy, dx, oy, ox),
            (y1, x0, x1, dy, dx, oy, ox),
        ):
            t = (wall - o_wall) / d_wall
            hit = o_along + t * d_along
            ok = (t > 1e-9) & (hit >= lo) & (hit <= hi)
            best = np.where(ok & (t < best), t, best)
    return best


def write_room_log(path: Path, scans: int = 12, step: float = 0.15) -> Path:
    """Write ``scans`` FLASER lines (181 beams) with ODOM lines between them; the pose
    fields hold the true poses (the reference). Returns ``path``."""
    angles_robot = np.radians(np.linspace(-90.0, 90.0, 181))
    lines = ["# synthetic room\n"]
    for k in range(scans):
        x, y, theta = 0.2 + k * step, -0.5 + 0.02 * k, 0.05 * math.sin(k / 3.0)
        angles = angles_robot + theta
        ranges = np.minimum(_box_hits(x, y, angles, _ROOM), _box_hits(x, y, angles, _PILLAR))
        ranges = np.where(np.isfinite(ranges), ranges, 0.0)
        stamp = 1.0 + 0.5 * k
        pose = f"{x:.4f} {y:.4f} {theta:.5f}"
        for j in range(2):
            lines.append(f"ODOM {pose} 0 0 0 {stamp + 0.1 * j:.3f} host {stamp + 0.1 * j:.3f}\n")
        text = " ".join(f"{r:.3f}" for r in ranges)
        lines.append(
            f"FLASER 181 {text} {pose} {pose} {stamp + 0.25:.3f} host {stamp + 0.25:.3f}\n"
        )
    path.write_text("".join(lines), encoding="utf-8")
    return path
