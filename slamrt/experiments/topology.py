"""Topological correctness of an atlas against the ground truth of a simulated run.

An atlas is **topologically correct** when all of the following hold (parameters in
:class:`TopologyParams`, defaults in brackets):

1. **It has a map**: at least one graph node.
2. **Each map is rigid-consistent with the truth**: every connected map (a ``map_id`` of the
   atlas: its nodes share one frame) is aligned to the world by one rigid motion, the SE(2)
   Umeyama fit of its trajectory samples' positions to the true positions at the same times
   (matched to within ``time_tolerance`` [0.06 s]; when the samples barely move, the rotation is
   the mean heading difference). After that alignment **every node** of the map lies within
   ``node_translation`` [0.5 m] and ``node_rotation_deg`` [10 deg] of the true sensor pose at
   the node's time. A drifted part, or two places merged in the wrong relative pose, puts nodes
   off.
3. **No map overlaps itself inconsistently**: for every two nodes of one map that are within
   ``pair_radius`` [2 m] of each other in the map or in the world (the same place), their
   relative pose in the map differs from their true relative pose by at most
   ``pair_translation`` [0.5 m] and ``pair_rotation_deg`` [10 deg]. This is local: a wrong merge
   that draws the corridor by door C on top of the corridor by door B fails here even when the
   global fit absorbs it. Two *unmerged* maps are in frames of their own: they claim no
   relative pose, so they may overlap (each is judged by itself; being split is incomplete, not
   wrong).
4. **Most map points are on a true wall**: after its map's alignment, at least ``wall_share``
   [90 %] of the map points of each map lie within ``wall_distance`` [0.3 m] of a wall segment of
   the world (3D maps: points more than ``floor_margin`` [0.15 m] above the floor only).

Correct is not complete: ``coverage`` (reported, not judged) is the share of the run's frames
that have a trajectory sample in the atlas; a chart that stops mapping at the first failure can
keep a correct but small map.

Ground truth is used here only, for evaluation, after a run; no component ever sees it.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from slamrt.atlas import Atlas


@dataclass(frozen=True)
class TopologyParams:
    """Thresholds of topological correctness (see the module docstring)."""

    node_translation: float = 0.5
    node_rotation_deg: float = 10.0
    pair_radius: float = 2.0
    pair_translation: float = 0.5
    pair_rotation_deg: float = 10.0
    wall_distance: float = 0.3
    wall_share: float = 0.9
    time_tolerance: float = 0.06
    floor_margin: float = 0.15
    max_points: int = 20000


@dataclass(frozen=True)
class GroundTruth:
    """The truth of a simulated run: sensor poses (x, y, heading) by time, and the walls."""

    times: np.ndarray  # (T,) sorted
    poses: np.ndarray  # (T, 3): x, y, heading
    segments: np.ndarray  # (S, 4): x0, y0, x1, y1
    height: float = 0.0  # sensor height above the floor (3D)

    def at(self, times: np.ndarray, tolerance: float) -> tuple[np.ndarray, np.ndarray]:
        """True poses (K, 3) at ``times`` (nearest sample) and which times had one (K,)."""
        times = np.asarray(times, dtype=float)
        if len(self.times) == 0:
            return np.zeros((len(times), 3)), np.zeros(len(times), bool)
        j = np.clip(np.searchsorted(self.times, times), 1, len(self.times) - 1)
        left = self.times[j - 1]
        j = np.where(np.abs(times - left) <= np.abs(self.times[j] - times), j - 1, j)
        if len(self.times) == 1:
            j = np.zeros(len(times), int)
        ok = np.abs(self.times[j] - times) <= tolerance
        return self.poses[j], ok


@dataclass
class MapCheck:
    """The verdict on one connected map of the atlas."""

    map_id: int
    nodes: int
    samples: int
    alignment: list[float] = field(default_factory=list)  # x, y, heading: map -> world
    max_node_error_m: float = 0.0
    max_node_error_deg: float = 0.0
    bad_nodes: int = 0
    bad_pairs: int = 0
    points: int = 0
    wall_share: float = 1.0
    ok: bool = True


@dataclass
class TopologyResult:
    """The verdict on an atlas: ``correct`` and why not (``reasons``), per map."""

    correct: bool
    maps: list[MapCheck] = field(default_factory=list)
    reasons: list[str] = field(default_factory=list)
    coverage: float = 0.0  # share of the true frames with a trajectory sample in the atlas

    def to_dict(self) -> dict[str, Any]:
        return {"correct": self.correct, "reasons": self.reasons, "coverage": self.coverage,
                "maps": [asdict(m) for m in self.maps]}  # fmt: skip


def _wrap(a: np.ndarray | float) -> Any:
    return np.arctan2(np.sin(a), np.cos(a))


def _planar(poses: np.ndarray) -> np.ndarray:
    """(N, 4, 4) -> (N, 3) x, y, heading."""
    poses = np.asarray(poses, dtype=float).reshape(-1, 4, 4)
    return np.column_stack(
        [poses[:, 0, 3], poses[:, 1, 3], np.arctan2(poses[:, 1, 0], poses[:, 0, 0])]
    )


def align_se2(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """The SE(2) motion (x, y, heading) taking ``source`` poses (N, 3) onto ``target`` (N, 3).

    Umeyama (least squares, no scale) on the positions; when the positions spread less than
    0.1 m, the rotation is the circular mean of the heading differences.
    """
    p, q = source[:, :2], target[:, :2]
    mp, mq = p.mean(axis=0), q.mean(axis=0)
    cov = (q - mq).T @ (p - mp) / len(p)
    if len(p) < 2 or np.sqrt(np.trace((p - mp).T @ (p - mp)) / len(p)) < 0.1:
        d = _wrap(target[:, 2] - source[:, 2])
        theta = math.atan2(float(np.sin(d).mean()), float(np.cos(d).mean()))
    else:
        u, _, vt = np.linalg.svd(cov)
        s = np.diag([1.0, np.sign(np.linalg.det(u @ vt)) or 1.0])
        r = u @ s @ vt
        theta = math.atan2(r[1, 0], r[0, 0])
    c, s_ = math.cos(theta), math.sin(theta)
    t = mq - np.array([[c, -s_], [s_, c]]) @ mp
    return np.array([t[0], t[1], theta])


def apply_se2(motion: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """``motion`` (x, y, heading) applied to poses (N, 3)."""
    c, s = math.cos(motion[2]), math.sin(motion[2])
    xy = poses[:, :2] @ np.array([[c, s], [-s, c]]) + motion[:2]
    return np.column_stack([xy, _wrap(poses[:, 2] + motion[2])])


def apply_points(motion: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``motion`` applied to points (N, 2+) (only x, y used)."""
    c, s = math.cos(motion[2]), math.sin(motion[2])
    return points[:, :2] @ np.array([[c, s], [-s, c]]) + motion[:2]


def wall_distances(points: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """Distance of each point (N, 2) to the nearest segment (S, 4)."""
    out = np.full(len(points), np.inf)
    if len(segments) == 0 or len(points) == 0:
        return out
    a, b = segments[:, :2], segments[:, 2:4]
    ab = b - a
    length2 = np.maximum((ab**2).sum(axis=1), 1e-12)
    for start in range(0, len(points), 2000):
        p = points[start : start + 2000, None, :]
        t = np.clip(((p - a) * ab).sum(axis=2) / length2, 0.0, 1.0)
        d = np.linalg.norm(p - (a + t[..., None] * ab), axis=2)
        out[start : start + 2000] = d.min(axis=1)
    return out


def _relative(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pose b in a's frame for all pairs: (N, N, 3)."""
    d = b[None, :, :2] - a[:, None, :2]
    c, s = np.cos(a[:, 2])[:, None], np.sin(a[:, 2])[:, None]
    x = c * d[..., 0] + s * d[..., 1]
    y = -s * d[..., 0] + c * d[..., 1]
    return np.stack([x, y, _wrap(b[None, :, 2] - a[:, None, 2])], axis=-1)


def _check_map(atlas: Atlas, map_id: int, truth: GroundTruth, p: TopologyParams) -> MapCheck:
    nodes = [n for n in atlas.graph.nodes.values() if n.map_id == map_id]
    node_est = _planar(np.array([n.pose for n in nodes]))
    node_true, node_has = truth.at(np.array([n.timestamp for n in nodes]), p.time_tolerance)
    times, poses = atlas.trajectory_poses(map_id)
    sample_est = _planar(poses)
    sample_true, sample_has = truth.at(times, p.time_tolerance)
    check = MapCheck(map_id, len(nodes), int(sample_has.sum()))
    if sample_has.sum() >= 1:
        motion = align_se2(sample_est[sample_has], sample_true[sample_has])
    elif node_has.any():
        motion = align_se2(node_est[node_has], node_true[node_has])
    else:
        check.ok = False
        check.bad_nodes = len(nodes)
        return check
    check.alignment = [float(v) for v in motion]
    aligned = apply_se2(motion, node_est)
    err_t = np.linalg.norm(aligned[:, :2] - node_true[:, :2], axis=1)
    err_r = np.degrees(np.abs(_wrap(aligned[:, 2] - node_true[:, 2])))
    bad = ~node_has | (err_t > p.node_translation) | (err_r > p.node_rotation_deg)
    check.bad_nodes = int(bad.sum())
    if node_has.any():
        check.max_node_error_m = float(err_t[node_has].max())
        check.max_node_error_deg = float(err_r[node_has].max())
    if len(nodes) > 1 and node_has.all():
        rel_est, rel_true = _relative(node_est, node_est), _relative(node_true, node_true)
        near = (np.linalg.norm(rel_est[..., :2], axis=2) < p.pair_radius) | (
            np.linalg.norm(rel_true[..., :2], axis=2) < p.pair_radius
        )
        diff = rel_est - rel_true
        wrong = (np.linalg.norm(diff[..., :2], axis=2) > p.pair_translation) | (
            np.degrees(np.abs(_wrap(diff[..., 2]))) > p.pair_rotation_deg
        )
        check.bad_pairs = int(np.triu(near & wrong, 1).sum())
    points = atlas.map_points(map_id)
    if atlas.dimension == 3 and len(points):
        points = points[points[:, 2] + truth.height > p.floor_margin]
    if len(points) > p.max_points:
        points = points[np.linspace(0, len(points) - 1, p.max_points).astype(int)]
    check.points = len(points)
    if len(points):
        d = wall_distances(apply_points(motion, points), truth.segments)
        check.wall_share = float((d <= p.wall_distance).mean())
    check.ok = check.bad_nodes == 0 and check.bad_pairs == 0 and check.wall_share >= p.wall_share
    return check


def topological_check(
    atlas: Atlas, truth: GroundTruth, params: TopologyParams | None = None
) -> TopologyResult:
    """Whether ``atlas`` is topologically correct against ``truth`` (module docstring)."""
    p = params or TopologyParams()
    map_ids = atlas.map_ids()
    if not map_ids:
        return TopologyResult(False, [], ["the atlas has no map (no graph node)"])
    result = TopologyResult(True)
    for map_id in map_ids:
        check = _check_map(atlas, map_id, truth, p)
        result.maps.append(check)
        if check.bad_nodes:
            result.reasons.append(
                f"map {map_id}: {check.bad_nodes} of {check.nodes} nodes off their true pose "
                f"(max {check.max_node_error_m:.2f} m, {check.max_node_error_deg:.1f} deg)"
            )
        if check.bad_pairs:
            result.reasons.append(
                f"map {map_id}: {check.bad_pairs} pairs of nearby nodes in a wrong relative pose"
            )
        if check.wall_share < p.wall_share:
            result.reasons.append(
                f"map {map_id}: only {100 * check.wall_share:.0f}% of {check.points} points "
                f"within {p.wall_distance} m of a wall"
            )
    result.correct = all(m.ok for m in result.maps)
    if len(truth.times) and atlas.trajectory:
        stamps = np.array([sample.timestamp for sample in atlas.trajectory])
        _, has = truth.at(stamps, p.time_tolerance)
        result.coverage = round(min(1.0, len(np.unique(stamps[has])) / len(truth.times)), 4)
    return result
