"""The contact corners of the GIMPs: 8 material points per GIMP (``GimpState.corners``), made as
the corners of its box x +/- l and then moved at the end of every step by the grid's displacement
at their position, as the GIMP centres are (docs/method.md, "Where the corners are").

Both the contact (:func:`mpmx.contact.penalty.broad_phase`) and that update evaluate the grid's
displacement at a corner with the Q1 basis of one cell: the cell of the GIMP's box at the box's
own corner c (the last cell of the box's span per axis on its + side, the first on its - side:
the rule of :func:`mpmx.gimp._axis_segments`), extrapolated to the tracked corner where the
GIMP has sheared or turned it out of that cell. So a corner moves with nodes of its GIMP's own
stencil (present on the GIMP's rank under mpirun), within a step and across steps alike.
Compiled kernels with their numpy twins (``tests/test_corners.py``).
"""
from __future__ import annotations

import numpy as np

from mpmx.compiled import _njit
from mpmx.grid import StructuredGrid, q1_basis
from mpmx.points import CORNER_SIGNS

#: a box edge within this fraction of a cell of a face is on it (:func:`mpmx.gimp._axis_segments`)
SNAP = 1e-9


def box_cells(grid: StructuredGrid, x: np.ndarray, l: np.ndarray, signs: np.ndarray,
              X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For corners of the boxes ``x +/- l`` (k, 3) with ``signs`` (k, 3) (+/-1 per axis): the
    cell (k, 3) of the box's span at that corner, and the reference coordinates of the points
    ``X`` (k, 3) [m] in it (outside [0, 1] where X left the cell)."""
    o, h, n = np.asarray(grid.origin, dtype=float), float(grid.h), np.asarray(grid.n)
    lo = np.clip(x - l, o, o + n * h)
    hi = np.clip(x + l, o, o + n * h)
    first = np.clip(np.floor((lo - o) / h + SNAP).astype(np.int64), 0, n - 1)
    last = np.maximum(np.clip(np.ceil((hi - o) / h - SNAP).astype(np.int64) - 1, 0, n - 1), first)
    ijk = np.where(signs > 0, last, first)
    return ijk, (X - o) / h - ijk


def corner_basis(grid: StructuredGrid, x: np.ndarray, l: np.ndarray, C: np.ndarray, keep: np.ndarray):
    """The corners ``keep`` (k,) (flat ids 8 p + c) of the GIMPs' corners ``C`` (N, 8, 3): their
    positions (k, 3), cells (k,), the cells' nodes (k, 8) and Q1 basis there (k, 8) (numpy; the
    twin of :func:`corner_cells`)."""
    p, c = keep // 8, keep % 8
    X = C.reshape(-1, 3)[keep]
    ijk, xi = box_cells(grid, x[p], l[p], CORNER_SIGNS[c], X)
    return X, grid.cell_id(ijk), grid.cell_nodes(ijk), q1_basis(xi, grid.h)[0]


def corner_motion(grid: StructuredGrid, x: np.ndarray, l: np.ndarray, C: np.ndarray,
                  local_block: np.ndarray, du: np.ndarray) -> np.ndarray:
    """(N, 8, 3) the grid's displacement [m] at the corners ``C`` (N, 8, 3) of the GIMP boxes
    ``x +/- l`` (N, 3), from the local dofs ``du`` (3 b,) of the blocks ``local_block`` (grid
    node -> local block, -1: none on this rank, taken as still) (numpy; the twin of
    :func:`move_corners`)."""
    keep = np.arange(8 * x.shape[0])
    _, _, nodes, N = corner_basis(grid, x, l, C, keep)
    block = local_block[nodes]
    u = np.where((block >= 0)[..., None], du.reshape(-1, 3)[np.maximum(block, 0)], 0.0)
    return np.einsum("ka,kai->ki", N, u).reshape(C.shape)


def moved_corners(grid: StructuredGrid, x: np.ndarray, l: np.ndarray, C: np.ndarray,
                  local_block: np.ndarray, du: np.ndarray, compiled: bool | None = None) -> np.ndarray:
    """(N, 8, 3) the corners ``C`` moved by the grid's displacement ``du`` (see
    :func:`corner_motion`); ``compiled`` (default: when numba is there): :func:`move_corners`."""
    from mpmx import compiled as kernels

    if not (kernels.AVAILABLE if compiled is None else compiled):
        return C + corner_motion(grid, x, l, C, local_block, du)
    out = np.empty_like(C)
    move_corners(np.ascontiguousarray(x, dtype=float), np.ascontiguousarray(l, dtype=float),
                 np.ascontiguousarray(C, dtype=float), CORNER_SIGNS, np.asarray(grid.origin, dtype=float),
                 float(grid.h), np.asarray(grid.n, dtype=np.int64), np.asarray(local_block, dtype=np.int64),
                 np.ascontiguousarray(du, dtype=float), out)
    return out


@_njit
def _box_span(x, l, origin, h, n, first, last):
    """The first and last cells ``first``, ``last`` (3,) of the box ``x +/- l`` (3,) per axis
    (the rule of :func:`box_cells`)."""
    for d in range(3):
        top = origin[d] + n[d] * h
        lo = min(max(x[d] - l[d], origin[d]), top)
        hi = min(max(x[d] + l[d], origin[d]), top)
        first[d] = min(max(np.int64(np.floor((lo - origin[d]) / h + SNAP)), 0), n[d] - 1)
        last[d] = max(min(max(np.int64(np.ceil((hi - origin[d]) / h - SNAP)) - 1, 0), n[d] - 1), first[d])


@_njit
def _corner_basis(first, last, sign, X, origin, h, ijk, xi, N):
    """The cell ``ijk`` (3,) of a box with the span ``first``, ``last`` (:func:`_box_span`) at
    its corner ``sign`` (3,) and the Q1 basis ``N`` (8,) of that cell at ``X`` (3,) (``xi``:
    scratch (3,))."""
    for d in range(3):
        i = last[d] if sign[d] > 0 else first[d]
        ijk[d] = i
        xi[d] = (X[d] - origin[d]) / h - i
    for a in range(8):
        ox, oy, oz = a & 1, (a >> 1) & 1, (a >> 2) & 1
        N[a] = ((xi[0] if ox else 1.0 - xi[0]) * (xi[1] if oy else 1.0 - xi[1])
                * (xi[2] if oz else 1.0 - xi[2]))


@_njit
def corners_in_box(C, lo, hi, out):
    """Flat ids 8 p + c of the corners ``C`` (N, 8, 3) inside the box [lo, hi] (3,), written to
    ``out`` (8 N,); returns how many."""
    count = 0
    for p in range(C.shape[0]):
        for c in range(8):
            inside = True
            for d in range(3):
                if C[p, c, d] < lo[d] or C[p, c, d] > hi[d]:
                    inside = False
                    break
            if inside:
                out[count] = 8 * p + c
                count += 1
    return count


@_njit
def corner_cells(keep, x, l, C, signs, origin, h, n, X, cell, nodes, N):
    """For the corners ``keep`` (flat ids 8 p + c) of ``C`` (N, 8, 3): their position ``X``
    (k, 3), the cell of their box's span ``cell`` (k,) (:func:`box_cells`), its nodes ``nodes``
    (k, 8) and their Q1 basis at the corner ``N`` (k, 8), local tensor order."""
    m0, m1 = n[0] + 1, n[1] + 1
    ijk = np.empty(3, dtype=np.int64)
    first = np.empty(3, dtype=np.int64)
    last = np.empty(3, dtype=np.int64)
    xi = np.empty(3)
    for r in range(keep.shape[0]):
        p, c = keep[r] // 8, keep[r] % 8
        for d in range(3):
            X[r, d] = C[p, c, d]
        _box_span(x[p], l[p], origin, h, n, first, last)
        _corner_basis(first, last, signs[c], C[p, c], origin, h, ijk, xi, N[r])
        cell[r] = ijk[0] + n[0] * (ijk[1] + n[1] * ijk[2])
        for a in range(8):
            nodes[r, a] = (ijk[0] + (a & 1)) + m0 * ((ijk[1] + ((a >> 1) & 1)) + m1 * (ijk[2] + ((a >> 2) & 1)))


@_njit
def move_corners(x, l, C, signs, origin, h, n, local_block, du, out):
    """``out`` (N, 8, 3) = the corners ``C`` moved by the grid's displacement: the Q1 basis of
    each corner's cell (:func:`box_cells`) on the local dofs ``du`` of the nodes'
    ``local_block`` (-1: not on this rank, taken as still)."""
    m0, m1 = n[0] + 1, n[1] + 1
    ijk = np.empty(3, dtype=np.int64)
    first = np.empty(3, dtype=np.int64)
    last = np.empty(3, dtype=np.int64)
    xi = np.empty(3)
    N = np.empty(8)
    for p in range(C.shape[0]):
        _box_span(x[p], l[p], origin, h, n, first, last)  # once per GIMP
        for c in range(8):
            _corner_basis(first, last, signs[c], C[p, c], origin, h, ijk, xi, N)
            u0 = u1 = u2 = 0.0
            for a in range(8):
                node = (ijk[0] + (a & 1)) + m0 * ((ijk[1] + ((a >> 1) & 1)) + m1 * (ijk[2] + ((a >> 2) & 1)))
                b = local_block[node]
                if b >= 0:
                    u0 += N[a] * du[3 * b]
                    u1 += N[a] * du[3 * b + 1]
                    u2 += N[a] * du[3 * b + 2]
            out[p, c, 0] = C[p, c, 0] + u0
            out[p, c, 1] = C[p, c, 1] + u1
            out[p, c, 2] = C[p, c, 2] + u2
