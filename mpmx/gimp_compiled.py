"""Compiled (numba) kernels of stage 1, the GIMP basis on the structured grid
(:func:`mpmx.gimp.locate_gimps`, whose numpy code is their checked twin; ``tests/test_compiled.py``):
the cells each GIMP domain overlaps, its split at the cell faces into the Q1 integration pieces,
and the GIMPs alone in their cells."""
from __future__ import annotations

import numpy as np

from mpmx.compiled import _njit


@_njit
def gimp_spans(x, l, origin, h, n, first, counts):
    """For the GIMP domains ``x +/- l`` (N, 3): the first cell ``first`` (N, 3) and the number of
    cells ``counts`` (N, 3) they overlap per axis, clipped to the grid of ``n`` (3,) cells of
    edge ``h`` from ``origin`` (3,) (the rule of :func:`mpmx.gimp._axis_segments`). Returns a
    boolean (N,): the domain reached outside the grid by more than a quarter of its half-width."""
    N = x.shape[0]
    snap = 1e-9
    clipped = np.zeros(N, dtype=np.bool_)
    for p in range(N):
        for d in range(3):
            o, m = origin[d], n[d]
            lo_raw, hi_raw = x[p, d] - l[p, d], x[p, d] + l[p, d]
            lo = min(max(lo_raw, o), o + m * h)
            hi = min(max(hi_raw, o), o + m * h)
            if lo > lo_raw + 0.25 * l[p, d] or hi < hi_raw - 0.25 * l[p, d]:
                clipped[p] = True
            f = min(max(np.int64(np.floor((lo - o) / h + snap)), 0), m - 1)
            e = min(max(np.int64(np.ceil((hi - o) / h - snap)) - 1, 0), m - 1)
            first[p, d] = f
            counts[p, d] = max(e, f) - f + 1
    return clipped


@_njit
def gimp_basis_spans(sel, x, l, v, first, mx, my, mz, origin, h, n, S, gradS, cell_volume, cell_gimps):
    """The GIMP basis of the GIMPs ``sel`` that overlap (mx, my, mz) cells, straight from their
    domains (no piece arrays): each piece (the domain cut at cell faces, clipped to the grid) is a
    Q1 integration point at its centroid weighted by its volume fraction. Writes ``S`` (n, s),
    ``gradS`` (n, s, 3) (x fastest over the stencil) and adds each piece's volume and a count of 1
    to its cell in ``cell_volume``, ``cell_gimps`` (num_cells,). Returns the index into ``sel`` of
    the first GIMP whose clipped domain is empty, or -1."""
    sx, sy = mx + 1, my + 1
    nx, ny = n[0], n[1]
    g1 = np.array([-1.0, 1.0]) / h
    lx = np.empty(mx); ly = np.empty(my); lz = np.empty(mz)
    cx = np.empty(mx); cy = np.empty(my); cz = np.empty(mz)
    s = sx * sy * (mz + 1)
    for r in range(sel.shape[0]):
        p = sel[r]
        for k in range(s):  # the rows start empty (the arrays need not be zeroed before)
            S[r, k] = 0.0
            gradS[r, k, 0] = 0.0
            gradS[r, k, 1] = 0.0
            gradS[r, k, 2] = 0.0
        for d in range(3):
            cnt = mx if d == 0 else (my if d == 1 else mz)
            L = lx if d == 0 else (ly if d == 1 else lz)
            X = cx if d == 0 else (cy if d == 1 else cz)
            o, m = origin[d], n[d]
            lo = min(max(x[p, d] - l[p, d], o), o + m * h)
            hi = min(max(x[p, d] + l[p, d], o), o + m * h)
            for k in range(cnt):
                c = first[p, d] + k
                a = max(lo, o + c * h)
                b = min(hi, o + (c + 1) * h)
                L[k] = max(b - a, 0.0)
                X[k] = (0.5 * (a + b) - o) / h - c  # reference coordinate of the centroid
        domain = 0.0
        for kz in range(mz):
            for ky in range(my):
                for kx in range(mx):
                    domain += lx[kx] * ly[ky] * lz[kz]
        if domain <= 0.0:
            return r
        scale = v[p] / domain
        for kz in range(mz):
            for ky in range(my):
                for kx in range(mx):
                    vol = lx[kx] * ly[ky] * lz[kz] * scale
                    if vol <= 0.0:
                        continue
                    cell = first[p, 0] + kx + nx * (first[p, 1] + ky + ny * (first[p, 2] + kz))
                    cell_volume[cell] += vol
                    cell_gimps[cell] += 1
                    w = vol / v[p]
                    x0, x1, x2 = cx[kx], cy[ky], cz[kz]
                    for a in range(8):
                        ox, oy, oz = a & 1, (a >> 1) & 1, (a >> 2) & 1
                        fx = x0 if ox else 1.0 - x0
                        fy = x1 if oy else 1.0 - x1
                        fz = x2 if oz else 1.0 - x2
                        k = ((kz + oz) * sy + (ky + oy)) * sx + (kx + ox)
                        S[r, k] += w * (fx * fy * fz)
                        gradS[r, k, 0] += w * (g1[ox] * fy * fz)
                        gradS[r, k, 1] += w * (fx * g1[oy] * fz)
                        gradS[r, k, 2] += w * (fx * fy * g1[oz])
    return -1


@_njit
def count_isolated(first, counts, n, cell_gimps):
    """Number of GIMPs (spans ``first``, ``counts`` (N, 3)) that share none of their cells with
    another GIMP: every cell of the span holds one GIMP in ``cell_gimps`` (num_cells,)."""
    nx, ny = n[0], n[1]
    isolated = 0
    for p in range(first.shape[0]):
        shared = False
        for kz in range(counts[p, 2]):
            for ky in range(counts[p, 1]):
                for kx in range(counts[p, 0]):
                    cell = first[p, 0] + kx + nx * (first[p, 1] + ky + ny * (first[p, 2] + kz))
                    if cell_gimps[cell] > 1:
                        shared = True
        if not shared:
            isolated += 1
    return isolated
