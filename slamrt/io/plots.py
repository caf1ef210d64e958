"""The map plot (``map.png``): map points per map and the trajectory coloured by chart state.

Drawn with matplotlib's object API on an Agg canvas (no pyplot, no display, no global state),
so it runs in tests, on servers and from several threads. 3D atlases are drawn from above.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection
from matplotlib.colors import Colormap
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

# mpl_toolkits ships no type information (matplotlib's py.typed covers only matplotlib)
from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar  # type: ignore[import-untyped]

from slamrt.atlas import Atlas

_MAP_COLOURS = "tab10"
_STATE_COLOURS = "Dark2"


def nice_length(extent: float) -> float:
    """A round scale-bar length (1, 2 or 5 times a power of ten) near a fifth of ``extent``."""
    target = max(extent, 1e-9) / 5.0
    power = 10.0 ** math.floor(math.log10(target))
    return max(f * power for f in (1.0, 2.0, 5.0) if f * power <= target)


def _subsample(points: np.ndarray, limit: int) -> np.ndarray:
    if len(points) <= limit:
        return points
    return points[np.linspace(0, len(points) - 1, limit).astype(np.int64)]


def plot_map(
    atlas: Atlas,
    path: str | Path,
    *,
    max_points: int = 200_000,
    title: str | None = None,
    dpi: int = 150,
) -> Path:
    """Draw the atlas into a PNG file and return its path.

    Args:
        atlas: the atlas (each map in its own frame: maps not yet merged may overlap).
        path: the PNG file.
        max_points: points drawn per map at most (evenly subsampled beyond that).
        title: the figure title (default: counts of maps, local maps and closures).
        dpi: resolution of the image.
    """
    fig = Figure(figsize=(8, 8), layout="constrained")
    ax = fig.add_subplot()
    map_cmap = matplotlib.colormaps[_MAP_COLOURS]
    state_cmap = matplotlib.colormaps[_STATE_COLOURS]
    map_handles = []
    for index, map_id in enumerate(atlas.map_ids()):
        colour = map_cmap(index % map_cmap.N)
        points = _subsample(atlas.map_points(map_id), max_points)
        ax.scatter(points[:, 0], points[:, 1], s=0.3, color=colour, linewidths=0, rasterized=True)
        n_local = len(atlas.local_maps_of(map_id))
        map_handles.append(
            Line2D([], [], ls="", marker="o", ms=4, color=colour, label=f"map {map_id} ({n_local})")
        )
    state_handles = _draw_trajectory(ax, atlas, state_cmap)
    if map_handles:
        maps_legend = ax.legend(handles=map_handles, title="maps (local maps)", loc="upper left")
        ax.add_artist(maps_legend)
    if state_handles:
        ax.legend(handles=state_handles, title="chart state", loc="upper right")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, lw=0.3, alpha=0.5)
    counts = atlas.counts()
    ax.set_title(
        title
        or f"maps: {counts['maps']}, local maps: {counts['local_maps']}, "
        f"closures: {counts['closures']}"
    )
    ax.autoscale_view()
    x0, x1 = ax.get_xlim()
    length = nice_length(x1 - x0)
    label = f"{length:g} m"
    ax.add_artist(AnchoredSizeBar(ax.transData, length, label, "lower right", frameon=False))
    path = Path(path)
    fig.savefig(path, dpi=dpi)
    return path


def _draw_trajectory(ax: Axes, atlas: Atlas, cmap: Colormap) -> list[Line2D]:
    """Draw the trajectory, each segment in the colour of its sample's state; legend handles."""
    if not atlas.trajectory:
        return []
    _, poses = atlas.trajectory_poses()
    xy = poses[:, :2, 3]
    states = [s.state or "(none)" for s in atlas.trajectory]
    maps = np.array([atlas.graph.nodes[s.node_id].map_id for s in atlas.trajectory])
    order = list(dict.fromkeys(states))
    colour_of = {state: cmap(i % cmap.N) for i, state in enumerate(order)}
    if len(xy) >= 2:
        segments = np.stack([xy[:-1], xy[1:]], axis=1)
        same_map = maps[1:] == maps[:-1]
        colours = [colour_of[state] for state in states[1:]]
        keep = np.flatnonzero(same_map)
        lines = LineCollection(
            list(segments[keep]), colors=[colours[i] for i in keep], linewidths=1.2
        )
        ax.add_collection(lines)
    ax.scatter(xy[:, 0], xy[:, 1], s=2, c=[colour_of[s] for s in states], linewidths=0)
    ax.plot(*xy[0], marker="o", ms=6, mfc="none", mec="k", ls="")
    return [Line2D([], [], color=colour_of[s], lw=2, label=s) for s in order]
