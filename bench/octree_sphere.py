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

``--cost``: the per-GIMP cost of a load step on the octree path against the compiled uniform
path (issue 14's target: at most 1.5x): the step setup and one Newton evaluation (residual and
tangent) per GIMP, on the same uniform mesh (``adaptivity`` `uniform` against `none`) and on
refined octrees, and the cost of a step of k = 1, 5 and the run's evaluations per increment;
then the contact work per contact corner (the refined octrees hold several corners per GIMP,
the uniform meshes a tenth of one) and the rest of the evaluation per GIMP, against the uniform
path's; and the compiled uniform path at h (4096 GIMPs, about the refined octrees' size: the
fixed cost of a step weighs more per GIMP on a small mesh).
Each case runs in its own process, N (default 5) rounds in turn; the table has the medians, and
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
#: the icosphere's facets against the exact sphere (``--facets``: the octree h/8 with 5, 6 and 7
#: subdivisions, 33.9079, 34.3229, 34.4300 N, extrapolated at order 1.96 to 34.4672 N)
FACET_FACTOR = 0.99581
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


def evaluate_cost(adaptivity: str, h: float, base: float | None, folder: Path, repeat: int = 5,
                  count_iterations: bool = False, layers: int = 0) -> dict:
    """Microseconds per GIMP of the first step's setup (warm: the median of ``repeat`` setups)
    and of one evaluation (stress, r and K at du = 0, the median of ``repeat``); with
    ``count_iterations``, also the Newton evaluations per increment of the whole run (its
    residual evaluations: iterations + 1, averaged over the increments)."""
    import mpmx
    from mpi4py import MPI

    from mpmx.log import RunLog
    from mpmx.model import build_model
    from mpmx.simulation import setup_step

    cfg = mpmx.load_config(config(folder, h, adaptivity, base, layers=layers), base_dir=folder)
    model = build_model(cfg, MPI.COMM_SELF)
    log = RunLog(MPI.COMM_SELF, quiet=True)
    setup_step(model, 0.25, 0.25, log)  # warm: numba's cache loads, the sphere's BVH
    model.timer.reset()
    t_setup = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        setup = setup_step(model, 0.25, 0.25, log)
        t_setup.append(time.perf_counter() - t0)
    phases = {k: round(1e6 * v / repeat / model.state.size, 3) for k, v in model.timer.totals.items()}
    system = setup.system
    du = np.zeros(system.num_dofs)
    system.evaluate(du)[3].destroy()  # warm (JIT, caches)
    t_eval, t_contact = [], []
    for _ in range(repeat):
        model.timer.reset()
        t0 = time.perf_counter()
        K = system.evaluate(du)[3]
        t_eval.append(time.perf_counter() - t0)
        t_contact.append(model.timer.totals.get("contact", 0.0))
        K.destroy()
    n = model.state.size
    corners = system.corners.size if system.corners is not None else 0
    out = {"gimps": n, "dofs": system.num_dofs, "setup_us": 1e6 * float(np.median(t_setup)) / n,
           "eval_us": 1e6 * float(np.median(t_eval)) / n, "phases": phases, "corners": corners,
           # the evaluation's contact phase (narrow phase, corner forces and stiffness) per corner
           "contact_us_corner": 1e6 * float(np.median(t_contact)) / max(corners, 1),
           "eval_rest_us": 1e6 * float(np.median(np.subtract(t_eval, t_contact))) / n,
           # the setup's contact phase (broad phase, the corners' cells and basis) per corner
           "setup_contact_us_corner": phases.get("contact", 0.0) * n / max(corners, 1)}
    if count_iterations:
        result = mpmx.run(cfg, output_dir=folder / "out", quiet=True)
        out["evals_per_step"] = float(np.mean([len(r.errors) for r in result.increments]))
        out["force"] = -float(result.increments[-1].contact_force[2])
    return out


#: the --cost rows: label -> (adaptivity, h, base, refinement layers, whether the first round
#: also runs the whole case for k_run); the first is the reference (compiled uniform);
#: "uniform h" (4096 GIMPs) is the compiled uniform path at about the refined octrees' size
COST_CASES = {"uniform h/2": ("none", H / 2, None, 0, True),
              "uniform h": ("none", H, None, 0, True),
              "uniform h/2 as an octree": ("uniform", H / 2, None, 0, True),
              "octree h/8 (base 2h)": ("rigid body surface", H / 8, 2 * H, 0, True),
              "octree h/16 (base 2h)": ("rigid body surface", H / 16, 2 * H, 0, True)}
#: with --cost-layers: the octree that meets the accuracy goal against the uniform mesh of its
#: dx refined (whose whole run, 1955 s, is not repeated for k_run: its k_run is left out)
LAYER_COST_CASES = {"uniform h/4": ("none", H / 4, None, 0, False),
                    "octree h/4 (base 2h), 4 layers": ("rigid body surface", H / 4, 2 * H, 4, True)}


def cost_table(folder: Path, rounds: int = 5, layers: bool = False) -> None:
    """Prints the per-GIMP cost table: each case in its own process, ``rounds`` times in turn
    (the machine is shared: the medians over the rounds), the uniform compiled path measured in
    the same run as the reference of the ratios; with ``layers`` also LAYER_COST_CASES."""
    cases = dict(COST_CASES, **(LAYER_COST_CASES if layers else {}))
    runs = {label: [] for label in cases}
    for r in range(rounds):
        for label, (ad, h, base, n_layers, count) in cases.items():
            proc = subprocess.run([sys.executable, __file__, "--cost-worker", ad, str(h), str(base), str(folder),
                                   "1" if r == 0 and count else "0", str(n_layers)], capture_output=True, text=True)
            if proc.returncode != 0:
                print(f"{label}: failed\n{proc.stderr[-2000:]}")
                continue
            runs[label].append(json.loads(proc.stdout.strip().splitlines()[-1]))
            print(f"  cost {label} (round {r + 1}): {runs[label][-1]}", file=sys.stderr, flush=True)
    med = {}
    for label, rs in runs.items():
        if rs:
            med[label] = dict(rs[0], setup_us=float(np.median([c["setup_us"] for c in rs])),
                              eval_us=float(np.median([c["eval_us"] for c in rs])))
    ref_runs = runs.get("uniform h/2", [])
    print(f"\nper-GIMP cost of the first step, medians of {rounds} rounds (setup: refinement, basis, "
          "reduction, contact search, ghost, pattern; evaluation: stress, r and K at du = 0; a step of "
          "k evaluations: setup + k evaluations, the linear solves left out; ratio: the median over the "
          "rounds of the ratio to the compiled uniform path in the same round, at the same k; k_run: "
          "the run's residual evaluations per increment)\n")
    print("| mesh | path | GIMPs | dofs | setup [µs/GIMP] | evaluation [µs/GIMP] | k_run "
          "| step k=1 [µs/GIMP] | k=5 | k=k_run |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for label, c in med.items():
        k_run = c.get("evals_per_step", float("nan"))
        cells = []
        for k in (1.0, 5.0, k_run):
            cost = c["setup_us"] + k * c["eval_us"]
            ratio = np.median([(a["setup_us"] + k * a["eval_us"]) / (b["setup_us"] + k * b["eval_us"])
                               for a, b in zip(runs[label], ref_runs)]) if ref_runs else float("nan")
            cells.append(f"{cost:.2f} ({ratio:.2f}x)")
        path = "compiled uniform" if cases[label][0] == "none" else "octree"
        print(f"| {label} | {path} | {c['gimps']} | {c['dofs']} | {c['setup_us']:.2f} | {c['eval_us']:.2f} | "
              f"{k_run:.2f} | " + " | ".join(cells) + " |")
    contact_table(runs, med)


def contact_table(runs: dict, med: dict) -> None:
    """Prints the contact work per corner: the corners per GIMP, the evaluation's contact phase
    per corner and the rest of the evaluation per GIMP, each with the median over the rounds of
    its ratio to the compiled uniform h/2 path in the same round (is the octree path slower per
    unit of work, or has it more contact work per GIMP?), and the setup's contact phase per
    corner."""
    ref_runs = runs.get("uniform h/2", [])

    def ratio(label, key):
        pairs = [(a[key], b[key]) for a, b in zip(runs[label], ref_runs) if key in a and key in b]
        return float(np.median([a / b for a, b in pairs])) if pairs else float("nan")

    print("\ncontact per corner (evaluation: the contact phase of one evaluation, narrow phase, corner "
          "forces and stiffness; rest: the evaluation without it; setup: the step setup's contact phase, "
          "broad phase and the corners' cells and basis; medians of the rounds, ratios to uniform h/2 "
          "in the same round)\n")
    print("| mesh | corners | corners / GIMP | contact, evaluation [µs/corner] | rest of the evaluation "
          "[µs/GIMP] | contact, setup [µs/corner] |")
    print("|---|---|---|---|---|---|")
    for label, c in med.items():
        rs = runs[label]
        if "contact_us_corner" not in rs[0]:
            continue
        m = {k: float(np.median([r[k] for r in rs])) for k in ("contact_us_corner", "eval_rest_us",
                                                               "setup_contact_us_corner")}
        print(f"| {label} | {c['corners']} | {c['corners'] / c['gimps']:.3f} | "
              f"{m['contact_us_corner']:.3f} ({ratio(label, 'contact_us_corner'):.2f}x) | "
              f"{m['eval_rest_us']:.2f} ({ratio(label, 'eval_rest_us'):.2f}x) | "
              f"{m['setup_contact_us_corner']:.3f} ({ratio(label, 'setup_contact_us_corner'):.2f}x) |")


def main() -> None:
    args = sys.argv[1:]
    if args and args[0] == "--case":  # a worker: one case, JSON on stdout
        folder = Path(args[2])
        out = run_case(args[1], folder)
        out["dofs"] = dof_count(args[1], folder)
        print(json.dumps(out))
        return
    if args and args[0] == "--cost-worker":
        print(json.dumps(evaluate_cost(args[1], float(args[2]), None if args[3] in ("none", "None") else float(args[3]),
                                       Path(args[4]), count_iterations=len(args) > 5 and args[5] == "1",
                                       layers=int(args[6]) if len(args) > 6 else 0)))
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
            cost_table(folder, rounds=int(args[args.index("--rounds") + 1]) if "--rounds" in args else 5,
                       layers="--cost-layers" in args)


if __name__ == "__main__":
    main()
