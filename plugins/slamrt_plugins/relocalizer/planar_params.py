"""The parameters of the 2D relocalizer ``global2d`` (:class:`Relocalizer2DParams`)."""

from __future__ import annotations

from pydantic import ConfigDict, Field

from slamrt.config.types import ParamsModel
from slamrt_plugins.loops.validator import LoopValidatorParams


def _consensus_defaults() -> LoopValidatorParams:
    return LoopValidatorParams.model_validate(
        {"min_score": 0.5, "min_consistent": 3, "min_sources": 2}
    )


class Relocalizer2DParams(ParamsModel):
    """Parameters of the ``global2d`` relocalizer."""

    model_config = ConfigDict(extra="forbid")

    matches_per_frame: float = Field(
        1.0, gt=0.0, description="Budget: place matches per frame on average (about 30 ms each)."
    )
    burst_matches: float = Field(6.0, gt=0.0, description="Budget: most matches in one frame.")
    query_maps: int = Field(2, ge=1, description="Local maps merged into the query.")
    query_every: int = Field(4, ge=1, description="Frames between queries from one node.")
    live_query: bool = Field(
        False, description="The newest local map in the query from its tracked scans, not stored."
    )
    live_voxel: float = Field(
        0.05, ge=0.001, le=10.0, description="Voxel of a live query's points, m."
    )
    min_query_points: int = Field(80, ge=10, description="Fewer query points: no search.")
    candidates: int = Field(3, ge=1, description="Places matched per query, best first.")
    descriptor_radius: float = Field(12.0, gt=0.0, le=1000.0, description="Polar image radius, m.")
    descriptor_rings: int = Field(24, ge=2, le=360, description="Polar image rings.")
    descriptor_sectors: int = Field(72, ge=8, le=720, description="Polar image sectors.")
    place_neighbours: int = Field(1, ge=0, description="Local maps each side in a place.")
    place_spacing: float = Field(
        0.5,
        ge=0.001,
        le=1000.0,
        description="Places along a local map: tracked poses this far apart, m.",
    )
    resolution: float = Field(0.1, ge=0.001, le=10.0, description="Likelihood grid cell, metres.")
    sigma: float = Field(0.15, gt=0.0, description="Likelihood fall-off, metres.")
    linear_window: float = Field(1.5, gt=0.0, le=100.0, description="Half-width of x, y search, m.")
    angular_window_deg: float = Field(
        8.0, gt=0.0, le=180.0, description="Rotation half-width, deg."
    )
    angular_step_deg: float = Field(2.0, ge=0.01, le=90.0, description="Rotation step, deg.")
    match_points: int = Field(80, ge=10, description="Query points matched at most.")
    min_score: float = Field(0.5, ge=0.0, le=1.0, description="Matches below are dropped.")
    load_neighbours: int = Field(2, ge=0, description="Local maps each side loaded with target.")
    verify_neighbours: int = Field(
        2, ge=0, description="Local maps each side of a place its ICP verification matches on."
    )
    independent_sources: bool = Field(
        True,
        description="The consensus counts query nodes as distinct only when their queries "
        "share no local map (source_spacing at least query_maps).",
    )
    sources_apart: bool = Field(
        False,
        description="A consensus pool also needs two of its query nodes anchored linear_window "
        "apart or more, whatever its lead over the half turn (off by default: on, orebro's "
        "only relocalization, right, from query nodes 0.06 m apart, is held back and never "
        "made; standpoint_margin judges such pools instead).",
    )
    standpoint_margin: float | None = Field(
        0.15,
        ge=0.0,
        le=1.0,
        description="A consensus pool whose query nodes are all anchored less than "
        "linear_window apart (one standpoint) needs each candidate's ICP overlap this far above "
        "its half-turned rival's (None: no such check; sources_apart refuses such pools).",
    )
    half_turn_margin: float | None = Field(
        0.05,
        ge=0.0,
        description="ICP overlap a place must beat its half-turned rival by (None: no rival).",
    )
    half_turn_fine: float | None = Field(
        0.5,
        gt=0.0,
        le=1.0,
        description="A tie with the half turn is judged again with the overlap's inlier "
        "distance times this (None: a tie drops the place).",
    )
    max_map_conflict: float | None = Field(
        None,
        ge=0.0,
        le=1.0,
        description="Refuse a pool whose merge puts more than this share of either map's "
        "points in the other's free space (None: no map check).",
    )
    max_local_conflict: float | None = Field(
        0.1,
        ge=0.0,
        le=1.0,
        description="Refuse a pool whose merge puts more than this share of the current map's "
        "points near the matched places (within descriptor_radius) in the earlier map's free "
        "space (None: no local check).",
    )
    hold_localized: bool = Field(
        False, description="Keep able_to_relocalize while still on the relocalized ground."
    )
    localized_radius: float = Field(
        15.0, gt=0.0, description="Held: local maps this near the robot are known ground, m."
    )
    localized_overlap: float = Field(
        0.5, ge=0.0, le=1.0, description="Held: scan share on known ground that keeps it."
    )
    localized_leave_after: int = Field(
        3, ge=1, description="Held: frames below localized_overlap that end it."
    )
    localized_distance: float = Field(
        6.0, gt=0.0, description="Held: ends when no node of the map is this near, m."
    )
    odometry_prior: bool = Field(
        True, description="Also match where the odometry across the last loss points to."
    )
    follow: int = Field(
        2,
        ge=0,
        description="Pool hypotheses (newest first) each new query is also matched at.",
    )
    older_queries: bool = Field(
        True,
        description="Re-queries alternate between the newest node and the current map's older "
        "nodes (round robin), so a map merges when any of its ground is found.",
    )
    global_search: bool = Field(
        True,
        description="A young current map (at most query_maps nodes: no second independent "
        "query yet) is also searched for over the whole of every earlier map.",
    )
    global_hold: bool = Field(
        False,
        description="A consensus pool found while a young map's global search runs waits for "
        "its verdict (Intel split at scan 650: merged right instead of 6 m off; at 450: "
        "Localized at step 30 instead of 21).",
    )
    global_veto_margin: float | None = Field(
        None,
        ge=0.0,
        le=1.0,
        description="A consensus pool found while a young map's global search runs is dropped "
        "when a peak that search has found, distinct from the pool's placement of its query, "
        "scores this much above that placement (None, the default: no such check; 0 merges "
        "Intel's split at scan 650 right but leaves the split and the kidnapping at 800 in two "
        "maps, a right pool there dropped, 0.652 against 0.858).",
    )
    global_growth: float = Field(
        1.5,
        gt=1.0,
        description="Global search: a node is searched again once its query holds this many "
        "times the points of its last search (a local map filling at a standing start).",
    )
    grid_cache_mb: float = Field(
        128.0,
        gt=0.0,
        description="Most megabytes of earlier maps' likelihood grids kept between searches "
        "(least recently used out; an evicted grid is rebuilt, the same, when a search needs "
        "it). The grid used last is kept whatever its size.",
    )
    global_tile: float = Field(
        1.5, gt=0.0, le=100.0, description="Global search: half-width of a tile, m."
    )
    global_reach: float = Field(
        3.0,
        ge=0.0,
        le=1000.0,
        description="Global search: tiles within this of the earlier map's robot poses, m.",
    )
    global_tiles_per_frame: float = Field(
        4.0, gt=0.0, description="Global search budget: tiles searched per frame on average."
    )
    global_burst_tiles: float = Field(
        16.0, gt=0.0, description="Global search budget: most tiles in one frame."
    )
    global_margin: float = Field(
        0.1,
        ge=0.0,
        le=1.0,
        description="Global search: every distinct placement must score this below the best.",
    )
    global_distinct: float = Field(
        1.0, gt=0.0, description="Global search: placements this far apart are distinct, m."
    )
    global_distinct_deg: float = Field(
        10.0, gt=0.0, le=180.0, description="Global search: or turned this much apart, deg."
    )
    consensus: LoopValidatorParams = Field(
        default_factory=_consensus_defaults, description="The loop validator's consensus."
    )
