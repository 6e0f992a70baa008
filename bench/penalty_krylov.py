"""Krylov iterations of the iterative and reuse solvers as the contact penalty stiffens the
Newton matrix (issue 15: rigid-body contact adds p_f E to the corner rows; p_f from 50 to 1e4).

The sphere of bench/newton_cost.py on a coarser mesh (``--h``, default 0.1 m: 10^3 cells,
3,993 dofs, 6,400 GIMPs), pressed 0.03 m in 3 increments, for each normal penalty factor and
each solver: Newton iterations, Krylov iterations per solve (mean and largest), and for the
reuse solvers the factorisations (or AMG set-ups) per Newton iteration. The solvers are forced
(``auto`` would factorise every matrix of a problem this small). The force at the end is
printed for each run: the solvers of one penalty give the same answer (to 1e-6).

Run: .venv/bin/python bench/penalty_krylov.py [--h 0.1] [--penalties 50 500 5000 10000]
     [--solvers cg-gamg gamg-reuse mumps-reuse cg-gmg gmg-reuse]
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT))
from newton_cost import sphere_input  # noqa: E402

SOLVERS = ("cg-gamg", "gamg-reuse", "mumps-reuse", "cg-gmg", "gmg-reuse")


def run(folder: Path, h: float, penalty: float, kind: str) -> dict:
    import mpmx

    data = json.loads(sphere_input(folder).read_text())
    data["Mesh"]["dx refined"] = h
    data["Rigid body"]["normal penalty factor"] = penalty
    data["Rigid body"]["prescribed displacement z"] = -0.03
    data["Solver"].update({"number of increments": 3, "linear solver": kind})
    res = mpmx.run(data, base_dir=folder, output_dir=folder / f"out_{kind}_{penalty:g}", quiet=True)
    trace = res.solver["trace"]
    its = np.array([t[1] for t in trace], dtype=float)
    newton = sum(h.iterations for h in res.increments)
    solves = res.solver["solves"]
    return {"penalty": penalty, "kind": kind, "newton": newton, "solves": solves,
            "mean": res.solver["krylov_iterations"] / max(solves, 1),
            "max": int(its.max()) if its.size else -1,  # (cg-gamg keeps no trace)
            "setups": res.solver["factorizations"], "force": float(res.increments[-1].contact_force[2])}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--h", type=float, default=0.1)
    ap.add_argument("--penalties", nargs="*", type=float, default=[50, 500, 5000, 10000])
    ap.add_argument("--solvers", nargs="*", default=list(SOLVERS), choices=SOLVERS)
    args = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for p in args.penalties:
            for kind in args.solvers:
                try:
                    rows.append(run(folder, args.h, p, kind))
                except Exception as exc:  # a failed run is a row too
                    rows.append({"penalty": p, "kind": kind, "error": str(exc).splitlines()[0][:60]})
                print(f"  done p_f {p:g} {kind}", file=sys.stderr, flush=True)
    print(f"{'p_f':>7s} {'solver':<12s} {'Newton':>6s} {'Krylov/solve':>12s} {'max':>5s} "
          f"{'set-ups/Newton':>14s} {'force z N':>12s}")
    for r in rows:
        if "error" in r:
            print(f"{r['penalty']:>7g} {r['kind']:<12s} failed: {r['error']}")
            continue
        print(f"{r['penalty']:>7g} {r['kind']:<12s} {r['newton']:>6d} {r['mean']:>12.1f} {r['max']:>5d} "
              f"{r['setups'] / max(r['newton'], 1):>14.2f} {r['force']:>12.4f}")


if __name__ == "__main__":
    main()
