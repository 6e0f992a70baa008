"""ParaView output: background mesh and GIMP boxes (.vtu), rigid body (.vtk), time series (.pvd).

Mirrors AMPSSIE's ``Octree*.vtu`` / ``mpDataV*.vtu`` / ``rbData*.vtk`` files. Every file is
written through :func:`mpmx.output.atomic.atomic_path`, so an interrupted run never leaves a
half-written dataset.

Data model: numpy arrays. Floats are written as float64, integers as int32/int64 and booleans
(e.g. ``"Sim active"``) as int32 so ParaView's Threshold filter can use them. Tensor fields of
shape ``(m, 3, 3)`` are stored row-major as 9 components (XX, XY, XZ, YX, ..., ZZ), which
ParaView recognises as a tensor.
"""
from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from pathlib import Path

import meshio
import numpy as np
import numpy.typing as npt

from mpmx.output.atomic import atomic_path

__all__ = [
    "TENSOR_TO_VTK_HEX",
    "VTK_HEX_SIGNS",
    "tensor_hex_to_vtk",
    "field_array",
    "write_background_mesh",
    "gimp_box_corners",
    "write_gimps",
    "write_rigid_body",
    "PVDCollection",
]

#: Permutation taking a tensor-product (dolfinx) hexahedron to VTK's counter-clockwise order:
#: ``vtk_cell = tensor_cell[:, TENSOR_TO_VTK_HEX]``.
TENSOR_TO_VTK_HEX = np.array([0, 1, 3, 2, 4, 5, 7, 6], dtype=np.int64)

#: Corner signs, shape (8, 3), of a box ``x +- l`` in VTK hexahedron order.
VTK_HEX_SIGNS = np.array(
    [
        [-1, -1, -1],
        [+1, -1, -1],
        [+1, +1, -1],
        [-1, +1, -1],
        [-1, -1, +1],
        [+1, -1, +1],
        [+1, +1, +1],
        [-1, +1, +1],
    ],
    dtype=np.float64,
)

Fields = Mapping[str, npt.ArrayLike]


def field_array(name: str, values: npt.ArrayLike, count: int) -> np.ndarray:
    """One data array as meshio writes it: shape ``(count,)`` or ``(count, k)``.

    ``values`` has shape ``(count,)``, ``(count, k)`` or ``(count, a, b, ...)``; the trailing
    axes are flattened row-major (so ``(count, 3, 3)`` -> 9 components). Floats become
    float64, bools int32, integers int32 (if already int32) or int64.
    """
    a = np.asarray(values)
    if a.ndim == 0 or a.shape[0] != count:
        raise ValueError(f"field {name!r} has shape {a.shape}, expected ({count}, ...)")
    if a.ndim > 2:
        a = a.reshape(count, -1)
    if a.dtype == np.bool_:
        a = a.astype(np.int32)
    elif np.issubdtype(a.dtype, np.floating):
        a = a.astype(np.float64, copy=False)
    elif np.issubdtype(a.dtype, np.integer):
        a = a.astype(np.int32 if a.dtype == np.int32 else np.int64, copy=False)
    else:
        raise TypeError(f"field {name!r} has unsupported dtype {a.dtype}")
    return np.ascontiguousarray(a)


def _fields(data: Fields | None, count: int) -> dict[str, np.ndarray]:
    """``{name: field_array(...)}`` for every entry of ``data`` (empty if ``None``)."""
    return {name: field_array(name, v, count) for name, v in (data or {}).items()}


def _points(points: npt.ArrayLike) -> np.ndarray:
    """Points as a contiguous float64 array of shape (n, 3)."""
    p = np.ascontiguousarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must have shape (n, 3), got {p.shape}")
    return p


def _write_mesh(path: Path | str, mesh: meshio.Mesh, file_format: str) -> None:
    """``meshio.write`` through an atomic temporary file.

    An empty .vtu (no points, e.g. no active GIMPs) is written uncompressed: meshio 7.0's
    zlib reader cannot read zero-block arrays back.
    """
    kwargs = {"compression": None} if file_format == "vtu" and len(mesh.points) == 0 else {}
    with atomic_path(Path(path)) as tmp:
        meshio.write(tmp, mesh, file_format=file_format, **kwargs)


def tensor_hex_to_vtk(hexes: npt.ArrayLike) -> np.ndarray:
    """Reorder tensor-product hexahedra, shape (c, 8), to VTK hexahedron order, shape (c, 8)."""
    h = np.asarray(hexes)
    if h.ndim != 2 or h.shape[1] != 8:
        raise ValueError(f"hexes must have shape (c, 8), got {h.shape}")
    if not np.issubdtype(h.dtype, np.integer):
        raise TypeError(f"hexes must be integers, got {h.dtype}")
    return np.ascontiguousarray(h[:, TENSOR_TO_VTK_HEX], dtype=np.int64)


def write_background_mesh(
    path: Path | str,
    points: npt.ArrayLike,
    hexes: npt.ArrayLike,
    cell_data: Fields | None = None,
    point_data: Fields | None = None,
) -> None:
    """Write the background hexahedral mesh as binary .vtu.

    Parameters
    ----------
    points : (n, 3) float
        Vertex coordinates.
    hexes : (c, 8) int
        Cells in tensor-product (dolfinx) local order: vertex 0 is the min corner, 1 = +x,
        2 = +y, 3 = +x+y, 4..7 the same at +z. Converted to VTK order on output.
    cell_data : {name: (c,) | (c, k) | (c, 3, 3)}
        Per-cell fields, e.g. ``"Sim active"``.
    point_data : {name: (n,) | (n, 3) | ...}
        Per-vertex fields, e.g. ``"displacement"``.
    """
    pts = _points(points)
    cells = tensor_hex_to_vtk(hexes)
    c = cells.shape[0]
    mesh = meshio.Mesh(
        pts,
        [("hexahedron", cells)],
        cell_data={k: [v] for k, v in _fields(cell_data, c).items()},
        point_data=_fields(point_data, pts.shape[0]),
    )
    _write_mesh(path, mesh, "vtu")


def gimp_box_corners(
    centres: npt.ArrayLike, half_widths: npt.ArrayLike
) -> tuple[np.ndarray, np.ndarray]:
    """Corners of each GIMP's axis-aligned box ``x +- l``.

    Parameters
    ----------
    centres : (N, 3) float
    half_widths : (N, 3) float (or anything broadcastable to it, e.g. (N, 1) or a scalar)

    Returns
    -------
    points : (N*8, 3) float64
        The 8 corners of GIMP ``p`` are rows ``8p .. 8p+7``, in VTK hexahedron order.
    cells : (N, 8) int64
        VTK hexahedron connectivity into ``points``.
    """
    x = _points(centres)
    n = x.shape[0]
    hw = np.broadcast_to(np.asarray(half_widths, dtype=np.float64), (n, 3))
    pts = (x[:, None, :] + VTK_HEX_SIGNS[None, :, :] * hw[:, None, :]).reshape(n * 8, 3)
    cells = np.arange(n * 8, dtype=np.int64).reshape(n, 8)
    return np.ascontiguousarray(pts), cells


def write_gimps(
    path: Path | str,
    centres: npt.ArrayLike,
    half_widths: npt.ArrayLike,
    cell_data: Fields | None = None,
) -> None:
    """Write the GIMPs as binary .vtu, one VTK hexahedron (its current box) per GIMP.

    Parameters
    ----------
    centres : (N, 3) float
    half_widths : (N, 3) float
        Current half-widths ``l`` of the GIMP domains.
    cell_data : {name: (N,) | (N, k) | (N, 3, 3)}
        e.g. ``"displacement"`` (N, 3), ``"cauchy stress"`` (N, 3, 3), ``"volume"`` (N,),
        ``"deformation gradient"`` (N, 3, 3). 3x3 tensors are stored as 9 components. Every
        field is also copied, under the same name, to the box's 8 corners as point data.
    """
    pts, cells = gimp_box_corners(centres, half_widths)
    n = cells.shape[0]
    fields = _fields(cell_data, n)
    mesh = meshio.Mesh(
        pts,
        [("hexahedron", cells)],
        cell_data={k: [v] for k, v in fields.items()},
        point_data={k: np.repeat(v, 8, axis=0) for k, v in fields.items()},
    )
    _write_mesh(path, mesh, "vtu")


def write_rigid_body(
    path: Path | str,
    vertices: npt.ArrayLike,
    faces: npt.ArrayLike,
    cell_data: Fields | None = None,
) -> None:
    """Write a triangulated rigid body surface as legacy binary .vtk.

    Parameters
    ----------
    vertices : (v, 3) float
    faces : (f, 3) int
        Triangles, indices into ``vertices``.
    cell_data : {name: (f,) | (f, k) | (f, 3, 3)}
        Per-triangle fields. Legacy VTK forbids spaces in names, so they become ``_``.
    """
    pts = _points(vertices)
    tris = np.asarray(faces)
    if tris.ndim != 2 or tris.shape[1] != 3 or not np.issubdtype(tris.dtype, np.integer):
        raise ValueError(f"faces must be an integer array of shape (f, 3), got {tris.shape} {tris.dtype}")
    tris = np.ascontiguousarray(tris, dtype=np.int64)
    fields = _fields(cell_data, tris.shape[0])
    mesh = meshio.Mesh(
        pts,
        [("triangle", tris)],
        cell_data={k.replace(" ", "_"): [v] for k, v in fields.items()},
    )
    _write_mesh(path, mesh, "vtk")


class PVDCollection:
    """A ParaView ``.pvd`` time series, rewritten atomically after every :meth:`add`.

    Creating a collection starts a new series: an existing file at ``pvd_path`` is replaced
    by an empty collection straight away (a new run overwrites the old series).
    """

    def __init__(self, pvd_path: Path | str, entries=()):
        self.path = Path(pvd_path)
        # (time, relative file, part); a restarted run passes the series it continues
        self.entries: list[tuple[float, str, int]] = [(float(t), str(f), int(p)) for t, f, p in entries]
        self.write()

    def add(self, time: float, data_file: Path | str, part: int = 0) -> None:
        """Record ``data_file`` at ``time`` and rewrite the .pvd.

        ``data_file`` is a path as the caller uses it (absolute, or relative to the current
        directory); it is stored relative to the .pvd's folder, with ``/`` separators.
        """
        rel = os.path.relpath(os.path.abspath(data_file), os.path.abspath(self.path.parent))
        self.entries.append((float(time), Path(rel).as_posix(), int(part)))
        self.write()

    def to_xml(self) -> str:
        """The .pvd document as text."""
        root = ET.Element(
            "VTKFile", type="Collection", version="0.1", byte_order="LittleEndian"
        )
        collection = ET.SubElement(root, "Collection")
        for time, file, part in self.entries:
            ET.SubElement(
                collection, "DataSet", timestep=repr(time), group="", part=str(part), file=file
            )
        ET.indent(root, space="  ")
        return '<?xml version="1.0"?>\n' + ET.tostring(root, encoding="unicode") + "\n"

    def write(self) -> None:
        """(Re)write the .pvd file atomically."""
        text = self.to_xml()
        with atomic_path(self.path) as tmp:
            tmp.write_text(text)


def write_octree_leaves(path, model, du, fill: np.ndarray) -> None:
    """``Octree_<n>.vtu``: the current leaves (hexahedra) with cell fields ``Sim active``
    (1 where GIMPs are), ``fill fraction`` (``fill`` (m,), :func:`mpmx.octree_model.leaf_fill`), ``level``
    (0 = base cells) and ``cell size`` [m], and the nodal ``displacement`` of the converged
    increment (T du_hat, ``du`` the global free dofs; zero at n = 0). Rank 0 writes it."""
    mesh = model.octree.mesh
    tree = mesh.tree
    nodal = np.zeros((len(mesh.lattice), 3)) if du is None else mesh.T @ np.asarray(du).reshape(-1, 3)
    write_background_mesh(path, tree.node_coordinates(mesh.lattice), mesh.conn,
                          cell_data={"Sim active": (fill > 0.0).astype(np.int32), "fill fraction": fill,
                                     "level": tree.levels.astype(np.int32), "cell size": tree.sizes()},
                          point_data={"displacement": nodal})
