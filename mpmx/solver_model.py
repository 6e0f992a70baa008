"""Which linear solver a run uses: a cost and memory model of the Newton solves, measured on
the 2-core Debian 12 VM (PETSc 3.18, MUMPS 5.5 with its PORD ordering, OpenBLAS), no PETSc
needed (:mod:`mpmx.resources` uses it to check the memory of an input).

The choices (`"linear solver"` in the input):

- ``mumps``, ``superlu_dist``, ``petsc-lu``: every Newton matrix factorised and solved exactly.
- ``mumps-reuse``, ``superlu_dist-reuse``, ``petsc-lu-reuse``: the factorisation of an earlier
  Newton matrix (of this increment or an earlier one) preconditions GMRES on the current one;
  the Newton iterations are inexact (Eisenstat-Walker forcing terms, tight at the end); a new
  factorisation is made when the Krylov iterations that the old one costs add up to the price
  of a factorisation (:data:`LU_REBUILD_ITERATIONS`).
- ``cg-gamg``: CG (GMRES for a non-symmetric tangent) with smoothed-aggregation AMG and the six
  rigid-body modes as near-null space, each Newton matrix solved to a relative 1e-12.
- ``gamg-reuse``: the same preconditioner kept across Newton iterations and increments, the
  Krylov solves inexact as for the reuse of a factorisation (:data:`GAMG_REBUILD_ITERATIONS`).
- ``cg-gmg``, ``gmg-reuse``: the same two with geometric multigrid on the structured background
  grid (:mod:`mpmx.fem.multigrid`) in place of AMG; on the octree their AMG twins. ``cg-gmg``
  sets up each Newton matrix anew but, since 24 Dec 2026, solves it inexactly as the reuse
  kinds do (at most 1e-8 of the true residual): 4.4 CG iterations per solve on the pressed
  icosphere instead of 7.7 (the cost model below counts the inexact solves since 25 Dec 2026).
- ``auto``: :func:`choose`, from the costs below and the memory.

The model (seconds and bytes, n = dofs of the background mesh, G = GIMPs), fitted to a rigid
sphere pressed into a Hencky block (27,783 dofs, deformed GIMPs: ~250-314 matrix entries per
row) and a plate pressed into a 32^3-cell cube (107,811 dofs):

- one LU factorisation: :data:`FACTOR_SECONDS` (n / 27,783)^:data:`FACTOR_EXPONENT`
  (measured 4.2-7.7 s at 27,783 dofs, 19-53 s at 107,811, the machine being shared);
- LU fill: :data:`FILL_ENTRIES` (n / 27,783)^(4/3) entries (nested-dissection growth in 3D;
  measured 77.1 M at 27,783 dofs and 343 M at 107,811), at most n^2, each
  :data:`FACTOR_BYTES_PER_ENTRY` bytes (MUMPS INFOG(22) / INFOG(29): 9.7 and 8.7);
- one preconditioned Krylov iteration with a factorisation: :data:`LU_APPLY_SECONDS_PER_ENTRY`
  per fill entry (the triangular solves, memory bound: 0.08 s at 77 M entries, 0.29 s at 343 M);
- GAMG set-up :data:`GAMG_SETUP_SECONDS_PER_DOF` n, one iteration (V-cycle, Chebyshev
  smoothing) :data:`GAMG_CYCLE_SECONDS_PER_DOF` n (0.5-0.75 s and 0.1 s at 27,783 dofs, 2 s and
  0.14 s at 107,811);
- the rest of a Newton iteration (stress update, assembly, contact):
  :data:`REST_SECONDS_PER_GIMP` G (0.45 s for the sphere's 51,200 GIMPs, 0.6-0.9 s for the
  cube's 262,144).

Per Newton iteration a reuse path costs its set-up divided by the Newton iterations one set-up
serves plus the Krylov iterations of a solve (:data:`LU_ITERATIONS_PER_REBUILD` ...,
measured by bench/newton_cost.py).

GAMG options, measured on the cube's deformed Newton matrix (107,811 dofs, GMRES to 1e-8;
iterations, solve + set-up seconds): PETSc's defaults with the rigid-body near-null space 45,
6.4 + 2.0; without it 39, 5.2 + 1.1; threshold 0.01: 41, 6.0 + 3.0; 0.05: 51, 8.1 + 4.2; no
graph squaring 43, 8.6 + 6.6; unsmoothed aggregation 38, 5.0 + 0.7; 4 smoothing steps 23,
5.9 + 2.1; W-cycles 41, 8.9 + 2.8; classical AMG 30, 6.0 + 9.3; ML 33, 7.2 + 1.5; BoomerAMG 25,
19 + 4. On the sphere's (27,783 dofs, CG to 1e-8): defaults with the near-null space 24, 2.5 +
0.75, without 32, 3.0 + 0.5, no squaring 16, 1.7 + 1.8. No option is better on both by more
than the machine's noise: the defaults, with the near-null space (cg-gamg, gamg-reuse).
MUMPS's orderings: PORD (its default here: METIS and SCOTCH are not in Debian's build) gave
the least fill (77.1 M entries at 27,783 dofs; AMD 93 M, AMF 104 M, QAMD 93 M); SuperLU_dist
factorises 3 times slower. Block low-rank MUMPS (BLR, CNTL(7) = 1e-4) factorises the cube's
matrix in 13.5 s instead of 19.4 s in 1.8 GB instead of 3.0 GB, GMRES then needing 3 iterations
instead of 1: used by ``mumps-reuse`` from 60,000 dofs (at 27,783 dofs it gains nothing).
"""
from __future__ import annotations

from dataclasses import dataclass

DIRECT = ("mumps", "superlu_dist", "petsc-lu")
REUSE = tuple(f"{d}-reuse" for d in DIRECT)
GEOMETRIC = ("cg-gmg", "gmg-reuse")
ITERATIVE = ("cg-gamg", "gamg-reuse") + GEOMETRIC
KINDS = ("auto",) + DIRECT + REUSE + ITERATIVE

#: reference size of the fits [dofs]
N_REF = 27_783
#: [s] one MUMPS factorisation of a deformed GIMP Newton matrix of N_REF dofs
FACTOR_SECONDS = 3.2
#: growth of the factorisation time with the dofs (bench/solver_crossover.py, 25 Dec 2026: 0.096 s
#: at 3,993 dofs, 0.20 s at 6,591, 3.2 s at 27,783; 107,811: 19-53 s)
FACTOR_EXPONENT = 1.8
#: LU factor entries at N_REF dofs (L and U, MUMPS INFOG(29))
FILL_ENTRIES = 77.1e6
#: bytes per factor entry, MUMPS's whole memory (INFOG(22)) over its entries
FACTOR_BYTES_PER_ENTRY = 10.0
#: [s] per factor entry and Krylov iteration (forward and backward substitution)
LU_APPLY_SECONDS_PER_ENTRY = 6.5e-10
#: [s] per dof, GAMG set-up with the near-null space
GAMG_SETUP_SECONDS_PER_DOF = 2.5e-5
#: [s] per dof, one GAMG-preconditioned Krylov iteration
GAMG_CYCLE_SECONDS_PER_DOF = 3.8e-6
#: [s] per dof at N_REF dofs, geometric multigrid's set-up (its levels made anew: the Galerkin
#: coarse matrices, ILU(0) of every level; below N_REF it grows as (n / N_REF)^GMG_SETUP_EXPONENT,
#: above it linearly: the 32^3 cube's matrices, 77-125 entries per row, cost less per dof) and one
#: preconditioned Krylov iteration (V-cycle, one ILU(0) sweep each way); cg-gmg's Krylov
#: iterations per solve (an Eisenstat-Walker tolerance, a set-up per Newton matrix), and
#: gmg-reuse's per solve and Newton iterations per set-up with a kept one. Measured on the
#: pressed sphere on 10-20 cells per metre (bench/solver_crossover.py, 25 Dec 2026, 3,993 to
#: 27,783 dofs): set-ups 0.027, 0.053, 0.087, 0.16 and 0.38 s, 1.2e-6 to 1.3e-6 s per dof and
#: iteration, 3.7-4.3 iterations per solve; gmg-reuse 13 and 1.6 (539 in 42 solves, 27 set-ups,
#: 15 Dec 2026).
GMG_SETUP_SECONDS_PER_DOF = 1.36e-5
GMG_SETUP_EXPONENT = 1.37
GMG_CYCLE_SECONDS_PER_DOF = 1.3e-6
GMG_KRYLOV_INEXACT = 4.3
GMG_KRYLOV_PER_SOLVE = 13.0
GMG_ITERATIONS_PER_REBUILD = 1.6
#: [s] per GIMP, what a Newton iteration costs besides the linear solve
REST_SECONDS_PER_GIMP = 6.0e-6
#: matrix entries per dof row of a deformed GIMP matrix (measured 250-314)
NNZ_PER_DOF = 314
#: bytes per matrix entry (value and column index)
BYTES_PER_NONZERO = 12
#: GMRES restart: Krylov vectors kept
KRYLOV_VECTORS = 100
#: GAMG's hierarchy, smoother and kept fine matrix, in copies of the Newton matrix
GAMG_MATRIX_COPIES = 1.5

#: Krylov iterations with a kept factorisation worth one new factorisation (its cost over the
#: cost of one iteration: 4.6 s / 0.08 s at 27,783 dofs, 19 s / 0.29 s at 107,811)
LU_REBUILD_ITERATIONS = 60
#: the same for GAMG (set-up over one iteration: 0.7 s / 0.1 s, 2 s / 0.14 s)
GAMG_REBUILD_ITERATIONS = 12
#: Newton iterations one factorisation serves and Krylov iterations per solve (measured with
#: bench/newton_cost.py: the sphere 43 / 10 and 535 / 43, the 32^3 cube 4 / 2 and 1); GAMG:
#: set-ups and iterations to a true residual of 1e-8 (45 on the cube's deformed matrix)
LU_ITERATIONS_PER_REBUILD = 5.0
LU_KRYLOV_PER_SOLVE = 10.0
GAMG_ITERATIONS_PER_REBUILD = 3.0
GAMG_KRYLOV_PER_SOLVE = 45.0
#: below this predicted factorisation time [s] auto factorises every Newton matrix: reuse would
#: save less than that per iteration, and exact Newton steps are reproducible bit for bit
EXACT_MAX_FACTOR_SECONDS = 0.06
#: a direct solver is used when its factor and kept matrix take at most this share of the
#: memory available
DIRECT_MEMORY_SHARE = 0.7


def factor_seconds(n_dofs: int) -> float:
    return FACTOR_SECONDS * (n_dofs / N_REF) ** FACTOR_EXPONENT


def gmg_setup_seconds(n_dofs: int) -> float:
    """Predicted seconds of one geometric multigrid set-up (:data:`GMG_SETUP_SECONDS_PER_DOF`)."""
    scale = n_dofs / N_REF
    return GMG_SETUP_SECONDS_PER_DOF * N_REF * (scale ** GMG_SETUP_EXPONENT if scale < 1.0 else scale)


def factor_entries(n_dofs: int) -> float:
    return min(FILL_ENTRIES * (n_dofs / N_REF) ** (4.0 / 3.0), float(n_dofs) ** 2)


def factor_bytes(n_dofs: int) -> float:
    """Bytes of an LU factorisation of a Newton matrix of ``n_dofs`` dofs."""
    return FACTOR_BYTES_PER_ENTRY * factor_entries(n_dofs)


def matrix_bytes(n_dofs: int) -> float:
    return float(BYTES_PER_NONZERO) * min(NNZ_PER_DOF * n_dofs, float(n_dofs) ** 2)


def solver_bytes(kind: str, n_dofs: int) -> float:
    """Bytes the linear solver ``kind`` adds to a run besides the Newton matrix: the factor and
    the kept copy of the matrix it factorises (direct: numeric-only refactorisations,
    :class:`mpmx.fem.reuse.KeptPreconditioner`), the factor, a kept copy of the matrix it was
    made from and the GMRES basis (reuse), the AMG hierarchy and the Krylov basis (iterative)."""
    basis = KRYLOV_VECTORS * 8.0 * n_dofs
    if kind in DIRECT:
        return factor_bytes(n_dofs) + matrix_bytes(n_dofs)
    if kind in REUSE:
        return factor_bytes(n_dofs) + matrix_bytes(n_dofs) + basis
    return GAMG_MATRIX_COPIES * matrix_bytes(n_dofs) + basis


def seconds_per_iteration(kind: str, n_dofs: int) -> float:
    """Predicted linear-solve time [s] per Newton iteration of ``kind``."""
    if kind in DIRECT:
        return factor_seconds(n_dofs)
    if kind in REUSE:
        apply = LU_APPLY_SECONDS_PER_ENTRY * factor_entries(n_dofs)
        return factor_seconds(n_dofs) / LU_ITERATIONS_PER_REBUILD + LU_KRYLOV_PER_SOLVE * apply
    if kind in GEOMETRIC:
        setup, cycle = gmg_setup_seconds(n_dofs), GMG_CYCLE_SECONDS_PER_DOF * n_dofs
        if kind == "cg-gmg":  # a set-up per solve, each solved inexactly
            return setup + GMG_KRYLOV_INEXACT * cycle
        return setup / GMG_ITERATIONS_PER_REBUILD + GMG_KRYLOV_PER_SOLVE * cycle
    setup = GAMG_SETUP_SECONDS_PER_DOF * n_dofs
    cycle = GAMG_CYCLE_SECONDS_PER_DOF * n_dofs
    if kind == "cg-gamg":  # to 1e-12, a set-up per solve
        return setup + 1.5 * GAMG_KRYLOV_PER_SOLVE * cycle
    return setup / GAMG_ITERATIONS_PER_REBUILD + GAMG_KRYLOV_PER_SOLVE * cycle


@dataclass(frozen=True)
class Choice:
    kind: str  # what the solver does
    note: str  # why, for the log ("" when it is the input's choice as it stands)
    fallback: str | None = None  # a direct solver to redo a failed iterative solve with


def choose(kind: str, n_dofs: int, direct: str, available: float | None,
           geometric: bool = False) -> Choice:
    """The solver for ``kind`` (the input's) on ``n_dofs`` dofs: ``direct`` is the direct
    package at hand (mumps, else superlu_dist in parallel or petsc-lu), ``available`` the
    memory [bytes] (None: unknown, not limiting), ``geometric`` whether a grid hierarchy for
    geometric multigrid exists (the uniform background; not the octree). ``auto``: factorise
    every matrix when that is cheap (:data:`EXACT_MAX_FACTOR_SECONDS`), else the cheaper per
    Newton iteration (:func:`seconds_per_iteration`) of ``<direct>-reuse``, if it fits, and the
    iterative path (:func:`cheapest_iterative`). A direct solver whose factor does not
    fit (:data:`DIRECT_MEMORY_SHARE` of ``available``) is never used: the iterative path takes
    its place, with a note; so does AMG for geometric multigrid without a grid hierarchy."""
    def fits(k: str) -> bool:
        return available is None or solver_bytes(k, n_dofs) <= DIRECT_MEMORY_SHARE * available

    if kind in GEOMETRIC and not geometric:
        twin = kind.replace("gmg", "gamg")
        return Choice(twin, f"linear solver: {kind} needs the uniform background grid (no "
                            f"octree): {twin} instead")
    if kind in ITERATIVE:
        return Choice(kind, "")
    if kind != "auto":
        if fits(kind):
            return Choice(kind, "")
        other = iterative_for(kind, geometric)
        return Choice(other, f"linear solver: {kind} would need about "
                             f"{solver_bytes(kind, n_dofs) / 1e9:.3g} GB for its factorisation of "
                             f"{n_dofs} dofs, more than fits in the {_gb(available)} GB available: "
                             f"{other} instead")
    reuse = f"{direct}-reuse"
    if factor_seconds(n_dofs) <= EXACT_MAX_FACTOR_SECONDS and fits(direct):
        return Choice(direct, "")
    iterative = cheapest_iterative(n_dofs, geometric)
    if fits(reuse) and seconds_per_iteration(reuse, n_dofs) <= seconds_per_iteration(iterative, n_dofs):
        return Choice(reuse, f"linear solver: auto chose {reuse} for {n_dofs} dofs (predicted "
                             f"{seconds_per_iteration(reuse, n_dofs):.3g} s per Newton iteration, "
                             f"{iterative} {seconds_per_iteration(iterative, n_dofs):.3g} s)")
    why = ("the factorisation would not fit in memory" if not fits(reuse) else
           f"predicted {seconds_per_iteration(iterative, n_dofs):.3g} s per Newton iteration, "
           f"{reuse} {seconds_per_iteration(reuse, n_dofs):.3g} s")
    return Choice(iterative, f"linear solver: auto chose {iterative} for {n_dofs} dofs ({why})",
                  fallback=reuse if fits(reuse) else direct if fits(direct) else None)


def _gb(x: float | None) -> str:
    return "?" if x is None else f"{x / 1e9:.3g}"


def cheapest_iterative(n_dofs: int, geometric: bool) -> str:
    """``auto``'s iterative path: the cheaper per Newton iteration of ``cg-gmg`` and
    ``gmg-reuse`` on the uniform grid (with today's model ``cg-gmg`` at every size: both costs
    grow linearly with the dofs), ``gamg-reuse`` on the octree."""
    if not geometric:
        return "gamg-reuse"
    return min(GEOMETRIC, key=lambda k: seconds_per_iteration(k, n_dofs))


def iterative_for(kind: str, geometric: bool = False) -> str:
    """The iterative solver that takes the place of ``kind`` when its factor does not fit."""
    base = "cg-gmg" if geometric else "cg-gamg"
    return base if kind in DIRECT else base.replace("cg-", "") + "-reuse"
