"""Pictures of the experiments: the ground-truth map and the charts' maps, side by side.

Each connected map of an atlas is drawn after the rigid alignment the topology check found for
it (so a correct map falls on the walls, and a wrong one visibly does not), over the world's
walls in light grey. Matplotlib's object API on an Agg canvas, as :mod:`slamrt.io.plots`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure

from slamrt.atlas import Atlas
from slamrt.experiments.topology import GroundTruth, TopologyResult, apply_points

_MAX_POINTS = 60_000


def _walls(ax: Axes, truth: GroundTruth, colour: str = "0.8", width: float = 1.0) -> None:
    segs = truth.segments.reshape(-1, 2, 2)
    ax.add_collection(LineCollection(list(segs), colors=colour, linewidths=width, zorder=0))


def _frame(ax: Axes, truth: GroundTruth, title: str) -> None:
    lo = np.minimum(truth.segments[:, :2].min(0), truth.segments[:, 2:4].min(0)) - 1.0
    hi = np.maximum(truth.segments[:, :2].max(0), truth.segments[:, 2:4].max(0)) + 1.0
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=9)
    ax.tick_params(labelsize=7)


def draw_truth(ax: Axes, truth: GroundTruth, title: str = "ground truth") -> None:
    """The world's walls and the true path."""
    _walls(ax, truth, "k", 1.2)
    xy = truth.poses[:, :2]
    jumps = np.flatnonzero(np.linalg.norm(np.diff(xy, axis=0), axis=1) > 1.0) + 1
    for part in np.split(xy, jumps):  # a kidnapping or a new session is no drive
        ax.plot(part[:, 0], part[:, 1], lw=0.6, color="tab:blue")
    for k in jumps:
        ax.annotate("", xy[k], xy[k - 1], arrowprops={"arrowstyle": "->", "ls": ":", "lw": 0.8})
    if len(truth.poses):
        ax.plot(*truth.poses[0, :2], marker="o", ms=5, mfc="none", mec="k")
    _frame(ax, truth, title)


def draw_atlas(
    ax: Axes, atlas: Atlas | None, topology: TopologyResult, truth: GroundTruth, title: str
) -> None:
    """The atlas's maps, each aligned to the world as the topology check aligned it."""
    _walls(ax, truth)
    cmap = matplotlib.colormaps["tab10"]
    if atlas is not None:
        for i, check in enumerate(topology.maps):
            if not check.alignment:
                continue
            motion = np.asarray(check.alignment)
            points = atlas.map_points(check.map_id)
            if len(points) > _MAX_POINTS:
                points = points[np.linspace(0, len(points) - 1, _MAX_POINTS).astype(int)]
            xy = apply_points(motion, points) if len(points) else np.zeros((0, 2))
            colour = cmap(i % cmap.N)
            ax.scatter(xy[:, 0], xy[:, 1], s=0.2, color=colour, linewidths=0, rasterized=True)
            _, poses = atlas.trajectory_poses(check.map_id)
            if len(poses):
                path = apply_points(motion, poses[:, :3, 3])
                ax.plot(path[:, 0], path[:, 1], lw=0.5, color=colour, alpha=0.7)
    verdict = "topologically correct" if topology.correct else "NOT topologically correct"
    _frame(ax, truth, f"{title}\n{verdict}, {len(topology.maps)} map(s)")


def panels_png(
    path: str | Path,
    truth: GroundTruth,
    panels: Sequence[tuple[str, Atlas | None, TopologyResult]],
    *,
    with_truth: bool = True,
    dpi: int = 130,
) -> Path:
    """One PNG: the ground truth (optional) and one panel per (title, atlas, verdict)."""
    n = len(panels) + int(with_truth)
    seg = truth.segments
    span = np.maximum(seg[:, :2].max(0), seg[:, 2:4].max(0)) - np.minimum(
        seg[:, :2].min(0), seg[:, 2:4].min(0)
    )
    aspect = float((span[1] + 2) / max(span[0] + 2, 1e-9))
    if aspect < 0.6:  # a long world (the flat): panels one above the other
        fig = Figure(figsize=(10, n * (10 * aspect + 0.9)), layout="constrained")
        axes = fig.subplots(n, 1, squeeze=False)[:, 0]
    else:
        fig = Figure(figsize=(4.2 * n, 4.2 * aspect + 0.9), layout="constrained")
        axes = fig.subplots(1, n, squeeze=False)[0]
    k = 0
    if with_truth:
        draw_truth(axes[0], truth)
        k = 1
    for ax, (title, atlas, topology) in zip(axes[k:], panels, strict=True):
        draw_atlas(ax, atlas, topology, truth, title)
    path = Path(path)
    fig.savefig(path, dpi=dpi)
    return path


def chart_png(
    path: str | Path, chart: str, sessions: Mapping[int, tuple[Atlas | None, TopologyResult]],
    truth: GroundTruth,
) -> Path:  # fmt: skip
    """A chart's final map per session (aligned, over the walls)."""
    panels = [(f"{chart}, end of session {k}", a, t) for k, (a, t) in sorted(sessions.items())]
    return panels_png(path, truth, panels, with_truth=False)
