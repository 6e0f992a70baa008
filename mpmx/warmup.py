"""Compile mpmx's numba kernels once, ahead of the first real run: ``python -m mpmx.warmup``.

numba compiles each kernel of :mod:`mpmx.compiled` on its first call and caches the machine
code next to the module (``mpmx/__pycache__``); with an empty cache that takes about 20 s on the
2-core Debian VM, once. ``make setup`` runs this, so that the demo and a user's first run start
warm. It runs the tutorial's contact cube for two increments without output in a temporary
folder (which also fills FFCx's cache with the ghost-penalty form), then with von Mises and
F-bar for one increment, then on an octree refined at the cube's face, then builds and searches
the contact BVH of a small sphere, and filters a small matrix for the multigrid smoother.
"""
from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

TUTORIAL = Path(__file__).resolve().parents[1] / "examples" / "contact_cube" / "input_data.json"


def main() -> int:
    import mpmx

    t0 = time.perf_counter()
    data = json.loads(TUTORIAL.read_text())
    data["Solver"]["number of increments"] = 2
    data["Output Data"] = {"vtu data": "no", "vtk data": "no", "text data": "none"}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "input_data.json"
        path.write_text(json.dumps(data))
        mpmx.run(path, output_dir=Path(tmp) / "output", quiet=True)
        # the elasto-plastic kernel (mpmx/plastic_kernel.py) and F-bar's: von Mises with F-bar
        plastic = json.loads(json.dumps(data))
        plastic["Solver"].update({"F-bar": "yes", "number of increments": 1})
        layer = plastic["Material"]["layers"][0]
        layer["type"] = "VonMises"
        layer["assigned material properties"]["yield stress"] = 1.0e5
        path.write_text(json.dumps(plastic))
        mpmx.run(path, output_dir=Path(tmp) / "plastic", quiet=True)
        # the octree's kernels (mpmx/octree_compiled.py): the cube on leaves refined at its face
        data["Mesh"].update({"adaptivity": "rigid body surface", "dx refined": 0.2, "base element size": 0.4})
        path.write_text(json.dumps(data))
        mpmx.run(path, output_dir=Path(tmp) / "octree", quiet=True)
    warm_contact_search()
    warm_smoother_matrix()
    print(f"mpmx: numba kernels compiled and cached in {time.perf_counter() - t0:.1f} s")
    return 0


def warm_contact_search() -> None:
    """The BVH's kernels (mpmx/contact/bvh.py): the tutorial's cube (12 triangles) is searched
    exhaustively, bodies above 32 triangles with the tree."""
    import numpy as np
    import trimesh

    from mpmx.contact import bvh

    sphere = trimesh.creation.icosphere(subdivisions=2)
    bvh.closest(bvh.build(sphere.vertices, sphere.faces), np.asarray(sphere.vertices) * 1.1)


def warm_smoother_matrix() -> None:
    """The finest multigrid smoother's filter (mpmx/fem/near_couplings.py), on one 2-node grid."""
    import numpy as np

    from mpmx.fem.near_couplings import near_couplings

    indptr = np.arange(0, 37, 6, dtype=np.int32)
    near_couplings(indptr, np.tile(np.arange(6, dtype=np.int32), 6), np.array([[0, 0, 0], [1, 0, 0]]), 0)


if __name__ == "__main__":
    sys.exit(main())
