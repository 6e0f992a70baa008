"""Generate meshes/cube.stl: the tutorial's rigid cube.

A unit cube (1 m edges) centred over the tutorial's 0.8 x 0.8 m deformable body, so its x-y extent
[-0.1, 0.9]^2 covers the body's top face; its base is at z = 0.8 (mpmx places a rigid body with its
lowest point on the top of the body anyway, keeping x and y as in the file). 8 vertices, 12
triangles, outward normals. Run: python meshes/make_cube.py
"""
from pathlib import Path

import trimesh

cube = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
cube.apply_translation((0.4, 0.4, 1.3))
assert cube.is_watertight and cube.volume > 0
cube.export(Path(__file__).with_name("cube.stl"))
print(f"cube.stl: {len(cube.vertices)} vertices, {len(cube.faces)} triangles, bounds {cube.bounds.tolist()}")
