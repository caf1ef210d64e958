"""The place index of one earlier map for the 2D relocalizer: polar images and the match grid.

:class:`PlaceIndex` holds, for one earlier map, the polar images (as FFTs over sectors) of its
places and the map's points as they were when the index was built; :func:`map_key` says when
the map has changed and its index must be rebuilt. The likelihood grid the matches run on is
not part of the index: :class:`PlaceGrids` builds it from the index's points when a search
needs it and keeps the grids in a least-recently-used cache of at most ``grid_cache_mb``
(a whole-map grid at 0.1 m costs 24 bytes a cell; freiburg-campus ends with 44 earlier maps
whose grids would hold about 430 MB). A grid is a function of its index's points and the grid
settings, so a rebuilt grid is the grid that was evicted, and a search gives the same result
whether its grid was cached or not. The grids have the pyramid levels the place match's window
needs (:func:`levels_for`); the wider searches on the same grid (the half-turn rival, the
global search's tiles) are exact with fewer levels (see
:mod:`slamrt_plugins.geometry.scan_matching`).
"""

from __future__ import annotations

import math
from collections import OrderedDict

import numpy as np

from slamrt.atlas import Atlas
from slamrt_plugins.geometry.lie import rigid_inverse, se2
from slamrt_plugins.geometry.scan_matching import LikelihoodGrid
from slamrt_plugins.loops.graph import neighbours, points_in_frame
from slamrt_plugins.relocalizer.descriptor import DescriptorParams, polar_image
from slamrt_plugins.relocalizer.planar_params import Relocalizer2DParams

MapKey = tuple[int, float]


class PlaceIndex:
    """Places (polar images, as FFTs over sectors) and the likelihood grid of one earlier map.

    A place is centred on a tracked pose of the map (a trajectory sample, one per
    ``place_spacing`` metres along each local map), not only on the anchors: a polar image
    changes fast with the centre, and a robot driving on old ground passes near some earlier
    pose but rarely within a metre of an anchor, which are ``distance`` apart (Intel, second
    session: the place within 1.5 m of the robot ranked 8th to 35th among the anchors, first
    or second among the tracked poses). The image of a place is its node's cloud (the local map
    and ``place_neighbours`` each side) seen from the sample's pose.
    """

    def __init__(self, atlas: Atlas, map_id: int, p: Relocalizer2DParams, key: MapKey) -> None:
        self.map_id = map_id
        self.key = key
        graph = atlas.graph
        d = DescriptorParams(p.descriptor_radius, p.descriptor_rings, p.descriptor_sectors)
        samples: dict[int, list[np.ndarray]] = {}
        for sample in atlas.trajectory:
            if sample.node_id in graph.nodes and graph.nodes[sample.node_id].map_id == map_id:
                kept = samples.setdefault(sample.node_id, [np.eye(4)])
                at = sample.relative_pose[:2, 3]
                if min(np.linalg.norm(k[:2, 3] - at) for k in kept) >= p.place_spacing:
                    kept.append(np.asarray(sample.relative_pose, dtype=float))
        images: list[np.ndarray] = []
        self.places: list[tuple[int, np.ndarray]] = []  # (node, pose of the place's centre)
        for k in sorted(k for k, n in graph.nodes.items() if n.map_id == map_id):
            cloud = points_in_frame(atlas, neighbours(graph, k, p.place_neighbours), k)
            for seen_from in samples.get(k, [np.eye(4)]):
                images.append(polar_image(moved(cloud, rigid_inverse(seen_from)), d))
                self.places.append((k, seen_from))
        stack = np.stack(images) if images else np.zeros((0, d.rings, d.sectors))
        self.spectra = np.fft.rfft(stack, axis=2)
        self.norms = np.sqrt((stack**2).sum(axis=(1, 2))) + 1e-9
        #: the map's points (x, y) when the index was built: what its match grid is built from
        self.points = np.ascontiguousarray(np.asarray(atlas.map_points(map_id), dtype=float)[:, :2])

    def rank(self, image: np.ndarray, count: int) -> list[tuple[float, int, np.ndarray]]:
        """The ``count`` best places as (similarity, node, pose of the query centre in the node).

        A node appears once, at its best place.
        """
        if not self.places:
            return []
        sectors = image.shape[1]
        spectrum = np.conj(np.fft.rfft(image, axis=1))[None]
        correlation = np.fft.irfft(self.spectra * spectrum, n=sectors, axis=2).sum(axis=1)
        shift = correlation.argmax(axis=1)
        score = correlation.max(axis=1) / (self.norms * (math.sqrt(float((image**2).sum())) + 1e-9))
        out: list[tuple[float, int, np.ndarray]] = []
        seen: set[int] = set()
        for i in np.argsort(-score):
            node, seen_from = self.places[i]
            if node in seen:
                continue
            seen.add(node)
            angle = 2 * math.pi * int(shift[i]) / sectors
            out.append((float(score[i]), node, seen_from @ se2(0.0, 0.0, angle)))
            if len(out) >= count:
                break
        return out


def levels_for(linear_window: float, resolution: float) -> int:
    """Pyramid levels a search of half-width ``linear_window`` uses at ``resolution``."""
    half = int(math.ceil(linear_window / resolution))
    return max(0, int(math.ceil(math.log2(2 * half + 1))))


class PlaceGrids:
    """The likelihood grids of the place indexes, least recently used first out when their
    pyramids exceed ``max_bytes`` (see the module docstring).

    The grid used last is always kept, also when it alone exceeds ``max_bytes``: the global
    search runs tile after tile on one map's grid.
    """

    def __init__(self, max_bytes: int, resolution: float, sigma: float, levels: int) -> None:
        self.max_bytes = max_bytes
        self.resolution, self.sigma, self.levels = resolution, sigma, levels
        self._grids: OrderedDict[tuple[int, MapKey], LikelihoodGrid] = OrderedDict()
        self.bytes = 0
        self.peak_bytes = 0
        self.built = 0
        self.reused = 0

    def get(self, index: PlaceIndex) -> LikelihoodGrid:
        """The match grid of ``index``, built from its points unless cached."""
        key = (index.map_id, index.key)
        grid = self._grids.get(key)
        if grid is not None:
            self._grids.move_to_end(key)
            self.reused += 1
            return grid
        self.drop(index.map_id)  # an older index of the map: replaced
        size = LikelihoodGrid.expected_nbytes(index.points, self.resolution, 1.0, self.levels)
        while self._grids and self.bytes + size > self.max_bytes:  # room made before the build
            _, old = self._grids.popitem(last=False)
            self.bytes -= old.nbytes
        grid = LikelihoodGrid(index.points, self.resolution, self.sigma, 1.0, self.levels)
        self.built += 1
        self._grids[key] = grid
        self.bytes += grid.nbytes
        self.peak_bytes = max(self.peak_bytes, self.bytes)
        return grid

    def drop(self, map_id: int) -> None:
        """Forget the grids of map ``map_id``."""
        for key in [k for k in self._grids if k[0] == map_id]:
            self.bytes -= self._grids.pop(key).nbytes

    def __len__(self) -> int:
        return len(self._grids)


def moved(points: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Points (N, 3) moved by a 4x4 pose."""
    return points[:, :3] @ pose[:3, :3].T + pose[:3, 3] if len(points) else points


def map_key(atlas: Atlas, map_id: int) -> MapKey:
    """What changes when a map changes: its node count and the sum of its node positions."""
    poses = [n.pose[:2, 3] for n in atlas.graph.nodes.values() if n.map_id == map_id]
    return len(poses), round(float(np.sum(poses)) if poses else 0.0, 3)
