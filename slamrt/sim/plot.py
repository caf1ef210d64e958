"""A picture of a world with the true path of a simulated run (the left panel of Fig. 10).

``plot_world(world, sessions, path)`` draws the walls, the dark regions (grey), the true
trajectory of each session coloured by step with the step numbers, and the kidnappings as
dashed arrows; ``draw_world(ax, world)`` draws just the world on any axes (e.g. beside the
maps of several charts). Matplotlib's object API on an Agg canvas, as in
:mod:`slamrt.io.plots`. Evaluation and documentation use it; nothing here reaches a SLAM run.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from slamrt.sim.simulate import Session
from slamrt.sim.world import World


def draw_world(ax: Axes, world: World) -> None:
    """Walls as black lines and dark regions as grey patches on ``ax``."""
    for region in world.regions.values():
        if region.kind == "dark":
            ax.fill(region.polygon[:, 0], region.polygon[:, 1], color="0.8", zorder=0)
    for a, b in zip(world.a, world.b, strict=True):
        ax.plot([a[0], b[0]], [a[1], b[1]], color="black", lw=1.2)
    ax.set_aspect("equal")


def draw_paths(ax: Axes, sessions: list[Session]) -> None:
    """The true path of each session, coloured by step, with step numbers and kidnappings."""
    colours = matplotlib.colormaps["tab20"]
    arrow = {"arrowstyle": "->", "linestyle": "--", "color": "tab:red"}
    for session in sessions:
        truth = np.array([f.truth for f in session.frames])
        for step in session.steps:
            part = truth[step.first_frame : step.last_frame + 1]
            if not len(part):
                continue
            ax.plot(part[:, 0], part[:, 1], color=colours(step.index % 20), lw=1.6)
            ax.annotate(str(step.index), tuple(part[0, :2]), fontsize=8, color="tab:red")
            for event in step.events:
                if "kidnap" in event:
                    start, end = event["kidnap"]["from"], event["kidnap"]["to"]
                    ax.annotate("", tuple(end), tuple(start), arrowprops=arrow)


def plot_world(
    world: World, sessions: list[Session], path: str | Path, title: str | None = None
) -> Path:
    """Write a PNG of ``world`` with the true paths of ``sessions``; returns its path."""
    span = np.ptp(np.vstack([world.a, world.b]), axis=0)
    fig = Figure(figsize=(min(16.0, 2 + span[0] / 3), min(10.0, 2 + span[1] / 3)))
    ax = fig.add_subplot()
    draw_world(ax, world)
    draw_paths(ax, sessions)
    ax.set_title(title or world.name)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=100)
    return out
