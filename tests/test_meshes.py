"""The rigid-body STL files in meshes/: closed, the right size, reproducible from their scripts."""
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from mpmx.contact.rigid import RigidBody

MESHES = Path(__file__).resolve().parents[1] / "meshes"
TIP = 0.05 / math.tan(math.radians(30.0))
SHAPES = {  # name: (volume [m^3], extent x y z [m])
    "cube": (1.0, (1.0, 1.0, 1.0)),
    "strip_footing": (0.02, (1.0, 0.2, 0.1)),
    "square_footing": (0.016, (0.4, 0.4, 0.1)),
    "pile": (math.pi * 0.05**2 * (1.0 + TIP / 3), (0.1, 0.1, 1.0 + TIP)),
    "sphere": (4 / 3 * math.pi * 0.1**3, (0.2, 0.2, 0.2)),
    "prandtl_strip": (0.06, (1.0, 0.3, 0.2)),
    "sliding_base": (2.4 * 0.6 * 0.4002, (2.4, 0.6, 0.4002)),
    "sliding_wall": (0.28 * 0.6 * 0.45, (0.28, 0.6, 0.45)),
}


@pytest.mark.parametrize("name", SHAPES)
def test_shapes_are_closed_and_sized(name):
    body = RigidBody.from_stl(MESHES / f"{name}.stl")  # refuses open surfaces
    volume, extent = SHAPES[name]
    assert body.surface.volume == pytest.approx(volume, rel=0.03)  # faceting of curved faces
    assert np.allclose(np.ptp(body.surface.bounds, axis=0), extent, rtol=0.01, atol=2e-3)
    # outward normals: the lowest face of a flat footing points down
    if "footing" in name or name in ("cube", "prandtl_strip"):
        lowest = body.surface.triangles_center[:, 2].argmin()
        assert body.surface.face_normals[lowest][2] == pytest.approx(-1.0)


def test_pile_tip_is_a_60_degree_cone():
    m = trimesh.load(MESHES / "pile.stl", force="mesh")
    tip = m.vertices[m.vertices[:, 2].argmin()]
    near = m.vertices[(m.vertices[:, 2] > tip[2] + 1e-6) & (m.vertices[:, 2] < tip[2] + 0.5 * TIP)]
    r = np.hypot(near[:, 0] - tip[0], near[:, 1] - tip[1])
    half_angle = np.degrees(np.arctan2(r, near[:, 2] - tip[2]))
    assert np.allclose(half_angle, 30.0, atol=1.0)


def test_scripts_reproduce_the_files(tmp_path):
    sys.path.insert(0, str(MESHES))
    from make_shapes import NAMES, make_all

    make_all(tmp_path)
    assert set(NAMES) <= set(SHAPES)
    for name in NAMES:
        a = trimesh.load(tmp_path / f"{name}.stl", force="mesh")
        b = trimesh.load(MESHES / f"{name}.stl", force="mesh")
        assert len(a.faces) == len(b.faces) and np.allclose(a.bounds, b.bounds)
