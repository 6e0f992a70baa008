"""The FEM reference of bench/octree_sphere.py: the same sphere, block and indentation, solved by
a conforming FEM (mpmx.fem.indentation: Hencky hexahedra, exact sphere, penalty contact) on
graded meshes refined in turn, with Richardson's extrapolation of the force (issue 14).

Level f has the coarse grading (cells of a/4 out to 1.6 a from the contact, a = 25 mm the Hertz
contact radius, then growing by 1.3 to the far faces) with every cell split f times per axis
(fine cells of a / (4 f), growth 1.3^(1/f)). Each level starts from the last one's solution
(interpolated) in a single increment, the first from zero in 4; the penalty kappa [Pa/m] is the
same on every level, and ``--penalty-check`` solves the finest level again at 10 kappa (the
penalty error is O(1/kappa): the difference times 10/9 is the bias of the table's forces).

    .venv/bin/python bench/sphere_fem_reference.py [--levels 1,2,3] [--kappa 1.6e11] [--penalty-check]
"""
from __future__ import annotations

import resource
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from octree_sphere import A_HERTZ, DEPTH, D, E, NU, R, W, hertz_force  # noqa: E402

from mpmx.fem.indentation import (Grading, SphereBlock, extrapolate_penalty, richardson,  # noqa: E402
                                  solve_sphere_indentation)

COARSE = Grading(A_HERTZ / 4, 1.6 * A_HERTZ, 1.3)


def main() -> None:
    args = sys.argv[1:]
    levels = [float(f) for f in (args[args.index("--levels") + 1] if "--levels" in args else "1,2,3").split(",")]
    kappa = float(args[args.index("--kappa") + 1]) if "--kappa" in args else 1.6e11
    problem = SphereBlock(W=W, D=D, R=R, E=E, nu=NU, d=DEPTH)
    print(f"sphere R = {R} m into a {W} x {W} x {D} m quarter block (E = {E:g} Pa, nu = {NU}), "
          f"d = {DEPTH * 1e3:.4g} mm; Hertz (quarter) F = {hertz_force():.5g} N; kappa = {kappa:g} Pa/m\n")
    print("| level | fine cell [mm] | cells | dofs | F [N] | Newton | wall [s] | peak memory [MB] |")
    print("|---|---|---|---|---|---|---|---|")
    forces, sizes, last = [], [], None
    for f in levels:
        grading = COARSE.refined(f)
        t0 = time.perf_counter()
        res = solve_sphere_indentation(problem, grading, kappa, increments=4 if last is None else 1, start=last)
        wall = time.perf_counter() - t0
        forces.append(float(res.force[-1]))
        sizes.append(1.0 / f)
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
        print(f"| {f:g} | {grading.fine_size * 1e3:.4g} | {'x'.join(map(str, res.cells))} | {res.dofs} | "
              f"{forces[-1]:.5f} | {sum(res.iterations)} | {wall:.0f} | {peak:.0f} |", flush=True)
        last = res
    if len(forces) >= 3:
        limit, p = richardson(forces, sizes)
        print(f"\nRichardson (the last three levels): F = {limit:.4f} N, observed order {p:.2f} "
              f"(the finest level is {100 * (forces[-1] / limit - 1):+.2f} % off it)")
    if "--penalty-check" in args:
        res = solve_sphere_indentation(problem, COARSE.refined(levels[-1]), 10 * kappa, increments=1, start=last)
        f10 = float(res.force[-1])
        f_inf = extrapolate_penalty(forces[-1], kappa, f10, 10 * kappa)
        print(f"penalty: level {levels[-1]:g} at 10 kappa F = {f10:.5f} N ({sum(res.iterations)} Newton "
              f"iterations); kappa -> infinity {f_inf:.5f} N: the table's forces are "
              f"{100 * (forces[-1] / f_inf - 1):+.3f} % off the exact contact")


if __name__ == "__main__":
    main()
