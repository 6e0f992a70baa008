"""Boundary conditions that leave the body free (issue 13): a constrained plane that no GIMP
reaches is reported (refused when it leaves a rigid-body mode free), and a singular Newton
matrix is detected (MUMPS null pivots, or a failed / huge solve) with the free mode named: an
input error (exit 2) without rigid bodies, a retried step failure with them."""
import subprocess
import sys

import numpy as np
import pytest
from mpi4py import MPI

import mpmx
from conftest import write_input
from mpmx.errors import InputError, SingularMatrixError, StepFailure
from mpmx.grid import StructuredGrid
from mpmx.rigid_modes import MODE_NAMES, check_planes, constraints, free_modes, mode_values

TX, TY, TZ, RX, RY, RZ = range(6)


def _free(bcs, grid):
    gram = np.zeros((6, 6))
    for _, nodes, comps in constraints(bcs, grid):
        m = mode_values(grid, nodes, comps)
        gram += m.T @ m
    return free_modes(gram)


@pytest.mark.parametrize("bcs, free", [
    ({}, [TX, TY, TZ, RX, RY, RZ]),
    ({"neg x-plane": "roller"}, [TY, TZ, RX]),
    ({"neg z-plane": "roller"}, [TX, TY, RZ]),
    ({"x dof": "fixed", "y dof": "fixed"}, [TZ]),
    ({"neg x-plane": "roller", "neg y-plane": "roller", "neg z-plane": "roller"}, []),
    ({"pos y-plane": "fixed"}, []),
])
def test_which_modes_the_boundary_conditions_leave_free(bcs, free):
    grid = StructuredGrid.from_extent([0.0, -1.0, 2.0], [0.4, 0.6, 0.8], 0.2)
    assert _free(bcs, grid) == (free, len(free)), [MODE_NAMES[k] for k in _free(bcs, grid)[0]]


def _lifted(grid, z0):
    """(num_cells,) fill: the cells above ``z0`` full, the others empty."""
    z = grid.origin[2] + (grid.cell_ijk(np.arange(grid.num_cells))[:, 2] + 0.5) * grid.h
    return (z > z0).astype(float)


def test_a_plane_no_gimp_reaches_is_refused_when_it_was_holding_the_body():
    grid = StructuredGrid.from_extent([0.0, 0.0, 0.0], [0.4, 0.4, 0.6], 0.1)
    bcs = {"neg z-plane": "roller", "x dof": "fixed", "y dof": "fixed"}
    with pytest.raises(InputError) as info:
        check_planes(bcs, grid, _lifted(grid, 0.2))
    [line] = str(info.value).splitlines()
    assert line.startswith("Boundary conditions.neg z-plane: 'roller', but no GIMP reaches the plane "
                           "z = 0 (the GIMPs' cells span z = 0.2 to 0.6 m): it holds nothing, which "
                           "leaves translation in z free"), line
    # held by another plane: only a warning; reached: nothing to say
    [warning] = check_planes(dict(bcs, **{"pos z-plane": "roller"}), grid, _lifted(grid, 0.2))
    assert warning.startswith("Boundary conditions.neg z-plane: 'roller', but no GIMP reaches")
    assert warning.endswith("(the other constraints hold the body)")
    assert check_planes(bcs, grid, _lifted(grid, -1.0)) == []


def _cube(edit):
    def both(d):
        d["Solver"]["number of increments"] = 2
        edit(d)
    return both


def _floating(d, bcs=None):
    """The tutorial's cube under its weight, no rigid body, held only by ``bcs``."""
    del d["Rigid body"]
    d["Boundary conditions"] = {"x dof": "fixed", "y dof": "fixed"} if bcs is None else bcs
    d["Material"]["layers"][0]["assigned material properties"]["density"] = 1000.0
    d["Solver"]["gravity z"] = -9.81
    d["Output Data"]["text data"] = "none"


def test_a_roller_below_the_gimps_exits_2_before_any_work(tmp_path):
    """The tutorial with the GIMPs lifted 0.4 m off the bottom roller: nothing holds the cube
    in z (main ran 8 cuts and exited 3 as "did not converge")."""
    path = write_input(tmp_path / "case", _cube(lambda d: (
        d["Mesh"].update({"domain size z": 1.2}),
        d["Initial GIMP distribution"].update({"Initial GIMP distribution origin z": 0.4}))))
    proc = subprocess.run([sys.executable, "-m", "mpmx", "run", str(path)], capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    [line] = proc.stderr.splitlines()
    assert line.startswith("mpmx: error: Boundary conditions.neg z-plane: 'roller', but no GIMP "
                           "reaches the plane z = 0"), line
    assert "leaves translation in z free" in line
    assert not (tmp_path / "case" / "output").exists()


def test_a_plane_no_gimp_reaches_is_warned_about(tmp_path, capsys):
    path = write_input(tmp_path, _cube(lambda d: (
        d["Mesh"].update({"domain size z": 1.2}),
        d["Boundary conditions"].update({"pos z-plane": "roller"}),
        d["Rigid body"].update({"prescribed displacement z": -0.02}))))
    res = mpmx.run(path)
    assert ("warning: Boundary conditions.pos z-plane: 'roller', but no GIMP reaches the plane "
            "z = 1.2 (the GIMPs' cells span z = 0 to 0.8 m): it holds nothing (the other "
            "constraints hold the body)") in capsys.readouterr().out
    assert res.increments[-1].time == 1.0


@pytest.mark.parametrize("solver", ["mumps", "petsc-lu", "cg-gamg"])
def test_a_singular_matrix_names_the_free_mode_and_is_not_retried(tmp_path, capsys, solver):
    """Whatever betrays it (MUMPS's null pivots, or a correction of 1e12 m: a matrix singular
    to round-off may factor with no pivot exactly null), the free mode is named."""
    path = write_input(tmp_path, _cube(lambda d: (_floating(d),
                                                  d["Solver"].update({"linear solver": solver}))))
    with pytest.raises(SingularMatrixError) as info:
        mpmx.run(path)
    assert str(info.value).startswith("the Newton matrix is singular: ")
    assert str(info.value).endswith("; a rigid-body mode is not restrained: translation in z; check "
                                    "the Boundary conditions")
    out = capsys.readouterr().out
    assert "retrying" not in out and "cutting" not in out
    assert out.count("Iteration   1") == 0  # refused at the first solve


@pytest.mark.parametrize("bcs, modes", [
    ({}, "6 rigid-body modes are not restrained: " + ", ".join(MODE_NAMES)),
    ({"neg z-plane": "roller"}, "not restrained: translation in x, translation in y, rotation about z"),
])
def test_every_free_mode_is_named(tmp_path, bcs, modes):
    with pytest.raises(SingularMatrixError, match=modes):
        mpmx.run(write_input(tmp_path, _cube(lambda d: _floating(d, bcs))), quiet=True)


def _first_matrix(tmp_path, edit):
    """The first Newton system of the input ``edit`` gives: (model, setup, A, -r)."""
    from mpmx.config import load_config
    from mpmx.fem import DistributedSystem
    from mpmx.log import RunLog
    from mpmx.simulation import build_model, setup_step

    model = build_model(load_config(write_input(tmp_path, edit)), MPI.COMM_WORLD)
    setup = setup_step(model, 0.5, 0.5, RunLog(quiet=True))
    system, bg = setup.system, model.background
    dist = DistributedSystem(bg.comm, system.touched_blocks, bg.num_blocks, bg.block_range)
    r, _, _, K, *_ = system.evaluate(np.zeros(system.num_dofs))
    rhs = dist.to_global(-r)
    return model, setup, dist.matrix(K), rhs


def test_with_rigid_bodies_a_singular_iterate_is_a_step_failure(tmp_path):
    """Contacts open, close and slip between iterates (a block sliding before the wall touches
    it): with rigid bodies a singular matrix is retried, its message naming the mode."""
    from mpmx.fem import LinearSolver
    from mpmx.rigid_modes import owned_modes

    for contacts, error, tail in ((False, SingularMatrixError, "; check the Boundary conditions"),
                                  (True, StepFailure, ", and no contact holds it at this iterate")):
        model, setup, A, rhs = _first_matrix(tmp_path / str(contacts), _cube(_floating))
        solver = LinearSolver(MPI.COMM_WORLD, "mumps", modes=owned_modes(model.background), max_step=1.0,
                              contacts=contacts)
        with pytest.raises(error) as info:
            solver.solve(A, rhs, setup.fixed)
        assert type(info.value) is error
        assert str(info.value).endswith("not restrained: translation in z" + tail)


def test_mumps_reports_null_pivots_and_leaves_petsc_options_alone():
    """A spring between two nodes, nothing holding them: MUMPS (ICNTL(24) = 1) finds the null
    pivot (INFOG(28) = 1); without rigid-body modes to test, the message says so."""
    from petsc4py import PETSc

    from mpmx.fem import LinearSolver

    before = PETSc.Options().getAll()
    A = PETSc.Mat().createAIJ((2, 2), nnz=2, comm=PETSc.COMM_SELF)
    A.setValues([0, 1], [0, 1], [1.0, -1.0, -1.0, 1.0])
    A.assemble()
    rhs = A.createVecLeft()
    rhs.set(0.0)
    solver = LinearSolver(MPI.COMM_SELF, "mumps")
    with pytest.raises(SingularMatrixError, match=r"singular: 1 null pivot\(s\); no rigid-body mode of "
                                                  "the whole body is free: a part of it, or a node, is "
                                                  "held by nothing; check the Boundary conditions"):
        solver.solve(A, rhs, np.zeros(0, dtype=np.int64))
    assert solver.null_pivots() == 1
    assert PETSc.Options().getAll() == before


@pytest.mark.parametrize("octree", [False, True])
def test_gamg_gets_the_rigid_body_modes_in_serial_too(tmp_path, monkeypatch, octree):
    """The serial Newton matrix has block size 3 (petsc4py's createAIJWithArrays drops its
    bsize on one process), so that GAMG is given the six rigid-body modes as its near-null
    space in serial as under mpirun (it had none in serial before: 274 CG iterations against
    206 on the 20^3 cube of bench/parallel_scaling.py)."""
    from mpmx.fem import linear

    seen = []
    attach = linear.LinearSolver._attach_modes

    def spy(self, A, fixed):
        attach(self, A, fixed)
        space = A.getNearNullSpace()
        seen.append((A.getBlockSize(), 0 if space is None or not space.handle else len(space.getVecs())))
    monkeypatch.setattr(linear.LinearSolver, "_attach_modes", spy)

    def edit(d):
        d["Solver"].update({"linear solver": "cg-gamg", "number of increments": 2})
        if octree:
            d["Mesh"]["adaptivity"] = "uniform"
    mpmx.run(write_input(tmp_path, edit), quiet=True)
    assert seen and all(s == (3, 6) for s in seen), seen
