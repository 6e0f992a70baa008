"""The block pattern and AIJ layout of the octree's Newton matrix
(:meth:`mpmx.octree_system.OctreeStepSystem._build_pattern`): compiled (numba) kernels, each
with its numpy twin (``tests/test_octree_system.py`` checks them against each other)."""
from __future__ import annotations

import numpy as np

from mpmx.compiled import _njit


@_njit
def _incidence(f, cliques, clique_ptr):
    """(f + 1,) CSR pointer and the cliques holding each node (each clique once per entry)."""
    ptr = np.zeros(f + 1, dtype=np.int64)
    for i in range(cliques.size):
        ptr[cliques[i] + 1] += 1
    for r in range(f):
        ptr[r + 1] += ptr[r]
    fill = ptr[:-1].copy()
    inc = np.empty(cliques.size, dtype=np.int64)
    for c in range(clique_ptr.size - 1):
        for i in range(clique_ptr[c], clique_ptr[c + 1]):
            a = cliques[i]
            inc[fill[a]] = c
            fill[a] += 1
    return ptr, inc


@_njit
def _visit(j, r, mark, indices, start, m, fill):
    """Column ``j`` of row ``r``: the row's m-th new column unless ``mark`` has it already (then
    written at ``indices[start + m]`` when ``fill``); returns the row's new column count."""
    if mark[j] == r:
        return m
    mark[j] = r
    if fill:
        indices[start + m] = j
    return m + 1


@_njit
def block_pattern(f, cliques, clique_ptr, extra_ptr, extra_cols):
    """The block pattern (CSR ``indptr`` (f + 1,), ``indices``, columns ascending per row) of
    the diagonal, every pair of nodes within a clique (clique c: ``cliques[clique_ptr[c]:
    clique_ptr[c + 1]]``, repeats allowed) and the entries of the CSR (``extra_ptr``,
    ``extra_cols``) (f rows; empty for none): np.unique of their keys row * f + col, row by row
    (the numpy twin: :meth:`mpmx.octree_system.OctreeStepSystem._build_pattern`)."""
    inc_ptr, inc = _incidence(f, cliques, clique_ptr)
    mark = np.full(f, -1, dtype=np.int64)
    indptr = np.zeros(f + 1, dtype=np.int64)
    for sweep in range(2):  # count, then fill
        if sweep == 1:
            for r in range(f):
                indptr[r + 1] += indptr[r]
            indices = np.empty(indptr[f], dtype=np.int64)
            mark[:] = -1
        else:
            indices = np.empty(0, dtype=np.int64)
        for r in range(f):
            m = 0
            start = indptr[r]
            mark[r] = r
            if sweep == 1:
                indices[start] = r
            m += 1
            for t in range(inc_ptr[r], inc_ptr[r + 1]):
                c = inc[t]
                for i in range(clique_ptr[c], clique_ptr[c + 1]):
                    m = _visit(cliques[i], r, mark, indices, start, m, sweep == 1)
            if extra_ptr.size > 1:
                for t in range(extra_ptr[r], extra_ptr[r + 1]):
                    m = _visit(extra_cols[t], r, mark, indices, start, m, sweep == 1)
            if sweep == 0:
                indptr[r + 1] = m
            else:
                indices[start:start + m] = np.sort(indices[start:start + m])
    return indptr, indices


@_njit
def block_slots(indptr, indices, block_base, stencils, out):
    """``out`` (c s s,) = ``block_base`` of block (u, t) of every stencil of ``stencils`` (c, s)
    (the position of column t in row u of the CSR pattern ``indptr``, ``indices``, columns
    ascending), flat over (stencil, u, t)."""
    c, s = stencils.shape
    for e in range(c):
        for u in range(s):
            a = stencils[e, u]
            lo, hi = indptr[a], indptr[a + 1]
            for t in range(s):
                pos = lo + np.searchsorted(indices[lo:hi], stencils[e, t])
                out[(e * s + u) * s + t] = block_base[pos]


def pattern_csr(f: int, cliques: list, extra=None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`block_pattern` of the diagonal of f nodes, the node pairs within each row of the
    arrays ``cliques`` ((c, s) int each) and the stored entries of ``extra`` (scipy CSR (f, f)
    or None): (f + 1,) indptr and the columns, ascending per row."""
    flat = np.concatenate([np.asarray(c, dtype=np.int64).ravel() for c in cliques]
                          + [np.zeros(0, dtype=np.int64)])
    ptr = np.cumsum(np.concatenate([[0]] + [np.full(len(c), np.shape(c)[1], dtype=np.int64)
                                            for c in cliques])).astype(np.int64)
    if extra is None:
        e_ptr, e_cols = np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    else:
        e_ptr, e_cols = extra.indptr.astype(np.int64), extra.indices.astype(np.int64)
    return block_pattern(int(f), flat, ptr, e_ptr, e_cols)


def stencil_slots(indptr: np.ndarray, indices: np.ndarray, block_base: np.ndarray,
                  stencils: np.ndarray) -> np.ndarray:
    """(c s s,) int32 :func:`block_slots` of ``stencils`` (c, s)."""
    out = np.empty(stencils.size * stencils.shape[1], dtype=np.int64)
    block_slots(indptr.astype(np.int64), indices.astype(np.int64), block_base.astype(np.int64),
                np.ascontiguousarray(stencils, dtype=np.int64), out)
    return out.astype(np.int32)


def pattern_numpy(f: int, cliques: list, extra=None) -> tuple[np.ndarray, np.ndarray]:
    """The numpy twin of :func:`pattern_csr`: np.unique of the keys row * f + col."""
    keys = [np.arange(f, dtype=np.int64) * (f + 1)]  # the diagonal (Dirichlet rows)
    keys += [(np.asarray(c, dtype=np.int64)[:, :, None] * f + np.asarray(c)[:, None, :]).ravel() for c in cliques]
    if extra is not None:
        coo = extra.tocoo()
        keys.append(coo.row.astype(np.int64) * f + coo.col)
    keys = np.unique(np.concatenate(keys))
    return np.concatenate([[0], np.cumsum(np.bincount(keys // f, minlength=f))]).astype(np.int64), keys % f


def slots_numpy(indptr: np.ndarray, indices: np.ndarray, block_base: np.ndarray,
                stencils: np.ndarray) -> np.ndarray:
    """The numpy twin of :func:`stencil_slots`: a search of the keys row * f + col."""
    f = indptr.size - 1
    keys = np.repeat(np.arange(f, dtype=np.int64), np.diff(indptr)) * f + indices
    k = (stencils[:, :, None] * f + stencils[:, None, :]).ravel()
    return block_base[np.searchsorted(keys, k)].astype(np.int32)


@_njit
def aij_layout(indptr, indices, aij_indptr, aij_indices, block_base):
    """The scalar AIJ layout of the 3 x 3 block CSR pattern (``indptr``, ``indices``): row
    pointer ``aij_indptr`` (3 f + 1,), columns ``aij_indices`` (9 nnzb,) and the AIJ offset of
    entry (0, 0) of every block ``block_base`` (nnzb,) (the numpy twin: :func:`aij_numpy`)."""
    f = indptr.size - 1
    aij_indptr[0] = 0
    for r in range(f):
        lo, hi = indptr[r], indptr[r + 1]
        w = 3 * (hi - lo)
        for i in range(3):
            aij_indptr[3 * r + i + 1] = 9 * lo + (i + 1) * w
            base = 9 * lo + i * w
            for j in range(lo, hi):
                for k in range(3):
                    aij_indices[base + 3 * (j - lo) + k] = 3 * indices[j] + k
        for j in range(lo, hi):
            block_base[j] = 9 * lo + 3 * (j - lo)


def aij_numpy(indptr: np.ndarray, indices: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(aij_indptr, aij_indices, block_base) of :func:`aij_layout`, vectorised."""
    f, nnzb = indptr.size - 1, indices.size
    per_row = np.diff(indptr).astype(np.int64)
    start = indptr[:-1].astype(np.int64)
    rows = np.repeat(np.arange(f), per_row)
    block_base = 9 * start[rows] + 3 * (np.arange(nnzb) - start[rows])
    aij_indptr = np.concatenate([[0], np.cumsum(np.repeat(3 * per_row, 3))]).astype(np.int64)
    cols = (3 * indices.astype(np.int64)[:, None] + np.arange(3)).ravel()
    length = np.repeat(3 * per_row, 3)
    idx = np.arange(9 * nnzb) - np.repeat(aij_indptr[:-1], length) + np.repeat(np.repeat(3 * start, 3), length)
    return aij_indptr, cols[idx], block_base


def block_layout(f: int, cliques: list, extra=None, compiled: bool = True) -> dict:
    """The pattern of the Newton matrix and its AIJ layout: ``indptr`` (f + 1,) and ``indices``
    (int32, the block CSR), ``keys`` (nnzb,) row * f + col (ascending), ``block_base``,
    ``aij_indptr``, ``aij_indices`` (int32), compiled or by the numpy twins."""
    indptr, indices = (pattern_csr if compiled else pattern_numpy)(f, cliques, extra)
    if compiled:
        aij_indptr = np.empty(3 * f + 1, dtype=np.int64)
        aij_indices = np.empty(9 * indices.size, dtype=np.int64)
        block_base = np.empty(indices.size, dtype=np.int64)
        aij_layout(indptr, indices, aij_indptr, aij_indices, block_base)
    else:
        aij_indptr, aij_indices, block_base = aij_numpy(indptr, indices)
    keys = np.repeat(np.arange(f, dtype=np.int64), np.diff(indptr)) * f + indices
    return {"indptr": indptr.astype(np.int32), "indices": indices.astype(np.int32), "keys": keys,
            "block_base": block_base, "aij_indptr": aij_indptr.astype(np.int32),
            "aij_indices": aij_indices.astype(np.int32)}
