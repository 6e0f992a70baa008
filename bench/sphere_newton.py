"""Newton iterations per increment on the sphere contact cases of bench/newton_cost.py (issue 15):
one run of a case with the given Solver keys, its per-iteration trace (error, corners in
contact, entering, leaving, switching their closest triangle or feature, line search factor)
and, with --reference, the force history's difference from a reference run's JSON.

Run: .venv/bin/python bench/sphere_newton.py sphere20k --solver '{"linear solver": "mumps"}'
     --json ref.json [--reference other.json] [--trace]
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from newton_cost import INPUTS, force_difference  # noqa: E402


def coarse_input(folder: Path, h: float = 0.1, name: str = "sphere20k_coarse") -> Path:
    """sphere20k on cells of ``h`` (0.1 m: 10^3 cells, 3,993 dofs), a quick proxy."""
    path = INPUTS["sphere20k"](folder)
    data = json.loads(path.read_text())
    data["Mesh"]["dx refined"] = h
    path = folder / f"{name}.json"
    path.write_text(json.dumps(data))
    return path


INPUTS = dict(INPUTS, sphere20k_coarse=coarse_input,
              sphere20k_mid=lambda folder: coarse_input(folder, 1.0 / 15.0, "sphere20k_mid"))


def run_case(case: str, solver: dict) -> dict:
    import mpmx

    with tempfile.TemporaryDirectory() as tmp:
        path = INPUTS[case](Path(tmp))
        data = json.loads(path.read_text())
        data["Solver"].update(solver)
        path.write_text(json.dumps(data))
        load = os.getloadavg()[0]
        t0 = time.perf_counter()
        res = mpmx.run(path, quiet=True)
        wall = time.perf_counter() - t0
    s = res.solver
    load = (load + os.getloadavg()[0]) / 2  # the 1-minute load average, at the start and the end
    return {"case": case, "solver_keys": solver, "wall": wall, "load": load,
            "iterations": [h.iterations for h in res.increments],
            "forces": [np.asarray(h.body_forces).tolist() for h in res.increments],
            "trace": [h.newton_trace for h in res.increments],
            "solves": s["solves"], "factorizations": s["factorizations"], "kind": s["kind"]}


def show(r: dict, ref: dict | None, trace: bool) -> None:
    if trace:
        for k, rows in enumerate(r["trace"]):
            print(f"increment {k + 1}")
            for it, row in enumerate(rows):
                f = "" if row["factor"] is None else f"  ls {row['factor']:g}"
                print(f"  {it:2d} err {row['error']:.3e}  active {row['active']}  +{row['entered']} "
                      f"-{row['left']}  switched {row['switched']}{f}")
    fz = r["forces"][-1][0][2]
    diffs = ""
    if ref is not None:
        per = [float(np.linalg.norm(np.subtract(a, b)) / np.linalg.norm(b))
               for a, b in zip(r["forces"], ref["forces"])]
        diffs = f"  dF/F {force_difference(r, ref):.2e} per increment {' '.join(f'{d:.1e}' for d in per)}"
    print(f"{r['case']} {json.dumps(r['solver_keys'])}: iterations {r['iterations']} "
          f"(total {sum(r['iterations'])}), solves {r['solves']}, factorisations "
          f"{r['factorizations']}, wall {r['wall']:.1f} s (load {r['load']:.2f}), "
          f"F_z {fz:.6f} N{diffs}")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("case", choices=sorted(INPUTS))
    ap.add_argument("--solver", default="{}", help="Solver keys (JSON)")
    ap.add_argument("--json", help="write the run here")
    ap.add_argument("--reference", help="a run's JSON to compare the forces with")
    ap.add_argument("--trace", action="store_true", help="print every iteration")
    args = ap.parse_args(argv)
    r = run_case(args.case, json.loads(args.solver))
    if args.json:
        Path(args.json).write_text(json.dumps(r))
    ref = json.loads(Path(args.reference).read_text()) if args.reference else None
    show(r, ref, args.trace)


if __name__ == "__main__":
    main()
