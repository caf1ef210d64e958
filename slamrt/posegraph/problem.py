"""A pose graph as arrays: the state, residuals, analytic Jacobians and chi2 of every edge.

Two error conventions:

- ``"gtsam"`` (the default, what the optimizer minimises): ``e = Log(Z^-1 Xi^-1 Xj)``, the Lie
  logarithm, ordered (x, y, theta) in 2D and (rotation, translation) in 3D as gtsam's ``Pose3``.
  The 3D information is permuted from g2o's (translation, rotation) blocks to (rotation,
  translation), exactly as gtsam's ``readG2o`` does, so the rotation information of the file
  (given for the quaternion's vector part) applies to the rotation vector unchanged.
  ``chi2 = sum e^T Omega e = 2 * gtsam's NonlinearFactorGraph.error``.
- ``"g2o"``: g2o's own ``EDGE_SE2`` / ``EDGE_SE3:QUAT`` errors: the relative error's
  translation and angle (2D) or translation and quaternion vector part with w >= 0 (3D).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from slamrt.posegraph import se2, se3
from slamrt.posegraph.graph import EdgeKind, PoseGraph

_G2O_TO_GTSAM_3D = np.array([3, 4, 5, 0, 1, 2])


def components(graph: PoseGraph) -> list[list[int]]:
    """Node ids of each connected component, each sorted, ordered by their first id."""
    ids = sorted(graph.nodes)
    index = {k: n for n, k in enumerate(ids)}
    if not ids:
        return []
    i = np.array([index[e.source] for e in graph.edges], dtype=int)
    j = np.array([index[e.target] for e in graph.edges], dtype=int)
    adj = coo_matrix((np.ones(len(i)), (i, j)), shape=(len(ids), len(ids)))
    _, labels = connected_components(adj, directed=False)
    groups: dict[int, list[int]] = {}
    for n, lab in enumerate(labels):
        groups.setdefault(int(lab), []).append(ids[n])
    return sorted(groups.values(), key=lambda g: g[0])


@dataclass
class State:
    """Poses of all nodes: ``rot`` is theta (n,) in 2D or R (n, 3, 3) in 3D; ``t`` (n, dim)."""

    rot: np.ndarray
    t: np.ndarray
    errors: np.ndarray | None = None  # gtsam-convention errors, cached by Problem.residuals
    between: tuple[np.ndarray, np.ndarray] | None = None  # Xi^-1 Xj of every edge, cached too

    def copy(self) -> State:
        return State(self.rot.copy(), self.t.copy())

    def is_finite(self) -> bool:
        return bool(np.all(np.isfinite(self.rot)) and np.all(np.isfinite(self.t)))


class Problem:
    """The arrays of one graph; node order is sorted id order."""

    def __init__(self, graph: PoseGraph) -> None:
        self.dim = graph.dimension
        self.d = graph.dof
        self.ids = sorted(graph.nodes)
        self.index = {k: n for n, k in enumerate(self.ids)}
        edges = graph.edges
        self.i = np.array([self.index[e.source] for e in edges], dtype=int)
        self.j = np.array([self.index[e.target] for e in edges], dtype=int)
        self.loop = np.array([e.kind != EdgeKind.ODOMETRY for e in edges], dtype=bool)
        meas = np.stack([e.measurement for e in edges]) if edges else np.zeros((0, 4, 4))
        info = np.stack([e.information for e in edges]) if edges else np.zeros((0, self.d, self.d))
        self.info_g2o = info
        if self.dim == 2:
            self.z = State(*se2.from_matrices(meas))
            self.omega = info
        else:
            self.z = State(meas[:, :3, :3], meas[:, :3, 3])
            p = _G2O_TO_GTSAM_3D
            self.omega = info[:, p][:, :, p]
        self.anchors = self._anchors(graph)

    def _anchors(self, graph: PoseGraph) -> np.ndarray:
        out = []
        for comp in components(graph):
            fixed = [k for k in comp if k in graph.fixed]
            out += fixed or [comp[0]]
        return np.array(sorted(self.index[k] for k in out), dtype=int)

    def state_of(self, graph: PoseGraph) -> State:
        mats = np.stack([graph.nodes[k].pose for k in self.ids])
        if self.dim == 2:
            return State(*se2.from_matrices(mats))
        return State(se3.project_to_so3(mats[:, :3, :3]), mats[:, :3, 3].copy())

    def poses(self, state: State) -> dict[int, np.ndarray]:
        """4x4 pose matrices by node id."""
        n = len(self.ids)
        m = np.tile(np.eye(4), (n, 1, 1))
        if self.dim == 2:
            r = se2.rot(state.rot)
            m[:, :2, :2] = r
            m[:, :2, 3] = state.t
        else:
            m[:, :3, :3] = state.rot
            m[:, :3, 3] = state.t
        return {k: m[n] for n, k in enumerate(self.ids)}

    def _relative(self, s: State):
        """E = Z^-1 Xi^-1 Xj (rotation, translation) and Xij = Xi^-1 Xj."""
        i, j, z = self.i, self.j, self.z
        if self.dim == 2:
            th_ij, t_ij = se2.between(s.rot[i], s.t[i], s.rot[j], s.t[j])
            th_e, t_e = se2.between(z.rot, z.t, th_ij, t_ij)
            return (th_e, t_e), (th_ij, t_ij)
        ri_t = np.swapaxes(s.rot[i], 1, 2)
        r_ij = ri_t @ s.rot[j]
        t_ij = np.einsum("mab,mb->ma", ri_t, s.t[j] - s.t[i])
        zr_t = np.swapaxes(z.rot, 1, 2)
        r_e = zr_t @ r_ij
        t_e = np.einsum("mab,mb->ma", zr_t, t_ij - z.t)
        return (r_e, t_e), (r_ij, t_ij)

    def residuals(self, s: State) -> np.ndarray:
        """gtsam-convention errors (m, d); cached on ``s`` (states are not mutated)."""
        if s.errors is None:
            (re, te), s.between = self._relative(s)
            s.errors = se2.log(re, te) if self.dim == 2 else se3.se3_log(re, te)
        return s.errors

    def jacobian_factors(self, s: State) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Errors (m, d), ``Jr^-1(e)`` and ``Ad(Xij^-1)`` (m, d, d) of every edge.

        The Jacobians of the errors w.r.t. right perturbations of Xi and Xj are
        ``-Jr^-1(e) Ad(Xij^-1)`` and ``Jr^-1(e)``.
        """
        e = self.residuals(s)
        if s.between is None:  # errors given without their relative poses
            s.between = self._relative(s)[1]
        rij, tij = s.between
        if self.dim == 2:
            jinv = se2.right_jacobian_inv(e)
            inv_th = -rij
            adj = se2.adjoint(inv_th, -se2.rotate(inv_th, tij))
        else:
            jinv = se3.se3_right_jacobian_inv(e)
            rinv = np.swapaxes(rij, 1, 2)
            adj = se3.se3_adjoint(rinv, -np.einsum("mab,mb->ma", rinv, tij))
        return e, jinv, adj

    def linearize(self, s: State) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Errors (m, d) and their Jacobians (m, d, d) w.r.t. right perturbations of Xi, Xj."""
        e, jinv, adj = self.jacobian_factors(s)
        return e, -jinv @ adj, jinv

    def edge_chi2(self, s: State, convention: str = "gtsam") -> np.ndarray:
        """``e^T Omega e`` of every edge (m,) in the given convention."""
        if convention == "gtsam":
            e = self.residuals(s)
            return np.einsum("ma,mab,mb->m", e, self.omega, e)
        if convention != "g2o":
            raise ValueError(f"unknown convention {convention!r}; expected 'gtsam' or 'g2o'")
        (re, te), _ = self._relative(s)
        if self.dim == 2:
            e = np.concatenate([te, se2.wrap(re)[:, None]], axis=1)
        else:
            e = np.concatenate([te, se3.matrix_to_quat(re)[:, :3]], axis=1)
        return np.einsum("ma,mab,mb->m", e, self.info_g2o, e)

    def chi2(self, s: State, convention: str = "gtsam") -> float:
        """Total chi2 over all edges."""
        return float(np.sum(self.edge_chi2(s, convention)))

    def retract(self, s: State, delta: np.ndarray) -> State:
        """X <- X Exp(delta) for every node; ``delta`` is (n, d)."""
        if self.dim == 2:
            dth, dt = se2.exp(delta)
            return State(*se2.compose(s.rot, s.t, dth, dt))
        dr, dt = se3.se3_exp(delta)
        return State(s.rot @ dr, s.t + np.einsum("mab,mb->ma", s.rot, dt))


def graph_chi2(graph: PoseGraph, convention: str = "gtsam") -> float:
    """chi2 of a graph at its current node poses."""
    p = Problem(graph)
    return p.chi2(p.state_of(graph), convention)
