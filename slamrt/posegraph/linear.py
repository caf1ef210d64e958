"""Sparse normal equations of a pose graph: fixed sparsity pattern, fast refill, sparse solve.

The block pattern of ``H = J^T Omega J`` is computed once per problem; each iteration only refills
the CSC data array with ``np.bincount``, and the same matrix object is refilled for every solve.
Anchor (gauge) nodes have no variables. A fill-reducing ordering of the node graph (SuperLU's
symmetric minimum degree at block level, which gives less fill than a scalar ordering of the same
matrix) is built into the variable numbering once. With CHOLMOD (scikit-sparse importable, the
``sparse`` extra) the symbolic analysis of that ordered pattern is made once and every iteration
refactors numerically only: a supernodal factor for 6-dof blocks (3D graphs; CHOLMOD's own
choice made a simplicial one on torus3D, about 4x slower per factorisation) and a simplicial one
for 3-dof blocks (2D), where supernodes stay small; only the lower triangle of H is stored,
the part CHOLMOD reads. Without it SuperLU factors the whole matrix in natural order with
diagonal pivots (H is symmetric positive definite). For 6-dof blocks a solve is first refined
by preconditioned conjugate gradients from a kept factorisation (see
:meth:`NormalEquations.solve`), since there a factorisation costs 20-35 such iterations.
``SLAMRT_SPARSE_SOLVER=superlu`` in the environment forces SuperLU.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.sparse import coo_matrix, csc_matrix
from scipy.sparse.linalg import splu

if TYPE_CHECKING:
    from sksparse.cholmod import Factor

try:  # optional: scikit-sparse builds against SuiteSparse, which pip cannot always provide
    from sksparse.cholmod import analyze as _analyze
    from sksparse.cholmod import cholesky as _cholmod
except Exception:  # noqa: BLE001 - any import failure means "not available"
    _cholmod = _analyze = None
if os.environ.get("SLAMRT_SPARSE_SOLVER", "").lower() == "superlu":  # force the fallback
    _cholmod = _analyze = None

_SUPERLU = {"diag_pivot_thresh": 0.0, "options": {"SymmetricMode": True}}
_CG_TOLERANCE = 1e-9  # relative residual of a solve refined from a kept factorisation
_CG_MAX_ITERATIONS = 20  # a factorisation costs 20-35 such iterations on the 3D graphs
_CG_PROBE = 3  # after this many iterations a refinement stops if its rate is too slow
_KEPT_FACTORS = 2
_TINY_DAMPING = 1e-30
_threads: list[Any] = []  # threadpoolctl's controller of the loaded BLAS / OpenMP, made once


def one_thread() -> contextlib.AbstractContextManager[Any]:
    """A context running BLAS and OpenMP on one thread (threadpoolctl, where importable).

    CHOLMOD's supernodal factor calls BLAS on many small dense blocks; a threaded BLAS spends
    more time starting and spinning its threads than it gains (sphere2500: 1.4-1.6 s of CPU for
    the whole optimization with OpenBLAS's 2 threads, 0.6 s with one, same iterations).
    :func:`slamrt.posegraph.optimize.optimize` runs inside it.
    """
    if not _threads:
        try:
            from threadpoolctl import (  # type: ignore[import-untyped, import-not-found, unused-ignore]
                ThreadpoolController,
            )
        except Exception:  # noqa: BLE001 - any import failure means "not available"
            _threads.append(None)
        else:
            _threads.append(ThreadpoolController())
    ctl = _threads[0]
    return contextlib.nullcontext() if ctl is None else ctl.limit(limits=1)


def solver_name() -> str:
    """The sparse factorisation in use: ``cholmod`` or ``superlu``."""
    return "cholmod" if _cholmod is not None else "superlu"


def factorized_spd(h: csc_matrix):
    """A solver ``b -> h^-1 b`` for a sparse symmetric positive definite matrix."""
    if _cholmod is not None:
        return _cholmod(h)
    return splu(h, permc_spec="MMD_AT_PLUS_A", **_SUPERLU).solve


def node_order(n: int, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """A fill-reducing rank (n,) of each of ``n`` nodes joined by edges ``a``-``b``."""
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    deg = np.bincount(np.r_[a, b], minlength=n).astype(float)
    m = coo_matrix(
        (
            np.r_[-np.ones(2 * a.size), deg + 1.0],
            (np.r_[a, b, np.arange(n)], np.r_[b, a, np.arange(n)]),
        ),
        shape=(n, n),
    ).tocsc()
    rank = np.empty(n, dtype=np.int64)
    rank[:] = splu(m, permc_spec="MMD_AT_PLUS_A", **_SUPERLU).perm_c
    return rank


class SingularSystem(Exception):
    """The damped normal equations could not be factored."""


class NormalEquations:
    """Assembles and solves ``(H + damping) dx = -b`` over the free nodes.

    With CHOLMOD, which reads only the lower triangle of a symmetric matrix, only that triangle
    is stored and filled; SuperLU gets the whole matrix.
    """

    def __init__(self, n_nodes: int, d: int, i: np.ndarray, j: np.ndarray, anchors: np.ndarray):
        self.d = d
        var = np.full(n_nodes, -1, dtype=np.int64)
        free = np.setdiff1d(np.arange(n_nodes), anchors)
        var[free] = np.arange(free.size)
        vi, vj = var[i], var[j]
        both = (vi >= 0) & (vj >= 0)
        var[free] = node_order(free.size, vi[both], vj[both])
        self.var = var
        self.n = free.size * d
        self.cholmod = _cholmod is not None  # the factorisation, fixed for this object's life
        self._factor: Factor | None = None  # CHOLMOD's analysis of the pattern, made once
        self._h: csc_matrix | None = None
        # 6-dof blocks: factorisations dominate, so solves are refined from kept factors
        self.refine = d >= 6
        self._kept: list[_Kept] = []
        self._uses = 0
        self._generation = 0  # counts assemblies: kept factorisations of the current H
        self._backoff = self._skip = 0
        self.factorizations = 0  # numeric factorisations made (counters for benches and tests)
        self.cg_iterations = 0  # preconditioned conjugate-gradient iterations made
        vi, vj = var[i], var[j]
        self._pattern(vi, vj, lower=self.cholmod)
        self.grad_rows = [
            (vi[:, None] * d + np.arange(d)).ravel(),
            (vj[:, None] * d + np.arange(d)).ravel(),
        ]
        self.grad_keep = [np.repeat(vi >= 0, d), np.repeat(vj >= 0, d)]
        # one slot per gradient entry of (Xi, Xj), in that order; anchors' entries go to bin n
        self.grad_slot = np.concatenate(
            [
                np.where(keep, rows, self.n)
                for rows, keep in zip(self.grad_rows, self.grad_keep, strict=True)
            ]
        )

    def _pattern(self, vi: np.ndarray, vj: np.ndarray, lower: bool) -> None:
        """CSC structure of H (or of its lower triangle) and the slot of every product entry.

        Unique (row, column) node blocks are found once (4 per edge); inside a block column the
        blocks are sorted by row, and the kept entries of a scalar column follow that order (a
        block's entries by row). Entries that are not stored (an anchor's, or the upper
        triangle's) get the slot ``nnz``, a bin that :meth:`assemble` drops.
        """
        d, nb = self.d, self.n // self.d
        bi = np.concatenate([vi, vi, vj, vj])
        bj = np.concatenate([vi, vj, vi, vj])
        ok = (bi >= 0) & (bj >= 0)
        if lower:
            ok &= bi >= bj
        keys, inv = np.unique(bj[ok] * max(nb, 1) + bi[ok], return_inverse=True)
        brow, bcol = keys % max(nb, 1), keys // max(nb, 1)
        aa, bb = np.arange(d)[:, None], np.arange(d)[None, :]
        kept = np.ones((keys.size, d, d), dtype=bool)
        if lower:  # a diagonal block keeps its lower half
            kept[brow == bcol] = aa >= bb
        per_block = kept.sum(axis=1)  # (blocks, d): stored entries of each scalar column
        count = np.bincount(bcol, minlength=nb)
        bstart = np.concatenate([[0], np.cumsum(count)])
        csum = np.concatenate([np.zeros((1, d), dtype=np.int64), np.cumsum(per_block, axis=0)])
        before = csum[:-1] - csum[bstart[bcol]]  # stored entries of earlier blocks, same column
        col_len = (csum[bstart[1:]] - csum[bstart[:-1]]).ravel()  # entries per scalar column
        self.indptr = np.concatenate([[0], np.cumsum(col_len)]).astype(np.int32)
        self.nnz = int(self.indptr[-1])
        within = np.cumsum(kept, axis=1) - 1  # rank of (a, b) among its block's column b
        base = self.indptr[:-1][bcol[:, None, None] * d + bb] + before[:, None, :]
        block_slots = np.where(kept, base + within, self.nnz)
        rows = np.empty(self.nnz + 1, dtype=np.int32)  # the last bin takes unstored entries
        rows[block_slots.ravel()] = np.broadcast_to(
            brow[:, None, None] * d + aa, block_slots.shape
        ).ravel()
        self.indices = rows[: self.nnz]
        slot = np.full((bi.size, d, d), self.nnz, dtype=np.int64)
        slot[ok] = block_slots[inv]
        self.slot = slot.ravel()
        diag = np.flatnonzero(brow == bcol)
        order = np.argsort(bcol[diag])
        self.diag_slot = block_slots[diag[order]][:, np.arange(d), np.arange(d)].ravel()

    def _scatter(self, vals: np.ndarray) -> np.ndarray:
        """H data (CSC order) from the products' entries in the order of ``slot``."""
        self._generation += 1
        return np.bincount(self.slot, weights=vals, minlength=self.nnz + 1)[: self.nnz]

    def assemble(self, e: np.ndarray, ji: np.ndarray, jj: np.ndarray, omega: np.ndarray):
        """H data (CSC order) and gradient b = J^T Omega e over the free variables."""
        oji, ojj = omega @ ji, omega @ jj
        jit = np.swapaxes(ji, 1, 2)
        jjt = np.swapaxes(jj, 1, 2)
        hij = jit @ ojj
        blocks = [jit @ oji, hij, np.swapaxes(hij, 1, 2), jjt @ ojj]
        data = self._scatter(np.concatenate([blk.ravel() for blk in blocks]))
        oe = np.einsum("mab,mb->ma", omega, e)
        b = np.zeros(self.n)
        for rows, keep, jac in zip(self.grad_rows, self.grad_keep, (jit, jjt), strict=True):
            g = np.einsum("mab,mb->ma", jac, oe).ravel()
            b += np.bincount(rows[keep], weights=g[keep], minlength=self.n)
        return data, b

    def assemble_factors(
        self, e: np.ndarray, jinv: np.ndarray, adj: np.ndarray, omega: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`assemble` for the Jacobians ``Ji = -jinv adj`` and ``Jj = jinv``.

        Planar blocks go through :meth:`assemble`. For 6-dof blocks the products share
        ``Hjj = jinv^T Omega jinv``: ``Hij = -adj^T Hjj``, ``Hii = -Hij adj``, ``bj = (Omega
        jinv)^T e`` and ``bi = -adj^T bj``, four batched products instead of seven.
        """
        if self.d != 6:
            return self.assemble(e, -jinv @ adj, jinv, omega)
        vals = np.empty((4,) + jinv.shape)
        oj = omega @ jinv
        np.matmul(np.swapaxes(jinv, 1, 2), oj, out=vals[3])
        adjt = np.swapaxes(adj, 1, 2)
        np.matmul(adjt, vals[3], out=vals[1])
        np.negative(vals[1], out=vals[1])
        np.matmul(vals[1], adj, out=vals[0])
        np.negative(vals[0], out=vals[0])
        vals[2] = np.swapaxes(vals[1], 1, 2)
        data = self._scatter(vals.ravel())
        g = np.empty((2,) + e.shape)
        np.matmul(np.swapaxes(oj, 1, 2), e[:, :, None], out=g[1][:, :, None])
        np.matmul(adjt, g[1][:, :, None], out=g[0][:, :, None])
        np.negative(g[0], out=g[0])
        b = np.bincount(self.grad_slot, weights=g.ravel(), minlength=self.n + 1)[: self.n]
        return data, b

    def solve(
        self, data: np.ndarray, b: np.ndarray, damping: float = 0.0, absolute: bool = False
    ) -> tuple[np.ndarray, float]:
        """Solve ``(H + damping * D) dx = -b``; D is diag(H), or the identity if ``absolute``.

        Returns the node increments (n_nodes, d) and the decrease of chi2 that the linearised
        model predicts for them (``-2 b.dx - dx.H.dx``, for chi2 = sum e^T Omega e; for an
        exact solution ``-b.dx + damping * dx.D.dx``).

        With ``refine`` (6-dof blocks) the system is first solved by conjugate gradients
        preconditioned with a kept factorisation of an earlier system (the one with the
        nearest damping), to a relative residual of ``_CG_TOLERANCE``; only when that does
        not converge within ``_CG_MAX_ITERATIONS`` (or, extrapolated from the first
        ``_CG_PROBE`` iterations, would not) is this system factored. Up to ``_KEPT_FACTORS``
        factorisations are kept, so the two damping values of Levenberg-Marquardt's rejected
        and accepted steps each keep their own.
        """
        out = np.zeros((self.var.size, self.d))
        if self.n == 0:
            return out, 0.0
        if self._h is None:  # one matrix object for every solve: only its data changes
            self._h = csc_matrix(
                (np.zeros(self.nnz), self.indices, self.indptr), shape=(self.n, self.n)
            )
        h = self._h
        np.copyto(h.data, data)
        scale = np.ones(self.n) if absolute else np.maximum(data[self.diag_slot], 1e-9)
        if damping > 0:
            h.data[self.diag_slot] += damping * scale
        self._uses += 1
        x, correction = None, 0.0
        near = self._preconditioner(damping, absolute) if self.refine else None
        if near is not None:
            near.used = self._uses
            refined = self._conjugate_gradients(h, -b, near.apply)
            if near.generation != self._generation:  # back off from stale factorisations
                self._backoff = 0 if refined is not None else min(2 * self._backoff + 1, 7)
                self._skip = self._backoff
            if refined is not None:
                x, correction = refined
        if x is None:
            try:
                x = self._factored(h, damping, absolute)(-b)
            except Exception as exc:  # noqa: BLE001 - SuperLU/CHOLMOD raise various types
                raise SingularSystem(str(exc)) from exc
        if not np.all(np.isfinite(x)):
            raise SingularSystem("non-finite solution")
        free = self.var >= 0
        out[free] = x.reshape(-1, self.d)[self.var[free]]
        predicted = float(-(b @ x) + damping * np.sum(scale * x * x))
        return out, predicted + correction

    def _preconditioner(self, damping: float, absolute: bool) -> _Kept | None:
        """The kept factorisation to refine from, or None to factor this system.

        One of the current H (the last assembly) with the nearest damping (log scale), else one
        of an earlier H, unless refinements from earlier ones failed lately (after ``k``
        failures in a row the next ``2^k - 1`` such systems, at most 7, are factored).
        """
        level = np.log10(max(damping, _TINY_DAMPING))
        same = [k for k in self._kept if k.absolute == absolute]
        current = [k for k in same if k.generation == self._generation]
        if not current:
            if self._skip > 0:
                self._skip -= 1
                return None
            current = same
        if not current:
            return None
        return min(current, key=lambda k: (abs(k.level - level), -k.used))

    def _factored(
        self, h: csc_matrix, damping: float, absolute: bool
    ) -> Callable[[np.ndarray], np.ndarray]:
        """Factor ``h``; with ``refine`` keep the factorisation, in place of one with the
        same damping or else of the least recently used."""
        self.factorizations += 1
        if self.cholmod:
            assert _analyze is not None, "CHOLMOD was importable when this object was made"
            if self._factor is None:
                mode = "supernodal" if self.d >= 6 else "simplicial"
                self._factor = _analyze(h, mode=mode, ordering_method="natural")
            if not self.refine:
                self._factor.cholesky_inplace(h)
                return self._factor
        elif not self.refine:
            return splu(h, permc_spec="NATURAL", **_SUPERLU).solve
        level = np.log10(max(damping, _TINY_DAMPING))
        like = [k for k in self._kept if k.absolute == absolute and abs(k.level - level) < 0.5]
        if like:
            slot = like[0]
        elif len(self._kept) >= _KEPT_FACTORS:
            slot = min(self._kept, key=lambda k: k.used)
        else:
            factor = None if self._factor is None else self._factor.copy()
            slot = _Kept(level, absolute, self._uses, self._generation, factor, _no_solve)
            self._kept.append(slot)
        slot.level, slot.absolute, slot.used = level, absolute, self._uses
        slot.generation = self._generation
        if slot.factor is not None:
            slot.factor.cholesky_inplace(h)
            slot.apply = slot.factor
        else:
            slot.apply = splu(h, permc_spec="NATURAL", **_SUPERLU).solve
        return slot.apply

    def _conjugate_gradients(
        self, h: csc_matrix, rhs: np.ndarray, precondition: Callable[[np.ndarray], np.ndarray]
    ) -> tuple[np.ndarray, float] | None:
        """``h^-1 rhs`` by preconditioned conjugate gradients, with ``r.x`` of the residual.

        None when the relative residual does not reach ``_CG_TOLERANCE`` in
        ``_CG_MAX_ITERATIONS`` iterations, or when after ``_CG_PROBE`` iterations its
        geometric rate would not reach it.
        """
        if self.cholmod:  # h holds the lower triangle: H v = L v + L^T v - diag(H) v
            upper, diag = h.T, h.data[self.diag_slot]

            def product(v: np.ndarray) -> np.ndarray:
                return h @ v + upper @ v - diag * v
        else:

            def product(v: np.ndarray) -> np.ndarray:
                return h @ v

        norm = float(np.linalg.norm(rhs))
        stop = _CG_TOLERANCE * norm
        probe = norm * _CG_TOLERANCE ** (_CG_PROBE / _CG_MAX_ITERATIONS)
        x = np.zeros_like(rhs)
        r = rhs.copy()
        z = precondition(r)
        p = z.copy()
        rz = float(r @ z)
        for k in range(1, _CG_MAX_ITERATIONS + 1):
            q = product(p)
            pq = float(p @ q)
            if not (pq > 0 and np.isfinite(pq)):
                return None
            alpha = rz / pq
            x += alpha * p
            r -= alpha * q
            self.cg_iterations += 1
            res = float(np.linalg.norm(r))
            if res <= stop:
                return x, float(r @ x)
            if k == _CG_PROBE and res > probe:
                return None
            z = precondition(r)
            rz, rz_old = float(r @ z), rz
            p = z + (rz / rz_old) * p
        return None


def _no_solve(b: np.ndarray) -> np.ndarray:
    raise SingularSystem("no factorisation made yet")


@dataclass
class _Kept:
    """A kept factorisation: its damping (log10), damping kind, last use, H and solver."""

    level: float
    absolute: bool
    used: int
    generation: int  # the assembly of H it factors (plus damping)
    factor: Factor | None  # CHOLMOD's factor object (None with SuperLU)
    apply: Callable[[np.ndarray], np.ndarray]
