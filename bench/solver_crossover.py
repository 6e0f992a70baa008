"""Where `auto` should leave the kept factorisation for geometric multigrid: the pressed sphere
of bench/newton_cost.py (meshes/sphere.stl pressed 0.06 m in 6 increments into a Hencky block
on rollers) on background grids of 10 to 20 cells per metre (the block's height the whole cells nearest 0.8 m), run with ``mumps-reuse`` and
``cg-gmg`` (and ``mumps``, every matrix factorised, on the smaller grids), each run in its own
process, one at a time.

For each run: dofs, wall time, Newton iterations, the linear solve's seconds per Newton
iteration (measured) beside :func:`mpmx.solver_model.seconds_per_iteration` (predicted), and
what ``auto`` picks at that size. Then, per grid, which of the two was cheaper per Newton
iteration and in wall time.

The machine is shared (2 cores): compare the runs of one grid, which follow each other.

Run: .venv/bin/python bench/solver_crossover.py [--cells 10 12 14 16 20] [--exact-below 8000]
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import newton_cost  # noqa: E402  (the sphere input and the one-run worker)


def sphere_on_grid(folder: Path, cells: int) -> Path:
    """The sphere case of bench/newton_cost.py on a grid of ``cells`` cells per metre."""
    path = newton_cost.sphere_input(folder)
    data = json.loads(path.read_text())
    data["Mesh"]["dx refined"] = 1.0 / cells
    dist = data["Initial GIMP distribution"]  # a whole number of cells, the nearest to 0.8 m
    dist["Initial GIMP distribution z"] = round(0.8 * cells) / cells
    out = folder / f"sphere_{cells}.json"
    out.write_text(json.dumps(data))
    return out


def main(argv=None) -> None:
    from mpmx import solver_model

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cells", nargs="+", type=int, default=[10, 12, 14, 16, 20])
    ap.add_argument("--exact-below", type=int, default=8000,
                    help="run mumps (every matrix factorised) only below this many dofs")
    ap.add_argument("--json", help="write every run's numbers here")
    args = ap.parse_args(argv)
    rows, results = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for cells in args.cells:
            dofs = 3 * (cells + 1) ** 3
            kinds = ["mumps-reuse", "cg-gmg"] + (["mumps"] if dofs < args.exact_below else [])
            path = sphere_on_grid(folder, cells)
            auto = solver_model.choose("auto", dofs, "mumps", None, geometric=True).kind
            for kind in kinds:
                r = newton_cost.run(path, kind, folder, {})
                its = max(sum(r["iterations"]), 1)
                rows.append((cells, dofs, kind, r, r["solver"]["time"] / its,
                             solver_model.seconds_per_iteration(kind, dofs), auto))
                results.setdefault(cells, {})[kind] = r
                print(f"  done {cells} cells, {kind}", file=sys.stderr, flush=True)
    head = (f"{'cells':>5s} {'dofs':>7s} {'solver':<12s} {'wall s':>7s} {'Newton':>6s} "
            f"{'solve s/it':>10s} {'model s/it':>10s} {'auto picks':<12s}")
    print(head)
    print("-" * len(head))
    for cells, dofs, kind, r, measured, model, auto in rows:
        print(f"{cells:5d} {dofs:7d} {kind:<12s} {r['wall']:7.1f} {sum(r['iterations']):6d} "
              f"{measured:10.3f} {model:10.3f} {auto:<12s}")
    print()
    for cells, runs in results.items():
        a, b = runs["mumps-reuse"], runs["cg-gmg"]
        per = [r["solver"]["time"] / max(sum(r["iterations"]), 1) for r in (a, b)]
        print(f"{cells} cells: per Newton iteration cg-gmg / mumps-reuse = {per[1] / per[0]:.2f}, "
              f"wall {b['wall'] / a['wall']:.2f}")
    if args.json:
        Path(args.json).write_text(json.dumps({str(k): v for k, v in results.items()}))


if __name__ == "__main__":
    main()
