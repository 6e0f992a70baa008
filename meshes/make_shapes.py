"""Generate the rigid-body STL files for soil-structure interaction problems with gmsh (OCC).

    strip_footing.stl  a flat rigid strip footing: 1.0 x 0.2 x 0.1 m box (B = 0.2 m wide)
    square_footing.stl a flat square footing: 0.4 x 0.4 x 0.1 m box
    pile.stl           a cylinder pile, radius 0.05 m, shaft 1.0 m, 60-degree conical tip
                       (apex angle 60 deg: tip length r / tan 30 deg), tip at the origin
    sphere.stl         a sphere of radius 0.1 m
    prandtl_strip.stl  the strip footing of examples/strip_footing: B = 1 m wide (x from -0.5 to
                       0.5: the half x >= 0 is modelled, symmetric about x = 0), 0.3 m along y
                       (beyond the 0.1 m thick plane-strain slice), 0.2 m high
    sliding_base.stl   examples/sliding_block's rigid base: x -0.4..2.0, y -0.2..0.4, top at
    sliding_wall.stl   z = 0.4002 (0.2 mm into the block: in touch from the start), and the
                       wall x 0.1..0.38, y -0.2..0.4, z 0.45..0.9 (both placed "as given")

mpmx places a rigid body with its lowest point on the top of the deformable body and keeps x, y
as in the file: the footings are centred on x = y = 0.5, the pile and sphere on x = y = 0.5.
Run: python meshes/make_shapes.py   (needs Debian's python3-gmsh)
"""
from __future__ import annotations

import math
from pathlib import Path

import gmsh

HERE = Path(__file__).parent


def _export(folder: Path, name: str, size: float) -> None:
    gmsh.option.setNumber("Mesh.MeshSizeMax", size)
    gmsh.option.setNumber("Mesh.MeshSizeMin", size / 4)
    gmsh.model.occ.synchronize()
    gmsh.model.mesh.generate(2)
    gmsh.write(str(folder / name))
    gmsh.model.remove()


def make_all(folder: Path = HERE) -> None:
    """Write the four STL files into ``folder`` (binary STL)."""
    folder = Path(folder)
    gmsh.initialize()
    gmsh.option.setNumber("General.Terminal", 0)
    gmsh.option.setNumber("Mesh.StlOneSolidPerSurface", 0)
    gmsh.option.setNumber("Mesh.Binary", 1)
    gmsh.model.add("strip")
    gmsh.model.occ.addBox(0.0, 0.4, 0.0, 1.0, 0.2, 0.1)
    _export(folder, "strip_footing.stl", 0.1)
    gmsh.model.add("square")
    gmsh.model.occ.addBox(0.3, 0.3, 0.0, 0.4, 0.4, 0.1)
    _export(folder, "square_footing.stl", 0.1)
    gmsh.model.add("pile")
    r, shaft = 0.05, 1.0
    tip = r / math.tan(math.radians(30.0))
    cyl = gmsh.model.occ.addCylinder(0.5, 0.5, tip, 0, 0, shaft, r)
    cone = gmsh.model.occ.addCone(0.5, 0.5, tip, 0, 0, -tip, r, 0.0)
    gmsh.model.occ.fuse([(3, cyl)], [(3, cone)])
    _export(folder, "pile.stl", 0.02)
    gmsh.model.add("sphere")
    gmsh.model.occ.addSphere(0.5, 0.5, 0.1, 0.1)
    _export(folder, "sphere.stl", 0.02)
    for name, lo, hi in (("prandtl_strip", (-0.5, -0.1, 0.0), (0.5, 0.2, 0.2)),
                         ("sliding_base", (-0.4, -0.2, 0.0), (2.0, 0.4, 0.4002)),
                         ("sliding_wall", (0.1, -0.2, 0.45), (0.38, 0.4, 0.9))):
        gmsh.model.add(name)
        gmsh.model.occ.addBox(*lo, *(b - a for a, b in zip(lo, hi)))
        _export(folder, f"{name}.stl", 1.0)
    gmsh.finalize()

#: every file make_all writes
NAMES = ("strip_footing", "square_footing", "pile", "sphere", "prandtl_strip", "sliding_base",
         "sliding_wall")


if __name__ == "__main__":
    make_all()
    for name in NAMES:
        print(f"{name}.stl", (HERE / f"{name}.stl").stat().st_size, "bytes")
