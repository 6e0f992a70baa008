"""Structured index arithmetic on the uniform hexahedral background grid.

The background mesh is a ``create_box`` of ``n = (nx, ny, nz)`` cubes of edge ``h`` with its minimum
corner at ``origin``. Locating a point is ``floor((x - origin) / h)``: exact, vectorised and much
faster than a bounding-box tree. Structured ids (no dolfinx numbering) are used everywhere in the
point arithmetic; :mod:`mpmx.fem` maps them to dolfinx cells and dofs.

Local vertex order of a cell is the tensor-product one (x fastest), as dolfinx's hexahedron:
vertex ``a`` sits at offset ``(a & 1, (a >> 1) & 1, (a >> 2) & 1)``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: cells per side of the xy tiles of :meth:`StructuredGrid.visit_key`
TILE = 8

#: (8, 3) integer offsets of the local vertices of a hexahedron, tensor-product order.
VERTEX_OFFSETS = np.array([[a & 1, (a >> 1) & 1, (a >> 2) & 1] for a in range(8)], dtype=np.int64)


@dataclass(frozen=True)
class StructuredGrid:
    """A uniform grid of ``n`` cubes of edge ``h`` [m] from ``origin`` [m]."""

    origin: np.ndarray  # (3,) float, minimum corner
    h: float  # cell edge length
    n: np.ndarray  # (3,) int, cells per direction

    @classmethod
    def from_extent(cls, origin, size, h: float) -> "StructuredGrid":
        """Grid covering ``[origin, origin + size]`` with cells of edge ``h``."""
        origin = np.asarray(origin, dtype=float)
        n = np.rint(np.asarray(size, dtype=float) / h).astype(np.int64)
        return cls(origin=origin, h=float(h), n=n)

    @property
    def upper(self) -> np.ndarray:
        """(3,) maximum corner of the grid."""
        return self.origin + self.n * self.h

    @property
    def num_cells(self) -> int:
        return int(np.prod(self.n))

    @property
    def num_nodes(self) -> int:
        return int(np.prod(self.n + 1))

    def cell_id(self, ijk: np.ndarray) -> np.ndarray:
        """Structured cell id of integer cell coordinates ``ijk`` (..., 3)."""
        return ijk[..., 0] + self.n[0] * (ijk[..., 1] + self.n[1] * ijk[..., 2])

    def visit_key(self, ijk: np.ndarray) -> np.ndarray:
        """Key (...) of cells ``ijk`` (..., 3) in the order the assembly visits them: columns of
        TILE x TILE cells in x and y, each swept bottom to top (x fastest within a layer).

        A stencil's matrix rows are those of its nodes, and the cells sharing a node come back
        to those rows soon: within the tile column the rows of a few node layers of
        (TILE + 1)^2 nodes stay in cache (L2), where a sweep over whole layers of the grid
        would keep several layers of all its nodes' rows (measured: a straddling step's kernel
        7-20 % faster at 24^3 and 32^3 cells; the same in an aligned step)."""
        ijk = np.asarray(ijk, dtype=np.int64)
        tiles = -(-self.n[:2] // TILE)
        tile = (ijk[..., 1] // TILE) * tiles[0] + ijk[..., 0] // TILE
        return (tile * self.n[2] + ijk[..., 2]) * (TILE * TILE) + (ijk[..., 1] % TILE) * TILE + ijk[..., 0] % TILE

    def cell_ijk(self, cell: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`cell_id`: (..., 3) integer coordinates."""
        cell = np.asarray(cell)
        i = cell % self.n[0]
        j = (cell // self.n[0]) % self.n[1]
        k = cell // (self.n[0] * self.n[1])
        return np.stack([i, j, k], axis=-1)

    def node_id(self, ijk: np.ndarray) -> np.ndarray:
        """Structured node id of integer node coordinates ``ijk`` (..., 3)."""
        m = self.n + 1
        return ijk[..., 0] + m[0] * (ijk[..., 1] + m[1] * ijk[..., 2])

    def node_ijk(self, node: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`node_id`: (..., 3) integer node coordinates."""
        m = self.n + 1
        node = np.asarray(node)
        return np.stack([node % m[0], (node // m[0]) % m[1], node // (m[0] * m[1])], axis=-1)

    def node_coordinates(self) -> np.ndarray:
        """(num_nodes, 3) coordinates of the nodes in structured order (x fastest)."""
        m = self.n + 1
        k, j, i = np.meshgrid(np.arange(m[2]), np.arange(m[1]), np.arange(m[0]), indexing="ij")
        ijk = np.stack([i.ravel(), j.ravel(), k.ravel()], axis=1)
        return self.origin + ijk * self.h

    def cell_nodes(self, cell_ijk: np.ndarray) -> np.ndarray:
        """(..., 8) structured node ids of the cells ``cell_ijk`` (..., 3), local tensor order."""
        return self.node_id(cell_ijk[..., None, :] + VERTEX_OFFSETS)

    def locate(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Cell (..., 3) holding each point ``x`` (..., 3) and the reference coordinates in it.

        Points on a cell face go to the cell above, except on the grid's upper faces; points
        outside the grid are attributed to the nearest boundary cell (their reference coordinates
        then fall outside [0, 1]; callers decide whether that is allowed).
        """
        s = (np.asarray(x, dtype=float) - self.origin) / self.h
        ijk = np.clip(np.floor(s).astype(np.int64), 0, self.n - 1)
        return ijk, s - ijk

    def contains(self, x: np.ndarray, tol: float = 1e-12) -> np.ndarray:
        """Boolean (...,): is each point inside the closed grid box (with relative tolerance)?"""
        eps = tol * self.h
        return np.all((x >= self.origin - eps) & (x <= self.upper + eps), axis=-1)


def q1_basis(xi: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Trilinear basis on a cube of edge ``h`` at reference coordinates ``xi`` (..., 3).

    Returns ``N`` (..., 8) and its physical gradient ``dN`` (..., 8, 3) [1/m], local tensor order.
    """
    xi = np.asarray(xi, dtype=float)
    # 1D factors (..., 3, 2): value of the "0" and "1" linear functions along each axis
    one_d = np.stack([1.0 - xi, xi], axis=-1)
    d_one_d = np.broadcast_to(np.array([-1.0, 1.0]) / h, one_d.shape)
    ox, oy, oz = VERTEX_OFFSETS.T
    fx, fy, fz = one_d[..., 0, ox], one_d[..., 1, oy], one_d[..., 2, oz]
    gx, gy, gz = d_one_d[..., 0, ox], d_one_d[..., 1, oy], d_one_d[..., 2, oz]
    N = fx * fy * fz
    dN = np.stack([gx * fy * fz, fx * gy * fz, fx * fy * gz], axis=-1)
    return N, dN
