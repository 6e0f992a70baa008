"""The kept preconditioner of the ``-reuse`` solvers and of geometric multigrid
(:class:`KeptPreconditioner`, a part of :class:`mpmx.fem.linear.LinearSolver`): when a new
factorisation or multigrid set-up pays, the copy of the matrix it is made from, the Krylov solve
it preconditions and the checks of that solve."""
from __future__ import annotations

import time
import zlib

import numpy as np
from petsc4py import PETSc

from mpmx.fem.distributed import EntrySubset


#: KSP reasons of a CG that met a matrix or preconditioner that is not positive definite (and
#: of an incomplete Cholesky smoother that failed on one)
INDEFINITE = (PETSc.KSP.ConvergedReason.DIVERGED_INDEFINITE_MAT,
              PETSc.KSP.ConvergedReason.DIVERGED_INDEFINITE_PC,
              PETSc.KSP.ConvergedReason.DIVERGED_PCSETUP_FAILED)


class KeptPreconditioner:
    """The reuse path of :class:`mpmx.fem.linear.LinearSolver` (its class docstring tells the
    method): it reads and sets the solver's ``ksp``, ``ksp_residual``, ``stats``, the kept matrix
    ``_P`` (with ``_P_key``, ``_P_nnz``), the excess iterations ``_spent`` and the rates ``_rate``
    and ``_fresh_rate``, and calls its ``_check``, ``_dispatch``, ``_switch_to_gmres``,
    ``_switch_to_fallback``, ``_attach_modes`` and ``_prepare_levels``."""

    def _solve_reusing(self, A: PETSc.Mat, rhs: PETSc.Vec, x: PETSc.Vec, fixed: np.ndarray,
                       rtol: float, true_residual: bool) -> None:
        ksp = self.ksp_residual if true_residual else self.ksp
        fresh = self.rebuild_always or not self._ready or self._stale(rtol) or self._pattern_moved(A)
        if fresh:
            self._rebuild(A, fixed)
        self._factored_now = fresh
        reason, step = self._krylov(ksp, A, rhs, x, rtol, fresh)
        if not fresh and reason >= 0 and ksp is self.ksp and not self.multigrid:
            # the preconditioned residual measures the error only where the kept factor is
            # close to A (a matrix of another pattern may be far from it): the true residual
            # must have dropped too
            r = rhs.duplicate()
            A.mult(x, r)
            r.aypx(-1.0, rhs)
            b = rhs.norm()
            ratio = r.norm() / b if b > 0.0 else 0.0
            r.destroy()
            self.stats.trace[-1] += (ratio,)
            if ratio > self._check_ratio:
                reason = -100  # redone with a new factorisation, below
        if not fresh and (reason < 0 or not np.isfinite(step) or step > self.max_step):
            # the kept preconditioner is too far from this matrix: a new one, and again
            self.stats.redone += 1
            self._rebuild(A, fixed)
            self._factored_now = True
            x.set(0.0)
            reason, step = self._krylov(ksp, A, rhs, x, rtol, True)
        if reason in INDEFINITE and self.multigrid and self.symmetric:
            self._switch_to_gmres()
            x.set(0.0)
            return self._dispatch(A, rhs, x, fixed, rtol, true_residual)
        if reason < 0 and self.fallback is not None:  # auto's iterative path: the direct solver
            self._switch_to_fallback()
            x.set(0.0)
            return self._dispatch(A, rhs, x, fixed, rtol, true_residual)
        self._check(A, fixed, reason, step)

    def _pattern_moved(self, A: PETSc.Mat) -> bool:
        """Whether ``A`` has a pattern far from the kept matrix's: more than
        :attr:`PATTERN_CHANGE` of its entries more or fewer (the GIMPs of the first increment
        lie inside their cells, 8-node stencils; once deformed most straddle a face: 1.6 times
        the entries, and a factorisation of the first pattern misleads the error estimate of
        the Krylov solve). Collective."""
        nnz = _nonzeros(A)
        return abs(nnz - self._P_nnz) > self.PATTERN_CHANGE * self._P_nnz

    def _stale(self, rtol: float) -> bool:
        """Whether the kept preconditioner no longer pays: the excess Krylov iterations since it
        was made, with those this solve is predicted to need beyond a fresh one's (from the
        last solve's rate), reach the price of a new one (``rebuild_iterations``)."""
        if self._rate is None:
            return self._spent >= self.rebuild_iterations
        predicted = _iterations(rtol, self._rate) - _iterations(rtol, self._fresh_rate)
        return self._spent + max(predicted, 0.0) >= self.rebuild_iterations

    def _krylov(self, ksp: PETSc.KSP, A: PETSc.Mat, rhs: PETSc.Vec, x: PETSc.Vec, rtol: float,
                fresh: bool) -> tuple[int, float]:
        """The Krylov solve of ``A x = rhs`` with the kept preconditioner: (reason, |x|_inf)
        (collective). Its iterations are capped where a new preconditioner would pay."""
        room = self.rebuild_iterations - self._spent + _iterations(rtol, self._fresh_rate)
        cap = 10000 if fresh else int(min(max(room + 1, self.MIN_ITERATIONS), 10 * self.RESTART))
        ksp.setOperators(A, self._P)  # the reuse flag keeps the preconditioner of _P
        ksp.setTolerances(rtol=rtol, atol=1e-300, max_it=cap)
        t0 = time.perf_counter()
        ksp.solve(rhs, x)
        self.stats.krylov_time += time.perf_counter() - t0
        ksp.setOperators(self._P, self._P)  # keep no reference to A
        its = ksp.getIterationNumber()
        reason = ksp.getConvergedReason()
        self.stats.krylov_iterations += its
        self.stats.trace.append((fresh, its, rtol))
        step = x.norm(PETSc.NormType.NORM_INFINITY)
        if reason >= 0 and np.isfinite(step) and its > 0:
            rate = min(rtol, 1.0) ** (1.0 / its)  # reached at least (the iteration count only)
            if fresh:
                self._fresh_rate = rate if self.multigrid else 0.0  # a factorisation of A: exact
            self._rate = rate
            self._spent += max(its - _iterations(rtol, self._fresh_rate), 0.0)
        return reason, step

    def _rebuild(self, A: PETSc.Mat, fixed: np.ndarray) -> None:
        """A new preconditioner from ``A``: its values copied into the kept matrix when the
        pattern is the same (numeric factorisation only), else a new kept copy (collective)."""
        pc = self.ksp.getPC()
        pc.setReusePreconditioner(False)
        same = self._keep_copy(A, fixed)
        if self.multigrid:
            self._attach_modes(self._P, fixed)
        if self.geometric:  # (cg-gmg and gmg-reuse both keep _P)
            self._prepare_levels()
        with self._factor_options():
            # built on the kept copy alone: the smoothers of GAMG's finest level keep no A
            self.ksp.setOperators(self._P, self._P)
            t0 = time.perf_counter()
            if self.geometric:
                self.levels.attach_smoother(self.ksp, self._P, self._P_key)
            self.ksp.setUp()
            self.stats.factor_time += time.perf_counter() - t0
        self.stats.factorizations += 1
        self.stats.numeric_only += int(same)
        pc.setReusePreconditioner(True)
        self._ready = True
        self._spent = 0
        self._rate = None

    def _keep_copy(self, A: PETSc.Mat, fixed: np.ndarray) -> bool:
        """Copy ``A`` into the kept matrix ``_P``: its values only when the pattern is the kept
        one's (a factorisation of ``_P`` is then numeric only: PETSc redoes the symbolic
        analysis for a new matrix object, even of the same pattern), else a new copy. Returns
        whether the pattern was the same (collective).

        For a direct solver the copy leaves out the entries that couple a Dirichlet dof of
        ``fixed`` (owned, global: zeroed rows and columns, but stored), so the factorisation
        orders and fills the free dofs' graph alone (:class:`~mpmx.fem.distributed.EntrySubset`).
        The strip footing's 846 fixed of 2,142 dofs held 169,122 of its 284,688 entries; MUMPS
        factorises it in 8.6 ms in place of 17.5 ms (125 in place of 280 MFlop). Only stored
        zeros are left out: it is the same matrix. A change of the fixed dofs on any rank makes
        a new copy on every rank (the key holds each rank's)."""
        filtered = not self.multigrid
        extra = zlib.crc32(np.ascontiguousarray(fixed, dtype=np.int64).view(np.uint8)) if filtered else 0
        key = _pattern_key(A, extra)
        same = self._P is not None and key == self._P_key
        if same and self._P_subset is not None:
            self._P_subset.update(A)
        elif same:
            A.copy(self._P, structure=PETSc.Mat.Structure.SAME_NONZERO_PATTERN)
        else:
            if self._P is not None:
                self._P.destroy()
            self._P_subset = _without_fixed_couplings(A, fixed) if filtered else None
            self._P = self._P_subset.mat if filtered else A.duplicate(copy=True)
            self._P_key = key
            self._P_nnz = _nonzeros(A)
        return same


def _without_fixed_couplings(A: PETSc.Mat, fixed: np.ndarray) -> EntrySubset:
    """``A`` (AIJ, this rank's rows) without the off-diagonal entries of the rows and columns of
    the ``fixed`` dofs (owned global dofs of each rank). Collective."""
    indptr, indices, data = A.getValuesCSR()  # this rank's rows, global columns
    row0, row1 = A.getOwnershipRange()
    is_fixed = np.zeros(A.getSize()[1], dtype=bool)
    is_fixed[np.concatenate(A.getComm().tompi4py().allgather(np.asarray(fixed, dtype=np.int64)))] = True
    rows = np.repeat(np.arange(row0, row1), np.diff(indptr))
    kept = np.flatnonzero(~(is_fixed[rows] | is_fixed[indices]) | (indices == rows))
    counts = np.bincount(rows[kept] - row0, minlength=row1 - row0)
    return EntrySubset(A, indices, data, np.concatenate(([0], np.cumsum(counts))), kept)


def _nonzeros(A: PETSc.Mat) -> float:
    """Stored entries of ``A`` over all ranks (collective)."""
    return float(A.getInfo(PETSc.Mat.InfoType.GLOBAL_SUM)["nz_used"])


def _iterations(rtol: float, rate: float) -> float:
    """Krylov iterations to reduce a residual by ``rtol`` at ``rate`` per iteration (at least 1;
    rate 0: one, a solve with a factorisation of the matrix itself)."""
    if rate <= 0.0:
        return 1.0
    if rate >= 1.0:
        return np.inf
    return max(np.log(rtol) / np.log(rate), 1.0)


def _pattern_key(A: PETSc.Mat, extra: int = 0) -> tuple:
    """A fingerprint of the sparsity pattern of ``A``: sizes and a checksum of its local CSR
    structure, with this rank's ``extra`` (a checksum of its fixed dofs), gathered over the
    ranks (collective)."""
    try:
        indptr, indices = A.getRowIJ()  # sequential AIJ: the structure alone
    except PETSc.Error:
        indptr = indices = None
    if indptr is None or indices is None:  # distributed: not supported
        indptr, indices, _ = A.getValuesCSR()
    local = (zlib.crc32(np.ascontiguousarray(indptr).view(np.uint8))
             ^ (zlib.crc32(np.ascontiguousarray(indices).view(np.uint8)) << 1), int(indices.size), extra)
    comm = A.getComm().tompi4py()
    return (A.getSize(), A.getBlockSize(), tuple(comm.allgather(local)))
