"""Geometric multigrid on the structured background grid: the trilinear interpolations between
the grid and its coarsenings by 2, as PETSc matrices, and the V-cycle (:func:`set_levels`) for PCMG (``"linear solver": "cg-gmg"`` and
``"gmg-reuse"``, :class:`mpmx.fem.linear.LinearSolver`).

The coarse operators are Galerkin's (P^T A P, made by PETSc), so the hierarchy needs only the
interpolations: each coarse level halves the cells along every axis that has more than one
(ceil(n / 2): a coarse node may lie one coarse cell beyond the domain), until the coarsest
level has at most :data:`COARSEST_DOFS` dofs. A fine node at an even index along an axis is a
coarse node, an odd one the mean of its two neighbours; in 3D the tensor product (up to 8
coarse nodes). Trilinear interpolation reproduces every linear displacement field, the rigid
modes among them, so no near-null space is needed (as smoothed aggregation does).

Dof numbering: level 0 is the Newton matrix's (dof 3 b + c of the global block b, dolfinx's
ownership ranges); a coarse node belongs to the rank that owns the fine node at its position,
and each level numbers its nodes rank by rank. Dofs past the grid's (the free rigid bodies'
6 each, owned by the last rank) are carried to every level unchanged.

Measured (2-core VM, CG to 1e-12, one ILU(0) sweep each way): the 32^3 cube's Newton matrices
(107,811 dofs, 8.2-13.5 M entries) 7 iterations, 0.5-0.9 s set-up + 0.6-1.0 s, where CG + GAMG
takes 51-65 iterations, 1.0 + 4.4 s; the pressed sphere's (27,783 dofs, 7.0 M entries) 7
iterations at a penalty factor of 50 and 1000, 2 at 10^4, 0.6 + 0.6 s (GAMG 52, 0.8 + 5.0 s).
One SOR sweep instead took 16-62 iterations, Chebyshev with Jacobi 13-200 (docs/method.md).
See bench/newton_cost.py and bench/penalty_krylov.py.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

#: the finest smoother factorises the near couplings alone (:meth:`KeptLevels.attach_smoother`)
#: where they are at most this share of the Newton matrix's entries (the pressed icosphere's
#: deformed matrices: 24 %)
SMOOTHER_MAX_KEPT = 0.5
#: the most near couplings of a row: 3 dofs of the 3^3 nodes of a node's cells
NEAR_PER_ROW = 81
#: the coarsest level has at most this many grid dofs (solved by LU). Its LU is redone with
#: each set-up, and a Galerkin coarse matrix is dense: at 3000 the pressed sphere on 16^3 cells
#: (14,739 dofs) kept 8^3 cells (2,187 dofs) as its coarsest level, and its LU took 40 % of
#: the solve; at 1000 (4^3 cells) the solve took 0.27-0.35 s per Newton iteration instead of
#: 0.47, on 12^3 and 14^3 cells 0.087 and 0.165 s instead of 0.133 and 0.233, the same Newton
#: iterations, CG iterations within 2 % (bench/solver_crossover.py; 400 was no better)
COARSEST_DOFS = 1000


def level_cells(n: np.ndarray) -> list[np.ndarray]:
    """Cells per axis of each level, finest first: halved (ceil) along the axes with more than
    one cell, until the nodes of a level hold at most :data:`COARSEST_DOFS` dofs or no axis
    can be halved."""
    levels = [np.asarray(n, dtype=np.int64)]
    while 3 * np.prod(levels[-1] + 1) > COARSEST_DOFS and np.any(levels[-1] > 1):
        m = levels[-1]
        levels.append(np.where(m > 1, (m + 1) // 2, m))
    return levels


def _axis_weights(n_fine: int, n_coarse: int) -> sp.csr_matrix:
    """(n_fine + 1, n_coarse + 1) linear interpolation along one axis (identity if not halved)."""
    i = np.arange(n_fine + 1)
    if n_coarse == n_fine:
        return sp.identity(n_fine + 1, format="csr")
    odd = i % 2 == 1
    rows = np.concatenate([i[~odd], i[odd], i[odd]])
    cols = np.concatenate([i[~odd] // 2, i[odd] // 2, i[odd] // 2 + 1])
    vals = np.concatenate([np.ones((~odd).sum()), np.full(odd.sum(), 0.5), np.full(odd.sum(), 0.5)])
    return sp.csr_matrix((vals, (rows, cols)), shape=(n_fine + 1, n_coarse + 1))


def node_interpolation(n_fine: np.ndarray, n_coarse: np.ndarray) -> sp.csr_matrix:
    """(fine nodes, coarse nodes) trilinear interpolation, structured ids (x fastest)."""
    Px, Py, Pz = (_axis_weights(int(a), int(b)) for a, b in zip(n_fine, n_coarse))
    return sp.kron(Pz, sp.kron(Py, Px), format="csr")


def _ids(n: np.ndarray) -> np.ndarray:
    """(num nodes, 3) ijk of the structured nodes of ``n`` cells per axis, x fastest."""
    m = n + 1
    k, j, i = np.meshgrid(np.arange(m[2]), np.arange(m[1]), np.arange(m[0]), indexing="ij")
    return np.stack([i.ravel(), j.ravel(), k.ravel()], axis=1)


class GridHierarchy:
    """The interpolations of :func:`level_cells`'s levels, numbered as described above.

    ``n`` cells per axis of the background grid, ``node_block`` (fine nodes,) its global block of
    each structured node, ``block_ranges`` (ranks, 2) each rank's owned blocks, ``rank``. The
    level numberings are computed alike on every rank (a coarse level has 1/8 of the nodes)."""

    def __init__(self, n: np.ndarray, node_block: np.ndarray, block_ranges: np.ndarray, rank: int):
        self.cells = level_cells(n)
        self.rank = rank
        self.block_ranges = np.asarray(block_ranges, dtype=np.int64).reshape(-1, 2)
        starts = self.block_ranges[:, 0]
        fine_owner = np.searchsorted(starts, node_block, side="right") - 1  # (fine nodes,)
        self.owner = [fine_owner]  # per level: owning rank of each structured node
        self.number = [node_block]  # per level: global node (block) number of each structured node
        self.block_ijk = np.empty((node_block.size, 3), dtype=np.int64)  # (grid blocks, 3)
        self.block_ijk[node_block] = _ids(self.cells[0])  # the structured indices of each global block
        scale = np.ones(3, dtype=np.int64)
        n0 = self.cells[0]
        for fine, coarse in zip(self.cells[:-1], self.cells[1:]):
            scale = scale * np.where(coarse < fine, 2, 1)
            pos = np.minimum(_ids(coarse) * scale, n0)  # the fine node at each coarse node
            owner = fine_owner[pos[:, 0] + (n0[0] + 1) * (pos[:, 1] + (n0[1] + 1) * pos[:, 2])]
            order = np.lexsort((np.arange(owner.size), owner))
            number = np.empty(owner.size, dtype=np.int64)
            number[order] = np.arange(owner.size)
            self.owner.append(owner)
            self.number.append(number)

    @property
    def num_levels(self) -> int:
        return len(self.cells)

    def local_interpolation(self, level: int, extra: int) -> tuple[sp.csr_matrix, tuple, tuple]:
        """The rows this rank owns of the interpolation from level ``level + 1`` to ``level``, in
        global dof numbers: (CSR (owned rows, all coarse dofs), (owned rows, rows), (owned
        columns, columns)); ``extra`` dofs past the grid's are carried unchanged (last rank)."""
        fine, coarse = self.cells[level], self.cells[level + 1]
        P = node_interpolation(fine, coarse)
        owner_f, owner_c = self.owner[level], self.owner[level + 1]
        mine = np.flatnonzero(owner_f == self.rank)
        mine = mine[np.argsort(self.number[level][mine])]  # owned rows in global order
        rows = P[mine].tocoo()
        col_nodes = self.number[level + 1][rows.col]
        n_rows_local, n_cols_local = 3 * mine.size, 3 * int(np.sum(owner_c == self.rank))
        n_rows, n_cols = 3 * owner_f.size, 3 * owner_c.size
        r = (3 * rows.row[:, None] + np.arange(3)).ravel()
        c = (3 * col_nodes[:, None] + np.arange(3)).ravel()
        v = np.repeat(rows.data, 3)
        last = self.rank == len(self.block_ranges) - 1
        if extra:
            if last:
                r = np.concatenate([r, n_rows_local + np.arange(extra)])
                c = np.concatenate([c, n_cols + np.arange(extra)])
                v = np.concatenate([v, np.ones(extra)])
                n_rows_local += extra
                n_cols_local += extra
            n_rows += extra
            n_cols += extra
        M = sp.csr_matrix((v, (r, c)), shape=(n_rows_local, n_cols))
        M.sort_indices()
        return M, (n_rows_local, n_rows), (n_cols_local, n_cols)

    def petsc_interpolations(self, comm, extra: int = 0) -> list:
        """PETSc AIJ interpolations, finest first (level l + 1 -> l), on ``comm`` (petsc4py)."""
        from petsc4py import PETSc

        out = []
        for level in range(self.num_levels - 1):
            M, rows, cols = self.local_interpolation(level, extra)
            P = PETSc.Mat().createAIJ(size=(rows, cols), csr=(M.indptr.astype(PETSc.IntType),
                                                             M.indices.astype(PETSc.IntType), M.data),
                                      comm=comm)
            P.assemble()
            out.append(P)
        return out


def hierarchy_of(bg) -> GridHierarchy:
    """The :class:`GridHierarchy` of a uniform background (:class:`mpmx.fem.background.Background`);
    collective (the block ranges are gathered)."""
    ranges = np.array(bg.comm.allgather(tuple(bg.block_range)), dtype=np.int64)
    return GridHierarchy(bg.grid.n, bg.node_block, ranges, bg.comm.rank)


def set_levels(pc, interpolations: list, parallel: bool, symmetric: bool = False) -> None:
    """Make ``pc`` (petsc4py PCMG) the V-cycle of :mod:`mpmx.fem.multigrid`: its levels from
    the ``interpolations`` (finest first), one ILU(0) sweep before and after each coarse
    correction (incomplete Cholesky, ICC(0), for a ``symmetric`` matrix: the same iterations
    for 12 % less time; when ``parallel``, additive Schwarz with an overlap of one row layer and
    ILU(0) on each rank's rows: block Jacobi without the overlap took 7x the serial iterations on
    the 32^3 cube, 208 against 28, Schwarz 28) and LU on
    the coarsest level (redundant on every rank when ``parallel``). The Galerkin coarse
    matrices are asked for by the caller's options (``pc_mg_galerkin both``)."""
    pc.setMGLevels(len(interpolations) + 1)
    for k, P in enumerate(interpolations):  # PCMG's level L - 1 is the finest
        pc.setMGInterpolation(len(interpolations) - k, P)
    for level in range(1, len(interpolations) + 1):
        smoother = pc.getMGSmoother(level)
        smoother.setType("richardson")
        # asm's sub-solver is ILU(0) by default (its options are read at its set-up)
        smoother.getPC().setType("asm" if parallel else "icc" if symmetric else "ilu")
        smoother.setTolerances(max_it=1)
    coarse = pc.getMGCoarseSolve()
    coarse.setType("preonly")
    coarse.getPC().setType("redundant" if parallel else "lu")


class KeptLevels:
    """PCMG's levels (:func:`set_levels`) for the Newton matrices of one sparsity pattern (the
    iterations of a step), set up on the kept matrix of :class:`mpmx.fem.linear.LinearSolver`
    (``cg-gmg`` and ``gmg-reuse``), into which each Newton matrix of that pattern has its values
    copied.

    A new pattern (a new kept matrix) gets new levels: the interpolations (made once) and the
    smoothers; PCMG makes the Galerkin coarse matrices P^T A P (``pc_mg_galerkin both``). A
    later matrix of the same pattern, its values in the same kept matrix, keeps them: PETSc then
    redoes only the numbers of the products and of the smoothers' ILU(0) or ICC(0) factors, and
    the solution is a fresh set-up's, bit for bit (tests/test_multigrid.py). Measured on the
    pressed icosphere (bench/newton_cost.py, 27,783 dofs, 7.0 M entries): 0.32 s of set-up per
    solve against 0.59 s for a whole one.

    Why not PETSc's own reuse: PCMG sets its finest residual matrix once (at its first set-up)
    and recomputes its Galerkin products in place, so a new matrix object of the same pattern
    left the residual on the first one (the pressed sphere: 60 CG iterations per solve
    instead of 7) and one of another pattern kept the last pattern's products (the cube's
    second increment: 116 instead of 39). Also tried: keeping the pattern's first coarse
    matrices for its later matrices (the finest smoother alone refactored): 0.04 s less per
    set-up on the icosphere, 15 % more CG iterations, and a GMRES breakdown on a coefficient
    jump of 10^4 (reverted)."""

    def __init__(self, hierarchy, comm):
        self.hierarchy = hierarchy  # GridHierarchy
        self.comm = comm  # mpi4py
        self.interpolations = None  # PETSc AIJ, finest first (made at the first set-up)
        self.made = False  # whether the KSP holds levels
        self.key = None  # the pattern they were made for (None: make new ones)
        self.fine = None  # the kept matrix they were made on (the caller's)
        self.smoother = None  # the finest smoother's matrix (near couplings), the kept
        self.smoother_key = None  # matrix's pattern it was made for, and its entries there
        self.smoother_entries = None  # (mpmx.fem.distributed.EntrySubset)

    def prepare(self, ksp, fine, key, symmetric: bool, configure) -> None:
        """Levels for setting ``ksp`` (PCMG) up on the kept matrix ``fine`` of pattern ``key``:
        those already made when both are theirs, else new ones (``configure()`` then reads the
        KSP's options; collective)."""
        if self.made and key is not None and key == self.key and fine is self.fine:
            return
        if self.made:
            ksp.reset()
        if self.interpolations is None:  # the grid's dofs, and the free bodies' past them
            extra = fine.getSize()[0] - 3 * self.hierarchy.owner[0].size
            self.interpolations = self.hierarchy.petsc_interpolations(self.comm, extra)
        set_levels(ksp.getPC(), self.interpolations, parallel=self.comm.size > 1, symmetric=symmetric)
        configure()
        self.made, self.key, self.fine = True, key, fine

    def attach_smoother(self, ksp, fine, key) -> None:
        """After :meth:`prepare`: the finest smoother factorises only the couplings of nodes at
        most one cell apart of the kept matrix ``fine`` (pattern ``key``;
        :mod:`mpmx.fem.near_couplings`), the whole ``fine`` its operator, where those are at
        most :data:`SMOOTHER_MAX_KEPT` of the entries (decided once per pattern, on all ranks
        together); that matrix's values are redone in place for a matrix of the same pattern,
        as ``fine``'s are (PETSc then redoes only the numbers of its factorisation). Under
        mpirun each rank's additive Schwarz block is then that matrix's. Otherwise, and on a
        single level (the LU of the coarsest), the smoother has the whole matrix. (The
        Galerkin coarse matrices are then made of both: a second product per level, which the
        32^3 cube's matrices, 65 % or more near couplings, did not repay: 4 set-ups 3.5 s
        instead of 1.7 s, 22 CG iterations instead of 13.) Collective."""
        from petsc4py import PETSc

        pc = ksp.getPC()
        if pc.getMGLevels() < 2:
            return
        finest = pc.getMGSmoother(pc.getMGLevels() - 1)
        if key is None or key != self.smoother_key:  # a new pattern: is the filter worth it?
            self._drop_smoother()
            self.smoother_key = key
            entries = fine.getInfo(PETSc.Mat.InfoType.GLOBAL_SUM)["nz_used"]
            if entries * SMOOTHER_MAX_KEPT > NEAR_PER_ROW * fine.getSize()[0]:
                self._make_smoother(fine)
        elif self.smoother is not None:  # the same pattern: its values redone in place
            self.smoother_entries.update(fine)
        finest.setOperators(fine, fine if self.smoother is None else self.smoother)

    def _make_smoother(self, fine) -> None:
        """The near couplings of ``fine`` as a new AIJ matrix (each rank its rows), with their
        positions in its entries for the later matrices of its pattern; none when they are
        more than :data:`SMOOTHER_MAX_KEPT` of its entries over all ranks (collective)."""
        from mpi4py import MPI

        from mpmx.fem.distributed import EntrySubset
        from mpmx.fem.near_couplings import smoother_pattern

        indptr, indices, data = fine.getValuesCSR()  # this rank's rows, global columns
        row0 = fine.getOwnershipRange()[0]
        near_indptr, kept = smoother_pattern(indptr, indices, self.hierarchy.block_ijk, row0)
        counts = self.comm.allreduce(np.array([kept.size, indices.size], dtype=np.int64), op=MPI.SUM)
        if counts[0] > SMOOTHER_MAX_KEPT * counts[1]:
            return
        self.smoother_entries = EntrySubset(fine, indices, data, near_indptr, kept)
        self.smoother = self.smoother_entries.mat

    def _drop_smoother(self) -> None:
        if self.smoother is not None:
            self.smoother.destroy()
        self.smoother = self.smoother_key = self.smoother_entries = None

    def forget(self) -> None:
        """New levels at the next set-up (a checkpoint: a restarted run starts so)."""
        self.key = self.fine = self.smoother_key = None

    def destroy(self) -> None:
        self.forget()
        self._drop_smoother()
        for P in self.interpolations or []:
            P.destroy()
        self.interpolations, self.made = None, False
