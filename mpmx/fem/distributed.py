"""PETSc linear algebra of the Newton system: local blocks -> global matrix and vectors.

Each rank assembles what its own GIMPs and corners touch into a *local* matrix over the nodes it
touches (its "touched" blocks, sorted by global block; PETSc AIJ with block size 3, built on the
arrays of :class:`mpmx.assembly.StepSystem`). In serial the touched set is every node and the
local matrix is the global one. In parallel the
local matrices are the subdomain matrices of a PETSc MATIS, which PETSc converts to a
distributed AIJ matrix, summing the overlaps and moving off-rank rows itself.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from mpi4py import MPI
from petsc4py import PETSc


def block_matrix(indptr: np.ndarray, indices: np.ndarray, data: np.ndarray) -> PETSc.Mat:
    """A rank's local matrix: sequential AIJ on the scalar CSR ``indptr``, ``indices`` and the
    values ``data`` in place (PETSc keeps a reference; no copy), with block size 3 (one block
    per node: GAMG's rigid-body near-null space needs it). petsc4py 3.18's
    ``createAIJWithArrays`` ignores its ``bsize`` on one process, so the block size is set after:
    the serial Newton matrices had block size 1 and GAMG no near-null space."""
    n = int(indptr.size) - 1
    A = PETSc.Mat().createAIJWithArrays((n, n), (indptr, indices, data), comm=PETSc.COMM_SELF)
    A.setBlockSize(3)
    A.assemble()
    return A


def to_scipy(A: PETSc.Mat) -> sp.csr_matrix:
    """A serial PETSc matrix as scipy CSR (for checks)."""
    indptr, indices, data = A.convert("aij").getValuesCSR()
    return sp.csr_matrix((data, indices, indptr), shape=A.getSize())


class EntrySubset:
    """A matrix of some of the stored entries of ``A``: this rank's rows, the entries at the
    positions ``kept`` (sorted) of its local CSR ``indices``/``data`` (:meth:`PETSc.Mat.getValuesCSR`),
    rows by ``kept_indptr``. :meth:`update` takes a later matrix of ``A``'s pattern: the values
    in place, so that a factorisation of :attr:`mat` redoes its numbers only. In serial PETSc
    uses the values array itself (one ``np.take``); in parallel they go in by ``setValuesCSR``.
    Collective (the parallel matrix)."""

    def __init__(self, A: PETSc.Mat, indices: np.ndarray, data: np.ndarray, kept_indptr: np.ndarray,
                 kept: np.ndarray):
        self.kept = kept
        self.pattern = (np.asarray(kept_indptr, dtype=PETSc.IntType), indices[kept].astype(PETSc.IntType))
        values = data[kept]
        if A.getComm().getSize() == 1:
            self.mat = PETSc.Mat().createAIJWithArrays(A.getSize(), (*self.pattern, values), comm=PETSc.COMM_SELF)
            self._values = values
        else:
            self.mat = PETSc.Mat().createAIJ(size=A.getSizes(), csr=(*self.pattern, values), comm=A.getComm())
            self._values = None
        self.mat.assemble()

    def update(self, A: PETSc.Mat) -> None:
        """The values of ``A`` (the pattern of the matrix this subset was made of) at ``kept``."""
        values = A.getValuesCSR()[2]
        if self._values is not None:
            np.take(values, self.kept, out=self._values)
        else:
            self.mat.setValuesCSR(*self.pattern, values[self.kept])
        self.mat.assemble()  # a new state: the next set-up redoes the numbers


class DistributedSystem:
    """Maps between a rank's touched blocks (local arrays) and the global PETSc objects."""

    def __init__(self, comm: MPI.Comm, touched_blocks: np.ndarray, num_blocks: int,
                 block_range: tuple[int, int]):
        self.comm = comm
        self.serial = comm.size == 1
        self.touched = touched_blocks  # (nt,) sorted global blocks
        self.num_blocks = num_blocks
        self.block_range = block_range
        n_owned = block_range[1] - block_range[0]
        self.sizes = (3 * n_owned, 3 * num_blocks)
        self.local_dofs = (3 * touched_blocks[:, None] + np.arange(3)).ravel().astype(PETSc.IntType)
        self._matis = None
        self._aij = None
        if not self.serial:
            self.lgmap = PETSc.LGMap().create(touched_blocks.astype(PETSc.IntType), bsize=3, comm=comm)
            gvec = self.vector()
            lvec = PETSc.Vec().createSeq(self.local_dofs.size, comm=PETSc.COMM_SELF)
            iset = PETSc.IS().createGeneral(self.local_dofs, comm=PETSc.COMM_SELF)
            self._scatter = PETSc.Scatter().create(gvec, iset, lvec, None)
            self._lvec, self._gvec_tmpl = lvec, gvec

    def vector(self) -> PETSc.Vec:
        """A zero global vector."""
        v = PETSc.Vec().createMPI(self.sizes, comm=self.comm)
        v.set(0.0)
        return v

    def to_global(self, local: np.ndarray) -> PETSc.Vec:
        """Sum the ranks' local arrays (over touched dofs) into a global vector."""
        v = self.vector()
        if self.serial:
            v.array[:] = local
        else:
            v.setValues(self.local_dofs, local, addv=PETSc.InsertMode.ADD_VALUES)
            v.assemble()
        return v

    def to_local(self, v: PETSc.Vec) -> np.ndarray:
        """Values of a global vector at this rank's touched dofs."""
        if self.serial:
            return v.array.copy()
        self._scatter.scatter(v, self._lvec, addv=PETSc.InsertMode.INSERT_VALUES,
                              mode=PETSc.ScatterMode.FORWARD)
        return self._lvec.array.copy()

    def matrix(self, local: PETSc.Mat) -> PETSc.Mat:
        """The global matrix from this rank's local block matrix (consumed)."""
        if self.serial:
            return local
        if self._matis is None:
            self._matis = PETSc.Mat().createIS((self.sizes, self.sizes), lgmapr=self.lgmap,
                                               lgmapc=self.lgmap, comm=self.comm)
        self._matis.setISLocalMat(local)
        self._matis.assemble()
        local.destroy()
        # petsc4py converts in place when out is None: pass an empty Mat the first time
        self._aij = self._matis.convert("aij", out=self._aij if self._aij is not None else PETSc.Mat())
        return self._aij

    def gather(self, v: PETSc.Vec) -> np.ndarray | None:
        """The whole vector on rank 0 (None elsewhere)."""
        if self.serial:
            return v.array.copy()
        scatter, out = PETSc.Scatter().toZero(v)
        scatter.scatter(v, out, addv=PETSc.InsertMode.INSERT_VALUES, mode=PETSc.ScatterMode.FORWARD)
        arr = out.array.copy() if self.comm.rank == 0 else None
        scatter.destroy(); out.destroy()
        return arr
