"""Background hexahedral mesh on dolfinx 0.5.2 and the PETSc linear algebra around it.

Dof numbering of the global system is dolfinx's: vector Q1, block size 3, dof = 3 * block + comp.
The point arithmetic works on structured node/cell ids (:mod:`mpmx.grid`); the tables here map
them to dolfinx's (reordered) numbering.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
import time

import numpy as np
import scipy.sparse as sp
from mpi4py import MPI
from petsc4py import PETSc

import dolfinx
import dolfinx.cpp
import dolfinx.fem
import dolfinx.fem.petsc
import dolfinx.mesh
import ufl

from mpmx.forms.ghost import ghost_penalty_form
from mpmx.grid import StructuredGrid

for _name in ("ffcx", "UFL", "FFCX", "dolfinx"):
    logging.getLogger(_name).setLevel(logging.WARNING)

#: ``"neg x-plane"`` etc. -> (axis, side) with side 0 the minimum face, 1 the maximum face.
PLANES = {f"{s} {a}-plane": (i, j) for i, a in enumerate("xyz") for j, s in enumerate(("neg", "pos"))}


def _allgather_concat(comm: MPI.Comm, arr: np.ndarray) -> np.ndarray:
    """Concatenation over ranks (in rank order) of each rank's 1D int64 ``arr``."""
    arr = np.ascontiguousarray(arr, dtype=np.int64)
    counts = np.array(comm.allgather(arr.size))
    out = np.empty(counts.sum(), dtype=np.int64)
    comm.Allgatherv(arr, [out, counts])
    return out


def slab_partitioner(comm: MPI.Comm, n: np.ndarray):
    """A deterministic cell partitioner for ``create_box``: equal slabs of whole cell columns
    along the longer horizontal axis (so a rigid body pressing on the top face is shared by all
    ranks), with the facet-neighbour ghosts that dolfinx's shared_facet mode needs.

    PT-SCOTCH, dolfinx's default, partitions differently from run to run; with this one runs on
    the same rank count (and restarts) repeat each other bit for bit. Falls back to the default
    when there are fewer columns of cells than ranks.
    """
    nx, ny = int(n[0]), int(n[1])
    axis_cells = max(nx, ny)
    if axis_cells < comm.size:
        return dolfinx.cpp.mesh.create_cell_partitioner()

    def owner(cells: np.ndarray, nparts: int) -> np.ndarray:
        # create_box numbers its cells x fastest: cell = i + nx (j + ny k)
        index = cells % nx if nx >= ny else (cells // nx) % ny
        return ((index * nparts) // axis_cells).astype(np.int32)

    def partition(_comm, nparts: int, graph, ghosting: bool):
        n_local = graph.num_nodes
        first = comm.exscan(n_local) or 0
        own = owner(first + np.arange(n_local, dtype=np.int64), nparts)
        rows, ranks = np.arange(n_local), own
        if ghosting:  # the ranks owning a facet neighbour see the cell as a ghost
            counts = np.diff(graph.offsets)
            nbr_row = np.repeat(np.arange(n_local), counts)
            nbr_own = owner(np.asarray(graph.array, dtype=np.int64), nparts)
            other = nbr_own != own[nbr_row]
            pairs = np.unique(np.stack([nbr_row[other], nbr_own[other]], axis=1), axis=0)
            rows = np.concatenate([rows, pairs[:, 0]])
            ranks = np.concatenate([ranks, pairs[:, 1]])
        first_flag = np.concatenate([np.zeros(n_local, dtype=np.int8),
                                     np.ones(rows.size - n_local, dtype=np.int8)])
        order = np.lexsort((ranks, first_flag, rows))  # per cell: owner first, then ghost ranks
        offsets = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=n_local))])
        return dolfinx.cpp.graph.AdjacencyList_int32(ranks[order].astype(np.int32),
                                                    offsets.astype(np.int32))

    return dolfinx.cpp.mesh.create_cell_partitioner(partition)


@dataclass
class GhostFaces:
    """The ghost-penalty faces of a step, by face normal: per normal x, y, z the structured id of
    the first node of the cell below each face (f,) (sorted), the node offsets (12, 3) of the
    two cells from it and the scalar face matrix (12, 12) [N/m] (acting alike on x, y, z)."""

    groups: list  # [(anchor_node (f,), offsets (12, 3), K (12, 12))] for the normals x, y, z

    def coo(self, bg) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Global rows, columns and values of K_G (repeated entries to be summed)."""
        rows, cols, vals = [], [], []
        for anchor, offsets, K in self.groups:
            if anchor.size == 0:
                continue
            blocks = bg.node_block[anchor[:, None] + bg.grid.node_id(offsets)[None, :]]  # (f, 12)
            a, b = np.nonzero(K)
            r = bg.bs * blocks[:, a][:, :, None] + np.arange(bg.bs)  # (f, nnz, 3)
            c = bg.bs * blocks[:, b][:, :, None] + np.arange(bg.bs)
            rows.append(r.ravel()); cols.append(c.ravel())
            vals.append(np.broadcast_to(K[a, b][None, :, None], r.shape).ravel())
        if not rows:
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros(0)
        return (np.concatenate(rows).astype(np.int64), np.concatenate(cols).astype(np.int64),
                np.concatenate(vals))


class Background:
    """dolfinx box mesh of hexahedra matching ``grid``, its vector Q1 space and dof tables.

    The system's numbering is dolfinx's global one: dof = 3 * block + component, each rank
    owning a contiguous range of blocks. Tables replicated on every rank map structured node
    ids to global blocks and structured cells to their owning rank, so a rank can address any
    node a GIMP or corner touches, owned or not.
    """

    def __init__(self, grid: StructuredGrid, comm: MPI.Comm = MPI.COMM_WORLD):
        self.grid = grid
        self.comm = comm
        t0 = time.perf_counter()
        ghost_mode = dolfinx.mesh.GhostMode.shared_facet if comm.size > 1 else dolfinx.mesh.GhostMode.none
        kwargs = {}
        if comm.size > 1:
            kwargs["partitioner"] = slab_partitioner(comm, grid.n)
        self.mesh = dolfinx.mesh.create_box(
            comm, [grid.origin, grid.upper], [int(n) for n in grid.n], dolfinx.mesh.CellType.hexahedron,
            ghost_mode=ghost_mode, **kwargs)
        self.V = dolfinx.fem.VectorFunctionSpace(self.mesh, ("Lagrange", 1))
        self.bs = self.V.dofmap.index_map_bs
        imap = self.V.dofmap.index_map
        self.num_owned_blocks = imap.size_local
        self.block_range = tuple(imap.local_range)  # owned global blocks [b0, b1)
        self.num_blocks = imap.size_global  # global
        self.num_dofs = self.bs * self.num_blocks

        # structured node id <-> global dof block (replicated tables)
        n_local = imap.size_local + imap.num_ghosts
        X = self.V.tabulate_dof_coordinates()[:n_local]
        local_nodes = grid.node_id(np.rint((X - grid.origin) / grid.h).astype(np.int64))
        self.owned_nodes = local_nodes[: imap.size_local]
        owned_global = np.arange(*self.block_range, dtype=np.int64)
        nodes_all = _allgather_concat(comm, self.owned_nodes)
        blocks_all = _allgather_concat(comm, owned_global)
        self.node_block = np.full(grid.num_nodes, -1, dtype=np.int64)  # struct node -> global block
        self.node_block[nodes_all] = blocks_all
        self.block_node = np.empty(self.num_blocks, dtype=np.int64)  # global block -> struct node
        self.block_node[blocks_all] = nodes_all

        # structured cell id <-> dolfinx local cell; owning rank of every cell (replicated)
        tdim = self.mesh.topology.dim
        cmap = self.mesh.topology.index_map(tdim)
        self.num_cells_local = cmap.size_local + cmap.num_ghosts
        gdofs = self.mesh.geometry.dofmap.array.reshape(-1, 8)[: self.num_cells_local]
        mid = self.mesh.geometry.x[gdofs].mean(axis=1)
        cell_struct = grid.cell_id(np.floor((mid - grid.origin) / grid.h).astype(np.int64))
        self.cell_local = np.full(grid.num_cells, -1, dtype=np.int64)
        self.cell_local[cell_struct] = np.arange(self.num_cells_local)
        self.owned_cells = cell_struct[: cmap.size_local]
        self.cell_owner = np.empty(grid.num_cells, dtype=np.int32)
        counts = comm.allgather(self.owned_cells.size)
        self.cell_owner[_allgather_concat(comm, self.owned_cells)] = np.repeat(
            np.arange(comm.size, dtype=np.int32), counts)

        # interior facets and their two cells (structured ids), for the ghost-penalty faces
        self.mesh.topology.create_connectivity(tdim - 1, tdim)
        f2c = self.mesh.topology.connectivity(tdim - 1, tdim)
        fmap = self.mesh.topology.index_map(tdim - 1)
        counts = np.diff(f2c.offsets)[: fmap.size_local]  # owned facets: each integrated once
        self.interior_facets = np.flatnonzero(counts == 2).astype(np.int32)
        pairs = f2c.array[f2c.offsets[self.interior_facets][:, None] + np.arange(2)]
        self.facet_cells = cell_struct[pairs]  # (n_interior, 2) structured cell ids
        self._facet_lower = self.facet_cells.min(axis=1)  # the cell below / behind the face
        diff = np.abs(grid.cell_ijk(self.facet_cells[:, 0]) - grid.cell_ijk(self.facet_cells[:, 1]))
        self._facet_axis = np.argmax(diff, axis=1)  # the face normal
        self._ghost_value = dolfinx.fem.Constant(self.mesh, PETSc.ScalarType(0.0))
        self._h = dolfinx.fem.Constant(self.mesh, PETSc.ScalarType(grid.h))
        self.setup_time = time.perf_counter() - t0

    # ------------------------------------------------------------------ dofs
    def node_dofs(self, nodes: np.ndarray) -> np.ndarray:
        """(..., 3) global dofs of structured node ids ``nodes`` (...)."""
        return self.bs * self.node_block[nodes][..., None] + np.arange(self.bs)

    def plane_dofs(self, plane: str, component: int) -> np.ndarray:
        """Owned global dofs of ``component`` on the nodes of a boundary ``plane``."""
        axis, side = PLANES[plane]
        coord = self.grid.origin[axis] + side * self.grid.n[axis] * self.grid.h
        tol = 1e-8 * self.grid.h
        verts = dolfinx.mesh.locate_entities_boundary(
            self.mesh, 0, lambda x: np.abs(x[axis] - coord) < tol)
        local = np.asarray(dolfinx.fem.locate_dofs_topological(self.V.sub(component), 0, verts),
                           dtype=np.int64)
        local = local[local < self.bs * self.num_owned_blocks]
        return local + self.bs * self.block_range[0]

    def component_dofs(self, component: int) -> np.ndarray:
        """Every owned global dof of ``component``."""
        return self.bs * np.arange(*self.block_range, dtype=np.int64) + component

    def owned_node_dofs(self, nodes: np.ndarray) -> np.ndarray:
        """Owned global dofs (flat) of the structured ``nodes`` that this rank owns."""
        blocks = self.node_block[nodes]
        blocks = blocks[(blocks >= self.block_range[0]) & (blocks < self.block_range[1])]
        return (self.bs * blocks[:, None] + np.arange(self.bs)).ravel()

    # ------------------------------------------------------------------ ghost penalty
    def ghost_faces(self, active: np.ndarray, partial: np.ndarray) -> np.ndarray:
        """Local interior facets between two ``active`` cells of which one is ``partial``."""
        c0, c1 = self.facet_cells[:, 0], self.facet_cells[:, 1]
        on = active[c0] & active[c1] & (partial[c0] | partial[c1])
        return self.interior_facets[on]

    def ghost_stencils(self, active: np.ndarray, partial: np.ndarray, ghost_value: float):
        """The ghost penalty K_G [N/m] on this rank's owned faces between two ``active`` cells of
        which one is ``partial`` ((num_cells,) bool), as a :class:`GhostFaces`, or None when no
        face needs it anywhere (collective).

        Every face of the uniform grid has the geometry of one of three reference faces (normal
        x, y or z), and the form is linear in the ghost value and acts on each displacement
        component alike: K_G is the sum over the faces of ghost_value times a reference 12-node
        scalar matrix (:meth:`ghost_face_matrices`, assembled once by dolfinx from the UFL form)
        times the 3x3 identity. (:meth:`ghost_entries_dolfinx` assembles the form on the faces
        themselves; the two agree to round-off, tested.)"""
        faces = self.ghost_faces(active, partial)
        if self.comm.allreduce(faces.size) == 0:
            return None
        on = np.isin(self.interior_facets, faces)
        lower, axis = self._facet_lower[on], self._facet_axis[on]
        g = self.grid
        groups = []
        for d, (offsets, K) in enumerate(self.ghost_face_matrices()):
            cells = np.sort(lower[axis == d])
            groups.append((np.asarray(g.node_id(g.cell_ijk(cells)), dtype=np.int64), offsets, ghost_value * K))
        return GhostFaces(groups=groups)

    def ghost_entries(self, active: np.ndarray, partial: np.ndarray, ghost_value: float):
        """:meth:`ghost_stencils` as COO entries: global rows, global columns and values (repeated
        entries to be summed), or None."""
        ghost = self.ghost_stencils(active, partial, ghost_value)
        return None if ghost is None else ghost.coo(self)

    def ghost_face_matrices(self) -> list:
        """Per face normal x, y, z: node offsets (12, 3) of the two cells sharing the face from
        the lower cell's first node, and the scalar ghost-penalty matrix (12, 12) of that face
        for a unit ghost value: the UFL form assembled by dolfinx on a two-cell mesh of this
        grid's cell size (on this process alone; once)."""
        if getattr(self, "_ghost_faces_ref", None) is None:
            h = self.grid.h
            ref = []
            for d in range(3):
                n = [1, 1, 1]
                n[d] = 2
                msh = dolfinx.mesh.create_box(MPI.COMM_SELF, [np.zeros(3), h * np.array(n, dtype=float)], n,
                                              dolfinx.mesh.CellType.hexahedron)
                V = dolfinx.fem.VectorFunctionSpace(msh, ("Lagrange", 1))
                value = dolfinx.fem.Constant(msh, PETSc.ScalarType(1.0))
                hc = dolfinx.fem.Constant(msh, PETSc.ScalarType(h))
                form = dolfinx.fem.form(ghost_penalty_form(V, value, hc, ufl.Measure("dS", domain=msh)))
                A = dolfinx.fem.petsc.assemble_matrix(form)
                A.assemble()
                indptr, indices, data = A.getValuesCSR()
                K = sp.csr_matrix((data, indices, indptr), shape=A.getSize()).toarray()[0::3, 0::3]  # component 0
                A.destroy()
                X = V.tabulate_dof_coordinates()  # (12, 3) node coordinates by block
                offsets = np.rint(X / h).astype(np.int64)
                ref.append((offsets, K))
            self._ghost_faces_ref = ref
        return self._ghost_faces_ref

    def ghost_entries_dolfinx(self, active: np.ndarray, partial: np.ndarray, ghost_value: float):
        """:meth:`ghost_entries` by dolfinx assembling the form on this step's faces (owned rows,
        global columns; the reference for the tests)."""
        faces = self.ghost_faces(active, partial)
        if self.comm.allreduce(faces.size) == 0:
            return None
        tags = dolfinx.mesh.meshtags(self.mesh, self.mesh.topology.dim - 1, faces,
                                     np.ones(faces.size, dtype=np.int32))
        dS = ufl.Measure("dS", domain=self.mesh, subdomain_data=tags, subdomain_id=1)
        self._ghost_value.value = ghost_value
        form = dolfinx.fem.form(ghost_penalty_form(self.V, self._ghost_value, self._h, dS))
        A = dolfinx.fem.petsc.assemble_matrix(form)
        A.assemble()
        indptr, indices, data = A.getValuesCSR()  # owned rows, global columns
        r0 = A.getOwnershipRange()[0]
        A.destroy()
        rows = r0 + np.repeat(np.arange(len(indptr) - 1), np.diff(indptr))
        keep = data != 0.0
        return rows[keep].astype(np.int64), indices[keep].astype(np.int64), data[keep]

    # ------------------------------------------------------------------ output helpers
    def structured_mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """Node coordinates (num_nodes, 3) and cells (num_cells, 8) in structured numbering."""
        g = self.grid
        cells = g.cell_ijk(np.arange(g.num_cells))
        return g.node_coordinates(), g.cell_nodes(cells)
