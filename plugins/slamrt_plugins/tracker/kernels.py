"""Compiled (numba) loops of the tracker's 2D refinement and checks.

The tracker's per-frame work on a planar scan is a few hundred points at a time: numpy's cost
there is its per-call overhead, not the arithmetic. These kernels do the same arithmetic in one
compiled loop each:

* :func:`grid_build` / :func:`grid_nearest`: the nearest point within a radius, on points
  sorted by their square cell (edge: the radius) of a dense grid over their bounding box: a
  query looks at the 3 x 3 cells around it, three runs of consecutive points. The same
  neighbour as a KD-tree (the nearest, strictly within the radius) at a fraction of the cost
  of building one on every frame (a counting sort).
* :func:`line_moments`: the normals and flatness of :func:`~slamrt_plugins.tracker.line_refine.
  line_normals` from the neighbour indices.
* :func:`scan_lines`, :func:`window_grid`: the line points of a scan and the window's grid
  (:meth:`~slamrt_plugins.tracker.line_refine.LineWindow.add`).
* :func:`refine_steps`, :func:`refine_pose`: the Gauss-Newton steps of
  :meth:`~slamrt_plugins.tracker.line_refine.LineWindow.refine` with its correspondence
  queries, and the whole refinement (the prior along weak directions, the pose).
* :func:`voxel_rows_2d`, :func:`check_2d`: the 2D check grid's table and the checks' inlier
  count and information (:mod:`slamrt_plugins.tracker.voxel_stats`,
  :mod:`slamrt_plugins.tracker.checks`).
* :func:`within_range`: the tracker's range filter.
* :func:`range_image`, :func:`conflict_2d`, :func:`conflict_at`: the free-space check
  (:mod:`slamrt_plugins.tracker.free_space`).

Sums run in another order than numpy's (BLAS) ones: results agree to rounding (about 1e-15
relative). ``cache=True`` keeps the machine code beside the module; :func:`warm_up` compiles (or
loads) every kernel, so that the first frame does not.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_MAX_CELLS = 1 << 22  # a window grid's cells at most (its cells grow beyond)


@njit(cache=True, nogil=True)
def grid_build(points: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A dense grid over the bounding box of ``points`` (M, 2) for :func:`grid_nearest`.

    Square cells of edge at least ``radius`` (larger when the box would need more than
    ``_MAX_CELLS``); the points sorted by cell (a counting sort, stable).

    Returns:
        ``(order, starts, frame)``: the points' order, the start of each cell's run in that
        order (cells row by row in x, then y; one more entry at the end), and ``(x0, y0,
        1 / cell, nx, ny)``.
    """
    count = points.shape[0]
    x0 = y0 = math.inf
    x1 = y1 = -math.inf
    for i in range(count):
        x0, x1 = min(x0, points[i, 0]), max(x1, points[i, 0])
        y0, y1 = min(y0, points[i, 1]), max(y1, points[i, 1])
    if count == 0:
        x0 = y0 = x1 = y1 = 0.0
    cell = radius
    while ((x1 - x0) / cell + 1.0) * ((y1 - y0) / cell + 1.0) > _MAX_CELLS:
        cell *= 2.0
    inverse = 1.0 / cell
    nx = int((x1 - x0) * inverse) + 1
    ny = int((y1 - y0) * inverse) + 1
    starts = np.zeros(nx * ny + 1, dtype=np.int64)
    cells = np.empty(count, dtype=np.int64)
    for i in range(count):
        ix = min(int((points[i, 0] - x0) * inverse), nx - 1)
        iy = min(int((points[i, 1] - y0) * inverse), ny - 1)
        cells[i] = ix * ny + iy
        starts[cells[i] + 1] += 1
    for c in range(nx * ny):
        starts[c + 1] += starts[c]
    fill = starts[:-1].copy()
    order = np.empty(count, dtype=np.int64)
    for i in range(count):
        order[fill[cells[i]]] = i
        fill[cells[i]] += 1
    frame = np.array((x0, y0, inverse, float(nx), float(ny)))
    return order, starts, frame


@njit(cache=True, nogil=True)
def _nearest(
    starts: np.ndarray, frame: np.ndarray, points: np.ndarray, qx: float, qy: float, bound2: float
) -> int:
    x0, y0, inverse = frame[0], frame[1], frame[2]
    nx, ny = int(frame[3]), int(frame[4])
    fx, fy = (qx - x0) * inverse, (qy - y0) * inverse
    if not (fx >= -1.0 and fy >= -1.0 and fx < nx + 1.0 and fy < ny + 1.0):  # NaN too
        return -1
    ix, iy = int(math.floor(fx)), int(math.floor(fy))
    low_y, high_y = max(iy - 1, 0), min(iy + 1, ny - 1)
    best, best_d2 = -1, bound2
    if low_y > high_y:
        return best
    for cx in range(max(ix - 1, 0), min(ix + 1, nx - 1) + 1):
        row = cx * ny
        for j in range(starts[row + low_y], starts[row + high_y + 1]):
            ex = points[j, 0] - qx
            ey = points[j, 1] - qy
            d2 = ex * ex + ey * ey
            if d2 < best_d2:
                best, best_d2 = j, d2
    return best


@njit(cache=True, nogil=True)
def grid_nearest(
    starts: np.ndarray, frame: np.ndarray, points: np.ndarray, queries: np.ndarray, radius: float
) -> np.ndarray:
    """Index into ``points`` (sorted by :func:`grid_build`, whose ``starts`` and ``frame``
    these are, with cells of at least ``radius``) of each query's nearest point strictly
    within ``radius``, -1 where there is none."""
    out = np.empty(queries.shape[0], dtype=np.int64)
    bound2 = radius * radius
    for i in range(queries.shape[0]):
        out[i] = _nearest(starts, frame, points, queries[i, 0], queries[i, 1], bound2)
    return out


@njit(cache=True, nogil=True)
def line_moments(points: np.ndarray, index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals (N, 2) and flatness (N) of ``points`` (N, 2) from the indices (N, k) of
    each point's ``k`` nearest points (see ``line_refine.line_normals``)."""
    count, k = index.shape
    normals = np.empty((count, 2))
    flatness = np.empty(count)
    for n in range(count):
        sx = sy = sxx = sxy = syy = 0.0
        for j in range(k):
            u = points[index[n, j], 0]
            v = points[index[n, j], 1]
            sx += u
            sy += v
            sxx += u * u
            sxy += u * v
            syy += v * v
        mx, my = sx / k, sy / k
        a = sxx - k * mx * mx
        b = sxy - k * mx * my
        c = syy - k * my * my
        diff = a - c
        half = math.sqrt(diff * diff + 4.0 * b * b)
        small, large = 0.5 * (a + c - half), 0.5 * (a + c + half)
        cosine = diff / half if half > 0.0 else 1.0
        nx = math.sqrt(max(0.5 * (1.0 - cosine), 0.0))
        normals[n, 0] = -nx if b > 0.0 else nx
        normals[n, 1] = math.sqrt(max(0.5 * (1.0 + cosine), 0.0))
        flatness[n] = max(small, 0.0) / max(large, 1e-12)
    return normals, flatness


@njit(cache=True, nogil=True)
def smallest_eigenvalue_sym3(a: float, b: float, c: float, d: float, e: float, f: float) -> float:
    """Smallest eigenvalue of ``[[a, b, c], [b, d, e], [c, e, f]]`` (trigonometric method)."""
    off = b * b + c * c + e * e
    q = (a + d + f) / 3.0
    p2 = (a - q) ** 2 + (d - q) ** 2 + (f - q) ** 2 + 2.0 * off
    if p2 <= 1e-30:
        return q
    p = math.sqrt(p2 / 6.0)
    a, d, f = (a - q) / p, (d - q) / p, (f - q) / p
    b, c, e = b / p, c / p, e / p
    half_det = 0.5 * (a * (d * f - e * e) - b * (b * f - e * c) + c * (b * e - d * c))
    phi = math.acos(min(1.0, max(-1.0, half_det))) / 3.0
    return q + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0)


@njit(cache=True, nogil=True)
def _eigenvector(h: np.ndarray, value: float, out: np.ndarray) -> bool:
    """Unit eigenvector of the symmetric 3x3 ``h`` for the single eigenvalue ``value``: the
    longest cross product of two rows of ``h - value I``; False when that is (nearly) zero
    (a double eigenvalue)."""
    m = h.copy()
    for i in range(3):
        m[i, i] -= value
    best, best_norm, scale = -1, 0.0, 0.0
    cross = np.empty((3, 3))
    for k in range(3):
        a, b = (0, 1) if k == 0 else ((0, 2) if k == 1 else (1, 2))
        cross[k, 0] = m[a, 1] * m[b, 2] - m[a, 2] * m[b, 1]
        cross[k, 1] = m[a, 2] * m[b, 0] - m[a, 0] * m[b, 2]
        cross[k, 2] = m[a, 0] * m[b, 1] - m[a, 1] * m[b, 0]
        norm = cross[k, 0] ** 2 + cross[k, 1] ** 2 + cross[k, 2] ** 2
        if norm > best_norm:
            best, best_norm = k, norm
    for i in range(3):
        for j in range(3):
            scale += m[i, j] * m[i, j]
    if best < 0 or best_norm <= 1e-16 * scale * scale:
        return False
    length = math.sqrt(best_norm)
    for i in range(3):
        out[i] = cross[best, i] / length
    return True


@njit(cache=True, nogil=True)
def _solve_3x3(h: np.ndarray, g: np.ndarray, step: np.ndarray) -> None:
    """``step = h^-1 g`` by Cramer's rule with the cofactors of the symmetric ``h``."""
    a, b, c, d, e, f = h[0, 0], h[0, 1], h[0, 2], h[1, 1], h[1, 2], h[2, 2]
    c00, c01, c02 = d * f - e * e, c * e - b * f, b * e - c * d
    c11, c12, c22 = a * f - c * c, b * c - a * e, a * d - b * b
    inverse_det = 1.0 / (a * c00 + b * c01 + c * c02)
    step[0] = (c00 * g[0] + c01 * g[1] + c02 * g[2]) * inverse_det
    step[1] = (c01 * g[0] + c11 * g[1] + c12 * g[2]) * inverse_det
    step[2] = (c02 * g[0] + c12 * g[1] + c22 * g[2]) * inverse_det


@njit(cache=True, nogil=True)
def _solve(h: np.ndarray, g: np.ndarray, matched: int, floor: float, step: np.ndarray) -> bool:
    """``step = H^-1 g`` on the directions whose eigenvalue of ``H / matched`` exceeds
    ``floor`` (solution remapping); False when none does. Closed forms: Cramer's rule when all
    do (the usual case); with one weak direction ``w``, ``H + (l1 - l0) w w^T`` (``w`` lifted
    to the next eigenvalue) solved for ``g`` without its ``w`` part; with one strong direction
    ``v``, ``v (v . g) / l``. An eigendecomposition where an eigenvalue is a double one."""
    a, b, c, d, e, f = h[0, 0], h[0, 1], h[0, 2], h[1, 1], h[1, 2], h[2, 2]
    limit = floor * matched
    q = (a + d + f) / 3.0
    p2 = (a - q) ** 2 + (d - q) ** 2 + (f - q) ** 2 + 2.0 * (b * b + c * c + e * e)
    if p2 > 1e-30:
        p = math.sqrt(p2 / 6.0)
        ba, bd, bf, bb, bc, be = (a - q) / p, (d - q) / p, (f - q) / p, b / p, c / p, e / p
        half_det = 0.5 * (ba * (bd * bf - be * be) - bb * (bb * bf - be * bc))
        half_det += 0.5 * bc * (bb * be - bd * bc)
        phi = math.acos(min(1.0, max(-1.0, half_det))) / 3.0
        large = q + 2.0 * p * math.cos(phi)
        small = q + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0)
        middle = 3.0 * q - large - small
    else:
        large = small = middle = q
    if small > limit:
        _solve_3x3(h, g, step)
        return True
    if large <= limit:
        return False
    axis = np.empty(3)
    if middle > limit:  # one weak direction
        if _eigenvector(h, small, axis):
            along = axis[0] * g[0] + axis[1] * g[1] + axis[2] * g[2]
            lifted = h.copy()
            for i in range(3):
                for j in range(3):
                    lifted[i, j] += (middle - small) * axis[i] * axis[j]
            _solve_3x3(lifted, g - along * axis, step)
            back = axis[0] * step[0] + axis[1] * step[1] + axis[2] * step[2]
            for i in range(3):
                step[i] -= back * axis[i]
            return True
    elif _eigenvector(h, large, axis):  # one strong direction
        along = (axis[0] * g[0] + axis[1] * g[1] + axis[2] * g[2]) / large
        for i in range(3):
            step[i] = axis[i] * along
        return True
    values, vectors = np.linalg.eigh(h * (1.0 / matched))
    strong = False
    step[:] = 0.0
    for i in range(3):
        if values[i] > floor:
            strong = True
            along = 0.0
            for r in range(3):
                along += vectors[r, i] * g[r]
            along /= values[i] * matched
            for r in range(3):
                step[r] += vectors[r, i] * along
    return strong


@njit(cache=True, nogil=True)
def refine_steps(
    body: np.ndarray,
    starts: np.ndarray,
    frame: np.ndarray,
    points: np.ndarray,
    lines: np.ndarray,
    start: np.ndarray,
    radius: float,
    huber: float,
    floor: float,
    iterations: int,
    reuse: int,
    tolerance_t: float,
    tolerance_r: float,
    min_matched: int,
    information: np.ndarray,
) -> tuple[int, float, float, float, int, float]:
    """The Gauss-Newton loop of ``LineWindow.refine`` from ``start`` (x, y, yaw).

    ``body`` (N, 2): the points in the body frame; ``starts``, ``frame``, ``points``,
    ``lines``: the window sorted by :func:`grid_build` (with ``radius``), ``lines`` per point
    (n_x, n_y, n . q).
    Writes ``J^T W J / matched`` of the last query's first step into ``information``.

    Returns:
        ``(status, x, y, yaw, matched, rms)``: status 0 done, 1 fewer than ``min_matched``
        points matched, 2 no direction constrained (both: the start stands).
    """
    count = body.shape[0]
    x, y, theta = start[0], start[1], start[2]
    bound2 = radius * radius
    features = np.empty((count, 5))
    normal = np.zeros((4, 4))
    hessian = np.empty((3, 3))
    gradient = np.empty(3)
    step = np.empty(3)
    row = np.empty(4)
    matched, rms = 0, math.inf
    steps = 0
    while steps < iterations:
        c, s = math.cos(theta), math.sin(theta)
        matched = 0
        for i in range(count):
            px, py = body[i, 0], body[i, 1]
            j = _nearest(starts, frame, points, px * c - py * s + x, px * s + py * c + y, bound2)
            if j < 0:
                continue
            nx, ny = lines[j, 0], lines[j, 1]
            features[matched, 0] = nx
            features[matched, 1] = ny
            features[matched, 2] = nx * px + ny * py
            features[matched, 3] = ny * px - nx * py
            features[matched, 4] = lines[j, 2]
            matched += 1
        if matched < min_matched:
            return 1, start[0], start[1], start[2], matched, math.inf
        for k in range(reuse):
            c, s = math.cos(theta), math.sin(theta)
            normal[:] = 0.0
            for i in range(matched):
                f = features[i]
                residual = f[0] * x + f[1] * y + f[2] * c + f[3] * s - f[4]
                row[0], row[1] = f[0], f[1]
                row[2] = f[2] * -s + f[3] * c
                row[3] = residual
                weight = huber / max(abs(residual), huber)
                for r in range(4):
                    wr = weight * row[r]
                    for q in range(r, 4):
                        normal[r, q] += wr * row[q]
            for r in range(3):
                gradient[r] = normal[r, 3]
                for q in range(3):
                    hessian[r, q] = normal[r, q] if q >= r else normal[q, r]
            if not _solve(hessian, gradient, matched, floor, step):
                return 2, start[0], start[1], start[2], 0, math.inf
            if k == 0:
                rms = math.sqrt(max(normal[3, 3], 0.0) / matched)
                for r in range(3):
                    for q in range(3):
                        information[r, q] = hessian[r, q] / matched
            x, y, theta = x - step[0], y - step[1], theta - step[2]
            steps += 1
            if abs(step[0]) + abs(step[1]) < tolerance_t and abs(step[2]) < tolerance_r:
                steps = iterations
                break
            if steps >= iterations:
                break
    return 0, x, y, theta, matched, rms


@njit(cache=True, nogil=True)
def _prior_along_weak(
    information: np.ndarray, floor: float, now: np.ndarray, prior: np.ndarray
) -> None:
    """``now`` (x, y, yaw), in place, with its components along the directions of
    ``information`` whose eigenvalue is at most ``floor`` replaced by those of ``prior``
    (4x4); see ``line_refine._prior_along_weak``."""
    h = information
    smallest = smallest_eigenvalue_sym3(h[0, 0], h[0, 1], h[0, 2], h[1, 1], h[1, 2], h[2, 2])
    if smallest > floor + 1e-9 * (abs(h[0, 0]) + abs(h[1, 1]) + abs(h[2, 2])):
        return  # no weak direction (clear of the floor by more than rounding)
    values, vectors = np.linalg.eigh(information)
    d = np.empty(3)
    d[0] = now[0] - prior[0, 3]
    d[1] = now[1] - prior[1, 3]
    turn = now[2] - math.atan2(prior[1, 0], prior[0, 0])
    d[2] = math.atan2(math.sin(turn), math.cos(turn))
    for i in range(3):
        if values[i] <= floor:
            along = vectors[0, i] * d[0] + vectors[1, i] * d[1] + vectors[2, i] * d[2]
            for r in range(3):
                now[r] -= vectors[r, i] * along


@njit(cache=True, nogil=True)
def refine_pose(
    body: np.ndarray,
    starts: np.ndarray,
    frame: np.ndarray,
    points: np.ndarray,
    lines: np.ndarray,
    pose: np.ndarray,
    prior: np.ndarray,
    use_prior: bool,
    radius: float,
    huber: float,
    floor: float,
    iterations: int,
    reuse: int,
    tolerance_t: float,
    tolerance_r: float,
    min_matched: int,
    out: np.ndarray,
    information: np.ndarray,
) -> tuple[int, int, float]:
    """``LineWindow.refine`` in one call: :func:`refine_steps` from ``pose`` (4x4), then
    (``use_prior``) the weak directions from ``prior`` (4x4); writes the refined pose into
    ``out`` (4x4; a planar correction of ``pose`` about z) and the information, body frame,
    into ``information``. Returns ``(status, matched, rms)`` (:func:`refine_steps`; on a
    status other than 0, ``out`` is ``pose`` and ``information`` zero)."""
    yaw0 = math.atan2(pose[1, 0], pose[0, 0])
    start = np.empty(3)
    start[0], start[1], start[2] = pose[0, 3], pose[1, 3], yaw0
    world = np.zeros((3, 3))
    status, x, y, theta, matched, rms = refine_steps(
        body,
        starts,
        frame,
        points,
        lines,
        start,
        radius,
        huber,
        floor,
        iterations,
        reuse,
        tolerance_t,
        tolerance_r,
        min_matched,
        world,
    )
    out[:] = pose
    if status:
        information[:] = 0.0
        return status, matched, math.inf
    if use_prior:
        start[0], start[1], start[2] = x, y, theta
        _prior_along_weak(world, floor, start, prior)
        x, y, theta = start[0], start[1], start[2]
    dc, ds = math.cos(theta - yaw0), math.sin(theta - yaw0)
    for j in range(3):
        a, b = pose[0, j], pose[1, j]
        out[0, j] = dc * a - ds * b
        out[1, j] = ds * a + dc * b
    out[0, 3], out[1, 3] = x, y
    # into the body frame: rotate the translation block by the final heading
    c, s = math.cos(theta), math.sin(theta)
    rotation = np.eye(3)
    rotation[0, 0], rotation[0, 1], rotation[1, 0], rotation[1, 1] = c, -s, s, c
    information[:] = rotation.T @ world @ rotation
    return 0, matched, rms


@njit(cache=True, nogil=True)
def nearest_k(points: np.ndarray, k: int) -> np.ndarray:
    """Indices (N, k) of each point's ``k`` nearest points of ``points`` (N, 2, N >= k),
    itself included, nearest first (exact, as a KD-tree query): on a :func:`grid_build` grid
    with about 4 points a cell on average, rings of cells around the point are searched until
    the ``k``-th distance so far is within the searched square."""
    count = points.shape[0]
    out = np.empty((count, k), dtype=np.int64)
    if count == 0:
        return out
    x0 = y0 = math.inf
    x1 = y1 = -math.inf
    for i in range(count):
        x0, x1 = min(x0, points[i, 0]), max(x1, points[i, 0])
        y0, y1 = min(y0, points[i, 1]), max(y1, points[i, 1])
    extent = max(x1 - x0, y1 - y0, 1e-9)
    cell = max(extent * 8.0 / count, 1e-9)
    order, starts, frame = grid_build(points, cell)
    inverse, nx, ny = frame[2], int(frame[3]), int(frame[4])
    cell = 1.0 / inverse
    best_d = np.empty(k)
    best_i = np.empty(k, dtype=np.int64)
    for i in range(count):
        qx, qy = points[i, 0], points[i, 1]
        fx, fy = (qx - x0) * inverse, (qy - y0) * inverse
        ix, iy = min(int(fx), nx - 1), min(int(fy), ny - 1)
        filled = 0
        ring = 0
        while True:
            for cx in range(max(ix - ring, 0), min(ix + ring, nx - 1) + 1):
                edge = cx == ix - ring or cx == ix + ring
                cy = max(iy - ring, 0)
                while cy <= min(iy + ring, ny - 1):
                    if not edge and cy != iy - ring and cy != iy + ring:
                        cy = iy + ring  # inside the ring: searched already
                        continue
                    c = cx * ny + cy
                    for r in range(starts[c], starts[c + 1]):
                        j = order[r]
                        ex, ey = points[j, 0] - qx, points[j, 1] - qy
                        d = ex * ex + ey * ey
                        if filled < k:
                            slot = filled
                            filled += 1
                        elif d < best_d[k - 1]:
                            slot = k - 1
                        else:
                            continue
                        while slot > 0 and best_d[slot - 1] > d:  # keep the list sorted
                            best_d[slot] = best_d[slot - 1]
                            best_i[slot] = best_i[slot - 1]
                            slot -= 1
                        best_d[slot] = d
                        best_i[slot] = j
                    cy += 1
            covered = ix - ring <= 0 and iy - ring <= 0 and ix + ring >= nx - 1
            if covered and iy + ring >= ny - 1:
                break
            if filled == k:
                # distance from the point to the edge of the searched square
                margin = min(fx - (ix - ring), (ix + ring + 1) - fx)
                margin = min(margin, min(fy - (iy - ring), (iy + ring + 1) - fy)) * cell
                if best_d[k - 1] <= margin * margin:
                    break
            ring += 1
        for m in range(k):
            out[i, m] = best_i[m]
    return out


@njit(cache=True, nogil=True)
def scan_lines(
    points: np.ndarray, neighbours: int, max_flatness: float
) -> tuple[np.ndarray, np.ndarray]:
    """The line points of a scan (N, >=2; z ignored) and per point (normal x, normal y,
    normal . point): those whose ``neighbours`` nearest points are flatter than
    ``max_flatness`` (``line_refine.line_normals``; fewer than 3 points: none)."""
    count = points.shape[0]
    xy = np.ascontiguousarray(points[:, :2])
    if count < 3:  # no neighbourhood: flatness 1, a zero normal
        if max_flatness >= 1.0:
            return xy.copy(), np.zeros((count, 3))
        return np.zeros((0, 2)), np.zeros((0, 3))
    normals, flatness = line_moments(xy, nearest_k(xy, min(neighbours, count)))
    kept = 0
    for i in range(count):
        if flatness[i] <= max_flatness:
            kept += 1
    out_points = np.empty((kept, 2))
    lines = np.empty((kept, 3))
    j = 0
    for i in range(count):
        if flatness[i] <= max_flatness:
            out_points[j, 0], out_points[j, 1] = xy[i, 0], xy[i, 1]
            lines[j, 0], lines[j, 1] = normals[i, 0], normals[i, 1]
            lines[j, 2] = normals[i, 0] * xy[i, 0] + normals[i, 1] * xy[i, 1]
            j += 1
    return out_points, lines


@njit(cache=True, nogil=True)
def window_grid(
    points: np.ndarray, lines: np.ndarray, radius: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``points`` (M, 2) and ``lines`` (M, 3) in :func:`grid_build`'s order, with its
    ``starts`` and ``frame``."""
    order, starts, frame = grid_build(points, radius)
    sorted_points = np.empty_like(points)
    sorted_lines = np.empty_like(lines)
    for r in range(order.shape[0]):
        sorted_points[r] = points[order[r]]
        sorted_lines[r] = lines[order[r]]
    return sorted_points, sorted_lines, starts, frame


@njit(cache=True, nogil=True)
def voxel_table_2d(
    points: np.ndarray, voxel_size: float, noise: float, max_planarity: float
) -> tuple[np.ndarray, np.ndarray]:
    """Sorted voxel keys and table rows (``VoxelStats``' 2D layout: mean 2, inverse
    regularised covariance xx xy yy, normal 2, planar flag) of ``points`` (N, >=2).

    Keys are ``VoxelStats._key``'s: the two int32 cells read as one little-endian int64."""
    count = points.shape[0]
    inverse = 1.0 / voxel_size
    keys = np.empty(count, dtype=np.int64)
    for i in range(count):
        ix = np.int64(np.int32(math.floor(points[i, 0] * inverse)))
        iy = np.int64(np.int32(math.floor(points[i, 1] * inverse)))
        keys[i] = (iy << 32) | (ix & 0xFFFFFFFF)
    order = np.argsort(keys, kind="mergesort")
    voxels = 0
    for r in range(count):
        if r == 0 or keys[order[r]] != keys[order[r - 1]]:
            voxels += 1
    out_keys = np.empty(voxels, dtype=np.int64)
    sums = np.zeros((voxels, 6))
    v = -1
    for r in range(count):
        i = order[r]
        if r == 0 or keys[i] != keys[order[r - 1]]:
            v += 1
            out_keys[v] = keys[i]
        x, y = points[i, 0], points[i, 1]
        sums[v, 0] += 1.0
        sums[v, 1] += x
        sums[v, 2] += y
        sums[v, 3] += x * x
        sums[v, 4] += x * y
        sums[v, 5] += y * y
    table = np.empty((voxels, 8))
    for v in range(voxels):
        n = sums[v, 0]
        mx, my = sums[v, 1] / n, sums[v, 2] / n
        share = 1.0 / n
        a = sums[v, 3] * share - mx * mx
        b = sums[v, 4] * share - mx * my
        c = sums[v, 5] * share - my * my
        ra, rc = a + noise, c + noise
        scale = 1.0 / (ra * rc - b * b)
        table[v, 0], table[v, 1] = mx, my
        table[v, 2] = rc * scale
        table[v, 3] = -b * scale
        table[v, 4] = ra * scale
        mid, diff = a + c, a - c
        half = math.sqrt(diff * diff + 4.0 * b * b)
        angle = 0.5 * math.atan2(2.0 * b, diff) + 0.5 * math.pi
        table[v, 5] = math.cos(angle)
        table[v, 6] = math.sin(angle)
        planarity = max(mid - half, 0.0) / max(mid + half, 1e-12)
        table[v, 7] = 1.0 if (n >= 2 and planarity <= max_planarity) else 0.0
    return out_keys, table


@njit(cache=True, nogil=True)
def check_2d(
    source: np.ndarray,
    pose: np.ndarray,
    keys: np.ndarray,
    table: np.ndarray,
    voxel_size: float,
    max_squared: float,
    information: np.ndarray,
) -> tuple[int, int, int]:
    """The 2D checks' measurements of ``source`` (N, >=2, body frame) at ``pose`` (4x4) on a
    :func:`voxel_table_2d` grid: ``(hits, inliers, used)``, the points in an occupied voxel,
    those within ``max_squared`` (Mahalanobis, squared) of its points, and those of them on a
    planar voxel; ``information`` gets their point-to-line ``J^T J`` (not normalised, body
    frame, (x, y, yaw))."""
    inverse = 1.0 / voxel_size
    r00, r01, r10, r11 = pose[0, 0], pose[0, 1], pose[1, 0], pose[1, 1]
    r02, r12, tx, ty = pose[0, 2], pose[1, 2], pose[0, 3], pose[1, 3]
    information[:] = 0.0
    hits = inliers = used = 0
    last = keys.shape[0] - 1
    for i in range(source.shape[0]):
        px, py, pz = source[i, 0], source[i, 1], source[i, 2]
        x = px * r00 + py * r01 + pz * r02 + tx
        y = px * r10 + py * r11 + pz * r12 + ty
        ix = np.int64(np.int32(math.floor(x * inverse)))
        iy = np.int64(np.int32(math.floor(y * inverse)))
        key = (iy << 32) | (ix & 0xFFFFFFFF)
        pos = min(np.searchsorted(keys, key), last)
        if last < 0 or keys[pos] != key:
            continue
        hits += 1
        row = table[pos]
        ox, oy = x - row[0], y - row[1]
        if row[2] * ox * ox + 2.0 * row[3] * ox * oy + row[4] * oy * oy > max_squared:
            continue
        inliers += 1
        if not row[7] > 0.0:
            continue
        used += 1
        nx = row[5] * r00 + row[6] * r10  # the normal in the body frame
        ny = row[5] * r01 + row[6] * r11
        jy = px * ny - py * nx
        information[0, 0] += nx * nx
        information[0, 1] += nx * ny
        information[0, 2] += nx * jy
        information[1, 1] += ny * ny
        information[1, 2] += ny * jy
        information[2, 2] += jy * jy
    information[1, 0] = information[0, 1]
    information[2, 0] = information[0, 2]
    information[2, 1] = information[1, 2]
    return hits, inliers, used


@njit(cache=True, nogil=True)
def _bearing_bin(x: float, y: float, scale: float, bins: int) -> int:
    index = int(math.atan2(y, x) * scale) % bins  # truncated toward zero, as numpy's astype
    return index + bins if index < 0 else index


@njit(cache=True, nogil=True)
def range_image(points: np.ndarray, scale: float, bins: int) -> np.ndarray:
    """``free_space.RangeImage``'s ranges: the nearest return per bearing bin of ``points``
    (N, >=2), widened by a bin on either side (the circle wraps), 0 where no return is."""
    image = np.full(bins + 2, np.inf)
    for i in range(points.shape[0]):
        x, y = points[i, 0], points[i, 1]
        b = _bearing_bin(x, y, scale, bins) + 1
        image[b] = min(image[b], math.hypot(x, y))
    image[0], image[bins + 1] = image[bins], image[1]
    out = np.empty(bins)
    for b in range(bins):
        value = min(min(image[b], image[b + 1]), image[b + 2])
        out[b] = 0.0 if math.isinf(value) else value
    return out


@njit(cache=True, nogil=True)
def conflict_2d(
    previous_points: np.ndarray,
    previous_ranges: np.ndarray,
    current_points: np.ndarray,
    current_ranges: np.ndarray,
    relative: np.ndarray,
    scale: float,
    bins: int,
    margin: float,
    margin_rate: float,
) -> float:
    """``free_space.conflict``: the larger share of either scan's points (N, 2) seen through
    by the other's range image, ``relative`` the current sensor's pose in the previous one's
    frame."""
    r00, r01, r10, r11 = relative[0, 0], relative[0, 1], relative[1, 0], relative[1, 1]
    tx, ty = relative[0, 3], relative[1, 3]
    stretch = 1.0 + margin_rate
    forward = 0
    for i in range(current_points.shape[0]):
        px, py = current_points[i, 0], current_points[i, 1]
        x = px * r00 + py * r01 + tx
        y = px * r10 + py * r11 + ty
        if math.hypot(x, y) * stretch < previous_ranges[_bearing_bin(x, y, scale, bins)] - margin:
            forward += 1
    backward = 0
    for i in range(previous_points.shape[0]):
        px, py = previous_points[i, 0] - tx, previous_points[i, 1] - ty
        x = px * r00 + py * r10
        y = px * r01 + py * r11
        if math.hypot(x, y) * stretch < current_ranges[_bearing_bin(x, y, scale, bins)] - margin:
            backward += 1
    return max(forward / current_points.shape[0], backward / previous_points.shape[0])


@njit(cache=True, nogil=True)
def conflict_at(
    previous_points: np.ndarray,
    previous_ranges: np.ndarray,
    previous_pose: np.ndarray,
    current_points: np.ndarray,
    current_ranges: np.ndarray,
    pose: np.ndarray,
    scale: float,
    bins: int,
    margin: float,
    margin_rate: float,
) -> float:
    """:func:`conflict_2d` of two scans taken at ``previous_pose`` and ``pose`` (4x4 rigid
    poses in one frame): the relative pose ``previous_pose^-1 pose`` made here."""
    relative = np.eye(4)
    for i in range(3):
        for j in range(3):
            value = 0.0
            for r in range(3):
                value += previous_pose[r, i] * pose[r, j]
            relative[i, j] = value
        offset = 0.0
        for r in range(3):
            offset += previous_pose[r, i] * (pose[r, 3] - previous_pose[r, 3])
        relative[i, 3] = offset
    return conflict_2d(
        previous_points,
        previous_ranges,
        current_points,
        current_ranges,
        relative,
        scale,
        bins,
        margin,
        margin_rate,
    )


@njit(cache=True, nogil=True)
def within_range(points: np.ndarray, low: float, high: float) -> np.ndarray:
    """The points (N, 3) with ``low < |p| < high``, in order (``points`` itself when all
    are)."""
    count = points.shape[0]
    low2, high2 = low * low, high * high
    keep = np.empty(count, dtype=np.bool_)
    kept = 0
    for i in range(count):
        x, y, z = points[i, 0], points[i, 1], points[i, 2]
        squared = x * x + y * y + z * z
        keep[i] = squared < high2 and squared > low2
        kept += keep[i]
    if kept == count:
        return points
    out = np.empty((kept, 3))
    j = 0
    for i in range(count):
        if keep[i]:
            out[j] = points[i]
            j += 1
    return out


_warm: list[bool] = []


def warm_up() -> None:
    """Compile (or load from the cache) every kernel on a tiny input, once per process."""
    if _warm:
        return
    _warm.append(True)
    rng = np.random.default_rng(0)
    points = rng.uniform(-1.0, 1.0, (12, 2))
    order, starts, frame = grid_build(points, 0.3)
    sorted_points = np.ascontiguousarray(points[order])
    grid_nearest(starts, frame, sorted_points, points, 0.3)
    normals, _ = line_moments(points, np.zeros((12, 3), dtype=np.int64))
    lines = np.empty((12, 3))
    lines[:, :2] = normals
    lines[:, 2] = 0.0
    refine_steps(
        points,
        starts,
        frame,
        sorted_points,
        lines,
        np.zeros(3),
        0.3,
        0.05,
        0.02,
        2,
        1,
        1e-3,
        1e-4,
        1,
        np.zeros((3, 3)),
    )
    refine_pose(
        points,
        starts,
        frame,
        sorted_points,
        lines,
        np.eye(4),
        np.eye(4),
        True,
        0.3,
        0.05,
        0.02,
        2,
        1,
        1e-3,
        1e-4,
        1,
        np.eye(4),
        np.zeros((3, 3)),
    )
    nearest_k(points, 3)
    kept, kept_lines = scan_lines(np.zeros((12, 3)) + np.c_[points, points[:, :1]], 6, 0.1)
    window_grid(kept, kept_lines, 0.3)
    cloud = np.zeros((12, 3))
    cloud[:, :2] = points
    voxel_keys, table = voxel_table_2d(cloud, 0.3, 0.01, 0.2)
    check_2d(cloud, np.eye(4), voxel_keys, table, 0.3, 9.0, np.zeros((3, 3)))
    within_range(cloud, 0.1, 1.0)
    image = range_image(points, 57.0, 360)
    conflict_2d(points, image, points, image, np.eye(4), 57.0, 360, 0.3, 0.05)
    conflict_at(points, image, np.eye(4), points, image, np.eye(4), 57.0, 360, 0.3, 0.05)
