"""Background hexahedral mesh on dolfinx 0.5.2 and the PETSc linear algebra around it.

Dof numbering of the global system is dolfinx's: vector Q1, block size 3, dof = 3 * block + comp.
The point arithmetic works on structured node/cell ids (:mod:`mpmx.grid`); the tables here map
them to dolfinx's (reordered) numbering.
"""
from __future__ import annotations

import logging
import time

import numpy as np
import scipy.sparse as sp
from mpi4py import MPI
from petsc4py import PETSc

import dolfinx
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


class Background:
    """dolfinx box mesh of hexahedra matching ``grid``, its vector Q1 space and dof tables."""

    def __init__(self, grid: StructuredGrid, comm: MPI.Comm = MPI.COMM_WORLD):
        self.grid = grid
        self.comm = comm
        t0 = time.perf_counter()
        self.mesh = dolfinx.mesh.create_box(
            comm, [grid.origin, grid.upper], [int(n) for n in grid.n], dolfinx.mesh.CellType.hexahedron)
        self.V = dolfinx.fem.VectorFunctionSpace(self.mesh, ("Lagrange", 1))
        self.bs = self.V.dofmap.index_map_bs
        imap = self.V.dofmap.index_map
        self.num_blocks = imap.size_local + imap.num_ghosts
        self.num_dofs = self.bs * self.num_blocks

        # structured node id -> dolfinx dof block
        X = self.V.tabulate_dof_coordinates()[: self.num_blocks]
        node_ijk = np.rint((X - grid.origin) / grid.h).astype(np.int64)
        self.node_block = np.full(grid.num_nodes, -1, dtype=np.int64)
        self.block_node = grid.node_id(node_ijk)  # dolfinx dof block -> structured node id
        self.node_block[self.block_node] = np.arange(self.num_blocks)

        # structured cell id -> dolfinx local cell
        tdim = self.mesh.topology.dim
        cmap = self.mesh.topology.index_map(tdim)
        self.num_cells_local = cmap.size_local + cmap.num_ghosts
        gdofs = self.mesh.geometry.dofmap.array.reshape(-1, 8)[: self.num_cells_local]
        mid = self.mesh.geometry.x[gdofs].mean(axis=1)
        cell_ijk = np.floor((mid - grid.origin) / grid.h).astype(np.int64)
        self.cell_local = np.full(grid.num_cells, -1, dtype=np.int64)
        self.cell_local[grid.cell_id(cell_ijk)] = np.arange(self.num_cells_local)

        # interior facets and their two cells (structured ids), for the ghost-penalty faces
        self.mesh.topology.create_connectivity(tdim - 1, tdim)
        f2c = self.mesh.topology.connectivity(tdim - 1, tdim)
        fmap = self.mesh.topology.index_map(tdim - 1)
        n_facets = fmap.size_local + fmap.num_ghosts
        counts = np.diff(f2c.offsets)[:n_facets]
        self.interior_facets = np.flatnonzero(counts == 2).astype(np.int32)
        cell_struct = np.empty(self.num_cells_local, dtype=np.int64)
        cell_struct[self.cell_local[self.cell_local >= 0]] = np.flatnonzero(self.cell_local >= 0)
        pairs = f2c.array[f2c.offsets[self.interior_facets][:, None] + np.arange(2)]
        self.facet_cells = cell_struct[pairs]  # (n_interior, 2) structured cell ids
        self._ghost_value = dolfinx.fem.Constant(self.mesh, PETSc.ScalarType(0.0))
        self._h = dolfinx.fem.Constant(self.mesh, PETSc.ScalarType(grid.h))
        self.setup_time = time.perf_counter() - t0

    # ------------------------------------------------------------------ dofs
    def node_dofs(self, nodes: np.ndarray) -> np.ndarray:
        """(..., 3) dofs of structured node ids ``nodes`` (...)."""
        return self.bs * self.node_block[nodes][..., None] + np.arange(self.bs)

    def plane_dofs(self, plane: str, component: int) -> np.ndarray:
        """Dofs of ``component`` on the nodes of a boundary ``plane`` (e.g. ``"neg z-plane"``)."""
        axis, side = PLANES[plane]
        coord = self.grid.origin[axis] + side * self.grid.n[axis] * self.grid.h
        tol = 1e-8 * self.grid.h
        verts = dolfinx.mesh.locate_entities_boundary(
            self.mesh, 0, lambda x: np.abs(x[axis] - coord) < tol)
        return np.asarray(dolfinx.fem.locate_dofs_topological(self.V.sub(component), 0, verts),
                          dtype=np.int64)

    def component_dofs(self, component: int) -> np.ndarray:
        """Every dof of ``component``."""
        return self.bs * np.arange(self.num_blocks, dtype=np.int64) + component

    # ------------------------------------------------------------------ ghost penalty
    def ghost_faces(self, active: np.ndarray, partial: np.ndarray) -> np.ndarray:
        """Local interior facets between two ``active`` cells of which one is ``partial``."""
        c0, c1 = self.facet_cells[:, 0], self.facet_cells[:, 1]
        on = active[c0] & active[c1] & (partial[c0] | partial[c1])
        return self.interior_facets[on]

    def ghost_matrix(self, active: np.ndarray, partial: np.ndarray, ghost_value: float):
        """Assemble the ghost penalty K_G [N/m] for structured-cell indicators ``active`` and
        ``partial`` (num_cells,) bool, as scipy CSR in dolfinx dof numbering; None if no face
        needs it. The form is built on the faces of this step only (JIT-cached after the first)."""
        faces = self.ghost_faces(active, partial)
        if faces.size == 0:
            return None
        tags = dolfinx.mesh.meshtags(self.mesh, self.mesh.topology.dim - 1, faces,
                                     np.ones(faces.size, dtype=np.int32))
        dS = ufl.Measure("dS", domain=self.mesh, subdomain_data=tags, subdomain_id=1)
        self._ghost_value.value = ghost_value
        form = dolfinx.fem.form(ghost_penalty_form(self.V, self._ghost_value, self._h, dS))
        A = dolfinx.fem.petsc.assemble_matrix(form)
        A.assemble()
        indptr, indices, data = A.getValuesCSR()
        A.destroy()
        return sp.csr_matrix((data, indices, indptr), shape=(self.num_dofs, self.num_dofs))

    # ------------------------------------------------------------------ output helpers
    def structured_mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """Node coordinates (num_nodes, 3) and cells (num_cells, 8) in structured numbering."""
        g = self.grid
        cells = g.cell_ijk(np.arange(g.num_cells))
        return g.node_coordinates(), g.cell_nodes(cells)


def block_matrix(indptr: np.ndarray, indices: np.ndarray, data: np.ndarray, num_blocks: int,
                 comm: MPI.Comm = MPI.COMM_SELF) -> PETSc.Mat:
    """PETSc BAIJ matrix with 3x3 blocks from a block-CSR pattern (sorted columns per row) and
    the values ``data`` (nnzb * 9,) stored row-major within each block."""
    A = PETSc.Mat().createBAIJ(size=(3 * num_blocks, 3 * num_blocks), bsize=3,
                               csr=(indptr.astype(PETSc.IntType), indices.astype(PETSc.IntType),
                                    data), comm=comm)
    A.assemble()
    return A


def to_scipy(A: PETSc.Mat) -> sp.csr_matrix:
    """A serial PETSc matrix as scipy CSR (for checks)."""
    indptr, indices, data = A.convert("aij").getValuesCSR()
    return sp.csr_matrix((data, indices, indptr), shape=A.getSize())


class LinearSolver:
    """PETSc KSP for K du = -r with Dirichlet dofs eliminated by zeroing rows and columns.

    ``kind``: ``"mumps"`` / ``"superlu_dist"`` / ``"petsc-lu"`` (direct), ``"cg-gamg"``
    (iterative, for large symmetric problems), ``"auto"`` (MUMPS if PETSc has it, else PETSc LU).
    """

    def __init__(self, comm: MPI.Comm, kind: str = "auto"):
        self.comm = comm
        if kind == "auto":
            kind = "mumps" if PETSc.Sys.hasExternalPackage("mumps") else "petsc-lu"
        self.kind = kind
        self.ksp = PETSc.KSP().create(comm)
        if kind == "cg-gamg":
            self.ksp.setType("cg")
            self.ksp.getPC().setType("gamg")
            self.ksp.setTolerances(rtol=1e-12, atol=1e-50, max_it=5000)
        else:
            self.ksp.setType("preonly")
            pc = self.ksp.getPC()
            pc.setType("lu")
            if kind in ("mumps", "superlu_dist"):
                pc.setFactorSolverType(kind)
        self.last_time = 0.0

    def solve(self, A: PETSc.Mat, rhs: np.ndarray, fixed: np.ndarray) -> np.ndarray:
        """Solve ``A x = rhs`` with ``x[fixed] = 0``; ``A`` is modified (rows/columns zeroed)."""
        t0 = time.perf_counter()
        fixed = fixed.astype(PETSc.IntType)
        A.zeroRowsColumns(fixed, diag=1.0)
        b = A.createVecRight()
        b.array[:] = rhs
        b.array[fixed] = 0.0
        x = A.createVecRight()
        self.ksp.setOperators(A)
        self.ksp.solve(b, x)
        reason = self.ksp.getConvergedReason()
        if reason < 0:
            raise FloatingPointError(f"linear solve failed (KSP reason {reason})")
        out = x.array.copy()
        b.destroy(); x.destroy()
        self.last_time = time.perf_counter() - t0
        return out
