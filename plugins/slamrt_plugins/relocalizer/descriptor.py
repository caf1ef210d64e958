"""Place descriptors for 2D global localization: a polar occupancy image and its ring key.

A place is the cloud around a graph node (its local map and its neighbours', in the node's
frame). :func:`polar_image` bins the points within ``radius`` of the node into ``rings`` x
``sectors`` cells (binary occupancy, as Scan Context does with heights); its *ring key*, the
occupied share of each ring, does not change when the place is rotated, so a query is ranked
against every stored place by ring-key distance first (one vectorized pass), and the short list
is compared by the best circular shift of the sectors, which also estimates the rotation
between the two places. Matching then only has to search a small window around that guess.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class DescriptorParams:
    """The polar binning: ``rings`` rings over ``radius`` metres, ``sectors`` angular sectors."""

    radius: float = 12.0
    rings: int = 24
    sectors: int = 72


def polar_image(points: np.ndarray, params: DescriptorParams) -> np.ndarray:
    """Binary occupancy (rings, sectors) of points (N, 2+) around the origin of their frame."""
    xy = np.asarray(points, dtype=float)[:, :2]
    image = np.zeros((params.rings, params.sectors), dtype=np.float32)
    if len(xy) == 0:
        return image
    r = np.hypot(xy[:, 0], xy[:, 1])
    keep = (r < params.radius) & (r > 0.2)
    ring = (r[keep] / params.radius * params.rings).astype(int)
    angle = np.arctan2(xy[keep, 1], xy[keep, 0])
    sector = ((angle + math.pi) / (2 * math.pi) * params.sectors).astype(int) % params.sectors
    image[ring, sector] = 1.0
    return image


def ring_key(image: np.ndarray) -> np.ndarray:
    """The occupied share of each ring: invariant to rotations of the place."""
    return image.mean(axis=1)


def best_shift(query: np.ndarray, target: np.ndarray, count: int = 2) -> list[tuple[float, float]]:
    """The ``count`` best rotations of ``query`` onto ``target`` as (similarity, angle rad).

    Similarity is the cosine between the images with the query's sectors shifted (circular
    cross-correlation over sectors, by FFT); the angle rotates the query's frame into the
    target's.
    """
    sectors = query.shape[1]
    spectrum = np.fft.rfft(target, axis=1) * np.conj(np.fft.rfft(query, axis=1))
    correlation = np.fft.irfft(spectrum, n=sectors, axis=1).sum(axis=0)
    norm = math.sqrt(float((query**2).sum()) * float((target**2).sum())) or 1.0
    order = np.argsort(-correlation)
    out: list[tuple[float, float]] = []
    for shift in order:
        angle = 2 * math.pi * int(shift) / sectors
        if any(abs(math.remainder(angle - a, 2 * math.pi)) < 2 * math.pi / 12 for _, a in out):
            continue  # a neighbour of a shift already kept
        out.append((float(correlation[shift]) / norm, math.remainder(angle, 2 * math.pi)))
        if len(out) >= count:
            break
    return out


@dataclass
class Place:
    """A stored place: the node it is centred on, its map, its image and ring key."""

    node_id: int
    map_id: int
    image: np.ndarray
    key: np.ndarray


def rank(query_key: np.ndarray, places: list[Place], count: int) -> list[Place]:
    """The ``count`` places whose ring keys are nearest the query's (L1 distance)."""
    if not places:
        return []
    keys = np.stack([p.key for p in places])
    distance = np.abs(keys - query_key).sum(axis=1)
    order = np.argsort(distance)[:count]
    return [places[i] for i in order]
