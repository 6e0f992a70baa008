"""The finest multigrid smoother's matrix: the Newton matrix without the couplings of grid nodes
more than one cell apart (:func:`near_couplings`, compiled, and :func:`near_couplings_numpy`, its
twin).

Why: once the GIMPs straddle cell faces, the Newton matrix's pattern couples every node with the
5^3 nodes around it (up to 375 entries per row; a Q1 FEM matrix has the 3^3 of its cells, 81).
ILU(0) or ICC(0) of the whole pattern was 72 % of a multigrid set-up on the pressed icosphere.
Of a deformed matrix's entries 24 % couple nodes at most one cell apart; the factorisation of
those alone is the finest smoother (its residual, the Galerkin coarse matrices and CG keep the
whole matrix, so the answer is the same, only reached in other iterations): on the icosphere
(27,783 dofs, bench/newton_cost.py) the set-ups 6.6 s instead of 23.4 s, 447 CG iterations in
51 solves instead of 221, the linear solve 21.4 s instead of 33.9 s, the forces 4e-12 apart.
"""
from __future__ import annotations

import numpy as np

from mpmx.compiled import _njit


def near_couplings_numpy(indptr: np.ndarray, indices: np.ndarray, block_ijk: np.ndarray,
                         row0: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The entries of the CSR pattern (``indptr``, ``indices``: a rank's rows, from global row
    ``row0``, with global columns; 3 dofs per node block) that couple grid blocks whose
    structured indices ``block_ijk`` ((global grid blocks, 3)) differ by at most one along
    every axis; rows and columns past the grid's blocks (a free rigid body's dofs) keep every
    entry. Returns the new indptr and the positions of the kept entries (the new matrix's
    indices and values are ``indices[kept]``, ``data[kept]``)."""
    n_blocks = block_ijk.shape[0]
    rows = np.repeat(np.arange(indptr.size - 1), np.diff(indptr))  # local
    br, bc = (rows + row0) // 3, indices // 3
    keep = np.ones(indices.size, dtype=bool)
    grid = np.flatnonzero((br < n_blocks) & (bc < n_blocks))
    far = np.abs(block_ijk[br[grid]] - block_ijk[bc[grid]]).max(axis=1) > 1
    keep[grid[far]] = False
    counts = np.bincount(rows[keep], minlength=indptr.size - 1)
    new_indptr = np.concatenate([[0], np.cumsum(counts)]).astype(indptr.dtype)
    return new_indptr, np.flatnonzero(keep)


@_njit
def near_couplings(indptr, indices, block_ijk, row0):
    """Compiled twin of :func:`near_couplings_numpy` (the same arrays)."""
    n_rows, n_blocks = indptr.size - 1, block_ijk.shape[0]
    new_indptr = np.zeros(n_rows + 1, dtype=indptr.dtype)
    kept = np.empty(indices.size, dtype=np.int64)
    m = 0
    for r in range(n_rows):
        br = (r + row0) // 3
        for e in range(indptr[r], indptr[r + 1]):
            bc = indices[e] // 3
            if br < n_blocks and bc < n_blocks:
                if (abs(block_ijk[br, 0] - block_ijk[bc, 0]) > 1 or abs(block_ijk[br, 1] - block_ijk[bc, 1]) > 1
                        or abs(block_ijk[br, 2] - block_ijk[bc, 2]) > 1):
                    continue
            kept[m] = e
            m += 1
        new_indptr[r + 1] = m
    return new_indptr, kept[:m]


def smoother_pattern(indptr: np.ndarray, indices: np.ndarray, block_ijk: np.ndarray,
                     row0: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """:func:`near_couplings`, or its numpy twin without numba (``MPMX_COMPILED=0``)."""
    from mpmx import compiled

    kernel = near_couplings if compiled.enabled() else near_couplings_numpy
    return kernel(indptr, indices, block_ijk, int(row0))
