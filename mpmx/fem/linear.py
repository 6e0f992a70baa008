"""The linear solvers of the Newton corrections (PETSc KSP): direct, kept-factorisation
reuse, AMG; see :class:`LinearSolver` and :mod:`mpmx.solver_model` (the reuse path:
:mod:`mpmx.fem.reuse`)."""
from __future__ import annotations

import time
from contextlib import contextmanager

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from mpmx import solver_model as sm
from mpmx.errors import SingularMatrixError, StepFailure
from mpmx.fem.distributed import DistributedSystem, to_scipy  # noqa: F401
from mpmx.fem.forcing import Forcing, SolverStats  # noqa: F401 (mpmx.fem.linear.Forcing)
from mpmx.fem.multigrid import KeptLevels
from mpmx.fem.reuse import INDEFINITE, KeptPreconditioner
from mpmx.fem.singular import free_rigid_modes, free_text


class LinearSolver(KeptPreconditioner):
    """PETSc KSP for K du = -r with Dirichlet dofs eliminated by zeroing rows and columns.

    ``kind`` (see :mod:`mpmx.solver_model`):

    - ``"mumps"`` / ``"superlu_dist"`` / ``"petsc-lu"`` (direct; petsc-lu is serial only): every
      Newton matrix factorised, an exact solve.
    - ``"<direct>-reuse"``: the factorisation of an earlier Newton matrix, kept, preconditions
      GMRES on the current one, solved to the relative tolerance ``rtol`` that
      :func:`mpmx.simulation.newton` gives (:class:`Forcing`): of the preconditioned residual
      (left preconditioning: with a factorisation of a nearby matrix, about the relative error
      of the correction, which a penalty-stiffened system's true residual does not tell: a true
      residual of 1e-4 could leave a step as poor as none) for the steps, of the true residual
      (right preconditioning) in Newton's end game. A step must also have cut the true residual
      by :attr:`TRUE_RESIDUAL_CHECK`, and a matrix whose entries are more than
      :attr:`PATTERN_CHANGE` more or fewer than the kept one's (the first deformed increment)
      gets a new factorisation.
      The matrix it was made from is kept as a copy (the PETSc matrices of the assembly share
      numpy arrays that the next iterations replace), so that a new factorisation of a matrix
      with the same pattern (the rest of the increment) reuses the symbolic analysis (numeric
      factorisation only); a matrix of another pattern (the next increments: the GIMPs moved) is
      preconditioned all the same, the global dof numbering being fixed. A new factorisation is
      made (:meth:`_stale`) when the Krylov iterations beyond what a fresh one needs (one) add up,
      with the ones this solve is predicted to take (from the last solve's convergence rate), to
      ``rebuild_iterations`` (:data:`~mpmx.solver_model.LU_REBUILD_ITERATIONS`: the measured
      price of a factorisation in Krylov iterations); a Krylov solve that fails, or gives a
      non-finite or huge correction, with a kept factorisation is redone with a new one. The
      decisions depend on iteration counts only, never on the clock: a run is reproducible.
    - ``"cg-gamg"``: CG (GMRES when ``symmetric`` is False, which
      :func:`mpmx.simulation.tangent_is_symmetric` decides) with smoothed-aggregation AMG and the
      six rigid-body modes of the nodes (``modes``) as near-null space, to a relative 1e-12.
    - ``"gamg-reuse"``: that preconditioner kept as a factorisation is by ``-reuse`` (rebuilt
      after :data:`~mpmx.solver_model.GAMG_REBUILD_ITERATIONS` excess iterations, counted against
      the rate of a fresh set-up, its interpolation kept for the rebuilds of the same pattern),
      the solves to the true residual, at most :attr:`GAMG_ETA_MAX`.
    - ``"cg-gmg"`` / ``"gmg-reuse"``: as ``cg-gamg`` / ``gamg-reuse`` with geometric multigrid
      on the structured background grid instead of AMG (:mod:`mpmx.fem.multigrid`: trilinear
      interpolations given as ``hierarchy``, Galerkin coarse operators, ILU(0) smoothing, LU on
      the coarsest level). Without a ``hierarchy`` (the octree) their AMG twins take their place.
    - ``"auto"``: :func:`mpmx.solver_model.choose` from ``num_dofs`` and the memory available.

    A direct solver is never given a problem whose factorisation does not fit in memory: the
    iterative path takes its place (:attr:`notes` says so, for the log). Should an iterative
    solve of ``auto`` fail to converge, that solve is redone by the direct solver.

    A singular matrix (the body, or a part of it, free to move) is detected after each solve:
    MUMPS reports its null pivots (ICNTL(24) = 1, INFOG(28)); a failed or non-finite solve, or
    a correction larger than ``max_step`` [m] (a matrix singular to round-off factors into a
    huge solution), is also suspect. Then :func:`free_rigid_modes` names the rigid-body modes
    that the matrix does not restrain (``modes``: (owned dofs, 6),
    :func:`mpmx.rigid_modes.owned_modes`). Without ``contacts`` that is an input error
    (:class:`~mpmx.errors.SingularMatrixError`, exit status 2), never a step to cut. With
    ``contacts`` the rigid bodies may hold what the boundary conditions leave free, and their
    contacts open, close and slip from one Newton iterate to the next (examples/sliding_block:
    the block slides on its base before the wall touches it), so a singular iterate is a
    :class:`~mpmx.errors.StepFailure` that names the free mode: retried and cut, and the final
    message if it persists.
    """

    #: GMRES restart of the reuse paths, and the most iterations of one solve
    RESTART = sm.KRYLOV_VECTORS
    #: at least this many iterations are allowed to a solve with a kept preconditioner
    MIN_ITERATIONS = 10
    #: -reuse with MUMPS from this many dofs on: block low-rank factorisations, of this accuracy
    BLR_MIN_DOFS = 60_000
    BLR_TOLERANCE = 1e-4
    #: a matrix with this share of entries more or fewer than the kept one gets a new one
    PATTERN_CHANGE = 0.1
    #: a step solved with a kept factorisation must reduce the true residual by this much, the
    #: first of an increment (new contacts: stiff penalty rows the kept factor does not know)
    #: by TRUE_RESIDUAL_FIRST (measured: 6e-3 to 8e-3 left steps that inverted GIMPs where exact
    #: steps converge, 7e-4 and below steps as good as exact ones; within an increment up to
    #: 5e-3 were good)
    TRUE_RESIDUAL_CHECK = 1e-2
    TRUE_RESIDUAL_FIRST = 1e-3
    #: the loosest tolerance of a gamg-reuse solve (the true residual)
    GAMG_ETA_MAX = 1e-8

    def __init__(self, comm: MPI.Comm, kind: str = "auto", num_dofs: int = 0, symmetric: bool = True,
                 modes: np.ndarray | None = None, max_step: float = np.inf, contacts: bool = False,
                 available: float | None = None, hierarchy=None):
        self.comm = comm
        self.hierarchy = hierarchy  # mpmx.fem.multigrid.GridHierarchy, or None
        self.modes = modes
        self.max_step = max_step  # [m] a correction beyond it (the mesh size) is checked for modes
        self.contacts = contacts  # contacts may hold what the boundary conditions leave free
        self._prefix = f"mpmx_solver_{id(self):x}_"  # this solver's keys in PETSc's options
        self.symmetric = symmetric  # False (F-bar, friction, non-associated flow): GMRES, not CG
        self.stats = SolverStats()
        self.num_dofs = num_dofs
        self.notes: list[str] = []  # for the run log
        direct = "mumps" if PETSc.Sys.hasExternalPackage("mumps") else (
            "superlu_dist" if comm.size > 1 else "petsc-lu")
        if kind not in sm.ITERATIVE and num_dofs > 0:
            available = self._available(available)  # collective
        choice = sm.choose(kind, num_dofs, direct, available, geometric=hierarchy is not None)
        if choice.note:
            self.notes.append(choice.note)
        self.fallback = choice.fallback
        self._configure(choice.kind)

    def _available(self, available: float | None) -> float | None:
        """The memory available to the solver [bytes]: the least over the ranks (collective)."""
        if available is None:
            from mpmx.resources import available_memory

            available = available_memory()
        value = self.comm.allreduce(np.inf if available is None else float(available), op=MPI.MIN)
        return None if not np.isfinite(value) else value

    @property
    def eta_max(self) -> float:
        """The loosest relative tolerance of an inexact solve (:class:`Forcing`): 1e-4 of the
        preconditioned residual with a kept factorisation (about the relative error of the
        correction), :attr:`GAMG_ETA_MAX` of the true residual with AMG, whose preconditioned
        residual says little about the error of a penalty-stiffened system (the 32^3 cube of
        bench/newton_cost.py: a true residual of 1e-6 left a Newton error of 9e-2 where the
        exact step leaves 4.5e-3)."""
        return self.GAMG_ETA_MAX if self.multigrid else Forcing.ETA_MAX

    @property
    def inexact(self) -> bool:
        """Whether the solves are inexact (Krylov with a kept preconditioner): Newton then gives
        each solve its relative tolerance (:class:`Forcing`)."""
        return self.reuse

    def _configure(self, kind: str) -> None:
        if getattr(self, "levels", None) is not None:
            self.levels.destroy()
        self.kind = kind
        if kind in sm.GEOMETRIC and self.comm.size > 1:
            # the parallel smoother (restricted additive Schwarz) is not symmetric: GMRES
            self.symmetric = False
        # cg-gmg: a new set-up (numbers only, KeptLevels) for every solve, each solved inexactly
        # (the forcing terms, at most GAMG_ETA_MAX of the true residual) as the reuse kinds'
        # are: the pressed icosphere 221 CG iterations in 50 solves instead of 387 to 1e-12,
        # the same Newton iterations, its forces 1.6e-12 from those of exact steps
        self.rebuild_always = kind == "cg-gmg"
        self.reuse = kind in sm.REUSE or kind in ("gamg-reuse", "gmg-reuse") or self.rebuild_always
        self.multigrid = kind in sm.ITERATIVE  # AMG or geometric multigrid
        self.geometric = kind in sm.GEOMETRIC
        # geometric: PCMG's levels on a kept fine matrix, made once per pattern
        self.levels = KeptLevels(self.hierarchy, self.comm) if self.geometric else None
        self.package = kind[:-len("-reuse")] if kind in sm.REUSE else kind
        self._P = None  # the kept preconditioner matrix (reuse), its pattern key
        self._P_key = None
        self._P_subset = None  # a direct solver's _P: A without the fixed couplings (_keep_copy)
        self._ready = False  # a kept preconditioner exists
        self._spent = 0  # excess Krylov iterations since the last set-up
        self._rate = None  # convergence factor per iteration of the last solve
        self._fresh_rate = 0.0  # that of the first solve after a set-up (0: exact LU)
        self._check_ratio = self.TRUE_RESIDUAL_CHECK  # of the current solve
        self._factored_now = False  # the last solve made its factorisation
        self.rebuild_iterations = (sm.GAMG_REBUILD_ITERATIONS if self.multigrid else sm.LU_REBUILD_ITERATIONS)
        self.ksp = PETSc.KSP().create(self.comm)
        self.ksp.setOptionsPrefix(self._prefix)
        self.ksp_residual = None  # reuse: the end game's KSP (true residual), sharing the PC
        pc = self.ksp.getPC()
        if self.geometric:
            pc.setType("mg")
        elif self.multigrid:
            pc.setType("gamg")
        else:
            pc.setType("lu")
            if self.package in ("mumps", "superlu_dist"):
                pc.setFactorSolverType(self.package)
        if not self.reuse:
            if self.multigrid:
                self.ksp.setType("cg" if self.symmetric else "gmres")
                if not self.symmetric:
                    self.ksp.setGMRESRestart(200)
                self.ksp.setTolerances(rtol=1e-12, atol=1e-50, max_it=10000)
            else:
                self.ksp.setType("preonly")
        else:
            # the steps: the preconditioned residual, about the error of the correction; the
            # end game: the true residual, held against the Newton tolerance
            self.ksp_residual = PETSc.KSP().create(self.comm)
            self.ksp_residual.setOptionsPrefix(self._prefix + "end_")
            self.ksp_residual.setPC(pc)
            step_norm = (PETSc.KSP.NormType.UNPRECONDITIONED if self.multigrid else
                         PETSc.KSP.NormType.PRECONDITIONED)
            for ksp, norm in ((self.ksp, step_norm),
                              (self.ksp_residual, PETSc.KSP.NormType.UNPRECONDITIONED)):
                if self.multigrid and self.symmetric:
                    ksp.setType("cg")
                else:
                    ksp.setType("gmres")
                    ksp.setGMRESRestart(self.RESTART)
                    if norm == PETSc.KSP.NormType.UNPRECONDITIONED:
                        ksp.setPCSide(PETSc.PC.Side.RIGHT)
                ksp.setNormType(norm)
        with self._options(self._solver_options()):
            self.ksp.setFromOptions()
            if self.ksp_residual is not None:
                self.ksp_residual.setFromOptions()
        self.last_time = 0.0

    def _solver_options(self) -> dict:
        """PETSc options of the KSP/PC, under this solver's prefix (measured, see
        :mod:`mpmx.solver_model`)."""
        if self.geometric:  # measured: see mpmx.fem.multigrid
            return {"pc_mg_galerkin": "both"}  # the smoothers: set_levels
        if self.multigrid:
            # the interpolation of the first set-up of an increment serves its later set-ups
            # (only the Galerkin coarse matrices are recomputed)
            return {"pc_gamg_reuse_interpolation": "true"} if self.reuse else {}
        return {}

    def _prepare_levels(self) -> None:
        """Geometric multigrid: PCMG's levels for a set-up on the kept matrix ``_P``
        (:class:`mpmx.fem.multigrid.KeptLevels`: new ones for a new pattern, else only the
        numbers redone; collective)."""
        def configure():
            with self._options(self._solver_options()):
                self.ksp.setFromOptions()

        self.levels.prepare(self.ksp, self._P, self._P_key, self.symmetric, configure)

    @contextmanager
    def _options(self, values: dict):
        """``values`` in PETSc's options database under this solver's prefix for the block, removed
        after: the process's options database is left as it was."""
        options = PETSc.Options()
        keys = [self._prefix + k for k in values]
        for key, value in zip(keys, values.values()):
            options[key] = value
        try:
            yield
        finally:
            for key in keys:
                options.delValue(key)

    def _factor_options(self):
        """MUMPS null-pivot detection (``-mat_mumps_icntl_24 1``) for the factorisations made in
        the block. PETSc reads it from its options database when it makes a factor (a new one
        for each new matrix), under this solver's prefix."""
        if self.package != "mumps":
            return self._options({})
        values = {"mat_mumps_icntl_24": 1}
        if self.reuse and self.num_dofs >= self.BLR_MIN_DOFS:
            # a preconditioner need not be exact: block low-rank compression (MUMPS's BLR)
            values.update({"mat_mumps_icntl_35": 1, "mat_mumps_cntl_7": self.BLR_TOLERANCE})
        return self._options(values)

    def _solve(self, A: PETSc.Mat, rhs: PETSc.Vec, x: PETSc.Vec, fixed: np.ndarray) -> int:
        """One solve with a new factorisation (or AMG set-up) of ``A``. A direct solver
        factorises the kept copy of ``A`` (:meth:`_keep_copy`): numerically only while the
        pattern is the last one's (the Newton iterations of an increment)."""
        with self._factor_options():
            t0 = time.perf_counter()
            if self.multigrid:
                self.ksp.setOperators(A)
            else:
                self.stats.numeric_only += int(self._keep_copy(A, fixed))
                self.ksp.setOperators(self._P)
            self.ksp.setUp()
            self.stats.factor_time += time.perf_counter() - t0
            self.stats.factorizations += 1
            t0 = time.perf_counter()
            self.ksp.solve(rhs, x)
            self.stats.krylov_time += time.perf_counter() - t0
        self.stats.krylov_iterations += self.ksp.getIterationNumber() if self.multigrid else 0
        self._factored_now = True
        return self.ksp.getConvergedReason()

    def null_pivots(self) -> int:
        """Null pivots MUMPS found in the last factorisation (INFOG(28), the same on every
        rank); 0 for the other solvers, and when the last solve made no factorisation."""
        if self.package != "mumps" or not self._factored_now:
            return 0
        try:
            return int(self.ksp.getPC().getFactorMatrix().getMumpsInfog(28))
        except PETSc.Error:  # no factor was made
            return 0

    def solve(self, A: PETSc.Mat, rhs: PETSc.Vec, fixed: np.ndarray, rtol: float | None = None,
              true_residual: bool = False, first: bool = False) -> PETSc.Vec:
        """Solve ``A x = rhs`` with ``x[fixed] = 0`` (``fixed``: owned global dofs); ``A`` and
        ``rhs`` are modified (rows/columns zeroed). When the solve is inexact (:attr:`inexact`):
        ``rtol`` is the relative reduction it must reach (None: 1e-10) of the preconditioned
        residual (about the relative error of x), or with ``true_residual`` of the residual
        itself (Newton's end game); ``first``: the first solve of an increment (a kept
        factorisation is then held to :attr:`TRUE_RESIDUAL_FIRST`); exact solvers ignore them."""
        t0 = time.perf_counter()
        fixed = fixed.astype(PETSc.IntType)
        converted = self.multigrid and "baij" in A.getType()
        if converted:
            A = A.convert("aij")  # PETSc 3.18's GAMG has no BAIJ graph support (block size is kept)
        A.zeroRowsColumns(fixed, diag=1.0)
        rhs.setValues(fixed, np.zeros(fixed.size), addv=PETSc.InsertMode.INSERT_VALUES)
        rhs.assemble()
        x = rhs.duplicate()
        try:
            self._check_ratio = self.TRUE_RESIDUAL_FIRST if first else self.TRUE_RESIDUAL_CHECK
            self._dispatch(A, rhs, x, fixed, 1e-10 if rtol is None else rtol, true_residual)
        finally:
            if converted:
                A.destroy()
        self.last_time = time.perf_counter() - t0
        self.stats.solves += 1
        self.stats.time += self.last_time
        return x

    def _dispatch(self, A: PETSc.Mat, rhs: PETSc.Vec, x: PETSc.Vec, fixed: np.ndarray, rtol: float,
                  true_residual: bool = False) -> None:
        if self.reuse:
            return self._solve_reusing(A, rhs, x, fixed, rtol, true_residual)
        if self.multigrid:
            self._attach_modes(A, fixed)
        reason = self._solve(A, rhs, x, fixed)
        if reason in INDEFINITE and self.multigrid and self.symmetric:
            self._switch_to_gmres()
            x.set(0.0)
            return self._dispatch(A, rhs, x, fixed, rtol, true_residual)
        if reason < 0 and self.fallback is not None:  # auto: redo with the direct solver
            self._switch_to_fallback()
            x.set(0.0)
            return self._dispatch(A, rhs, x, fixed, rtol, true_residual)
        self._check(A, fixed, reason, x.norm(PETSc.NormType.NORM_INFINITY))  # collective

    def _switch_to_gmres(self) -> None:
        """CG met an indefinite Newton matrix (a symmetric tangent need not be positive: the
        pressed icosphere's 19th, in its 4th increment): GMRES, with the same multigrid
        (ILU(0) smoothing), from now on, the solve redone; a note for the log."""
        stats = self.stats
        self.release()
        self.symmetric = False
        self._configure(self.kind)
        self.stats = stats
        self.notes.append("linear solver: CG met an indefinite Newton matrix; GMRES from now on")

    def _switch_to_fallback(self) -> None:
        kind, self.fallback = self.fallback, None
        stats = self.stats
        self.release()
        self._configure(kind)
        self.stats = stats
        self.notes.append(f"linear solver: the iterative solve failed; {kind} from now on")

    def _attach_modes(self, A: PETSc.Mat, fixed: np.ndarray) -> None:
        """The six rigid-body modes (orthonormalised) as GAMG's near-null space of ``A``."""
        if self.modes is None or A.getBlockSize() != 3:
            return
        vecs = []
        for k in range(self.modes.shape[1]):
            v = A.createVecLeft()
            v.array[:] = self.modes[:, k]
            for u in vecs:
                v.axpy(-v.dot(u), u)
            norm = v.norm()
            if norm > 0.0:
                v.scale(1.0 / norm)
                vecs.append(v)
        A.setNearNullSpace(PETSc.NullSpace().create(vectors=vecs, comm=A.getComm()))

    def state_dict(self) -> dict:
        """What a checkpoint keeps of the solver (:meth:`restore`): the kind it runs with now
        and whether it still takes CG, which the switches of a run may have changed (CG that
        met an indefinite matrix: GMRES; ``auto``'s failed iterative solve: the direct
        solver), so that a restart goes on with the solver of the uninterrupted run."""
        return {"kind": self.kind, "symmetric": bool(self.symmetric), "fallback": self.fallback}

    def restore(self, state: dict | None) -> None:
        """Take up the solver of :meth:`state_dict` (a restart; None: a checkpoint of a version
        without it, the solver as configured)."""
        if not state or (state["kind"], state["symmetric"], state["fallback"]) == (
                self.kind, self.symmetric, self.fallback):
            return
        stats = self.stats
        self.release()
        self.symmetric, self.fallback = state["symmetric"], state["fallback"]
        self._configure(state["kind"])
        self.stats = stats
        self.notes.append(f"linear solver: {state['kind']}"
                          + ("" if state["symmetric"] else " (GMRES)") + ", as at the checkpoint")

    def forget(self) -> None:
        """Drop the kept preconditioner (the next solve makes a new one, analysis included), as
        a run restarted from a checkpoint starts: called where a checkpoint is written, so that
        a restarted run repeats the uninterrupted one bit for bit."""
        if self.levels is not None:
            self.levels.forget()  # new levels at the next set-up
        if self._P is not None:
            self._P.destroy()
            self._P = self._P_subset = None
        self._P_key = None
        self._ready = False
        self._spent = 0
        self._rate = None
        self._fresh_rate = 0.0

    def resize(self, num_dofs: int) -> None:
        """Prepare for systems of ``num_dofs`` global dofs (an octree refined anew): when that is
        not the size of the last one, the KSPs are made anew and a kept preconditioner dropped
        (a reset KSP keeps GAMG's levels, which refuse the new size)."""
        size = self.ksp.getOperators()[0].getSize()[0]
        if size in (-1, num_dofs):
            return
        self.forget()
        self.ksp.destroy()
        if self.ksp_residual is not None:
            self.ksp_residual.destroy()
        self._configure(self.kind)

    def release(self) -> None:
        """Free the kept preconditioner and matrix (the factor is the largest memory of a run)."""
        if self.levels is not None:
            self.levels.destroy()
        if self._P is not None:
            self._P.destroy()
            self._P = self._P_subset = None
        if self.ksp_residual is not None:
            self.ksp_residual.destroy()
        self.ksp.destroy()
        self._ready = False

    def _check(self, A: PETSc.Mat, fixed: np.ndarray, reason: int, step: float) -> None:
        """Raise SingularMatrixError for null pivots or a rigid-body mode that ``A`` does not
        restrain, StepFailure for another failed or non-finite solve; ``step``: the largest
        component of the correction [m] (collective)."""
        pivots = self.null_pivots()
        finite = bool(np.isfinite(step))
        if pivots == 0 and reason >= 0 and finite and step <= self.max_step:
            return
        alone, nullity = free_rigid_modes(A, fixed, self.modes) if self.modes is not None else ([], 0)
        failed = (f"linear solve failed (KSP reason {reason})" if reason < 0
                  else "the linear solve gave a non-finite correction" if not finite
                  else f"a correction of {step:.3g} m, beyond the mesh")
        if pivots == 0 and nullity == 0:
            if reason >= 0 and finite:
                return  # a large but regular correction: Newton's line search or cuts take it
            raise StepFailure(failed)
        head = f"{pivots} null pivot(s)" if pivots else failed
        message = f"the Newton matrix is singular: {head}; {free_text(alone, nullity, self.contacts)}"
        error = StepFailure if self.contacts else SingularMatrixError
        raise error(message)
