"""Does the answer depend on the number of load increments? The final rigid-body force of a
case solved in 3, 6, 12 and 24 increments (exact MUMPS steps), with the GIMP contact corners as
mpmx places them (the axis-aligned box x_p +/- l_p) and two experiments patched into the broad
phase and the point update (not mpmx's behaviour): ``--convected``, the corners of each GIMP's
initial box convected by its deformation gradient, x_p + F_p (l0_p * s_c) (CPDI's domain
corners); ``--tracked``, the corners tracked as material points: made as the box once, then
moved at the end of each step by the grid's displacement at their position (so that the shared
corners of neighbouring GIMPs stay shared). The experiments are serial and on the uniform grid
only, and their corners are not in checkpoints.

Cases: ``sphere`` (meshes/sphere.stl pressed 0.03 m into a Hencky block on 10^3 cells:
tests/test_parallel.py's ``pressed_sphere``), ``tutorial`` (examples/contact_cube: a flat
cube pressing a block, 1D), ``footing`` (examples/strip_footing pressed 0.012 m, a quarter of
its travel: von Mises, F-bar, a rough footing).

Run: .venv/bin/python bench/increment_dependence.py [--cases sphere tutorial footing]
     [--increments 3 6 12 24] [--convected] [--tracked]
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def case_input(case: str, folder: Path) -> dict:
    sys.path.insert(0, str(ROOT / "tests"))
    if case == "sphere":
        from conftest import TUTORIAL
        from test_parallel import pressed_sphere

        data = json.loads(TUTORIAL.read_text())
        pressed_sphere(data)
        return data
    name = {"tutorial": "contact_cube", "footing": "strip_footing"}[case]
    data = json.loads((ROOT / "examples" / name / "input_data.json").read_text())
    for stl in (ROOT / "examples" / name).glob("*.stl"):
        (folder / stl.name).write_bytes(stl.read_bytes())
    if case == "footing":
        data["Rigid body"]["prescribed displacement z"] = -0.012
    return data


def _place(corners, X, grid) -> None:
    """Move the broad phase's ``corners`` to the positions ``X`` (k, 3): their cells, nodes and
    Q1 basis there (the numpy path of mpmx.contact.penalty.broad_phase)."""
    from mpmx.contact import penalty

    ijk, xi = grid.locate(X)
    corners.N = penalty.q1_basis(xi, grid.h)[0]
    corners.X, corners.cell, corners.nodes = X, grid.cell_id(ijk), grid.cell_nodes(ijk)


def convect_corners() -> None:
    """The experiment: the broad phase's corners moved to x_p + F_p (l0_p * s_c)."""
    import numpy as np

    import mpmx.simulation as sim
    from mpmx.contact import penalty

    search = sim.contact_search

    def contact_search(model, t_end, dt, placed=None):
        corners = search(model, t_end, dt, placed)
        if corners is None:
            return corners
        st = model.state
        s = penalty.CORNER_SIGNS[corners.key % 8]
        _place(corners, st.x[corners.owner] + np.einsum("cij,cj->ci", st.F[corners.owner],
                                                        st.l0[corners.owner] * s), model.grid)
        return corners

    sim.contact_search = contact_search


def track_corners() -> None:
    """The experiment: corners as material points, moved by the grid's displacement."""
    import numpy as np

    import mpmx.simulation as sim
    from mpmx.contact import penalty

    search, update = sim.contact_search, sim.update_points

    def start(st):
        if getattr(st, "corner_X", None) is None or st.corner_X.shape[0] != st.size:
            st.corner_X = st.x[:, None, :] + st.l[:, None, :] * penalty.CORNER_SIGNS[None]

    def contact_search(model, t_end, dt, placed=None):
        corners = search(model, t_end, dt, placed)
        start(model.state)
        if corners is None:
            return corners
        _place(corners, model.state.corner_X[corners.owner, corners.key % 8], model.grid)
        return corners

    def update_points(model, system, du, trial):
        st = model.state
        start(st)
        C = st.corner_X.reshape(-1, 3)
        ijk, xi = model.grid.locate(C)
        N = penalty.q1_basis(xi, model.grid.h)[0]
        block = system.local_block[model.grid.cell_nodes(ijk)]  # (8 N, 8); -1: an untouched node
        u = np.where((block >= 0)[..., None], du[3 * np.maximum(block, 0)[..., None] + np.arange(3)], 0.0)
        st.corner_X = (C + np.einsum("ma,mai->mi", N, u)).reshape(-1, 8, 3)
        update(model, system, du, trial)

    sim.contact_search, sim.update_points = contact_search, update_points


def worker(path: str, corners: str, out: str) -> None:
    import numpy as np

    import mpmx

    if corners == "convected":
        convect_corners()
    elif corners == "tracked":
        track_corners()
    try:
        res = mpmx.run(path, quiet=True)
        force = np.asarray(res.increments[-1].body_forces[0]).tolist()
        result = {"force": force, "iterations": sum(h.iterations for h in res.increments)}
    except (mpmx.errors.SolverError, mpmx.errors.InputError) as error:
        result = {"error": str(error).splitlines()[0][:100]}
    Path(out).write_text(json.dumps(result))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="+", default=["sphere", "tutorial", "footing"])
    ap.add_argument("--increments", type=int, nargs="+", default=[3, 6, 12, 24])
    ap.add_argument("--convected", action="store_true", help="also the convected corners (experiment)")
    ap.add_argument("--tracked", action="store_true", help="also the tracked corners (experiment)")
    ap.add_argument("--worker", nargs=3, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        return worker(*args.worker)
    folder = Path(tempfile.mkdtemp(prefix="mpmx_increments_"))
    print(f"{'case':<9s} {'corners':<10s} {'incs':>4s} {'Newton':>6s} {'F_x [N]':>12s} {'F_z [N]':>14s} "
          f"{'vs finest':>9s}")
    for case in args.cases:
        data = case_input(case, folder)
        data["Output Data"] = {"vtu data": "no", "vtk data": "no"}
        data["Solver"]["linear solver"] = "mumps"
        for kind in ["box"] + ["convected"] * args.convected + ["tracked"] * args.tracked:
            rows = []
            for n in args.increments:
                data["Solver"]["number of increments"] = n
                path = folder / f"{case}_{n}.json"
                path.write_text(json.dumps(data))
                out = folder / f"{case}_{n}_{kind}.out.json"
                subprocess.run([sys.executable, __file__, "--worker", str(path), kind, str(out)],
                               check=True, cwd=folder)
                rows.append((n, json.loads(out.read_text())))
            finest = next((r["force"][2] for _, r in reversed(rows) if "force" in r), None)
            for n, r in rows:
                label = kind
                if "error" in r:
                    print(f"{case:<9s} {label:<10s} {n:4d} failed: {r['error']}")
                    continue
                rel = r["force"][2] / finest - 1.0 if finest else float("nan")
                print(f"{case:<9s} {label:<10s} {n:4d} {r['iterations']:6d} {r['force'][0]:12.3f} "
                      f"{r['force'][2]:14.4f} {100 * rel:+8.2f}%", flush=True)


if __name__ == "__main__":
    main()
