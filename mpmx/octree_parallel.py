"""The octree mesh under ``mpirun -n N`` (issue 14): what is shared, what is split.

Every rank builds the same octree (the same bodies at the same places, the same refinement),
the same node lattice, constraints T and free-node numbering: the tree is small and
deterministic. What is split over the ranks:

- **rows**: the free nodes (PETSc's block rows), numbered slab by slab (:func:`free_numbering`),
  each rank owning the nodes in its GIMP slab (:func:`block_range`);
- **GIMPs**: in slabs of the initial GIMP box along its longer horizontal axis, by the GIMP's
  centre (:class:`GimpSlabs`; the slabs do not follow the leaves, so a rigid body pressing on
  the top is shared by every rank, as :func:`mpmx.fem.background.slab_partitioner` does on the
  uniform grid). A GIMP and the GIMPs it splits into stay on its rank until the next
  :func:`mpmx.simulation.migrate`; a split is rank-count independent
  (:func:`mpmx.octree.split_to_leaves` with ``comm``);
- **contact corners**: those of a rank's GIMPs (so each is evaluated once);
- **ghost faces**: the entries of K_G in the rows a rank owns.

Each rank assembles its share into a local matrix over the free nodes it touches
(:func:`localise`: the stencils of its GIMPs, its corners' nodes, the columns of its ghost
rows and the rows it owns), as the uniform path's :class:`mpmx.assembly.StepSystem` does, and
:class:`mpmx.fem.DistributedSystem` sums them (PETSc MATIS). Leaf sums (fill fractions, GIMPs
per leaf) and node flags (supported nodes) are summed over the ranks (:func:`summed`).
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp

from mpmx.points import GimpState, take


def block_range(num_blocks: int, comm, ranges: np.ndarray | None = None) -> tuple[int, int]:
    """The free nodes [b0, b1) that rank ``comm.rank`` owns: ``ranges`` (size + 1,) the first
    free node of each rank's (:func:`free_numbering`), or else equal contiguous ranges."""
    size = 1 if comm is None else comm.size
    rank = 0 if comm is None else comm.rank
    if ranges is not None and len(ranges) == size + 1:
        return (int(ranges[rank]), int(ranges[rank + 1]))
    return (rank * num_blocks // size, (rank + 1) * num_blocks // size)


def free_numbering(tree, lattice: np.ndarray, slabs: "GimpSlabs | None"):
    """T (q, f) CSR with sorted indices, the free nodes (f,) (:meth:`mpmx.octree.Octree.
    constraints` of the nodes ``lattice`` (q, 3)) and the first free node of each rank's rows
    (size + 1,) or None. With several ranks the free nodes are ordered by the GIMP slab holding
    them (:meth:`GimpSlabs.owner`; in lattice order within a slab), so that a rank owns the
    rows of its GIMPs' nodes; with one rank, in lattice order."""
    T, free = tree.constraints(lattice)
    ranges = None
    if slabs is not None and slabs.size > 1:
        slab = slabs.owner(tree.node_coordinates(lattice[free]))
        order = np.argsort(slab, kind="stable")
        T, free = T.tocsc()[:, order], free[order]
        ranges = np.concatenate([[0], np.cumsum(np.bincount(slab, minlength=slabs.size))])
    T = T.tocsr()
    T.sort_indices()
    return T, free, ranges


def summed(comm, values: np.ndarray) -> np.ndarray:
    """``values`` (any shape, numbers or bool) summed over the ranks (a bool array: or)."""
    values = np.asarray(values)
    if comm is None or comm.size == 1:
        return values
    if values.dtype == bool:
        return comm.allreduce(values.astype(np.int64)) > 0
    return comm.allreduce(values)


@dataclass
class GimpSlabs:
    """Which rank holds a GIMP: slab ``floor(size (x_axis - lo) / width)`` of its centre,
    clipped to 0..size-1."""

    axis: int  # 0 (x) or 1 (y): the longer horizontal axis of the initial GIMP box
    lo: float  # [m] where the box starts along it
    width: float  # [m] its extent along it
    size: int  # ranks

    @classmethod
    def of_box(cls, origin: np.ndarray, extent: np.ndarray, comm) -> "GimpSlabs":
        axis = 0 if extent[0] >= extent[1] else 1
        return cls(axis, float(origin[axis]), float(extent[axis]), 1 if comm is None else comm.size)

    def owner(self, x: np.ndarray) -> np.ndarray:
        """(n,) rank of the GIMPs centred at ``x`` (n, 3)."""
        s = np.floor((x[:, self.axis] - self.lo) / self.width * self.size).astype(np.int64)
        return np.clip(s, 0, self.size - 1)

    def own(self, state: GimpState, rank: int) -> GimpState:
        """The GIMPs of ``state`` (every rank's) that ``rank`` holds, in their order."""
        if self.size == 1:
            return state
        return take(state, np.flatnonzero(self.owner(state.x) == rank))


def localise(mesh, basis, corners, ghost: sp.csr_matrix | None):
    """A rank's share of a step's system in its local numbering: the free nodes it touches,
    ``touched`` (t,) sorted (its GIMPs' stencils, its corners' nodes, the columns of the ghost
    rows it owns, and the rows it owns), and ``basis`` (stencils), ``corners`` (nodes) and the
    owned rows of ``ghost`` (t, t) renumbered to positions in ``touched``. In serial: all free
    nodes, nothing renumbered."""
    comm = mesh.comm
    if comm is None or comm.size == 1:
        return np.arange(mesh.num_blocks, dtype=np.int64), basis, corners, ghost
    b0, b1 = mesh.block_range
    parts = [np.arange(b0, b1, dtype=np.int64)] + [g.stencils.ravel() for g in basis.groups]
    if corners is not None and corners.size:
        parts.append(corners.nodes.ravel())
    rows = None
    if ghost is not None:
        rows = ghost.tocsr()[b0:b1].tocoo()
        parts.append(rows.col.astype(np.int64))
    touched = np.unique(np.concatenate(parts)).astype(np.int64)

    def local(nodes):
        return np.searchsorted(touched, nodes).astype(np.int64)

    basis = replace(basis, groups=[replace(g, stencils=local(g.stencils)) for g in basis.groups])
    if corners is not None and corners.size:
        corners.nodes = local(corners.nodes)
    if rows is not None:
        t = touched.size
        ghost = sp.csr_matrix((rows.data, (local(rows.row + b0), local(rows.col))), shape=(t, t))
        ghost = ghost if ghost.nnz else None
    return touched, basis, corners, ghost


def owned(dofs: np.ndarray, mesh) -> np.ndarray:
    """The global ``dofs`` in this rank's rows."""
    b0, b1 = mesh.block_range
    return dofs[(dofs >= 3 * b0) & (dofs < 3 * b1)]
