"""Tests for mpmx.output: VTU/VTK/PVD writers, CSV tables and atomic replacement."""
from __future__ import annotations

import csv
import os
import xml.etree.ElementTree as ET
from pathlib import Path

import meshio
import numpy as np
import pytest

from mpmx.output import vtk as out_vtk
from mpmx.output.atomic import atomic_path
from mpmx.output.tables import append_csv_row, write_csv
from mpmx.output.vtk import (
    PVDCollection,
    gimp_box_corners,
    write_background_mesh,
    write_gimps,
    write_rigid_body,
)

# VTK hexahedron faces, each ordered counter-clockwise seen from outside.
VTK_HEX_FACES = [(0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7)]
# Expected corner offsets (in units of the cell size) at each VTK hexahedron position.
VTK_CORNERS = np.array(
    [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], float
)


def hex_volume(p: np.ndarray) -> float:
    """Signed volume of a VTK-ordered hexahedron with corners ``p`` (8, 3) (divergence theorem)."""
    v = 0.0
    for a, b, c, d in VTK_HEX_FACES:
        for t in ((a, b, c), (a, c, d)):
            v += np.dot(p[t[0]], np.cross(p[t[1]], p[t[2]])) / 6.0
    return v


def box_mesh(n: int = 2, h: float = 0.4) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Tensor-product (dolfinx-order) hex mesh of an n^3 box: points (m,3), hexes (c,8), cell origins (c,3)."""
    g = np.arange(n + 1)
    k, j, i = np.meshgrid(g, g, g, indexing="ij")  # x fastest
    points = np.stack([i.ravel(), j.ravel(), k.ravel()], axis=1) * h

    def vid(i, j, k):
        return i + (n + 1) * (j + (n + 1) * k)

    hexes, origins = [], []
    for ck in range(n):
        for cj in range(n):
            for ci in range(n):
                hexes.append([vid(ci + di, cj + dj, ck + dk) for dk in (0, 1) for dj in (0, 1) for di in (0, 1)])
                origins.append([ci * h, cj * h, ck * h])
    return points, np.array(hexes, dtype=np.int64), np.array(origins)


def no_temp_files(folder: Path) -> bool:
    return not [p for p in folder.iterdir() if ".tmp" in p.name]


# --------------------------------------------------------------------------- background mesh


def test_background_mesh_vtk_order_and_data(tmp_path):
    h = 0.4
    points, hexes, origins = box_mesh(2, h)
    active = np.array([1, 0, 1, 1, 0, 1, 1, 1], dtype=bool)
    disp = np.random.default_rng(0).normal(size=(points.shape[0], 3))
    path = tmp_path / "Octree_1.vtu"
    write_background_mesh(path, points, hexes, cell_data={"Sim active": active},
                          point_data={"displacement": disp})

    mesh = meshio.read(path)
    cells = mesh.cells_dict["hexahedron"]
    assert cells.shape == (8, 8)
    for cell, origin in zip(cells, origins):
        corners = mesh.points[cell]
        assert hex_volume(corners) == pytest.approx(h**3, rel=1e-12)
        np.testing.assert_allclose(corners, origin + VTK_CORNERS * h, atol=1e-14)
    np.testing.assert_array_equal(mesh.cell_data["Sim active"][0], active.astype(int))
    np.testing.assert_array_equal(mesh.point_data["displacement"], disp)
    assert mesh.point_data["displacement"].dtype == np.float64
    assert no_temp_files(tmp_path)


def test_background_mesh_is_binary_vtu(tmp_path):
    points, hexes, _ = box_mesh(1, 1.0)
    path = tmp_path / "Octree_0.vtu"
    write_background_mesh(path, points, hexes)
    root = ET.parse(path).getroot()
    assert root.attrib["type"] == "UnstructuredGrid"
    formats = {da.attrib.get("format") for da in root.iter("DataArray")}
    assert formats == {"binary"}


def test_background_mesh_rejects_wrong_cell_data_length(tmp_path):
    points, hexes, _ = box_mesh(2)
    with pytest.raises(ValueError, match="Sim active"):
        write_background_mesh(tmp_path / "m.vtu", points, hexes, cell_data={"Sim active": np.ones(3)})
    assert not (tmp_path / "m.vtu").exists()
    assert no_temp_files(tmp_path)


# --------------------------------------------------------------------------- GIMPs


def test_gimp_box_corners_vtk_order():
    centres = np.array([[0.1, 0.2, 0.3], [1.0, 2.0, 3.0]])
    hw = np.array([[0.05, 0.1, 0.2], [0.5, 0.25, 0.125]])
    pts, cells = gimp_box_corners(centres, hw)
    assert pts.shape == (16, 3) and cells.shape == (2, 8)
    for p in range(2):
        corners = pts[cells[p]]
        np.testing.assert_allclose(corners, centres[p] - hw[p] + VTK_CORNERS * 2 * hw[p], atol=1e-15)
        assert hex_volume(corners) == pytest.approx(np.prod(2 * hw[p]), rel=1e-12)


def test_write_gimps_round_trip(tmp_path):
    rng = np.random.default_rng(1)
    n = 64
    centres = rng.uniform(0, 0.8, size=(n, 3))
    hw = rng.uniform(0.05, 0.1, size=(n, 3))
    disp = rng.normal(size=(n, 3))
    sigma = rng.normal(size=(n, 3, 3))
    F = np.eye(3) + 0.1 * rng.normal(size=(n, 3, 3))
    vol = np.prod(2 * hw, axis=1)
    path = tmp_path / "mpDataV_3.vtu"
    write_gimps(path, centres, hw, {"displacement": disp, "cauchy stress": sigma,
                                    "volume": vol, "deformation gradient": F})

    mesh = meshio.read(path)
    cells = mesh.cells_dict["hexahedron"]
    assert cells.shape == (n, 8)
    corners = mesh.points[cells]  # (n, 8, 3)
    np.testing.assert_allclose(corners.min(axis=1), centres - hw, rtol=0, atol=1e-15)
    np.testing.assert_allclose(corners.max(axis=1), centres + hw, rtol=0, atol=1e-15)
    assert all(hex_volume(c) > 0 for c in corners)

    cd, pd = mesh.cell_data, mesh.point_data
    np.testing.assert_array_equal(cd["displacement"][0], disp)
    np.testing.assert_array_equal(cd["cauchy stress"][0], sigma.reshape(n, 9))
    np.testing.assert_array_equal(cd["deformation gradient"][0], F.reshape(n, 9))
    np.testing.assert_array_equal(cd["volume"][0], vol)
    assert cd["cauchy stress"][0].dtype == np.float64
    # point data: every corner carries its GIMP's value, same names
    np.testing.assert_array_equal(pd["displacement"][cells[:, 5]], disp)
    np.testing.assert_array_equal(pd["cauchy stress"][cells[:, 2]], sigma.reshape(n, 9))
    np.testing.assert_array_equal(pd["volume"][cells].min(axis=1), vol)
    np.testing.assert_array_equal(pd["volume"][cells].max(axis=1), vol)

    root = ET.parse(path).getroot()
    ncomp = {da.attrib["Name"]: da.attrib.get("NumberOfComponents")
             for da in root.iter("DataArray") if "Name" in da.attrib}
    assert ncomp["cauchy stress"] == "9" and ncomp["displacement"] == "3"


# --------------------------------------------------------------------------- rigid body


def test_rigid_body_round_trip(tmp_path):
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float) + [0.2, 0.3, 0.8]
    faces = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    force = np.arange(12.0).reshape(4, 3) / 7.0
    path = tmp_path / "rbData_2.vtk"
    write_rigid_body(path, vertices, faces, cell_data={"contact force": force})

    assert path.read_bytes().startswith(b"# vtk DataFile Version")
    mesh = meshio.read(path)
    np.testing.assert_array_equal(mesh.points, vertices)
    np.testing.assert_array_equal(mesh.cells_dict["triangle"], faces)
    np.testing.assert_allclose(mesh.cell_data["contact_force"][0], force, rtol=0, atol=0)
    assert no_temp_files(tmp_path)


# --------------------------------------------------------------------------- pvd


def test_pvd_collection(tmp_path):
    pvd = tmp_path / "mpData.pvd"
    pvd.write_text("stale series")
    coll = PVDCollection(pvd)
    root = ET.parse(pvd).getroot()  # fresh, empty, valid XML
    assert root.find("Collection") is not None and len(root.find("Collection")) == 0

    sub = tmp_path / "vtu"
    sub.mkdir()
    times = [0.0, 0.05, 0.1 + 0.2]
    for i, t in enumerate(times):
        coll.add(t, sub / f"mpDataV_{i}.vtu")

    root = ET.parse(pvd).getroot()
    assert root.tag == "VTKFile" and root.attrib["type"] == "Collection"
    ds = root.find("Collection").findall("DataSet")
    assert [float(d.attrib["timestep"]) for d in ds] == times
    assert [d.attrib["file"] for d in ds] == [f"vtu/mpDataV_{i}.vtu" for i in range(3)]
    assert {d.attrib["part"] for d in ds} == {"0"}
    assert no_temp_files(tmp_path)

    PVDCollection(pvd)  # a new run starts a new series
    assert ET.parse(pvd).getroot().find("Collection").findall("DataSet") == []


# --------------------------------------------------------------------------- csv


def read_rows(path: Path) -> list[list[str]]:
    with open(path, newline="") as f:
        return list(csv.reader(f))


def test_append_csv_row(tmp_path):
    path = tmp_path / "cube_summary.csv"
    header = ["increment", "time", "sigma_zz", "label"]
    x = 0.6037299414518334
    append_csv_row(path, header, [1, x, -384000.0 / 3.0, "contact cube"])
    append_csv_row(path, header, [np.int64(2), np.float64(1 / 3), 1e-300, "b"])
    rows = read_rows(path)
    assert rows[0] == header
    assert len(rows) == 3
    assert sum(r == header for r in rows) == 1
    assert rows[1][0] == "1" and rows[2][0] == "2"
    assert rows[1][1] == repr(x) and float(rows[1][1]) == x  # shortest round-trip text
    assert float(rows[2][1]) == 1 / 3 and float(rows[2][2]) == 1e-300
    assert float(rows[1][2]) == -384000.0 / 3.0
    assert no_temp_files(tmp_path)


def test_append_csv_row_to_empty_file_writes_header(tmp_path):
    path = tmp_path / "t.csv"
    path.write_text("")
    append_csv_row(path, ["a", "b"], [1, 2.5])
    assert read_rows(path) == [["a", "b"], ["1", "2.5"]]


def test_append_csv_row_mismatched_header(tmp_path):
    path = tmp_path / "t.csv"
    append_csv_row(path, ["a", "b"], [1, 2])
    before = path.read_bytes()
    with pytest.raises(ValueError) as err:
        append_csv_row(path, ["a", "c"], [3, 4])
    msg = str(err.value)
    assert "t.csv" in msg and "'b'" in msg and "'c'" in msg
    assert path.read_bytes() == before
    with pytest.raises(ValueError):
        append_csv_row(path, ["a", "b"], [1, 2, 3])  # wrong row length
    assert path.read_bytes() == before


def test_write_csv(tmp_path):
    path = tmp_path / "table.csv"
    path.write_text("old\n")
    write_csv(path, ["z", "s"], [[0.1, 2], [0.30000000000000004, 3]])
    rows = read_rows(path)
    assert rows == [["z", "s"], ["0.1", "2"], ["0.30000000000000004", "3"]]
    assert no_temp_files(tmp_path)


# --------------------------------------------------------------------------- atomic


def test_atomic_path_success(tmp_path):
    final = tmp_path / "data.vtu"
    final.write_text("old")
    with atomic_path(final) as tmp:
        assert tmp.parent == final.parent and tmp.suffix == ".vtu" and tmp != final
        assert str(os.getpid()) in tmp.name
        tmp.write_text("new")
        assert final.read_text() == "old"
    assert final.read_text() == "new"
    assert no_temp_files(tmp_path)


def test_atomic_path_failure_keeps_old_file(tmp_path):
    final = tmp_path / "data.csv"
    final.write_text("a,b\n1,2\n")
    with pytest.raises(RuntimeError):
        with atomic_path(final) as tmp:
            with open(tmp, "w") as f:
                f.write("a,b\n1,")
                f.flush()
                raise RuntimeError("crash mid-write")
    assert final.read_text() == "a,b\n1,2\n"
    assert no_temp_files(tmp_path)


def test_writer_crash_mid_write_keeps_old_vtu(tmp_path, monkeypatch):
    path = tmp_path / "mpDataV_1.vtu"
    centres = np.zeros((1, 3))
    write_gimps(path, centres, np.full((1, 3), 0.1), {"volume": np.array([0.008])})
    before = path.read_bytes()

    def broken_write(filename, mesh, file_format=None, **kw):
        Path(filename).write_bytes(b"<VTKFile half")
        raise OSError("disk full")

    monkeypatch.setattr(out_vtk.meshio, "write", broken_write)
    with pytest.raises(OSError):
        write_gimps(path, centres, np.full((1, 3), 0.2), {"volume": np.array([0.064])})
    assert path.read_bytes() == before
    assert no_temp_files(tmp_path)


def test_write_gimps_empty(tmp_path):
    path = tmp_path / "mpDataV_0.vtu"
    write_gimps(path, np.zeros((0, 3)), np.zeros((0, 3)), {"volume": np.zeros(0)})
    # meshio 7.0 cannot read an empty grid back; check the XML that ParaView reads
    piece = ET.parse(path).getroot().find("UnstructuredGrid/Piece")
    assert piece.attrib["NumberOfPoints"] == "0" and piece.attrib["NumberOfCells"] == "0"
    assert no_temp_files(tmp_path)
