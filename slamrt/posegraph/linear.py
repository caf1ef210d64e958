"""Sparse normal equations of a pose graph: fixed sparsity pattern, fast refill, sparse solve.

The block pattern of ``H = J^T Omega J`` is computed once per problem; each iteration only refills
the CSC data array with ``np.bincount``, and the same matrix object is refilled for every solve.
Anchor (gauge) nodes have no variables. A fill-reducing ordering of the node graph (SuperLU's
symmetric minimum degree at block level, which gives less fill than a scalar ordering of the same
matrix) is built into the variable numbering once. With CHOLMOD (scikit-sparse importable, the
``sparse`` extra) the symbolic analysis of that ordered pattern is made once and every iteration
refactors numerically only: a supernodal factor for 6-dof blocks (3D graphs; CHOLMOD's own
choice made a simplicial one on torus3D, about 4x slower per factorisation) and a simplicial one
for 3-dof blocks (2D), where supernodes stay small. Without it SuperLU factors in natural
order with diagonal pivots (H is symmetric positive definite).
``SLAMRT_SPARSE_SOLVER=superlu`` in the environment forces SuperLU.
"""

from __future__ import annotations

import contextlib
import os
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
    """Assembles and solves ``(H + damping) dx = -b`` over the free nodes."""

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
        self._factor: Factor | None = None  # CHOLMOD's analysis of the pattern, made once
        self._h: csc_matrix | None = None
        vi, vj = var[i], var[j]
        self._pattern(vi, vj)
        self.grad_rows = [
            (vi[:, None] * d + np.arange(d)).ravel(),
            (vj[:, None] * d + np.arange(d)).ravel(),
        ]
        self.grad_keep = [np.repeat(vi >= 0, d), np.repeat(vj >= 0, d)]

    def _pattern(self, vi: np.ndarray, vj: np.ndarray) -> None:
        """CSC structure of H and the data slot of every Jacobian-product entry.

        Unique (row, column) node blocks are found once (4 per edge); inside a block column the
        blocks are sorted by row, so scalar entry (a, b) of block k of block column c sits at
        ``colptr[c * d + b] + k * d + a``.
        """
        d, nb = self.d, self.n // self.d
        bi = np.concatenate([vi, vi, vj, vj])
        bj = np.concatenate([vi, vj, vi, vj])
        ok = (bi >= 0) & (bj >= 0)
        self.keep = np.repeat(ok, d * d)
        keys, inv = np.unique(bj[ok] * max(nb, 1) + bi[ok], return_inverse=True)
        brow, bcol = keys % max(nb, 1), keys // max(nb, 1)
        count = np.bincount(bcol, minlength=nb)
        bstart = np.concatenate([[0], np.cumsum(count)])
        k_in_col = np.arange(keys.size) - bstart[bcol]
        col_len = np.repeat(count * d, d)  # entries per scalar column
        self.indptr = np.concatenate([[0], np.cumsum(col_len)]).astype(np.int32)
        # slots of every unique block's (a, b) entries, shape (blocks, d, d)
        aa, bb = np.arange(d)[:, None], np.arange(d)[None, :]
        base = self.indptr[:-1][bcol[:, None, None] * d + bb] + k_in_col[:, None, None] * d
        block_slots = base + aa
        self.nnz = int(self.indptr[-1])
        self.indices = np.empty(self.nnz, dtype=np.int32)
        self.indices[block_slots.ravel()] = np.broadcast_to(
            brow[:, None, None] * d + aa, block_slots.shape
        ).ravel()
        self.slot = block_slots[inv].ravel()
        diag = np.flatnonzero(brow == bcol)
        order = np.argsort(bcol[diag])
        self.diag_slot = block_slots[diag[order]][:, np.arange(d), np.arange(d)].ravel()

    def assemble(self, e: np.ndarray, ji: np.ndarray, jj: np.ndarray, omega: np.ndarray):
        """H data (CSC order) and gradient b = J^T Omega e over the free variables."""
        oji, ojj = omega @ ji, omega @ jj
        jit = np.swapaxes(ji, 1, 2)
        jjt = np.swapaxes(jj, 1, 2)
        hij = jit @ ojj
        blocks = [jit @ oji, hij, np.swapaxes(hij, 1, 2), jjt @ ojj]
        vals = np.concatenate([blk.ravel() for blk in blocks])[self.keep]
        data = np.bincount(self.slot, weights=vals, minlength=self.nnz)
        oe = np.einsum("mab,mb->ma", omega, e)
        b = np.zeros(self.n)
        for rows, keep, jac in zip(self.grad_rows, self.grad_keep, (jit, jjt), strict=True):
            g = np.einsum("mab,mb->ma", jac, oe).ravel()
            b += np.bincount(rows[keep], weights=g[keep], minlength=self.n)
        return data, b

    def solve(
        self, data: np.ndarray, b: np.ndarray, damping: float = 0.0, absolute: bool = False
    ) -> tuple[np.ndarray, float]:
        """Solve ``(H + damping * D) dx = -b``; D is diag(H), or the identity if ``absolute``.

        Returns the node increments (n_nodes, d) and the decrease of chi2 that the linearised
        model predicts for them (``-b.dx + damping * dx.D.dx``, for chi2 = sum e^T Omega e).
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
        try:
            if _cholmod is not None:
                if self._factor is None:
                    mode = "supernodal" if self.d >= 6 else "simplicial"
                    self._factor = _analyze(h, mode=mode, ordering_method="natural")
                self._factor.cholesky_inplace(h)
                x = self._factor(-b)
            else:
                x = splu(h, permc_spec="NATURAL", **_SUPERLU).solve(-b)
        except Exception as exc:  # noqa: BLE001 - SuperLU/CHOLMOD raise various types
            raise SingularSystem(str(exc)) from exc
        if not np.all(np.isfinite(x)):
            raise SingularSystem("non-finite solution")
        free = self.var >= 0
        out[free] = x.reshape(-1, self.d)[self.var[free]]
        predicted = float(-(b @ x) + damping * np.sum(scale * x * x))
        return out, predicted
