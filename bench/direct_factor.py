"""What a direct factorisation of one Newton matrix costs, by package and ordering.

Runs an input (default examples/strip_footing without output) until its K-th linear solve
(default 40: the footing's 6th increment, GIMPs straddling), takes that Newton matrix with its
Dirichlet rows and columns eliminated as the solver gets it (AIJ, block size 3; since 25 Dec
2026 the solver factorises a copy without the zeroed entries of those rows and columns, which
the assembled pattern keeps: both are measured, the factorised one first), and factorises
it with each variant, one after the other in this process: the first factorisation (analysis
included), a numeric-only refactorisation of the same matrix object with new values, a
triangular solve; medians of ``--repeat``. For MUMPS also the factor entries (INFOG(29)) and
the flops of the elimination (RINFOG(3)), and the GFlop/s they make. The machine is shared (2
cores): compare within a run.

Run: .venv/bin/python bench/direct_factor.py [--input PATH] [--solve 40] [--repeat 5]
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

#: (name, factor package, PETSc options under the variant's prefix)
VARIANTS = [
    ("mumps (its choice)", "mumps", {"mat_mumps_icntl_24": 1}),
    ("mumps AMD", "mumps", {"mat_mumps_icntl_24": 1, "mat_mumps_icntl_7": 0}),
    ("mumps AMF", "mumps", {"mat_mumps_icntl_24": 1, "mat_mumps_icntl_7": 2}),
    ("mumps SCOTCH", "mumps", {"mat_mumps_icntl_24": 1, "mat_mumps_icntl_7": 3}),
    ("petsc LU nd", "petsc", {"pc_factor_mat_ordering_type": "nd"}),
    ("petsc LU amd", "petsc", {"pc_factor_mat_ordering_type": "amd"}),
    ("petsc LU qmd", "petsc", {"pc_factor_mat_ordering_type": "qmd"}),
    ("superlu", "superlu", {}),
    ("umfpack", "umfpack", {}),
]


def newton_matrix(path: Path, solve: int):
    """The ``solve``-th Newton matrix of a run of ``path`` (serial), as scipy CSR, eliminated:
    (the copy the solver factorises, the assembled matrix with its zeroed entries)."""
    import scipy.sparse as sp

    import mpmx
    from mpmx.fem import linear

    taken = {}
    original = linear.LinearSolver.solve

    def solve_and_take(self, A, rhs, fixed, *args, **kwargs):
        x = original(self, A, rhs, fixed, *args, **kwargs)  # A: rows and columns eliminated
        taken["count"] = taken.get("count", 0) + 1
        if taken["count"] == solve:
            taken["matrix"] = linear.to_scipy(self._P), linear.to_scipy(A)
        return x

    linear.LinearSolver.solve = solve_and_take
    try:
        mpmx.run(path, quiet=True)
    finally:
        linear.LinearSolver.solve = original
    if "matrix" not in taken:
        raise SystemExit(f"the run made {taken.get('count', 0)} solves, fewer than {solve}")
    return tuple(sp.csr_matrix(M) for M in taken["matrix"])


def measure(K, package: str, options: dict, repeat: int) -> dict | None:
    from petsc4py import PETSc

    prefix = f"bench_{abs(hash((package, tuple(options.items())))):x}_"
    opts = PETSc.Options()
    for key, value in options.items():
        opts[prefix + key] = value

    def matrix(scale):
        A = PETSc.Mat().createAIJ(K.shape, csr=(K.indptr.astype(PETSc.IntType), K.indices.astype(PETSc.IntType),
                                                scale * K.data), comm=PETSc.COMM_SELF)
        A.setBlockSize(3)
        A.assemble()
        return A

    first, numeric, solves, info = [], [], [], {}
    try:
        for _ in range(repeat):
            ksp = PETSc.KSP().create(PETSc.COMM_SELF)
            ksp.setOptionsPrefix(prefix)
            ksp.setType("preonly")
            ksp.getPC().setType("lu")
            ksp.getPC().setFactorSolverType(package)
            ksp.setFromOptions()
            A = matrix(1.0)
            t0 = time.perf_counter()
            ksp.setOperators(A)
            ksp.setUp()
            first.append(time.perf_counter() - t0)
            K2 = matrix(1.5)
            K2.copy(A, structure=PETSc.Mat.Structure.SAME_NONZERO_PATTERN)  # new values, same object
            t0 = time.perf_counter()
            ksp.setOperators(A)  # as mpmx.fem.linear does for each Newton matrix
            ksp.setUp()
            numeric.append(time.perf_counter() - t0)
            x, b = A.createVecs()
            b.set(1.0)
            t0 = time.perf_counter()
            ksp.solve(b, x)
            solves.append(time.perf_counter() - t0)
            r = b.duplicate()
            A.mult(x, r)
            r.axpy(-1.0, b)
            info["residual"] = r.norm() / b.norm()
            if package == "mumps":
                F = ksp.getPC().getFactorMatrix()
                info["entries"] = float(F.getMumpsInfog(29))
                info["flops"] = float(F.getMumpsRinfog(3))
            for obj in (ksp, A, K2, x, b, r):
                obj.destroy()
    except PETSc.Error:
        return None  # the package is not in this PETSc
    finally:
        for key in options:
            opts.delValue(prefix + key)
    return {"first": float(np.median(first)), "numeric": float(np.median(numeric)),
            "solve": float(np.median(solves)), **info}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--input", type=Path, default=ROOT / "examples" / "strip_footing" / "input_data.json")
    ap.add_argument("--solve", type=int, default=40)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    data = json.loads(args.input.read_text())
    data["Output Data"] = {"vtu data": "no", "vtk data": "no"}
    data.setdefault("Solver", {})["linear solver"] = "mumps"
    folder = Path(tempfile.mkdtemp(prefix="mpmx_direct_factor_"))
    path = folder / "input_data.json"
    path.write_text(json.dumps(data))
    if not Path(data.get("Rigid body", {}).get("geometry", "x")).is_absolute():
        import shutil

        for stl in args.input.parent.glob("*.stl"):
            shutil.copy(stl, folder)
    for label, K in zip(("factorised", "assembled"), newton_matrix(path, args.solve)):
        print(f"{args.input} solve {args.solve}, {label}: {K.shape[0]:,} dofs, {K.nnz:,} entries "
              f"({K.nnz / K.shape[0]:.0f} per row)")
        table(K, args.repeat)


def table(K, repeat: int) -> None:
    print(f"{'variant':<20s} {'first ms':>9s} {'numeric ms':>10s} {'solve ms':>9s} {'factor entries':>15s} "
          f"{'MFlop':>8s} {'GFlop/s':>8s} {'residual':>9s}")
    for name, package, options in VARIANTS:
        m = measure(K, package, options, repeat)
        if m is None:
            print(f"{name:<20s} (not in this PETSc)")
            continue
        flops = m.get("flops")
        print(f"{name:<20s} {1e3 * m['first']:9.1f} {1e3 * m['numeric']:10.1f} {1e3 * m['solve']:9.2f} "
              f"{m.get('entries', float('nan')):15,.0f} {flops / 1e6 if flops else float('nan'):8.0f} "
              f"{flops / m['numeric'] / 1e9 if flops else float('nan'):8.1f} {m['residual']:9.1e}", flush=True)


if __name__ == "__main__":
    main()
