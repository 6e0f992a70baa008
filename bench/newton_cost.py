"""What the Newton iterations cost with and without reusing the linear solver's work (issue 15).

Cases (each run twice, one run at a time, each in its own process so that its peak memory is
its own):

  sphere   a rigid sphere (meshes/sphere.stl, radius 0.1 m) pressed 0.06 m, in 6 increments,
           into a Hencky block of 1 x 1 x 0.8 m on rollers (E = 1 MPa, nu = 0.3; 20^3 cells
           of 0.05 m: 27,783 dofs, 51,200 GIMPs)
  footing  examples/strip_footing as it stands (von Mises with F-bar, a rough footing: a
           non-symmetric tangent; 12 increments, 2,142 dofs)
  cube32   the cube of bench/mpm_vs_fem.py: 32^3 cells filled with GIMPs, a plate pressed
           0.01 m in 2 increments (107,811 dofs, 262,144 GIMPs)
  sphere20k  the sphere case with the issue's STL, an icosphere of 20,480 triangles (not run
           by default: its 'base' spends most of its time in the r-tree contact search)

'base' (with --baseline TREE) is main before issue 15 (bab21b6, its own source tree: the
r-tree contact search, MUMPS up to 30,000 dofs, CG + GAMG beyond; its ghost penalty was the
one before issue 13, so its forces differ from the others' by that). 'before' is today's
Newton and solver of main before the issue-15 changes: every Newton matrix factorised (cg-gamg
for the cube), the line search only on the retry of a failed increment, no predictor. 'after'
is this version: the linear solver given (default auto, which takes cg-gmg, geometric multigrid,
for the sphere and the cube, and factorises each of the footing's matrices, numerically only
within an increment), its default line search (the footing's input asks for "always") and its default
predictor (`extrapolate` since 25 Dec 2026: on the faceted spheres, whose penalty contact has
several equilibria within the tolerance, it reaches one 0.03-0.05 % from the start at zero's,
so 'dF rel' there is that, not the solver's error). For each run: wall
time, Newton iterations, linear solves and their time, factorisations (or AMG set-ups),
Krylov iterations, peak resident memory, and the largest difference of the bodies' force
history from 'before' (relative to that increment's force). Then, per case, the speed-up of
the wall time and the linear solve per Newton iteration against the rest of an iteration.

The machine is shared (2 cores): the two runs of a case follow each other, and the times are
only comparable within a case.

Run: .venv/bin/python bench/newton_cost.py [--cases sphere footing cube32] [--baseline TREE]
     [--baseline-python PY] [--before sphere=mumps] [--after sphere=mumps-reuse]
     [--after-solver CASE=JSON] [--repeat N]

The base of 24 Dec 2026 ran in a venv of its own: /usr/bin/python3 -m venv
--system-site-packages V; V/bin/pip install --no-deps -e TREE; V/bin/pip install trimesh==4.5.3
rtree; then --baseline TREE --baseline-python V/bin/python (pip gives today's venv trimesh
5.2.5, which makes the base's r-tree contact search 1.6x slower). Warm the base's numba cache
first (cd /tmp && V/bin/python -m mpmx.warmup, 16 s), or its first run pays the compilation.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CASES = ("sphere", "footing", "cube32", "sphere20k")
BEFORE = {"sphere": "mumps", "footing": "mumps", "cube32": "cg-gamg", "sphere20k": "mumps"}
#: the default everywhere (the footing's auto factorises each of its matrices, numerically only
#: within an increment; --after footing=mumps-reuse keeps a factorisation for GMRES instead)
AFTER = {"sphere": "auto", "footing": "auto", "cube32": "auto", "sphere20k": "auto"}


def sphere_input(folder: Path) -> Path:
    data = {
        "Mesh": {"domain size x": 1.0, "domain size y": 1.0, "domain size z": 1.0, "dx refined": 0.05},
        "Initial GIMP distribution": {"Initial GIMP distribution x": 1.0, "Initial GIMP distribution y": 1.0,
                                      "Initial GIMP distribution z": 0.8},
        "Boundary conditions": {p: "roller" for p in ("neg x-plane", "pos x-plane", "neg y-plane",
                                                      "pos y-plane", "neg z-plane")},
        "Material": {"number of layers": 1, "layers": [{"type": "Hencky",
                     "assigned material properties": {"E": 1.0e6, "nu": 0.3}}]},
        "Rigid body": {"geometry": "sphere.stl", "prescribed displacement z": -0.06, "normal penalty factor": 50},
        "Solver": {"solve type": "static", "number of increments": 6},
        "Output Data": {"vtu data": "no", "vtk data": "no"},
    }
    path = folder / "sphere.json"
    path.write_text(json.dumps(data))
    return path


def sphere20k_input(folder: Path) -> Path:
    """The sphere case with the issue's STL: an icosphere of radius 0.1 m refined 5 times
    (20,480 triangles; the issue measured 424 s on it, 200 s of them in the contact search)."""
    import trimesh

    path = sphere_input(folder)
    data = json.loads(path.read_text())
    mesh = trimesh.creation.icosphere(subdivisions=5, radius=0.1)
    ref = trimesh.load(ROOT / "meshes" / "sphere.stl")  # placed as meshes/sphere.stl is
    mesh.apply_translation(ref.bounds.mean(axis=0) - mesh.bounds.mean(axis=0))
    mesh.export(folder / "sphere20k.stl")
    data["Rigid body"]["geometry"] = str(folder / "sphere20k.stl")
    path = folder / "sphere20k.json"
    path.write_text(json.dumps(data))
    return path


def footing_input(folder: Path) -> Path:
    data = json.loads((ROOT / "examples" / "strip_footing" / "input_data.json").read_text())
    data["Output Data"] = {"vtu data": "no", "vtk data": "no"}
    path = folder / "footing.json"
    path.write_text(json.dumps(data))
    return path


def cube_input(folder: Path) -> Path:
    sys.path.insert(0, str(ROOT / "bench"))
    from mpm_vs_fem import problem

    return problem(folder, 32, "auto")


INPUTS = {"sphere": sphere_input, "footing": footing_input, "cube32": cube_input,
          "sphere20k": sphere20k_input}


#: Solver keys of each run besides the linear solver: 'before' is main's Newton (a line search
#: only on the retry of a failed increment, from zero), 'after' this branch's defaults
BEFORE_SOLVER = {"line search": "on retry", "predictor": "none"}
AFTER_SOLVER = {"sphere": {}, "footing": {}, "cube32": {}, "sphere20k": {}}


def baseline_input(data: dict) -> dict:
    """The input for the main before issue 15 (bab21b6): without the keys it did not know, with
    its contact penalty the same stiffness as this one's (it had only the tutorial's scaling
    eps = p E V0^(2/3); the same eps is p_tutorial = p V0^(-1/3)). Its ghost penalty was the one
    before issue 13 (on every cell not full, 0.01): its answers differ from 'before' by that."""
    data = json.loads(json.dumps(data))
    data["Solver"].setdefault("load type", "rigid body displacement")
    for key in ("line search", "predictor", "ghost fill threshold", "linear solver"):
        data["Solver"].pop(key, None)
    body = data.get("Rigid body")
    if body is not None and body.get("penalty scaling", "GIMP stiffness") == "GIMP stiffness":
        mesh, dist = data["Mesh"], data["Initial GIMP distribution"]
        l0 = mesh["dx refined"] / dist.get("GIMPs per element", 2)
        for key in ("normal penalty factor", "tangential penalty factor"):
            if key in body:
                body[key] = body[key] / l0
        body.pop("penalty scaling", None)
    return data


def worker(path: str, kind: str, out: str, solver_json: str = "{}") -> None:
    """One run of ``path`` with the linear solver ``kind`` (and the Solver keys ``solver_json``);
    its numbers to the JSON file ``out``. Also runs the main before issue 15 (``kind`` 'base',
    its tree on PYTHONPATH): its result had ``history`` for ``increments`` and no ``solver``."""
    import resource
    import time

    import mpmx

    data = json.loads(Path(path).read_text())
    if kind == "base":
        data = baseline_input(data)
    else:
        data["Solver"]["linear solver"] = kind
        data["Solver"].update(json.loads(solver_json))
    case = Path(path).with_name(f"{Path(path).stem}_{kind}_{abs(hash(solver_json))}.json")
    case.write_text(json.dumps(data))
    t0 = time.perf_counter()
    res = mpmx.run(case, quiet=True)
    wall = time.perf_counter() - t0
    records = getattr(res, "increments", None) or res.history
    solver = getattr(res, "solver", None) or {
        "kind": "main's auto", "solves": sum(h.iterations for h in records),
        "time": res.timings.get("solve", float("nan")), "factorizations": -1,
        "factor_time": float("nan"), "krylov_iterations": -1, "trace": []}
    Path(out).write_text(json.dumps({
        "wall": wall, "iterations": [h.iterations for h in records],
        "errors": [h.errors for h in records],
        "forces": [np.asarray(h.body_forces).tolist() for h in records],
        "solver": {k: v for k, v in solver.items() if k != "trace"},
        "trace": [[int(t[0]), int(t[1])] + [float(v) for v in t[2:]] for t in solver["trace"]],
        "timings": res.timings, "summary": list(res.summary.values()),
        "peak_rss": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
    }))


def run(path: Path, kind: str, folder: Path, solver: dict | None = None, tree: str | None = None,
        python: str | None = None) -> dict:
    import os

    tag = abs(hash(json.dumps(solver or {}, sort_keys=True)))
    out = folder / f"{path.stem}_{kind}_{tag}.out.json"
    env = dict(os.environ, PYTHONPATH=tree) if tree else None
    subprocess.run([python or sys.executable, __file__, "--worker", str(path), kind, str(out),
                    json.dumps(solver or {})], check=True, env=env)
    return json.loads(out.read_text())


def force_difference(a: dict, b: dict) -> float:
    """Largest |F_a - F_b| / |F_b| over the increments (forces of all bodies), inf when the
    histories do not have the same increments."""
    fa, fb = a["forces"], b["forces"]
    if len(fa) != len(fb):
        return float("inf")
    worst = 0.0
    for x, y in zip(fa, fb):
        x, y = np.asarray(x), np.asarray(y)
        scale = np.linalg.norm(y)
        if scale > 0.0:
            worst = max(worst, float(np.linalg.norm(x - y) / scale))
    return worst


def fastest(tries: list) -> dict | None:
    """The run of ``tries`` with the lowest wall time, with the wall times of all of them
    (``walls``), or None for no runs."""
    if not tries:
        return None
    best = dict(min(tries, key=lambda r: r["wall"]))
    best["walls"] = sorted(r["wall"] for r in tries)
    return best


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", nargs="+", default=list(CASES[:3]), choices=CASES)
    ap.add_argument("--before", nargs="*", default=[], help="case=solver, e.g. sphere=mumps")
    ap.add_argument("--after", nargs="*", default=[], help="case=solver (default auto)")
    ap.add_argument("--after-solver", nargs="*", default=[], metavar="CASE=JSON",
                    help="Solver keys of the 'after' run, e.g. sphere20k='{\"predictor\": \"extrapolate\", "
                         "\"first contact set\": \"last converged\"}' (default: this version's)")
    ap.add_argument("--json", help="write every run's numbers here")
    ap.add_argument("--baseline", metavar="TREE",
                    help="also run the main before issue 15 from this source tree (a worktree of "
                         "bab21b6), as 'base': the speed-ups are given against it too")
    ap.add_argument("--baseline-python", metavar="PY",
                    help="the interpreter of the 'base' runs (default this one): e.g. a venv with "
                         "the base tree installed and trimesh 4.5.3, whose closest-point queries "
                         "(the base's contact search) are 1.6x faster than trimesh 5.2.5's")
    ap.add_argument("--repeat", type=int, default=1, metavar="N",
                    help="run each case's runs N times, interleaved (base, before, after, base, "
                         "...), and report the fastest of each with the spread of the wall times "
                         "(the VM's noise: the same run took 12.9 s and 21.7 s minutes apart)")
    ap.add_argument("--worker", nargs=4, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        return worker(*args.worker)
    before = dict(BEFORE, **dict(item.split("=", 1) for item in args.before))
    after = dict(AFTER, **dict(item.split("=", 1) for item in args.after))
    after_solver = dict(AFTER_SOLVER, **{k: json.loads(v) for k, v in (item.split("=", 1) for item in args.after_solver)})
    rows, results = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for case in args.cases:
            path = INPUTS[case](folder)
            tries = {"base": [], "before": [], "after": []}
            for _ in range(max(args.repeat, 1)):
                if args.baseline:
                    tries["base"].append(run(path, "base", folder, tree=args.baseline,
                                             python=args.baseline_python))
                tries["before"].append(run(path, before[case], folder, BEFORE_SOLVER))
                tries["after"].append(run(path, after[case], folder, after_solver[case]))
            base, ref, new = (fastest(tries[k]) for k in ("base", "before", "after"))
            results[case] = {"before": ref, "after": new, "base": base}
            for label, r in (("base", base), ("before", ref), ("after", new)):
                if r is not None:
                    rows.append((case, label, r, force_difference(r, ref)))
            print(f"  done {case}", file=sys.stderr, flush=True)
    head = (f"{'case':<8s} {'run':<6s} {'solver':<18s} {'wall s':>7s} {'Newton':>6s} {'solves':>6s} "
            f"{'solve s':>8s} {'factor':>6s} {'factor s':>8s} {'Krylov':>6s} {'peak GB':>7s} {'dF rel':>8s}")
    print(head)
    print("-" * len(head))
    for case, label, r, diff in rows:
        s = r["solver"]
        print(f"{case:<8s} {label:<6s} {s['kind']:<18s} {r['wall']:7.1f} {sum(r['iterations']):6d} "
              f"{s['solves']:6d} {s['time']:8.1f} {s['factorizations']:6d} {s['factor_time']:8.1f} "
              f"{s['krylov_iterations']:6d} {r['peak_rss'] / 1e9:7.2f} {diff:8.1e}"
              + (f"  (walls {', '.join(f'{w:.1f}' for w in r['walls'])})" if len(r["walls"]) > 1 else ""))
    print()
    for case in args.cases:
        ref, new, base = results[case]["before"], results[case]["after"], results[case]["base"]
        line = [f"{case}: wall time {ref['wall'] / new['wall']:.2f}x lower than before"
                + (f", {base['wall'] / new['wall']:.2f}x lower than base" if base else "")]
        for label, r in (("base", base), ("before", ref), ("after", new)):
            if r is None:
                continue
            its = max(sum(r["iterations"]), 1)
            solve = r["solver"]["time"] / its
            rest = (r["wall"] - r["solver"]["time"]) / its
            line.append(f"{label}: linear solve {solve:.2f} s per Newton iteration, the rest "
                        f"{rest:.2f} s ({solve / rest:.1f}x)")
        last = [round(float(np.log10(max(e[-1], 1e-300)) / np.log10(max(e[-2], 1e-300))), 2)
                for e in new["errors"] if len(e) >= 3 and 0.0 < e[-2] < 1.0]
        line.append(f"after: log e_last / log e_before-last per increment {last}")
        print("; ".join(line[:1]) + "\n  " + "\n  ".join(line[1:]))
    if args.json:
        Path(args.json).write_text(json.dumps(results))


if __name__ == "__main__":
    main()
