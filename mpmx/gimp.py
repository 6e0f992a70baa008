"""GIMP domains split at cell faces into pieces: Q1 integration points that reproduce GIMP.

A GIMP ``p`` occupies the axis-aligned box ``x_p +/- l_p``. Cut at the grid's cell faces it falls
into up to ``Mx * My * Mz`` pieces (boxes inside one cell each). The GIMP basis of node ``v``,

    S_vp = (1 / V_p) int_{Omega_p} N_v dx,    grad S_vp = (1 / V_p) int_{Omega_p} grad N_v dx,

is exactly the piece-volume-weighted sum of the trilinear basis N_v (and its gradient) at the
pieces' centroids, because N_v and each component of grad N_v are products of functions linear
along each axis, whose box average is their value at the box centre. So GIMP is "Q1 with these
integration points": a piece is (cell, reference coordinates of its centroid, volume weight).

Everything is vectorised over GIMPs; the only loops run over the (small, fixed) number of pieces
per axis and the 8 cell vertices.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mpmx.grid import VERTEX_OFFSETS, StructuredGrid, q1_basis


@dataclass
class Pieces:
    """The pieces of all GIMPs on a dense (N, Mx, My, Mz) layout; empty slots have zero volume."""

    cell_ijk: np.ndarray  # (N, Mx, My, Mz, 3) int, structured cell of each piece
    xi: np.ndarray  # (N, Mx, My, Mz, 3) reference coordinates of the piece centroid in its cell
    volume: np.ndarray  # (N, Mx, My, Mz) piece volume [m^3] (GIMP volume times its box fraction)
    first_cell: np.ndarray  # (N, 3) int, lowest cell index the GIMP touches on each axis
    clipped: np.ndarray  # (N,) bool, domain reached outside the grid and was clipped

    @property
    def shape(self) -> tuple[int, int, int]:
        return self.volume.shape[1:]

    def flat(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Non-empty pieces as flat arrays: owner GIMP (M,), cell ijk (M, 3), xi (M, 3), volume (M,)."""
        keep = self.volume > 0.0
        owner = np.broadcast_to(np.arange(self.volume.shape[0])[:, None, None, None], self.volume.shape)
        return owner[keep], self.cell_ijk[keep], self.xi[keep], self.volume[keep]


def _axis_segments(grid: StructuredGrid, centre: np.ndarray, half: np.ndarray, axis: int):
    """Cut the 1D intervals ``centre +/- half`` (N,) at the grid lines of ``axis``.

    Returns first cell (N,), cell index (N, M), segment length (N, M), segment midpoint (N, M)
    and a clipped flag (N,), with ``M`` the largest number of cells any interval spans.
    """
    o, h, n = grid.origin[axis], grid.h, int(grid.n[axis])
    lo_raw, hi_raw = centre - half, centre + half
    lo = np.clip(lo_raw, o, o + n * h)
    hi = np.clip(hi_raw, o, o + n * h)
    clipped = (lo > lo_raw + 1e-12 * h) | (hi < hi_raw - 1e-12 * h)
    first = np.clip(np.floor((lo - o) / h).astype(np.int64), 0, n - 1)
    last = np.clip(np.ceil((hi - o) / h).astype(np.int64) - 1, 0, n - 1)
    last = np.maximum(last, first)
    m = int(np.max(last - first)) + 1 if centre.size else 1
    cells = first[:, None] + np.arange(m)[None, :]
    a = np.maximum(lo[:, None], o + cells * h)
    b = np.minimum(hi[:, None], o + (cells + 1) * h)
    length = np.where(cells <= last[:, None], np.maximum(b - a, 0.0), 0.0)
    mid = 0.5 * (a + b)
    return first, np.minimum(cells, n - 1), length, mid, clipped


def split_gimps(grid: StructuredGrid, x: np.ndarray, l: np.ndarray, v: np.ndarray) -> Pieces:
    """Split the GIMP domains ``x +/- l`` (N, 3) at cell faces; piece volumes sum to ``v`` (N,).

    A domain reaching outside the grid is clipped to it (flagged in ``Pieces.clipped``) and its
    volume spread over what remains, so the basis stays a partition of unity.
    """
    segs = [_axis_segments(grid, x[:, d], l[:, d], d) for d in range(3)]
    first = np.stack([s[0] for s in segs], axis=1)
    cx, cy, cz = (s[1] for s in segs)
    lx, ly, lz = (s[2] for s in segs)
    mx_, my_, mz_ = (s[3] for s in segs)
    clipped = segs[0][4] | segs[1][4] | segs[2][4]

    box = lx[:, :, None, None] * ly[:, None, :, None] * lz[:, None, None, :]
    domain = box.sum(axis=(1, 2, 3))
    if np.any(domain <= 0.0):
        bad = np.flatnonzero(domain <= 0.0)
        raise ValueError(f"{bad.size} GIMP domain(s) lie entirely outside the background mesh "
                         f"(first at x = {x[bad[0]]})")
    volume = box * (v / domain)[:, None, None, None]

    shape = box.shape
    cell_ijk = np.empty(shape + (3,), dtype=np.int64)
    cell_ijk[..., 0] = cx[:, :, None, None]
    cell_ijk[..., 1] = cy[:, None, :, None]
    cell_ijk[..., 2] = cz[:, None, None, :]
    mid = np.empty(shape + (3,))
    mid[..., 0] = mx_[:, :, None, None]
    mid[..., 1] = my_[:, None, :, None]
    mid[..., 2] = mz_[:, None, None, :]
    xi = (mid - grid.origin) / grid.h - cell_ijk
    return Pieces(cell_ijk=cell_ijk, xi=xi, volume=volume, first_cell=first, clipped=clipped)


@dataclass
class GimpBasis:
    """GIMP basis of every GIMP on its stencil of nodes (the nodes of all cells it overlaps).

    The stencil of GIMP p is the structured node block from ``first_cell[p]`` of size
    ``(Mx+1, My+1, Mz+1)``, flattened x fastest; nodes a GIMP does not reach carry zeros.
    """

    nodes: np.ndarray  # (N, ns) structured node ids
    S: np.ndarray  # (N, ns) basis values, sum over the stencil is 1
    gradS: np.ndarray  # (N, ns, 3) basis gradients [1/m], sum over the stencil is 0


def gimp_basis(grid: StructuredGrid, pieces: Pieces, v: np.ndarray) -> GimpBasis:
    """Accumulate the Q1 basis at the pieces into the GIMP basis S_vp and grad S_vp."""
    n_gimps = pieces.volume.shape[0]
    Mx, My, Mz = pieces.shape
    sx, sy, sz = Mx + 1, My + 1, Mz + 1
    N, dN = q1_basis(pieces.xi, grid.h)  # (N, Mx, My, Mz, 8), (..., 8, 3)
    weight = pieces.volume / v[:, None, None, None]
    S = np.zeros((n_gimps, sz, sy, sx))
    gradS = np.zeros((n_gimps, sz, sy, sx, 3))
    for kz in range(Mz):
        for ky in range(My):
            for kx in range(Mx):
                w = weight[:, kx, ky, kz]
                for a, (ox, oy, oz) in enumerate(VERTEX_OFFSETS):
                    S[:, kz + oz, ky + oy, kx + ox] += w * N[:, kx, ky, kz, a]
                    gradS[:, kz + oz, ky + oy, kx + ox] += w[:, None] * dN[:, kx, ky, kz, a]
    # stencil node ids; indices beyond the grid only ever carry zero weight: clip them
    oz, oy, ox = np.meshgrid(np.arange(sz), np.arange(sy), np.arange(sx), indexing="ij")
    offsets = np.stack([ox.ravel(), oy.ravel(), oz.ravel()], axis=1)  # (ns, 3)
    node_ijk = np.minimum(pieces.first_cell[:, None, :] + offsets[None], grid.n)
    return GimpBasis(nodes=grid.node_id(node_ijk), S=S.reshape(n_gimps, -1),
                     gradS=gradS.reshape(n_gimps, -1, 3))


def cell_fill_fraction(grid: StructuredGrid, pieces: Pieces) -> np.ndarray:
    """(num_cells,) fraction of each cell's volume covered by GIMP pieces (current volumes)."""
    _, ijk, _, vol = pieces.flat()
    filled = np.bincount(grid.cell_id(ijk), weights=vol, minlength=grid.num_cells)
    return filled / grid.h**3


def isolated_gimps(grid: StructuredGrid, pieces: Pieces) -> np.ndarray:
    """Boolean (N,): GIMPs that share no cell with any other GIMP."""
    owner, ijk, _, _ = pieces.flat()
    cells = grid.cell_id(ijk)
    pairs = np.unique(np.stack([cells, owner], axis=1), axis=0)
    gimps_per_cell = np.bincount(pairs[:, 0], minlength=grid.num_cells)
    shared = np.zeros(pieces.volume.shape[0], dtype=bool)
    np.logical_or.at(shared, pairs[:, 1], gimps_per_cell[pairs[:, 0]] > 1)
    return ~shared
