"""Parallel scaling of one load step of a large contact cube on 1 and 2 MPI ranks.

A unit cube of n^3 cells (default n = 30: 216,000 GIMPs, 2x2x2 per cell) filling the mesh, on
rollers at the sides and base, pressed by a rigid plate. One load step is solved (Newton to the
tolerance) under ``mpirun -n 1`` and ``mpirun -n 2``; every phase is timed on every rank and the
slowest rank is reported, per Newton iteration (material+assembly, contact, solve) and per step
(locate, pattern, ghost, bcs, update). Prints the table and the speed-ups.

``--adaptivity uniform``: the same cube on the octree path (every leaf at the cell size,
issue 14); ``--adaptivity "rigid body surface"``: base cells 4x the cell size, refined under
the plate.

Run: .venv/bin/python bench/parallel_scaling.py [--n 30] [--ranks 1 2] [--solver mumps]
     [--adaptivity none]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PER_ITERATION = ["material", "assembly", "contact", "solve"]
PER_STEP = ["octree", "locate", "pattern", "ghost", "bcs", "update"]


def worker(path: str, out: str, solver_kind: str) -> None:
    """Run under mpirun: one load step, timings of every rank to ``out`` (rank 0 writes)."""
    from mpi4py import MPI

    from mpmx.config import load_config
    from mpmx.fem import LinearSolver
    from mpmx.log import RunLog
    from mpmx.simulation import build_model, migrate, newton, setup_step, update_points

    comm = MPI.COMM_WORLD
    t_build = time.perf_counter()
    model = build_model(load_config(path), comm)
    t_build = time.perf_counter() - t_build
    solver = LinearSolver(comm, solver_kind)
    log = RunLog(comm, quiet=True)
    model.timer.reset()
    comm.Barrier()
    t0 = time.perf_counter()
    setup = setup_step(model, 1.0, 1.0, log)
    res = newton(setup, solver, 1e-9, 10, 1.0, log, model.timer)
    with model.timer("update"):
        update_points(model, setup.system, res.du_local, res.trial)
        migrate(model)
    comm.Barrier()
    total = time.perf_counter() - t0
    timings = dict(model.timer.totals)
    timings["iterations"] = len(res.errors) - 1
    timings["evaluations"] = len(res.errors)
    timings["gimps"] = model.state.size
    timings["total"] = total
    timings["build"] = t_build
    everyone = comm.gather(timings, root=0)
    if comm.rank == 0:
        n_gimps = sum(t["gimps"] for t in everyone)
        worst = {k: max(t.get(k, 0.0) for t in everyone) for k in PER_ITERATION + PER_STEP + ["total", "build"]}
        worst.update(gimps=n_gimps, iterations=everyone[0]["iterations"],
                     evaluations=everyone[0]["evaluations"], ranks=comm.size,
                     dofs=3 * model.background.num_blocks)
        Path(out).write_text(json.dumps(worst))


def problem(folder: Path, n: int, solver: str, adaptivity: str = "none") -> Path:
    sys.path.insert(0, str(ROOT / "bench"))
    from mpm_vs_fem import problem as cube

    path = cube(folder, n, solver)
    if adaptivity != "none":  # the octree path (n a multiple of 4 for "rigid body surface")
        data = json.loads(path.read_text())
        data["Mesh"]["adaptivity"] = adaptivity
        if adaptivity == "rigid body surface":
            data["Mesh"]["base element size"] = 4.0 / n
        path.write_text(json.dumps(data))
    return path


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=30)
    ap.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--solver", default="mumps")
    ap.add_argument("--adaptivity", default="none", choices=["none", "uniform", "rigid body surface"])
    ap.add_argument("--worker", nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        return worker(*args.worker, args.solver)
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        path = problem(folder, args.n, args.solver, args.adaptivity)
        for r in args.ranks:
            out = folder / f"t{r}.json"
            subprocess.run(["mpirun", "-n", str(r), "--oversubscribe", sys.executable, __file__,
                            "--solver", args.solver, "--worker", str(path), str(out)],
                           check=True, env=env, stdout=subprocess.DEVNULL)
            rows[r] = json.loads(out.read_text())
            print(f"  done {r} rank(s)", file=sys.stderr, flush=True)
    base = rows[args.ranks[0]]
    mesh = "" if args.adaptivity == "none" else f" (octree, adaptivity {args.adaptivity!r})"
    print(f"contact cube {args.n}^3 cells{mesh}, {base['gimps']} GIMPs, {base['dofs']} dofs, solver {args.solver}, "
          f"{base['iterations']} Newton iterations")
    print(f"{'phase':<22s}" + "".join(f"{f'{r} rank(s)':>12s}" for r in args.ranks) +
          "".join(f"{f'speed-up {r}':>12s}" for r in args.ranks[1:]))
    lines = [(f"{p} / iteration", lambda t, p=p: t[p] / t["evaluations"] if p != "solve" else t[p] / max(t["iterations"], 1))
             for p in PER_ITERATION] + [(f"{p} / step", lambda t, p=p: t[p]) for p in PER_STEP] + \
            [("assembly+contact / it", lambda t: (t["material"] + t["assembly"] + t["contact"]) / t["evaluations"]),
             ("whole step", lambda t: t["total"])]
    for name, f in lines:
        vals = [f(rows[r]) for r in args.ranks]
        print(f"{name:<22s}" + "".join(f"{v:12.3f}" for v in vals) +
              "".join(f"{vals[0] / v if v > 0 else float('nan'):12.2f}" for v in vals[1:]))
    for r in args.ranks:
        t = rows[r]
        print(f"linear-solve share of the step on {r} rank(s): {t['solve'] / t['total']:.0%}")
    print("times in s, slowest rank; 'material' = deformation gradient + Hencky stress and tangent, "
          "'assembly' = forces, element matrices, PETSc matrix")


if __name__ == "__main__":
    from mpmx.resources import keep_freed_memory

    with keep_freed_memory():  # as in a run: steps reuse the freed arrays
        main()
