"""Generate the rigid-body STL files for soil-structure interaction problems with gmsh (OCC).

    strip_footing.stl  a flat rigid strip footing: 1.0 x 0.2 x 0.1 m box (B = 0.2 m wide)
    square_footing.stl a flat square footing: 0.4 x 0.4 x 0.1 m box
    pile.stl           a cylinder pile, radius 0.05 m, shaft 1.0 m, 60-degree conical tip
                       (apex angle 60 deg: tip length r / tan 30 deg), tip at the origin
    sphere.stl         a sphere of radius 0.1 m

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
    gmsh.finalize()


if __name__ == "__main__":
    make_all()
    for f in ("strip_footing.stl", "square_footing.stl", "pile.stl", "sphere.stl"):
        print(f, (HERE / f).stat().st_size, "bytes")
