"""FEM reference of a rigid sphere pressed into an elastic block (issue 14's benchmark).

A quarter block [0, W] x [0, W] x [0, D] on rollers at x = 0, y = 0 (symmetry) and z = 0; its top
z = D is pushed by a rigid, frictionless sphere of radius R centred on the symmetry axis,
lowered by ``indentation`` from touching. The sphere is exact (not faceted) and the contact a
penalty on the top face's penetration:

    Pi_c = int_top kappa / 2 <R - |x - c|>^2 dA,   x = X + u,

with kappa [Pa/m] per unit reference area, so the contact pressure is kappa times the
penetration and its error is O(1 / kappa) (:func:`extrapolate_penalty`). The block is the
Hencky material of :mod:`mpmx.materials.hencky` through the FEM twin's quadrature path
(:mod:`mpmx.fem.reference`, forms in ``forms/reference.py``): total-Lagrangian vector Q1 hexahedra,
2 x 2 x 2 Gauss points, the first Piola stress and its tangent filled by mpmx's kernel.

The mesh is a tensor product of graded axes (:func:`graded_axis`): uniform cells of
``fine_size`` out to ``fine_extent`` from the contact (x and y from 0, z from the top), then
cells growing by ``growth`` to the block's far faces. Halving ``fine_size`` and taking the
square root of ``growth`` doubles the cells per axis (:func:`refined`), which is the series
:func:`richardson` extrapolates.

The force is the z component of the contact force on the sphere, int kappa <R - r> (x - c)_z / r
dA (a quarter of the whole block's, as the benchmark's MPM runs report theirs). Used by
``bench/sphere_fem_reference.py``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

import dolfinx
import dolfinx.fem
import dolfinx.fem.petsc
import dolfinx.mesh
import dolfinx.nls.petsc
import ufl

from mpmx.errors import SolverError, StepFailure
from mpmx.fem.twin_quadrature import MaterialProblem, quadrature_material
from mpmx.forms import reference as forms
from mpmx.materials.hencky import Hencky, hencky_update


@dataclass(frozen=True)
class SphereBlock:
    """The problem: block W x W x D [m] (a quarter), sphere radius R [m], Young's modulus E
    [Pa], Poisson's ratio nu, indentation d [m]."""
    W: float
    D: float
    R: float
    E: float
    nu: float
    d: float


@dataclass(frozen=True)
class Grading:
    """A graded mesh: uniform cells of ``fine_size`` [m] out to ``fine_extent`` [m] from the
    contact, then cells growing by the ratio ``growth`` (> 1) to the far faces."""
    fine_size: float
    fine_extent: float
    growth: float

    def refined(self, factor: float = 2.0) -> "Grading":
        """About ``factor`` times the cells per axis: the fine size over ``factor``, the growth
        to the power 1 / ``factor`` (so each coarse cell is split into ``factor`` cells)."""
        return Grading(self.fine_size / factor, self.fine_extent, float(self.growth ** (1.0 / factor)))


@dataclass
class IndentationResult:
    force: np.ndarray  # (n_inc,) contact force on the sphere, z [N] (positive: pushing it up)
    indentation: np.ndarray  # (n_inc,) sphere displacement [m]
    contact_radius: float  # sqrt(4 A / pi), A the quarter's penetrated top area at the end [m]
    cells: tuple  # cells per axis
    dofs: int
    iterations: list  # Newton iterations per increment
    axes: tuple = ()  # the mesh's node coordinates per axis [m]
    nodal_u: np.ndarray | None = None  # (nx+1, ny+1, nz+1, 3) displacement at the end [m] (serial runs)

    def displacement_at(self, x: np.ndarray) -> np.ndarray:
        """(N, 3) displacement [m] at points ``x`` (N, 3), trilinear on the tensor mesh."""
        from scipy.interpolate import RegularGridInterpolator

        hi = np.array([a[-1] for a in self.axes])
        return RegularGridInterpolator(self.axes, self.nodal_u)(np.clip(x, 0.0, hi))


def graded_axis(length: float, grading: Grading) -> np.ndarray:
    """Node coordinates [m] from 0 to ``length``: cells of ``fine_size`` out to
    ``fine_extent`` (rounded to whole cells), then a geometric growth by ``growth`` whose cells
    are scaled to end exactly at ``length``."""
    h, r = grading.fine_size, grading.growth
    n_fine = max(1, int(round(min(grading.fine_extent, length) / h)))
    x = list(np.arange(n_fine + 1) * h)
    if x[-1] >= length - 1e-12 * length:
        return np.linspace(0.0, length, len(x))
    rest = length - x[-1]
    # the number of growing cells whose sum is closest to the rest
    n = max(1, int(round(np.log1p(rest * (r - 1) / (h * r)) / np.log(r))))
    sizes = h * r ** np.arange(1, n + 1)
    sizes *= rest / sizes.sum()
    return np.concatenate([x, x[-1] + np.cumsum(sizes)])


def _graded_mesh(comm, problem: SphereBlock, grading: Grading):
    """Hexahedra of the tensor product of graded axes: fine at x = 0, y = 0 and z = D; the
    mesh, its cells per axis and its axes' node coordinates."""
    ax = graded_axis(problem.W, grading)
    az = problem.D - graded_axis(problem.D, grading)[::-1]
    n = [len(ax) - 1, len(ax) - 1, len(az) - 1]
    mesh = dolfinx.mesh.create_box(comm, [np.zeros(3), np.ones(3)], n, dolfinx.mesh.CellType.hexahedron)
    x = mesh.geometry.x
    for k, axis in enumerate((ax, ax, az)):
        x[:, k] = np.interp(x[:, k], np.linspace(0.0, 1.0, len(axis)), axis)
    return mesh, tuple(n), (ax, ax, az)


def solve_sphere_indentation(problem: SphereBlock, grading: Grading, kappa: float, increments: int = 2,
                             comm=MPI.COMM_WORLD, rtol: float = 1e-10,
                             start: IndentationResult | None = None) -> IndentationResult:
    """Solve the indentation on the graded mesh with penalty ``kappa`` [Pa/m]; ``increments``
    equal steps of the sphere's displacement (the problem is conservative: the end state does
    not depend on them); each Newton step is solved by MUMPS. ``start``: the result of a coarser
    mesh (serial), interpolated as the first guess of a single increment to the end (the
    problem is conservative), cut in halves from zero if Newton fails from there."""
    mesh, n, axes = _graded_mesh(comm, problem, grading)
    fdim = 2
    V = dolfinx.fem.VectorFunctionSpace(mesh, ("Lagrange", 1))
    u = dolfinx.fem.Function(V)
    v, du = ufl.TestFunction(V), ufl.TrialFunction(V)
    tol = 1e-9 * problem.W

    bcs = []
    for axis, coord in ((0, 0.0), (1, 0.0), (2, 0.0)):
        facets = dolfinx.mesh.locate_entities_boundary(mesh, fdim, lambda x, a=axis, c=coord: np.abs(x[a] - c) < tol)
        dofs = dolfinx.fem.locate_dofs_topological(V.sub(axis), fdim, facets)
        bcs.append(dolfinx.fem.dirichletbc(PETSc.ScalarType(0.0), dofs, V.sub(axis)))

    # ---- material: the quadrature path of the FEM twin
    model = Hencky(E=problem.E, nu=problem.nu)
    dx = forms.measure(mesh)
    R_mat, J_mat, update = quadrature_material(u, model, hencky_update, dx=dx)

    # ---- contact: penalty on the top face against the exact sphere
    top = dolfinx.mesh.locate_entities_boundary(mesh, fdim, lambda x: np.abs(x[2] - problem.D) < tol)
    tags = dolfinx.mesh.meshtags(mesh, fdim, np.sort(top).astype(np.int32), np.ones(len(top), dtype=np.int32))
    ds = ufl.Measure("ds", domain=mesh, subdomain_data=tags, subdomain_id=1,
                     metadata={"quadrature_degree": 8})
    centre = dolfinx.fem.Constant(mesh, np.array([0.0, 0.0, problem.D + problem.R], dtype=PETSc.ScalarType))
    k_c = dolfinx.fem.Constant(mesh, PETSc.ScalarType(kappa))
    x = ufl.SpatialCoordinate(mesh) + u
    r = ufl.sqrt(ufl.dot(x - centre, x - centre))
    pen = ufl.conditional(ufl.lt(r, problem.R), problem.R - r, 0.0)
    R_c = ufl.derivative(0.5 * k_c * pen**2 * ds, u, v)
    R = R_mat + R_c
    J = J_mat + ufl.derivative(R_c, u, du)
    force_form = dolfinx.fem.form(k_c * pen * (x[2] - centre[2]) / r * ds)

    nl = MaterialProblem(R, u, bcs, J, update=update)
    solver = dolfinx.nls.petsc.NewtonSolver(comm, nl)
    solver.convergence_criterion = "residual"
    solver.rtol = rtol
    solver.atol = 1e-14 * problem.E * problem.W**2
    solver.max_it = 30
    solver.error_on_nonconvergence = False
    solver.report = False
    ksp = solver.krylov_solver
    ksp.setType("preonly")
    ksp.getPC().setType("lu")
    ksp.getPC().setFactorSolverType("mumps")

    ends, forces, iterations = [], [], []
    target = np.linspace(0.0, problem.d, increments + 1)[1:]
    done, step, u_prev, d_prev = 0.0, problem.d / increments, None, 0.0
    X_nodes = V.tabulate_dof_coordinates()
    if start is not None:
        u.x.array[:] = start.displacement_at(X_nodes).ravel()
        u.x.scatter_forward()
        target, step = np.array([problem.d]), problem.d
    while done < problem.d * (1 - 1e-12):
        d_k = min(done + step, problem.d)
        u_start = u.x.array.copy()
        if u_prev is not None:  # predictor: the last increment's field, scaled to the new indentation
            u.x.array[:] = u_start + (u_start - u_prev) * (d_k - done) / (done - d_prev)
        centre.value = np.array([0.0, 0.0, problem.D + problem.R - d_k])
        try:
            its, converged = solver.solve(u)
        except StepFailure:
            converged = False
        if not converged:  # cut the increment
            u.x.array[:] = u_start if done > 0.0 or start is None else 0.0
            step /= 2
            if step < problem.d / 1024:
                raise SolverError(f"FEM sphere indentation did not converge at d = {d_k:.4g} m "
                                  f"(residuals {nl.history[-3:]})")
            continue
        u_prev, d_prev, done = u_start, done, d_k
        update()
        if np.any(np.isclose(d_k, target, rtol=1e-9)):
            ends.append(d_k)
            iterations.append(int(its))
            forces.append(-comm.allreduce(dolfinx.fem.assemble_scalar(force_form), op=MPI.SUM))
        ahead = target[target > d_k * (1 + 1e-9)]
        if ahead.size:  # grow a cut step back, never past the next target
            step = min(step * 2, float(ahead[0]) - d_k)
    forces, ends = np.array(forces), np.array(ends)

    # the contact patch at the end: the area where the block penetrates the sphere
    area = comm.allreduce(dolfinx.fem.assemble_scalar(
        dolfinx.fem.form(ufl.conditional(ufl.lt(r, problem.R), 1.0, 0.0) * ds)), op=MPI.SUM)
    dofs = V.dofmap.index_map.size_global * V.dofmap.index_map_bs
    nodal_u = None
    if comm.size == 1:
        ijk = [np.searchsorted(a, X_nodes[:, k] - 1e-9 * problem.W) for k, a in enumerate(axes)]
        nodal_u = np.zeros((len(axes[0]), len(axes[1]), len(axes[2]), 3))
        nodal_u[ijk[0], ijk[1], ijk[2]] = u.x.array.reshape(-1, 3)[: len(X_nodes)]
    return IndentationResult(force=forces, indentation=ends, contact_radius=float(np.sqrt(4.0 * area / np.pi)),
                             cells=n, dofs=int(dofs), iterations=iterations, axes=axes, nodal_u=nodal_u)


def extrapolate_penalty(f1: float, kappa1: float, f2: float, kappa2: float) -> float:
    """The force at kappa -> infinity from two penalties, the error being O(1 / kappa)."""
    return (kappa2 * f2 - kappa1 * f1) / (kappa2 - kappa1)


def richardson(forces, sizes=(1.0, 0.5, 0.25)) -> tuple[float, float]:
    """(the limit, the observed order p) of F(h) = F_inf + C h^p through three forces on meshes
    of (relative) sizes ``sizes``, coarse to fine; (nan, nan) when they do not converge
    monotonically (the differences change sign)."""
    from scipy.optimize import brentq

    (f1, f2, f3), (h1, h2, h3) = forces[-3:], sizes[-3:]
    if (f1 - f2) * (f2 - f3) <= 0.0:
        return float("nan"), float("nan")
    ratio = (f1 - f2) / (f2 - f3)

    def mismatch(p):
        return (h1**p - h2**p) / (h2**p - h3**p) - ratio

    try:
        p = brentq(mismatch, 0.05, 12.0)
    except ValueError:
        return float("nan"), float("nan")
    C = (f2 - f3) / (h2**p - h3**p)
    return float(f3 - C * h3**p), float(p)
