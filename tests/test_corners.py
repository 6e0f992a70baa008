"""The contact corners as material points (mpmx/contact/corners.py): the compiled kernels against
their numpy twins; a linear displacement field moves every corner exactly (also a corner that a
shear carried out of its box's cell, and on the octree across hanging faces); the corners of
split GIMPs, of checkpoints of earlier versions; and the answer that they fix, a pressed
sphere's force that does not depend on the increment count."""
import json

import numpy as np
import pytest
from mpi4py import MPI

from mpmx import compiled as kernels
from mpmx.contact.corners import box_cells, corner_basis, corner_cells, corner_motion, moved_corners
from mpmx.grid import StructuredGrid
from mpmx.points import CORNER_SIGNS, WIDTH_WITHOUT_CORNERS, box_corners, fill_block, halve, pack, unpack


def sheared_block(seed: int = 3):
    """GIMPs of a 4 x 3 x 5 block of 0.25 m cells (2 per cell edge) whose corners are the boxes'
    carried by a shear and a rotation (so many lie outside the cell of their box corner)."""
    grid = StructuredGrid.from_extent([0.0, 0.0, 0.0], [1.0, 0.75, 1.25], 0.25)
    st = fill_block([0.25, 0.25, 0.25], [0.5, 0.25, 0.75], 0.25)
    rng = np.random.default_rng(seed)
    F = np.eye(3) + 0.3 * rng.standard_normal((3, 3))
    C = st.x[:, None, :] + np.einsum("ij,pcj->pci", F, st.l[:, None, :] * CORNER_SIGNS[None])
    return grid, st, C


def linear_field(grid: StructuredGrid, A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(3 nodes,) the nodal values of u(X) = A X + b on every node of ``grid``."""
    X = grid.origin + grid.node_ijk(np.arange(grid.num_nodes)) * grid.h
    return (X @ A.T + b).ravel()


def test_a_linear_field_moves_every_corner_exactly():
    grid, st, C = sheared_block()
    box = box_corners(st.x, st.l)
    left = np.abs(C - box).max()
    assert left > 0.5 * grid.h / 4  # the corners left their boxes by a good part of a cell
    A, b = np.array([[0.01, 0.02, -0.03], [0.0, -0.02, 0.01], [0.03, 0.01, 0.02]]), np.array([1e-3, -2e-3, 5e-4])
    du = linear_field(grid, A, b)
    block = np.arange(grid.num_nodes)
    for compiled in [False] + [True] * kernels.AVAILABLE:
        moved = moved_corners(grid, st.x, st.l, C, block, du, compiled=compiled)
        assert np.abs(moved - (C + C @ A.T + b)).max() < 1e-15 * 1e3


def test_corner_cells_are_the_box_corner_cells():
    """The cell of a box corner on a face is the box's own, not the one beyond."""
    grid = StructuredGrid.from_extent([0.0, 0.0, 0.0], [1.0, 1.0, 1.0], 0.25)
    x, l = np.array([[0.375, 0.375, 0.375]]), np.array([[0.125, 0.125, 0.125]])  # the box [0.25, 0.5]^3
    ijk, xi = box_cells(grid, np.repeat(x, 8, 0), np.repeat(l, 8, 0), CORNER_SIGNS, box_corners(x, l)[0])
    assert np.array_equal(ijk, np.ones((8, 3), dtype=np.int64))  # all in the box's cell (1, 1, 1)
    assert np.allclose(xi, (CORNER_SIGNS + 1) / 2)


@pytest.mark.skipif(not kernels.AVAILABLE, reason="numba not installed")
def test_compiled_corner_kernels_match_numpy():
    grid, st, C = sheared_block(5)
    keep = np.sort(np.random.default_rng(1).choice(8 * st.size, 100, replace=False)).astype(np.int64)
    X, cell, nodes, N = corner_basis(grid, st.x, st.l, C, keep)
    out = [np.empty((100, 3)), np.empty(100, dtype=np.int64), np.empty((100, 8), dtype=np.int64), np.empty((100, 8))]
    corner_cells(keep, st.x, st.l, C, CORNER_SIGNS, grid.origin, float(grid.h), np.asarray(grid.n), *out)
    assert np.array_equal(out[0], X) and np.array_equal(out[1], cell) and np.array_equal(out[2], nodes)
    assert np.abs(out[3] - N).max() < 1e-15
    rng = np.random.default_rng(2)
    block = np.where(rng.random(grid.num_nodes) < 0.8, np.arange(grid.num_nodes), -1)  # some nodes absent
    du = 1e-3 * rng.standard_normal(3 * grid.num_nodes)
    twin = C + corner_motion(grid, st.x, st.l, C, block, du)
    assert np.abs(moved_corners(grid, st.x, st.l, C, block, du, compiled=True) - twin).max() < 1e-16


def test_octree_corners_follow_a_linear_field_across_hanging_faces():
    from mpmx.octree_loads import moved_leaf_corners
    from mpmx.octree_system import OctreeMesh
    from test_octree_system import graded_tree, tiling_gimps

    tree = graded_tree()
    mesh = OctreeMesh(tree, MPI.COMM_SELF)
    st = tiling_gimps(tree)
    F = np.array([[1.1, 0.15, 0.0], [-0.1, 0.95, 0.05], [0.0, 0.1, 1.0]])
    C = st.x[:, None, :] + np.einsum("ij,pcj->pci", F, st.l[:, None, :] * CORNER_SIGNS[None])
    C = np.clip(C, 1e-3, 0.8 - 1e-3)
    A, b = np.array([[0.02, -0.01, 0.0], [0.01, 0.03, -0.02], [0.0, 0.02, 0.01]]), np.array([1e-3, 0.0, -1e-3])
    X = mesh.free_coordinates()
    du = (X @ A.T + b).ravel()
    moved = moved_leaf_corners(mesh, np.arange(mesh.num_blocks), st.x, st.l, C, du, chunk=1000)
    assert np.abs(moved - (C + C @ A.T + b)).max() < 1e-14


def test_split_gimps_share_the_cut_corners_and_old_checkpoint_rows_read():
    st = fill_block([0.0, 0.0, 0.0], [1.0, 1.0, 1.0], 0.5)
    F = np.array([[1.0, 0.2, 0.0], [0.0, 1.0, 0.1], [0.0, 0.0, 0.9]])
    st.corners = st.x[:, None, :] + np.einsum("ij,pcj->pci", F, st.l[:, None, :] * CORNER_SIGNS[None])
    kids = halve(st, np.arange(st.size) == 3, 2, 100)
    a, b = kids.corners[-2], kids.corners[-1]  # the - and + children along z
    parent = st.corners[3]
    assert np.array_equal(a[:4], parent[:4]) and np.array_equal(b[4:], parent[4:])
    assert np.array_equal(a[4:], b[:4]) and np.allclose(a[4:], 0.5 * (parent[:4] + parent[4:]))
    rows = pack(st)
    assert np.array_equal(unpack(rows).corners, st.corners)
    old = unpack(rows[:, :WIDTH_WITHOUT_CORNERS])  # a checkpoint written before the corners were kept
    assert np.array_equal(old.corners, box_corners(st.x, st.l)) and np.array_equal(old.F, st.F)


def test_pressed_sphere_force_does_not_depend_on_the_increment_count(tmp_path):
    """The sphere of tests/test_parallel.py pressed 0.03 m in 3 and in 6 increments: 2,290.0 and
    2,287.9 N (0.09 %); with the corners remade as the boxes at every step they were 3,246 and
    3,794 N (17 %), and 4,226 N in 24 increments (docs/method.md)."""
    import mpmx
    from conftest import TUTORIAL
    from test_parallel import pressed_sphere

    data = json.loads(TUTORIAL.read_text())
    pressed_sphere(data)
    data["Output Data"] = {"vtu data": "no", "vtk data": "no"}
    data["Solver"]["linear solver"] = "mumps"
    forces = []
    for n in (3, 6):
        data["Solver"]["number of increments"] = n
        path = tmp_path / f"sphere_{n}.json"
        path.write_text(json.dumps(data))
        res = mpmx.run(str(path), output_dir=tmp_path / f"out{n}", quiet=True)
        forces.append(res.increments[-1].body_forces[0][2])
    assert abs(forces[0] / forces[1] - 1.0) < 3e-3
    assert -2400.0 < forces[1] < -2200.0
