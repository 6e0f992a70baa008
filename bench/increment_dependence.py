"""Does the answer depend on the number of load increments? The final rigid-body force of a
case solved in 3, 6, 12 and 24 increments (exact MUMPS steps), with the GIMP contact corners as
mpmx keeps them (``tracked``: material points, made as the box once, then moved at the end of
each step by the grid's displacement at their position, so that the shared corners of
neighbouring GIMPs stay shared) and two experiments patched into the point update (not mpmx's
behaviour): ``--box``, the corners remade as the axis-aligned box x_p +/- l_p after every step
(mpmx until 25 Dec 2026); ``--convected``, remade as each GIMP's initial box convected by its
deformation gradient, x_p + F_p (l0_p * s_c) (CPDI's domain corners).

Cases: ``sphere`` (meshes/sphere.stl pressed 0.03 m into a Hencky block on 10^3 cells:
tests/test_parallel.py's ``pressed_sphere``), ``tutorial`` (examples/contact_cube: a flat
cube pressing a block, 1D), ``footing`` (examples/strip_footing pressed 0.012 m, a quarter of
its travel: von Mises, F-bar, a rough footing).

Run: .venv/bin/python bench/increment_dependence.py [--cases sphere tutorial footing]
     [--increments 3 6 12 24] [--box] [--convected]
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


def remake_corners(kind: str) -> None:
    """The experiments: after every step's point update the corners are remade, as the box
    x_p +/- l_p (``box``: mpmx before the corners were material points) or as the initial box
    carried by F, x_p + F_p (l0_p * s_c) (``convected``)."""
    import numpy as np

    import mpmx.simulation as sim
    from mpmx.points import CORNER_SIGNS, box_corners

    update = sim.update_points

    def update_points(model, system, du, trial):
        update(model, system, du, trial)
        st = model.state
        if kind == "box":
            st.corners = box_corners(st.x, st.l)
        else:
            st.corners = st.x[:, None, :] + np.einsum("pij,pcj->pci", st.F, st.l0[:, None, :] * CORNER_SIGNS[None])

    sim.update_points = update_points


def worker(path: str, corners: str, out: str) -> None:
    import numpy as np

    import mpmx

    if corners in ("box", "convected"):
        remake_corners(corners)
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
    ap.add_argument("--box", action="store_true", help="also the corners remade as the boxes (experiment)")
    ap.add_argument("--convected", action="store_true", help="also the convected corners (experiment)")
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
        for kind in ["tracked"] + ["box"] * args.box + ["convected"] * args.convected:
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
