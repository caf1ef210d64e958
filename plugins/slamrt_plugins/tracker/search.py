"""A wide initial search for 2D frames without a motion prior: correlative scan-to-map matching.

Without odometry the tracker's prediction is constant velocity, and a robot that turns or
changes speed between scans (a log recorded at one scan a metre, 15 degrees apart) leaves
ICP's basin of a few decimetres and degrees. :func:`search_start` finds a better start:
branch-and-bound correlative matching (:func:`slamrt_plugins.geometry.scan_matching.
correlative_match`) of the frame's points on a likelihood grid of the tracker's map (the
KISS-ICP voxel map, the map points near the prediction), over a window of ``linear_window``
metres and ``angular_window_deg`` degrees around the prediction (2 m and 60 degrees: a robot
at 1 m/s and 60 deg/s scanning once a second; one-degree steps, which ICP refines). ICP and the
checks then run from the match as from any prediction; the search decides nothing itself.

On orebro (237 scans, no odometry; the constant-velocity prediction is off by 1.3 m / 35 deg
at the 90th percentile, 2.3 m / 63 deg at the 99th), tracking alone with a reset at each loss:
80 frames fail without the search, 14 with a 1.5 m / 30 deg window, 1 with this one. Not
solved: along a corridor the best match may be an alias; 4 accepted steps there lie more
than 0.3 m or 3 degrees off the reference (1.7-1.9 m along the corridor at two of them).
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import ConfigDict, Field

from slamrt.config.types import ParamsModel
from slamrt_plugins.geometry.scan_matching import LikelihoodGrid, correlative_match, thin_points


class SearchParams(ParamsModel):
    """Parameters of the 2D tracker's wide initial search (frames without odometry)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    enabled: bool = Field(True, description="Search around the prediction when no odometry.")
    linear_window: float = Field(
        2.0, gt=0.0, le=100.0, description="Half-width of the x and y window, metres."
    )
    angular_window_deg: float = Field(
        60.0, gt=0.0, le=180.0, description="Half-width of the rotation window, degrees."
    )
    angular_step_deg: float = Field(1.0, ge=0.05, le=90.0, description="Rotation step, degrees.")
    resolution: float = Field(0.1, ge=0.01, le=10.0, description="Likelihood grid cell, metres.")
    sigma: float = Field(0.15, gt=0.0, le=10.0, description="Likelihood fall-off, metres.")
    points: int = Field(300, ge=10, le=100_000, description="Frame points matched at most.")


def search_start(
    map_points: np.ndarray,
    source: np.ndarray,
    guess: np.ndarray,
    params: SearchParams,
    reach: float,
) -> np.ndarray | None:
    """The best pose of ``source`` (sensor frame) on ``map_points`` (map frame) near ``guess``.

    Only map points within ``reach`` + the window of the prediction build the grid (the
    frame's points cannot land farther). None without map points or without a match.
    """
    xy = np.asarray(map_points, dtype=float)[:, :2]
    if len(xy) == 0 or len(source) == 0:
        return None
    centre = guess[:2, 3]
    offset = xy - centre
    near = np.einsum("ij,ij->i", offset, offset) <= (reach + params.linear_window) ** 2
    if not near.any():
        return None
    grid = LikelihoodGrid(
        xy[near], params.resolution, params.sigma, margin=params.linear_window + 1.0
    )
    points = thin_points(source, params.resolution, params.points)
    match = correlative_match(
        grid,
        points,
        guess,
        linear_window=params.linear_window,
        angular_window=math.radians(params.angular_window_deg),
        angular_step=math.radians(params.angular_step_deg),
    )
    if match is None:
        return None
    pose = np.array(guess, dtype=float, copy=True)
    pose[:2, :2] = match.pose[:2, :2]
    pose[:2, 3] = match.pose[:2, 3]
    return pose
