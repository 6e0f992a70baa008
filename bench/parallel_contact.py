"""The pressed sphere of bench/newton_cost.py, whole runs on 1 and 2 MPI ranks (cg-gmg).

Cases: ``sphere`` (meshes/sphere.stl, 804 triangles) and ``sphere20k`` (the icosphere of 20,480
triangles), both pressed 0.06 m in 6 increments into 20^3 cells (27,783 dofs, 51,200 GIMPs).
Each run is a separate ``mpirun -n N`` process; printed per run: wall time of ``mpmx.run``
(imports included), Newton iterations, the linear solve's time, its multigrid set-ups' time,
Krylov iterations, the final F_z and the largest difference of the force history from the
serial run's (relative to each increment's force). With ``--baseline TREE`` the same runs are
made with that source tree too (on PYTHONPATH; its numba cache warmed first:
``cd /tmp && PYTHONPATH=TREE python -m mpmx.warmup``), and the ratio of wall times is printed.
The machine is shared (2 cores): compare within a case.

Run: .venv/bin/python bench/parallel_contact.py [--cases sphere sphere20k] [--ranks 1 2]
     [--solver cg-gmg] [--baseline TREE]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))


def worker(path: str, out: str) -> None:
    """Under mpirun: one run of ``path``; rank 0 writes its numbers to ``out``."""
    import time

    t0 = time.perf_counter()
    import mpmx
    from mpi4py import MPI

    res = mpmx.run(path, quiet=True)
    wall = time.perf_counter() - t0
    if MPI.COMM_WORLD.rank == 0:
        s = res.solver
        Path(out).write_text(json.dumps({
            "wall": wall, "iterations": sum(h.iterations for h in res.increments),
            "solve": s["time"], "setup": s["factor_time"], "krylov": s["krylov_iterations"],
            "kind": s["kind"], "forces": [np.asarray(h.body_forces).tolist() for h in res.increments]}))


def run(path: Path, ranks: int, out: Path, tree: str | None) -> dict:
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_rmaps_base_oversubscribe="1")
    if tree:
        env["PYTHONPATH"] = tree
    subprocess.run(["mpirun", "-n", str(ranks), sys.executable, __file__, "--worker", str(path), str(out)],
                   check=True, env=env)
    return json.loads(out.read_text())


def main() -> None:
    import newton_cost

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="+", default=["sphere", "sphere20k"], choices=["sphere", "sphere20k"])
    ap.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--solver", default="cg-gmg")
    ap.add_argument("--baseline", help="a source tree to run too (PYTHONPATH)")
    ap.add_argument("--worker", nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        return worker(*args.worker)
    folder = Path(tempfile.mkdtemp(prefix="mpmx_parallel_contact_"))
    trees = [("this", None)] + ([("base", args.baseline)] if args.baseline else [])
    print(f"{'case':<10s} {'tree':<5s} {'ranks':>5s} {'wall s':>7s} {'Newton':>6s} {'solve s':>7s} "
          f"{'set-ups s':>9s} {'Krylov':>6s} {'F_z [N]':>16s} {'dF vs serial':>12s}")
    for case in args.cases:
        path = getattr(newton_cost, f"{case}_input")(folder)
        data = json.loads(path.read_text())
        data["Solver"]["linear solver"] = args.solver
        path.write_text(json.dumps(data))
        walls = {}
        for label, tree in trees:
            serial = None
            for n in args.ranks:
                r = run(path, n, folder / f"{case}_{label}_{n}.json", tree)
                serial = serial or r
                walls[label, n] = r["wall"]
                print(f"{case:<10s} {label:<5s} {n:5d} {r['wall']:7.1f} {r['iterations']:6d} {r['solve']:7.1f} "
                      f"{r['setup']:9.1f} {r['krylov']:6d} {r['forces'][-1][0][2]:16.6f} "
                      f"{newton_cost.force_difference(r, serial):12.1e}", flush=True)
        for n in args.ranks:
            line = f"{case} on {n} rank(s):"
            if n != args.ranks[0]:
                line += f" {walls['this', args.ranks[0]] / walls['this', n]:.2f}x faster than on {args.ranks[0]}"
            if args.baseline:
                line += f" {walls['base', n] / walls['this', n]:.2f}x faster than base"
            print(line)


if __name__ == "__main__":
    main()
