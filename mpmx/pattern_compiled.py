"""Compiled (numba) kernels of the Newton matrix's pattern on the structured grid
(:meth:`mpmx.assembly.StepSystem._build_pattern`, whose numpy code is their checked twin): the
node-offset table of the stencils, the nodes they touch, the block CSR with each block's AIJ
offset, and its scalar (AIJ) CSR."""
from __future__ import annotations

import numpy as np

from mpmx.compiled import _njit


@_njit
def mark_stencils(mask, anchor, lin, codes, ncodes):
    """Set ``mask[(anchor + lin[u]) * ncodes + codes[u, w]]`` for every node pair (u, w) of the
    stencils at ``anchor`` (n,) (repeats of the previous anchor are skipped: sort them first)."""
    s = lin.shape[0]
    last = -1
    for p in range(anchor.shape[0]):
        a = anchor[p]
        if a == last:
            continue
        last = a
        for u in range(s):
            row = (a + lin[u]) * ncodes
            for w in range(s):
                mask[row + codes[u, w]] = True


@_njit
def pattern_csr(mask, ncodes, shift, local_block, num_blocks, posmap):
    """Block CSR of the node pairs in ``mask`` (num_nodes * ncodes,): node a couples node
    a + shift[code] for each set entry a * ncodes + code. ``local_block`` (num_nodes,) numbers the
    rows and columns. Returns indptr (num_blocks + 1,), indices (nnzb,) int32, columns sorted
    within each row, and writes to ``posmap`` the position of each set entry's (0, 0) value in
    the scalar (AIJ) CSR of 3x3 blocks: 9 * (first block of its row) + 3 * (its place in the row)."""
    num_nodes = mask.shape[0] // ncodes
    indptr = np.zeros(num_blocks + 1, dtype=np.int32)
    for a in range(num_nodes):
        r = local_block[a]
        for c in range(ncodes):
            if mask[a * ncodes + c]:
                indptr[r + 1] += 1
    for r in range(num_blocks):
        indptr[r + 1] += indptr[r]
    indices = np.empty(indptr[num_blocks], dtype=np.int32)
    col = np.empty(ncodes, dtype=np.int64)
    code = np.empty(ncodes, dtype=np.int64)
    for a in range(num_nodes):
        k = 0
        for c in range(ncodes):
            if mask[a * ncodes + c]:
                col[k] = local_block[a + shift[c]]
                code[k] = c
                k += 1
        for i in range(1, k):  # insertion sort by column (k <= ncodes, nearly sorted)
            cc, kk = col[i], code[i]
            j = i - 1
            while j >= 0 and col[j] > cc:
                col[j + 1] = col[j]
                code[j + 1] = code[j]
                j -= 1
            col[j + 1] = cc
            code[j + 1] = kk
        start = indptr[local_block[a]] if k else 0
        for i in range(k):
            indices[start + i] = col[i]
            posmap[a * ncodes + code[i]] = 9 * start + 3 * i
    return indptr, indices


@_njit
def touched_nodes(mask, ncodes, shift, present):
    """Mark in ``present`` (num_nodes,) the nodes of every pair set in ``mask``."""
    num_nodes = mask.shape[0] // ncodes
    for a in range(num_nodes):
        for c in range(ncodes):
            if mask[a * ncodes + c]:
                present[a] = True
                present[a + shift[c]] = True


@_njit
def scalar_csr(indptr, indices):
    """PETSc's scalar CSR (AIJ) of a block CSR with 3x3 blocks: row 3 a + i holds the columns
    3 b + (0, 1, 2) of every block column b of block row a. Returns indptr, indices (int32)."""
    nb = indptr.shape[0] - 1
    out_ptr = np.empty(3 * nb + 1, dtype=np.int32)
    out_idx = np.empty(9 * indices.shape[0], dtype=np.int32)
    out_ptr[0] = 0
    for a in range(nb):
        s, n = indptr[a], indptr[a + 1] - indptr[a]
        for i in range(3):
            base = 9 * s + 3 * n * i
            out_ptr[3 * a + i + 1] = base + 3 * n
            for j in range(n):
                c = 3 * indices[s + j]
                out_idx[base + 3 * j] = c
                out_idx[base + 3 * j + 1] = c + 1
                out_idx[base + 3 * j + 2] = c + 2
    return out_ptr, out_idx
