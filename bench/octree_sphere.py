"""A rigid sphere pressed into an elastic block: uniform meshes against the octree (issue 14).

Quarter model: a block W x W x D (W = D = 0.2 m, E = 1 MPa, nu = 0.3) on rollers at x = 0,
y = 0 (symmetry) and z = 0, free elsewhere; a rigid sphere of radius R = 0.2 m (icosphere, 6
subdivisions) centred on the symmetry axis, pressed d = 3.125 mm in 4 increments, so that the
Hertz contact radius a = sqrt(R d) = 25 mm = W / 8. The reference is the conforming FEM of the
same block (``FEM_REFERENCE``: bench/sphere_fem_reference.py, Richardson's limit of three graded
meshes, times the facets' factor measured by ``--facets``); Hertz's half space,
F = 4/3 E/(1 - nu^2) sqrt(R) d^(3/2) (a quarter of it here), is 10 % below that finite block.

Cases: the uniform mesh at h = 25 mm and h/2 (h/4: 262,144 GIMPs, with --fine), the uniform
mesh at h solved by the octree code (`adaptivity` `uniform`: the same force to round-off), the
octree with dx refined = h/4, h/8 and h/16 near the sphere and base cells of 2 h elsewhere, the
octree h/4 graded by 4 `refinement layers`, and the octree on a block 4 times wider and deeper
(closer to the half space). Each case runs in its own process (wall time and peak memory of
that process). Prints a table.

    .venv/bin/python bench/octree_sphere.py [--fine] [--buffer] [--far-field] [--layers] [--facets]
                                            [--cost | --cost-only] [--rounds N]

``--buffer``: h/8 with a refinement buffer of h/2, and h/4 with buffers of h/2 and h.
``--far-field``: the octree on base cells of h and h/2 (h/4, h/8, h/16): how much the coarse
base cells away from the contact stiffen the block. ``--layers``: the octree h/4 graded by 1,
2, 3 and 5 `refinement layers` (base 2h), and 2 (base h). ``--facets``: the octree h/8 with
icospheres of 5 and 7 subdivisions, extrapolated to the exact sphere (``FACET_FACTOR``).

``--cost``: the per-GIMP cost of a run on the octree path against the compiled uniform path
(issue 14's target: at most 1.5x): each case's whole run, the time of everything but the
linear solves and the output per GIMP and increment, with the contact corners' clearance
(:mod:`mpmx.contact.clearance`) and with every corner queried in every evaluation; on the same
uniform mesh (``adaptivity`` `uniform` against `none`), on refined octrees and on the octree
that meets the accuracy goal (4 layers); the compiled uniform path at h (4096 GIMPs) shows the
fixed cost of a step on a small mesh.
Each case runs in its own process, N (default 3) rounds in turn; the table has the medians, and
the ratios are the medians over the rounds of the ratio within a round (the load of a shared
machine changes from one minute to the next).
"""
from __future__ import annotations

import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

W, D, R, E, NU = 0.2, 0.2, 0.2, 1e6, 0.3
A_HERTZ = W / 8
DEPTH = A_HERTZ**2 / R
H = 0.025


def hertz_force() -> float:
    """Quarter of Hertz's force [N] of a rigid sphere on an elastic half space."""
    return 4.0 / 3.0 * E / (1 - NU**2) * np.sqrt(R) * DEPTH**1.5 / 4.0


#: the FEM reference (bench/sphere_fem_reference.py, 15 Dec 2026): Richardson's limit of the
#: conforming Hencky FEM of this block with the exact sphere, levels 1, 2, 3 (8,232, 73,167 and
#: 238,521 dofs: 32.6208, 32.0662, 31.9799 N; observed order 2.25; the finest 0.18 % off it),
#: 31.922 N at kappa = 1.6e11 Pa/m, over 1 - 0.084 % for the penalty (``--penalty-check`` at
#: level 2: 32.0662 N at kappa, 32.0905 N at 10 kappa)
FEM_EXACT_SPHERE = 31.949
#: the icosphere's facets against the exact sphere (``--facets``, 25 Dec 2026, the contact corners
#: as material points: the octree h/8 with 5, 6 and 7 subdivisions, 32.9112, 33.3176, 33.4164 N,
#: extrapolated at order 2.04 to 33.448 N; with the box corners of before 0.99581)
FACET_FACTOR = 0.99610
#: the reference of the table: the FEM force for this bench's faceted sphere (6 subdivisions)
FEM_REFERENCE = FEM_EXACT_SPHERE * FACET_FACTOR


def sphere_stl(folder: Path, subdivisions: int = 6) -> Path:
    import trimesh

    path = folder / ("sphere.stl" if subdivisions == 6 else f"sphere{subdivisions}.stl")
    if not path.exists():
        s = trimesh.creation.icosphere(subdivisions, radius=R)
        s.apply_translation([0.0, 0.0, R])  # touching z = 0; placed "on top" of the block
        s.export(path)
    return path


def config(folder: Path, h: float, adaptivity: str = "none", base: float | None = None,
           scale: float = 1.0, increments: int = 4, buffer: float = 0.0, layers: int = 0,
           subdivisions: int = 6) -> dict:
    w, d = W * scale, D * scale
    margin = max(h, base or h)  # room for the free faces' lateral bulge
    mesh = {"domain size x": w + margin, "domain size y": w + margin, "domain size z": d,
            "dx refined": h, "adaptivity": adaptivity}
    if base is not None:
        mesh["base element size"] = base
    if buffer:
        mesh["refinement buffer"] = buffer
    if layers:
        mesh["refinement layers"] = layers
    return {
        "Mesh": mesh,
        "Initial GIMP distribution": {"Initial GIMP distribution x": w, "Initial GIMP distribution y": w,
                                      "Initial GIMP distribution z": d},
        "Boundary conditions": {"neg x-plane": "roller", "neg y-plane": "roller", "neg z-plane": "roller"},
        "Material": {"number of layers": 1, "layers": [
            {"type": "Elastic", "assigned material properties": {"E": E, "nu": NU}}]},
        "Rigid body": {"geometry": str(sphere_stl(folder, subdivisions)), "prescribed displacement z": -DEPTH,
                       "normal penalty factor": 50},
        "Solver": {"solve type": "static", "number of increments": increments},
        "Output Data": {"vtu data": "no", "vtk data": "no"},
    }


CASES = {
    "uniform h": dict(h=H),
    "uniform h/2": dict(h=H / 2),
    "uniform h/4": dict(h=H / 4),
    "uniform h, as an octree": dict(h=H, adaptivity="uniform"),
    "octree h/4 (base 2h)": dict(h=H / 4, adaptivity="rigid body surface", base=2 * H),
    "octree h/8 (base 2h)": dict(h=H / 8, adaptivity="rigid body surface", base=2 * H),
    "octree h/16 (base 2h)": dict(h=H / 16, adaptivity="rigid body surface", base=2 * H),
    "octree h/8, buffer": dict(h=H / 8, adaptivity="rigid body surface", base=2 * H, buffer=H / 2),
    "octree h/4, buffer h/2": dict(h=H / 4, adaptivity="rigid body surface", base=2 * H, buffer=H / 2),
    "octree h/4, buffer h": dict(h=H / 4, adaptivity="rigid body surface", base=2 * H, buffer=H),
    "octree h/4 (base h), buffer h": dict(h=H / 4, adaptivity="rigid body surface", base=H, buffer=H),
    "octree h/4 (base h/2)": dict(h=H / 4, adaptivity="rigid body surface", base=H / 2),
    "octree h/8 (base h)": dict(h=H / 8, adaptivity="rigid body surface", base=H),
    "octree h/8 (base h/2)": dict(h=H / 8, adaptivity="rigid body surface", base=H / 2),
    "octree h/16 (base h/2)": dict(h=H / 16, adaptivity="rigid body surface", base=H / 2),
    "octree h/4, 4x block": dict(h=H / 4, adaptivity="rigid body surface", base=4 * H, scale=4.0),
    "octree h/4 (base 2h), layers 1": dict(h=H / 4, adaptivity="rigid body surface", base=2 * H, layers=1),
    "octree h/4 (base 2h), layers 2": dict(h=H / 4, adaptivity="rigid body surface", base=2 * H, layers=2),
    "octree h/4 (base 2h), layers 3": dict(h=H / 4, adaptivity="rigid body surface", base=2 * H, layers=3),
    "octree h/4 (base 2h), layers 4": dict(h=H / 4, adaptivity="rigid body surface", base=2 * H, layers=4),
    "octree h/4 (base 2h), layers 5": dict(h=H / 4, adaptivity="rigid body surface", base=2 * H, layers=5),
    "octree h/4 (base h), layers 2": dict(h=H / 4, adaptivity="rigid body surface", base=H, layers=2),
    "octree h/8 (base 2h), icosphere 5": dict(h=H / 8, adaptivity="rigid body surface", base=2 * H, subdivisions=5),
    "octree h/8 (base 2h), icosphere 7": dict(h=H / 8, adaptivity="rigid body surface", base=2 * H, subdivisions=7),
}


def run_case(name: str, folder: Path) -> dict:
    import mpmx

    cfg = mpmx.load_config(config(folder, **CASES[name]), base_dir=folder)
    t0 = time.perf_counter()
    result = mpmx.run(cfg, output_dir=folder / "out", quiet=True)
    wall = time.perf_counter() - t0
    force = -float(result.increments[-1].contact_force[2])
    return {"force": force, "wall": wall, "gimps": int(result.state.size),
            "peak_MB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
            "dofs": None, "timings": {k: round(v, 3) for k, v in result.timings.items()}}


def dof_count(name: str, folder: Path) -> int:
    """The dofs of the last increment's system (the octree's change with the patch)."""
    import mpmx
    from mpi4py import MPI

    from mpmx.model import build_model

    cfg = mpmx.load_config(config(folder, **CASES[name]), base_dir=folder)
    model = build_model(cfg, MPI.COMM_SELF)
    if model.octree is None:
        return int(model.background.num_dofs)
    from mpmx.log import RunLog
    from mpmx.octree_model import setup_octree_step

    setup = setup_octree_step(model, 1.0, 0.25, RunLog(MPI.COMM_SELF, quiet=True))
    return int(setup.system.num_dofs)


#: the phases of a run that are not the linear solves or the output (mpmx.run's timings)
SOLVE_PHASES = ("solve", "output")


def run_cost(adaptivity: str, h: float, base: float | None, folder: Path, layers: int = 0,
             clearance: bool = True) -> dict:
    """The whole run of a case, timed by phase: the time of everything but the linear solves
    and the output per GIMP and increment (``us_per_gimp_increment``: the GIMPs of each
    increment, splits included, summed over the increments), the contact phase's share of it,
    the Newton evaluations and the force. ``clearance`` False: every contact corner is
    queried in every evaluation (:mod:`mpmx.contact.clearance`, the baseline)."""
    import mpmx
    from mpmx.contact import clearance as clearance_module

    clearance_module.ENABLED = clearance
    counted = count_evaluations()
    cfg = mpmx.load_config(config(folder, h, adaptivity, base, layers=layers), base_dir=folder)
    t0 = time.perf_counter()
    result = mpmx.run(cfg, output_dir=folder / "out", quiet=True)
    wall = time.perf_counter() - t0
    timings = result.timings
    work = sum(v for k, v in timings.items() if k not in SOLVE_PHASES)
    gimp_increments = sum(r.gimps for r in result.increments)
    gimp_evaluations = counted["gimps"]  # every evaluation: line searches and retried increments too
    return {"gimps": int(result.increments[-1].gimps), "gimp_increments": int(gimp_increments),
            "evaluations": int(sum(len(r.errors) for r in result.increments)), "all_evaluations": counted["calls"],
            "us_per_gimp_increment": 1e6 * work / gimp_increments,
            "us_per_gimp_evaluation": 1e6 * work / gimp_evaluations, "contact_share": timings.get("contact", 0.0) / work,
            "solve_s": timings.get("solve", 0.0), "wall": wall, "force": -float(result.increments[-1].contact_force[2])}


def count_evaluations() -> dict:
    """Counts every Newton evaluation of the process (uniform and octree systems, residual
    only or with the tangent) and the GIMPs it evaluated: {"calls": n, "gimps": sum}."""
    from mpmx.assembly import StepSystem
    from mpmx.octree_system import OctreeStepSystem

    counted = {"calls": 0, "gimps": 0}
    for cls in (StepSystem, OctreeStepSystem):
        def counting(self, *args, _evaluate=cls.evaluate, **kwargs):
            counted["calls"] += 1
            counted["gimps"] += self.state.size
            return _evaluate(self, *args, **kwargs)
        cls.evaluate = counting
    return counted


#: the --cost rows: label -> (adaptivity, h, base, refinement layers); the first is the
#: reference (compiled uniform); "uniform h" (4096 GIMPs) is the compiled uniform path at
#: about the size of the refined octrees without layers (the fixed cost of a step weighs more
#: per GIMP on a small mesh); the last is the octree that meets the accuracy goal
COST_CASES = {"uniform h/2": ("none", H / 2, None, 0),
              "uniform h": ("none", H, None, 0),
              "uniform h/2 as an octree": ("uniform", H / 2, None, 0),
              "octree h/8 (base 2h)": ("rigid body surface", H / 8, 2 * H, 0),
              "octree h/16 (base 2h)": ("rigid body surface", H / 16, 2 * H, 0),
              "octree h/4 (base 2h), 4 layers": ("rigid body surface", H / 4, 2 * H, 4)}


def cost_table(folder: Path, rounds: int = 3) -> None:
    """Prints the per-GIMP cost table: each case's whole run in its own process, with the
    clearance of the contact corners and without it, ``rounds`` times in turn (the machine is
    shared: medians over the rounds), the compiled uniform h/2 path of the same round the
    reference of the ratios."""
    runs = {(label, on): [] for label in COST_CASES for on in (True, False)}
    for r in range(rounds):
        for label, (ad, h, base, n_layers) in COST_CASES.items():
            for on in (True, False):
                proc = subprocess.run([sys.executable, __file__, "--cost-worker", ad, str(h), str(base), str(folder),
                                       str(n_layers), "1" if on else "0"], capture_output=True, text=True)
                if proc.returncode != 0:
                    print(f"{label}: failed\n{proc.stderr[-2000:]}")
                    continue
                runs[label, on].append(json.loads(proc.stdout.strip().splitlines()[-1]))
                print(f"  cost {label}, clearance {on} (round {r + 1}): {runs[label, on][-1]}",
                      file=sys.stderr, flush=True)

    def ratio(label, on, key="us_per_gimp_increment"):
        pairs = zip(runs[label, on], runs["uniform h/2", on])
        return float(np.median([a[key] / b[key] for a, b in pairs]))

    def med(label, on, key):
        return float(np.median([c[key] for c in runs[label, on]]))

    print(f"\nper-GIMP cost of the whole run (4 increments), medians of {rounds} rounds: the time of "
          "everything but the linear solves and the output, per GIMP and increment (each increment's "
          "GIMPs, splits included); ratio: the median over the rounds of the ratio to the compiled "
          "uniform h/2 path in the same round, with the same contact search; per evaluation: the same "
          "time per GIMP and Newton evaluation (every evaluation of the run: line searches and retried "
          "increments too); 'every "
          "corner queried': without the clearance of mpmx.contact.clearance (the same forces, bit for "
          "bit)\n")
    print("| mesh | path | GIMPs | Newton evaluations (all) | µs per GIMP and increment | ratio | per evaluation: µs "
          "| ratio | contact share | every corner queried: µs per GIMP and increment | ratio | contact share "
          "| force [N] |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for label in COST_CASES:
        if not runs[label, True] or not runs[label, False]:
            continue
        c = runs[label, True][0]
        path = "compiled uniform" if COST_CASES[label][0] == "none" else "octree"
        same = all(a["force"] == b["force"] for a, b in zip(runs[label, True], runs[label, False]))
        print(f"| {label} | {path} | {c['gimps']} | {c['evaluations']} ({c['all_evaluations']}) | "
              f"{med(label, True, 'us_per_gimp_increment'):.1f} | {ratio(label, True):.2f}x | "
              f"{med(label, True, 'us_per_gimp_evaluation'):.2f} | "
              f"{ratio(label, True, 'us_per_gimp_evaluation'):.2f}x | "
              f"{100 * med(label, True, 'contact_share'):.1f} % | "
              f"{med(label, False, 'us_per_gimp_increment'):.1f} | {ratio(label, False):.2f}x | "
              f"{100 * med(label, False, 'contact_share'):.1f} % | {c['force']:.6g}{'' if same else ' (differs!)'} |")


def main() -> None:
    args = sys.argv[1:]
    if args and args[0] == "--case":  # a worker: one case, JSON on stdout
        folder = Path(args[2])
        out = run_case(args[1], folder)
        out["dofs"] = dof_count(args[1], folder)
        print(json.dumps(out))
        return
    if args and args[0] == "--cost-worker":
        print(json.dumps(run_cost(args[1], float(args[2]), None if args[3] in ("none", "None") else float(args[3]),
                                  Path(args[4]), layers=int(args[5]), clearance=args[6] == "1")))
        return
    optional = {"uniform h/4": "--fine", "octree h/8, buffer": "--buffer", "octree h/4, buffer h/2": "--buffer",
                "octree h/4, buffer h": "--buffer", "octree h/4 (base h), buffer h": "--buffer",
                "octree h/4 (base h/2)": "--far-field", "octree h/8 (base h)": "--far-field",
                "octree h/8 (base h/2)": "--far-field", "octree h/16 (base h/2)": "--far-field",
                "octree h/4 (base 2h), layers 1": "--layers", "octree h/4 (base 2h), layers 2": "--layers",
                "octree h/4 (base 2h), layers 3": "--layers", "octree h/4 (base 2h), layers 5": "--layers",
                "octree h/4 (base h), layers 2": "--layers",
                "octree h/8 (base 2h), icosphere 5": "--facets", "octree h/8 (base 2h), icosphere 7": "--facets"}
    names = [n for n in CASES if n not in optional or optional[n] in args]
    if "--cost-only" in args:
        names, args = [], args + ["--cost"]
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            folder = Path(tmp) / name.replace(" ", "_").replace("/", "")
            folder.mkdir()
            sphere_stl(folder)
            proc = subprocess.run([sys.executable, __file__, "--case", name, str(folder)],
                                  capture_output=True, text=True)
            if proc.returncode != 0:
                print(f"{name}: failed\n{proc.stderr[-2000:]}")
                continue
            rows[name] = json.loads(proc.stdout.strip().splitlines()[-1])
            print(f"  {name}: {rows[name]}", file=sys.stderr, flush=True)
        ref = FEM_REFERENCE
        hz = hertz_force()
        if rows:
            print(f"\nsphere R = {R} m into a {W} x {W} x {D} m quarter block, d = {DEPTH * 1e3:.4g} mm, "
                  f"a = {A_HERTZ * 1e3:.4g} mm; Hertz (quarter) F = {hz:.5g} N; reference: the FEM "
                  f"F = {FEM_EXACT_SPHERE:.5g} N (exact sphere) x {FACET_FACTOR} (facets) = {ref:.5g} N\n")
            print("| case | F [N] | vs FEM | vs Hertz | dofs | GIMPs | wall [s] | peak memory [MB] |")
            print("|---|---|---|---|---|---|---|---|")
        for name, r in rows.items():
            vs_ref = f"{100 * (r['force'] / ref - 1):+.2f} %"
            print(f"| {name} | {r['force']:.5g} | {vs_ref} | {100 * (r['force'] / hz - 1):+.2f} % | "
                  f"{r['dofs']} | {r['gimps']} | {r['wall']:.1f} | {r['peak_MB']:.0f} |")
        facets = [rows.get(n, {}).get("force") for n in ("octree h/8 (base 2h), icosphere 5", "octree h/8 (base 2h)",
                                                         "octree h/8 (base 2h), icosphere 7")]
        if None not in facets:
            from mpmx.fem.indentation import richardson

            exact, p = richardson(facets)
            print(f"\nfacets: the exact sphere's force {exact:.5g} N (order {p:.2f}); the 6-subdivision "
                  f"icosphere's is {facets[1] / exact:.5f} of it (FACET_FACTOR = {FACET_FACTOR})")
        if "--cost" in args:
            folder = Path(tmp) / "cost"
            folder.mkdir()
            cost_table(folder, rounds=int(args[args.index("--rounds") + 1]) if "--rounds" in args else 3)


if __name__ == "__main__":
    main()
