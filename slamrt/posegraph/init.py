"""Initial estimates for pose-graph optimization: chained odometry and chordal relaxation.

- ``odometry_poses``: compose measurements along a spanning tree grown from each component's
  anchor, odometry edges before loop closures (0-1 breadth-first search).
- ``chordal_state``: rotations first, by linear least squares on rotation-matrix entries
  (angle synchronisation on (cos, sin) in 2D; the chordal relaxation ``R_j = R_i R_ij`` in 3D),
  projected back onto the rotation group; then translations by linear least squares with those
  rotations fixed. Anchors keep their current poses, so the gauge is unchanged.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from scipy.sparse import coo_matrix, diags, identity

from slamrt.posegraph import se2, se3
from slamrt.posegraph.graph import EdgeKind, PoseGraph
from slamrt.posegraph.linear import factorized_spd
from slamrt.posegraph.problem import Problem, State, components


def odometry_poses(graph: PoseGraph) -> dict[int, np.ndarray]:
    """4x4 poses by chaining measurements from each component's anchor (kept where it is)."""
    adj: dict[int, list[tuple[int, int, np.ndarray]]] = {k: [] for k in graph.nodes}
    for e in graph.edges:
        cost = 0 if e.kind == EdgeKind.ODOMETRY else 1
        adj[e.source].append((cost, e.target, e.measurement))
        adj[e.target].append((cost, e.source, np.linalg.inv(e.measurement)))
    poses: dict[int, np.ndarray] = {}
    for comp in components(graph):
        fixed = [k for k in comp if k in graph.fixed]
        root = fixed[0] if fixed else comp[0]
        best = {root: 0}
        parent: dict[int, tuple[int, np.ndarray]] = {}
        queue = deque([root])
        done: set[int] = set()
        order: list[int] = []  # pop order: every node after its parent
        while queue:
            node = queue.popleft()
            if node in done:
                continue
            done.add(node)
            order.append(node)
            for cost, other, meas in adj[node]:
                d = best[node] + cost
                if other not in done and d < best.get(other, 1 << 60):
                    best[other] = d
                    parent[other] = (node, meas)
                    (queue.appendleft if cost == 0 else queue.append)(other)
        poses[root] = graph.nodes[root].pose.copy()
        for node in order[1:]:
            up, meas = parent[node]
            poses[node] = poses[up] @ meas
    return poses


def _least_squares(p: Problem, rows, cols, vals, consts, w, k: int, knowns):
    """Minimise sum_r w_r (sum_c A_rc x_c + const_r)^2 over the free nodes' ``k`` unknowns.

    ``cols`` index node * k + component; anchors' unknowns take their value from ``known``.
    One factorisation serves every (const, known) pair; returns one solution per pair.
    """
    var = np.full(len(p.ids), -1)
    free = np.setdiff1d(np.arange(len(p.ids)), p.anchors)
    var[free] = np.arange(free.size)
    node, comp = cols // k, cols % k
    ok = var[node] >= 0
    n_eq = consts[0].size
    a = coo_matrix(
        (vals[ok], (rows[ok], var[node[ok]] * k + comp[ok])), shape=(n_eq, free.size * k)
    ).tocsc()
    aw = (diags(w) @ a).tocsc()
    normal = (a.T @ aw).tocsc()
    normal = normal + identity(normal.shape[0], format="csc") * (1e-12 * normal.diagonal().max())
    solve = factorized_spd(normal.tocsc())
    out = []
    for const, known in zip(consts, knowns, strict=True):
        moved = vals[~ok] * known[node[~ok], comp[~ok]]
        c = const + np.bincount(rows[~ok], weights=moved, minlength=n_eq)
        x = known.copy()
        x[free] = solve(-(aw.T @ c)).reshape(free.size, k)
        out.append(x)
    return out


def chordal_state(p: Problem, start: State) -> State:
    """Chordal initialisation of ``p``; anchors keep their poses from ``start``."""
    m = p.i.size
    if p.dim == 2:
        kappa = np.maximum(p.omega[:, 2, 2], 1e-12)
        c, s = np.cos(p.z.rot), np.sin(p.z.rot)
        # [c_j, s_j] - R(theta_ij) [c_i, s_i] = 0: two equations per edge.
        r0, r1 = 2 * np.arange(m), 2 * np.arange(m) + 1
        rows = np.concatenate([r0, r1, r0, r0, r1, r1])
        cols = np.concatenate([2 * p.j, 2 * p.j + 1, 2 * p.i, 2 * p.i + 1, 2 * p.i, 2 * p.i + 1])
        vals = np.concatenate([np.ones(m), np.ones(m), -c, s, -s, -c])
        known = np.stack([np.cos(start.rot), np.sin(start.rot)], axis=1)
        (cs,) = _least_squares(
            p, rows, cols, vals, [np.zeros(2 * m)], np.repeat(kappa, 2), 2, [known]
        )
        theta = np.arctan2(cs[:, 1], cs[:, 0])
        rot_i = se2.rot(theta[p.i])
    else:
        omega_r = p.omega[:, :3, :3]
        kappa = 3.0 / np.maximum(np.trace(np.linalg.inv(omega_r), axis1=1, axis2=2), 1e-12)
        # Columns of R^T: c_j - R_ij^T c_i = 0, three equations per edge, same for each column.
        zt = np.swapaxes(p.z.rot, 1, 2)
        eq = 3 * np.arange(m)
        rows = [eq + a for a in range(3)]
        cols = [3 * p.j + a for a in range(3)]
        vals = [np.ones(m) for _ in range(3)]
        for a in range(3):
            for b in range(3):
                rows.append(eq + a)
                cols.append(3 * p.i + b)
                vals.append(-zt[:, a, b])
        rows, cols, vals = (np.concatenate(x) for x in (rows, cols, vals))
        # Column `col` of R^T is row `col` of R.
        knowns = [start.rot[:, col, :].copy() for col in range(3)]
        consts = [np.zeros(3 * m)] * 3
        sol = _least_squares(p, rows, cols, vals, consts, np.repeat(kappa, 3), 3, knowns)
        cols_r = np.stack(sol, axis=1)
        rot = se3.project_to_so3(cols_r)
        rot[p.anchors] = start.rot[p.anchors]
        theta, rot_i = rot, rot[p.i]
    # Translations: t_j - t_i = R_i t_ij, weighted by the translation information's scale.
    dim = p.dim
    om_t = p.omega[:, :2, :2] if dim == 2 else p.omega[:, 3:, 3:]
    tau = dim / np.maximum(np.trace(np.linalg.inv(om_t), axis1=1, axis2=2), 1e-12)
    rhs = -np.einsum("mab,mb->ma", rot_i, p.z.t).ravel()
    eq = np.arange(m)
    rows = np.concatenate([dim * eq + a for a in range(dim)] * 2)
    cols = np.concatenate([dim * p.j + a for a in range(dim)] + [dim * p.i + a for a in range(dim)])
    vals = np.concatenate([np.ones(dim * m), -np.ones(dim * m)])
    (t,) = _least_squares(p, rows, cols, vals, [rhs], np.repeat(tau, dim), dim, [start.t.copy()])
    if dim == 2:
        theta = theta.copy()
        theta[p.anchors] = start.rot[p.anchors]
    t[p.anchors] = start.t[p.anchors]
    return State(theta, t)
