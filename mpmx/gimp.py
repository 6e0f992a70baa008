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
from functools import cached_property

import numpy as np

from mpmx.errors import StepFailure
from mpmx.grid import VERTEX_OFFSETS, StructuredGrid, q1_basis


@dataclass
class Pieces:
    """The pieces of all GIMPs on a dense (N, Mx, My, Mz) layout; empty slots have zero volume."""

    cell_ijk: np.ndarray  # (N, Mx, My, Mz, 3) int, structured cell of each piece
    xi: np.ndarray  # (N, Mx, My, Mz, 3) reference coordinates of the piece centroid in its cell
    volume: np.ndarray  # (N, Mx, My, Mz) piece volume [m^3] (GIMP volume times its box fraction)
    first_cell: np.ndarray  # (N, 3) int, lowest cell index the GIMP touches on each axis
    counts: np.ndarray  # (N, 3) int, number of cells the GIMP touches on each axis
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

    Returns first cell (N,), cell index (N, M), segment length (N, M), segment midpoint (N, M),
    a clipped flag (N,) and the number of cells spanned (N,), with ``M`` the largest such number.
    """
    o, h, n = grid.origin[axis], grid.h, int(grid.n[axis])
    lo_raw, hi_raw = centre - half, centre + half
    lo = np.clip(lo_raw, o, o + n * h)
    hi = np.clip(hi_raw, o, o + n * h)
    # A domain may overshoot the mesh a little (a GIMP rotating at a clamped face: l = l0 diag(U)
    # grows faster than its centre moves); it is clipped. Beyond a quarter of its half-width
    # the GIMP has really left the mesh.
    clipped = (lo > lo_raw + 0.25 * half) | (hi < hi_raw - 0.25 * half)
    # a domain edge within round-off of a cell face is on it: no sliver piece, no wider stencil
    snap = 1e-9
    first = np.clip(np.floor((lo - o) / h + snap).astype(np.int64), 0, n - 1)
    last = np.clip(np.ceil((hi - o) / h - snap).astype(np.int64) - 1, 0, n - 1)
    last = np.maximum(last, first)
    m = int(np.max(last - first)) + 1 if centre.size else 1
    cells = first[:, None] + np.arange(m)[None, :]
    a = np.maximum(lo[:, None], o + cells * h)
    b = np.minimum(hi[:, None], o + (cells + 1) * h)
    length = np.where(cells <= last[:, None], np.maximum(b - a, 0.0), 0.0)
    mid = 0.5 * (a + b)
    return first, np.minimum(cells, n - 1), length, mid, clipped, last - first + 1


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
    counts = np.stack([s[5] for s in segs], axis=1)

    box = lx[:, :, None, None] * ly[:, None, :, None] * lz[:, None, None, :]
    domain = box.sum(axis=(1, 2, 3))
    if np.any(domain <= 0.0):
        bad = np.flatnonzero(domain <= 0.0)
        raise StepFailure(f"{bad.size} GIMP domain(s) lie entirely outside the background mesh "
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
    return Pieces(cell_ijk=cell_ijk, xi=xi, volume=volume, first_cell=first, counts=counts,
                  clipped=clipped)


@dataclass
class StencilGroup:
    """GIMPs that overlap the same number of cells per axis, ``shape = (mx, my, mz)``.

    Their stencil is the ``(mx+1) x (my+1) x (mz+1)`` block of nodes from the first cell they
    touch (flattened x fastest): 8 nodes for a GIMP inside one cell, 27 for one straddling a
    cell corner. Grouping keeps every array dense without padding GIMPs to the widest stencil.
    """

    shape: tuple[int, int, int]
    gimps: np.ndarray  # (n,) indices into the GIMP arrays
    anchor: np.ndarray  # (n, 3) int, first cell touched (structured ijk)
    offsets: np.ndarray  # (s, 3) int, stencil node offsets from the anchor cell's first node
    anchor_node: np.ndarray  # (n,) int64, structured id of the stencil's first node
    node_shift: np.ndarray  # (s,) int64, structured id of each stencil node minus anchor_node
    S: np.ndarray  # (n, s) basis values, sum over the stencil is 1
    gradS: np.ndarray  # (n, s, 3) basis gradients [1/m], sum over the stencil is 0

    @property
    def size(self) -> int:
        return self.gimps.shape[0]

    @cached_property
    def nodes(self) -> np.ndarray:
        """(n, s) structured node ids of the stencils."""
        return self.anchor_node[:, None] + self.node_shift[None, :]


@dataclass
class GimpBasis:
    """GIMP basis S_vp and grad S_vp of every GIMP on its stencil, by stencil shape."""

    groups: list[StencilGroup]
    num_gimps: int

    def padded(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per-GIMP (N, smax) nodes, (N, smax) S, (N, smax, 3) grad S; padding repeats a stencil
        node with zero weight (for checks and small problems)."""
        smax = max(g.nodes.shape[1] for g in self.groups)
        nodes = np.zeros((self.num_gimps, smax), dtype=np.int64)
        S = np.zeros((self.num_gimps, smax))
        gradS = np.zeros((self.num_gimps, smax, 3))
        for g in self.groups:
            s = g.nodes.shape[1]
            nodes[g.gimps] = g.nodes[:, :1]
            nodes[g.gimps, :s], S[g.gimps, :s], gradS[g.gimps, :s] = g.nodes, g.S, g.gradS
        return nodes, S, gradS


def _group(grid: StructuredGrid, shape, sel: np.ndarray, anchor: np.ndarray, S: np.ndarray,
           gradS: np.ndarray) -> StencilGroup:
    offsets = stencil_offsets(shape)
    return StencilGroup(shape=tuple(int(s) for s in shape), gimps=sel, anchor=anchor, offsets=offsets,
                        anchor_node=np.asarray(grid.node_id(anchor), dtype=np.int64),
                        node_shift=np.asarray(grid.node_id(offsets), dtype=np.int64),
                        S=S.reshape(sel.size, -1), gradS=gradS.reshape(sel.size, -1, 3))


def _shape_groups(grid: StructuredGrid, counts: np.ndarray, first: np.ndarray):
    """Yield (mx, my, mz) and the GIMPs with that many cells per axis, sorted by first cell in the
    assembly's visiting order (:meth:`StructuredGrid.visit_key`), so that GIMPs sharing a stencil
    are contiguous: the assembly sums their element matrices before scattering them. The sort is
    stable: GIMPs keep their order from step to step, which makes
    it cheap."""
    c = counts.astype(np.int64)
    base = int(c.max()) + 1 if c.size else 1
    code = c[:, 0] + base * (c[:, 1] + base * c[:, 2])
    values = np.flatnonzero(np.bincount(code)) if c.size else []
    for value in values:
        sel = np.flatnonzero(code == value) if len(values) > 1 else np.arange(code.size)
        sel = sel[np.argsort(grid.visit_key(first[sel]), kind="stable")]
        yield (int(value % base), int(value // base % base), int(value // base**2)), sel


def stencil_offsets(shape) -> np.ndarray:
    """(s, 3) node offsets of a stencil of ``shape`` cells per axis, x fastest."""
    mx, my, mz = shape
    oz, oy, ox = np.meshgrid(np.arange(mz + 1), np.arange(my + 1), np.arange(mx + 1), indexing="ij")
    return np.stack([ox.ravel(), oy.ravel(), oz.ravel()], axis=1)


def gimp_basis(grid: StructuredGrid, pieces: Pieces, v: np.ndarray) -> GimpBasis:
    """Accumulate the Q1 basis at the pieces into the GIMP basis S_vp and grad S_vp (numpy; the
    compiled :func:`locate_gimps` does the same without the piece arrays)."""
    N_all, dN_all = q1_basis(pieces.xi, grid.h)  # (N, Mx, My, Mz, 8), (..., 8, 3)
    weight_all = pieces.volume / v[:, None, None, None]
    groups = []
    for (mx, my, mz), sel in _shape_groups(grid, pieces.counts, pieces.first_cell):
        sx, sy, sz = mx + 1, my + 1, mz + 1
        S = np.zeros((sel.size, sz, sy, sx))
        gradS = np.zeros((sel.size, sz, sy, sx, 3))
        N, dN, weight = N_all[sel], dN_all[sel], weight_all[sel]
        for kz in range(mz):
            for ky in range(my):
                for kx in range(mx):
                    w = weight[:, kx, ky, kz]
                    for a, (ox, oy, oz) in enumerate(VERTEX_OFFSETS):
                        S[:, kz + oz, ky + oy, kx + ox] += w * N[:, kx, ky, kz, a]
                        gradS[:, kz + oz, ky + oy, kx + ox] += w[:, None] * dN[:, kx, ky, kz, a]
        groups.append(_group(grid, (mx, my, mz), sel, pieces.first_cell[sel], S, gradS))
    return GimpBasis(groups=groups, num_gimps=pieces.volume.shape[0])


@dataclass
class Located:
    """The GIMP basis of a step and what the step needs to know about the cells (local)."""

    basis: GimpBasis
    clipped: np.ndarray  # (N,) bool, domain reached outside the grid and was clipped
    cell_volume: np.ndarray  # (num_cells,) GIMP volume in each cell [m^3] (current volumes)
    cell_gimps: np.ndarray  # (num_cells,) int, GIMPs with a piece in each cell
    first: np.ndarray  # (N, 3) int, first cell each GIMP touches per axis
    counts: np.ndarray  # (N, 3) int, cells each GIMP touches per axis
    pairs: np.ndarray | None = None  # (k, 2) (cell, GIMP) pairs of the numpy path, else None


def locate_gimps(grid: StructuredGrid, x: np.ndarray, l: np.ndarray, v: np.ndarray) -> Located:
    """Stage 1 on one rank: the GIMP basis of the domains ``x +/- l`` (N, 3) of volumes ``v`` (N,),
    the GIMP volume and count per cell. Compiled straight from the domains when numba is there
    (:func:`mpmx.gimp_compiled.gimp_basis_spans`: the same pieces without their arrays); otherwise
    through :func:`split_gimps` and :func:`gimp_basis`. Raises
    :class:`~mpmx.errors.StepFailure` for a domain entirely outside the grid."""
    from mpmx import compiled, gimp_compiled

    if not compiled.AVAILABLE:
        pieces = split_gimps(grid, x, l, v)
        pairs = cell_gimp_pairs(grid, pieces)
        return Located(basis=gimp_basis(grid, pieces, v), clipped=pieces.clipped,
                       cell_volume=cell_fill_fraction(grid, pieces) * grid.h**3,
                       cell_gimps=gimps_per_cell(grid, pairs), first=pieces.first_cell,
                       counts=pieces.counts, pairs=pairs)
    x, l, v = (np.ascontiguousarray(a, dtype=float) for a in (x, l, v))
    n = np.asarray(grid.n, dtype=np.int64)
    origin = np.asarray(grid.origin, dtype=float)
    first = np.empty((x.shape[0], 3), dtype=np.int64)
    counts = np.empty((x.shape[0], 3), dtype=np.int64)
    clipped = gimp_compiled.gimp_spans(x, l, origin, float(grid.h), n, first, counts)
    cell_volume = np.zeros(grid.num_cells)
    cell_gimps = np.zeros(grid.num_cells, dtype=np.int64)
    groups = []
    for (mx, my, mz), sel in _shape_groups(grid, counts, first):
        s = (mx + 1) * (my + 1) * (mz + 1)
        S, gradS = np.empty((sel.size, s)), np.empty((sel.size, s, 3))  # written whole by the kernel
        bad = gimp_compiled.gimp_basis_spans(sel, x, l, v, first, mx, my, mz, origin, float(grid.h), n,
                                             S, gradS, cell_volume, cell_gimps)
        if bad >= 0:
            empty = np.any(np.minimum(x + l, grid.upper) <= np.maximum(x - l, grid.origin), axis=1)
            raise StepFailure(f"{max(int(empty.sum()), 1)} GIMP domain(s) lie entirely outside the "
                              f"background mesh (first at x = {x[sel[bad]]})")
        groups.append(_group(grid, (mx, my, mz), sel, first[sel], S, gradS))
    return Located(basis=GimpBasis(groups=groups, num_gimps=x.shape[0]), clipped=clipped,
                   cell_volume=cell_volume, cell_gimps=cell_gimps, first=first, counts=counts)


def count_isolated(grid: StructuredGrid, located: Located, cell_gimps: np.ndarray) -> int:
    """Number of this rank's GIMPs that share no cell with another GIMP, given the (global)
    GIMP count per cell ``cell_gimps``."""
    if located.pairs is not None:  # the numpy path
        return int(isolated_gimps(located.first.shape[0], located.pairs, cell_gimps).sum())
    from mpmx import gimp_compiled

    return int(gimp_compiled.count_isolated(located.first, located.counts,
                                            np.asarray(grid.n, dtype=np.int64), cell_gimps))


def cell_fill_fraction(grid: StructuredGrid, pieces: Pieces) -> np.ndarray:
    """(num_cells,) fraction of each cell's volume covered by GIMP pieces (current volumes)."""
    _, ijk, _, vol = pieces.flat()
    filled = np.bincount(grid.cell_id(ijk), weights=vol, minlength=grid.num_cells)
    return filled / grid.h**3


def cell_gimp_pairs(grid: StructuredGrid, pieces: Pieces) -> np.ndarray:
    """(k, 2) distinct (cell, GIMP) pairs of the pieces (the pieces of one GIMP lie in distinct
    cells, so they are distinct without a sort)."""
    owner, ijk, _, _ = pieces.flat()
    return np.stack([grid.cell_id(ijk), owner], axis=1)


def gimps_per_cell(grid: StructuredGrid, pairs: np.ndarray) -> np.ndarray:
    """(num_cells,) number of distinct GIMPs with a piece in each cell, from
    :func:`cell_gimp_pairs` (sum it over ranks)."""
    return np.bincount(pairs[:, 0], minlength=grid.num_cells)


def isolated_gimps(num_gimps: int, pairs: np.ndarray, per_cell: np.ndarray) -> np.ndarray:
    """Boolean (num_gimps,): GIMPs that share no cell with any other GIMP, from their
    :func:`cell_gimp_pairs` and the (global) :func:`gimps_per_cell`."""
    shared = np.zeros(num_gimps, dtype=bool)
    np.logical_or.at(shared, pairs[:, 1], per_cell[pairs[:, 0]] > 1)
    return ~shared
