"""FEM twin of an mpmx problem: the same body, material, constraints and loading, solved by a
total-Lagrangian, conforming hexahedral finite element model on dolfinx 0.5.2.

:func:`solve_reference` takes the config dict of :func:`mpmx.config.load_config`:

* **Mesh**: the deformable body only -- the "Initial GIMP distribution" box -- meshed by
  ``dolfinx.mesh.create_box`` with hexahedra of edge ``Mesh."dx refined"`` (rounded to a whole
  number per axis), unless ``n_cells`` is given. Vector Q1, 2x2x2 Gauss points per cell.
* **Material** (``Material.layers[0]``): ``"Elastic"`` = Hencky through quadrature-space P and
  dP/dF filled by :func:`mpmx.materials.hencky.hencky_update` at the Gauss points;
  ``"NeoHookean"`` = pure UFL strain energy (see :mod:`mpmx.forms.reference`).
* **Constraints** ("Boundary conditions"): ``"<side> <a>-plane": "roller"`` fixes the normal
  component on that face of the body, ``"fixed"`` all three (a clamp), when the body's face lies
  on that plane of the mesh (the only case in which the MPM constraint touches the body;
  otherwise it is skipped and a note says so). A face within ``PLANE_GAP`` cells of the plane
  counts as on it, with a note: the MPM nodes on the plane then hold the body through the
  sliver of the first cell, an O(gap / L) difference (the cantilever example keeps its clamped
  root 0.05 mm off the mesh plane so that the root GIMPs' domains stay inside the mesh).
  ``"<a> dof": "fixed"`` fixes that component everywhere.
* **Rigid body**: its flat lowest face (triangles with outward normal -z at its lowest z) becomes
  a prescribed z displacement of the body's top-face nodes beneath it, ramped linearly to
  ``"prescribed displacement z"`` over the increments; x and y stay free there unless fixed
  otherwise (frictionless contact, no penalty overlap).
* **Loads**: dead body force rho_0 g (``density`` of the layer's properties and a gravity vector)
  and a nominal traction on a face of the body, both ramped with the pseudo-time.
* **Newton**: ``dolfinx.nls.petsc.NewtonSolver`` on a ``dolfinx.fem.petsc.NonlinearProblem``
  (residual criterion, rtol = ``Solver."tolerance"``); for the quadrature path the problem's
  ``form`` hook re-evaluates the kernel before every residual/Jacobian assembly. Each increment
  starts with the new boundary values written into u, so the residual of iteration 0 is a pure
  force imbalance and the Dirichlet rows stay zero.

Returned per increment (:class:`ReferenceResult`): pseudo-time, reaction force of the top
constraint on the body, top-centre displacement, volume-weighted (current configuration) mean,
min and max Cauchy sigma_zz over the Gauss points, Newton residuals; ``sample(points, n)`` gives
the displacement at initial positions (``Function.eval`` with a ``BoundingBoxTree``);
``gauss_points`` (initial positions of this rank's Gauss points) with ``sigma_zz_gauss[n]``
(Cauchy sigma_zz there) and ``gauss_volume`` (their reference volumes).

The stages of :func:`solve_reference`: the input checks and the geometry of the footprint
(:mod:`mpmx.fem.twin_input`, no dolfinx), the constraints and dead loads, the material's forms
(:mod:`mpmx.fem.twin_quadrature` for the quadrature path), dolfinx's Newton solver, then one
solve and one recorded row per increment.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

import basix
import dolfinx
import dolfinx.fem
import dolfinx.fem.petsc
import dolfinx.geometry
import dolfinx.mesh
import dolfinx.nls.petsc
import ufl

from mpmx.errors import InputError, SolverError, StepFailure
from mpmx.fem.twin_input import (PLANE_GAP, PLANES, cells_per_axis, check_twin_input,
                                 flat_bottom_footprint, gravity_vector, in_triangles,
                                 material_from_layer)
from mpmx.fem.twin_quadrature import MaterialProblem, quadrature_material
from mpmx.forms import reference as forms
from mpmx.materials.neohookean import NeoHookean

for _name in ("ffcx", "UFL", "FFCX", "dolfinx"):
    logging.getLogger(_name).setLevel(logging.WARNING)

# ------------------------------------------------------------------------------------ results
@dataclass
class ReferenceResult:
    """Per-increment results of the FEM twin (arrays indexed by increment, 0 = first solved)."""

    material: str  # the input's type, e.g. "Elastic"
    path: str  # "ufl" (pure UFL material) or "quadrature" (kernel at the Gauss points)
    n_cells: tuple
    body_origin: np.ndarray  # (3,)
    body_extent: np.ndarray  # (3,)
    top_centre: np.ndarray  # (3,) initial position of the top-face centre
    time: np.ndarray  # (n,) pseudo-time at the end of each increment
    prescribed_uz: np.ndarray  # (n,) prescribed top displacement (0 without a rigid body)
    reaction: np.ndarray  # (n, 3) force of the top constraint on the body [N]
    top_centre_displacement: np.ndarray  # (n, 3) [m]
    sigma_zz_mean: np.ndarray  # (n,) volume-weighted in the current configuration [Pa]
    sigma_zz_min: np.ndarray  # (n,)
    sigma_zz_max: np.ndarray  # (n,)
    residuals: list  # per increment: |R_free| per Newton iteration [N], iteration 0 first
    iterations: np.ndarray  # (n,) Newton iterations
    volume: np.ndarray  # (n,) current volume [m^3]
    notes: list = field(default_factory=list)
    gauss_points: np.ndarray = None  # (m, 3) initial positions of this rank's Gauss points
    gauss_volume: np.ndarray = None  # (m,) their reference volumes [m^3]
    sigma_zz_gauss: list = field(default_factory=list)  # per increment (m,) Cauchy sigma_zz [Pa]
    _displacements: list = field(default_factory=list, repr=False)  # dof arrays per increment
    _sampler: object = field(default=None, repr=False)

    @property
    def num_increments(self) -> int:
        return len(self.time)

    def sample(self, points, increment: int = -1) -> np.ndarray:
        """Displacement (m, 3) at initial positions ``points`` (m, 3) after ``increment``
        (default the last); NaN for points outside the body. Collective in parallel: every rank
        calls it with the same points and gets every value."""
        return self._sampler(np.asarray(points, dtype=float).reshape(-1, 3),
                             self._displacements[increment])

    def rows(self) -> list[dict]:
        """One dict per increment, for tables."""
        out = []
        for n in range(self.num_increments):
            out.append({
                "increment": n + 1, "time": float(self.time[n]),
                "prescribed_uz": float(self.prescribed_uz[n]),
                "reaction_x": float(self.reaction[n, 0]), "reaction_y": float(self.reaction[n, 1]),
                "reaction_z": float(self.reaction[n, 2]),
                "top_centre_uz": float(self.top_centre_displacement[n, 2]),
                "sigma_zz_mean": float(self.sigma_zz_mean[n]),
                "sigma_zz_min": float(self.sigma_zz_min[n]),
                "sigma_zz_max": float(self.sigma_zz_max[n]),
                "iterations": int(self.iterations[n]),
            })
        return out


# ------------------------------------------------------------------------------------ sampling
def _make_sampler(mesh, V):
    tdim = mesh.topology.dim
    tree = dolfinx.geometry.BoundingBoxTree(mesh, tdim)
    u = dolfinx.fem.Function(V)
    comm = mesh.comm

    def sample(points: np.ndarray, values: np.ndarray) -> np.ndarray:
        u.x.array[:] = values
        cand = dolfinx.geometry.compute_collisions(tree, points)
        hits = dolfinx.geometry.compute_colliding_cells(mesh, cand, points)
        out = np.zeros((len(points), 3))
        found = np.zeros(len(points))
        idx, cells = [], []
        for i in range(len(points)):
            c = hits.links(i)
            if len(c):
                idx.append(i)
                cells.append(c[0])
        if idx:
            out[idx] = u.eval(points[idx], np.asarray(cells, dtype=np.int32))
            found[idx] = 1.0
        if comm.size > 1:
            out = comm.allreduce(out * found[:, None], op=MPI.SUM)
            found = comm.allreduce(found, op=MPI.SUM)
            out = out / np.maximum(found, 1.0)[:, None]
        out[found == 0] = np.nan
        return out

    return sample


# ------------------------------------------------------------------------------------ solver
@dataclass
class _Loads:
    """The twin's dead loads, ramped by the pseudo-time t: prescribed top displacement,
    body force and traction (dolfinx Constants, set per increment, so the compiled forms do not
    depend on their values and come from the JIT cache)."""

    bcs: list
    prescribed_dofs: np.ndarray  # dofs of V under the rigid body's flat face (z components)
    gz: object  # Constant: the prescribed z displacement [m]
    uz_total: float = 0.0
    body_force: object = None  # Constant (3,) [N/m^3] or None
    b_total: np.ndarray | None = None
    t_vec: object = None  # Constant (3,) [Pa] or None
    t_total: np.ndarray | None = None
    ds: object = None  # the traction face's measure
    face_marker: object = None  # (axis, side) -> the marker of that face of the body

    def ramp(self, t: float) -> None:
        self.gz.value = t * self.uz_total
        if self.body_force is not None:
            self.body_force.value = t * self.b_total
        if self.t_vec is not None:
            self.t_vec.value = t * self.t_total


def solve_reference(config: dict, n_cells=None, increments=None, comm=MPI.COMM_WORLD, *,
                    path: str | None = None, gravity=None, traction=None,
                    linear_solver: str = "auto") -> ReferenceResult:
    """Solve the FEM twin of ``config`` (from :func:`mpmx.config.load_config`, or an input path).

    ``n_cells``: cells per axis (three ints) or along the body's longest edge (one int, the
    others in proportion); default the body extent over ``Mesh."dx refined"``.
    ``increments``: load increments (default ``Solver."number of increments"``).
    ``path``: ``"ufl"`` or ``"quadrature"`` to override the material's default (the neo-Hookean
    model can run either way, which cross-checks the quadrature pipeline; Hencky needs
    ``"quadrature"``). ``gravity``: a gravity vector [m/s^2] overriding the config's; the body
    force is density * gravity with ``density`` from the layer's properties (default 0).
    ``traction``: ``(plane, vector)``, e.g. ``("pos z-plane", (0, 0, -1e4))``, a nominal dead
    traction [Pa] on that face of the body. All loads are ramped with the pseudo-time.
    """
    if not isinstance(config, dict):  # a path to an input file
        from mpmx.config import load_config

        config = load_config(config)
    check_twin_input(config)
    solver_block = config.get("Solver", {})
    if traction is None and solver_block.get("traction plane", "none") != "none":
        traction = (solver_block["traction plane"], tuple(solver_block[f"traction {a}"] for a in "xyz"))
    notes: list[str] = []
    dist = config["Initial GIMP distribution"]
    origin = np.array([dist[f"Initial GIMP distribution origin {a}"] for a in "xyz"], dtype=float)
    extent = np.array([dist[f"Initial GIMP distribution {a}"] for a in "xyz"], dtype=float)
    n = cells_per_axis(extent, float(config["Mesh"]["dx refined"]), n_cells)
    n_inc = int(increments if increments is not None else config["Solver"]["number of increments"])
    if n_inc < 1:
        raise ValueError("increments must be at least 1")
    layers = config["Material"]["layers"]
    if len(layers) != 1:
        raise InputError("Material.layers: the FEM twin supports one layer")
    model, kernel, default_path, kind = material_from_layer(layers[0])
    path = path or default_path
    if path not in ("ufl", "quadrature"):
        raise ValueError(f"path must be 'ufl' or 'quadrature', got {path!r}")
    if path == "ufl" and not isinstance(model, NeoHookean):
        raise ValueError(f"material {kind!r} cannot be written in UFL; use path='quadrature'")

    mesh = dolfinx.mesh.create_box(comm, [origin, origin + extent], n,
                                   dolfinx.mesh.CellType.hexahedron)
    V = dolfinx.fem.VectorFunctionSpace(mesh, ("Lagrange", 1))
    u = dolfinx.fem.Function(V)
    loads = _constraints(config, mesh, V, origin, extent, notes)
    density = float(layers[0]["assigned material properties"].get("density", 0.0))
    _dead_loads(loads, config, mesh, origin, extent, density, gravity, traction, notes)
    dx = forms.measure(mesh)
    update = None
    if path == "ufl":
        lam_, mu_ = model.lame
        mu_c = dolfinx.fem.Constant(mesh, PETSc.ScalarType(mu_))
        lam_c = dolfinx.fem.Constant(mesh, PETSc.ScalarType(lam_))
        R, Jac = forms.neohookean_forms(u, mu_c, lam_c, loads.body_force, loads.t_vec, loads.ds, dx)
    else:
        R, Jac, update = quadrature_material(u, model, kernel, loads.body_force, loads.t_vec,
                                             loads.ds, dx)
    problem = MaterialProblem(R, u, loads.bcs, Jac, update=update)
    solver = _newton_solver(comm, problem, config["Solver"], model.E * float(np.prod(np.sort(extent)[1:])),
                            linear_solver)
    gauss = _GaussPoints(mesh, u)
    top_centre = np.array([origin[0] + extent[0] / 2, origin[1] + extent[1] / 2,
                           origin[2] + extent[2]])
    sampler = _make_sampler(mesh, V)
    result = ReferenceResult(
        material=kind, path=path, n_cells=tuple(n), body_origin=origin, body_extent=extent,
        top_centre=top_centre, time=np.zeros(n_inc), prescribed_uz=np.zeros(n_inc),
        reaction=np.zeros((n_inc, 3)), top_centre_displacement=np.zeros((n_inc, 3)),
        sigma_zz_mean=np.zeros(n_inc), sigma_zz_min=np.zeros(n_inc), sigma_zz_max=np.zeros(n_inc),
        residuals=[], iterations=np.zeros(n_inc, dtype=int), volume=np.zeros(n_inc),
        notes=notes, gauss_points=gauss.X, gauss_volume=gauss.dV, _sampler=sampler)
    residual_form = dolfinx.fem.form(R)
    # locate_dofs_topological on V.sub(c) returns dofs of V (bs * block + c); keep the owned ones
    n_owned = V.dofmap.index_map.size_local * V.dofmap.index_map_bs
    owned_prescribed = loads.prescribed_dofs[loads.prescribed_dofs < n_owned]
    for k in range(n_inc):
        t = (k + 1) / n_inc
        loads.ramp(t)
        its = _solve_increment(solver, problem, u, loads.bcs, update, k, t)
        reaction_z = _reaction(comm, residual_form, owned_prescribed)
        _record(result, k, t, t * loads.uz_total, reaction_z, its, problem.history, gauss,
                model, kernel, u, sampler)
    return result


def _constraints(config: dict, mesh, V, origin: np.ndarray, extent: np.ndarray,
                 notes: list) -> _Loads:
    """The twin's Dirichlet conditions: the prescribed z displacement of the top-face nodes
    under the rigid body's flat face, the rollers and clamps of the faces of the body that lie
    on a constrained mesh plane, and the fixed ``"<a> dof"`` components; in ``_Loads`` with the
    prescribed displacement's Constant (loads not yet set)."""
    mesh_cfg = config["Mesh"]
    tdim, fdim = mesh.topology.dim, mesh.topology.dim - 1
    tol_x = 1e-8 * float(extent.max())
    m_origin = np.array([mesh_cfg.get(f"domain origin {a}", 0.0) for a in "xyz"], dtype=float)
    m_size = np.array([mesh_cfg[f"domain size {a}"] for a in "xyz"], dtype=float)

    def face_marker(axis, side):
        c = origin[axis] + side * extent[axis]
        return lambda x: np.abs(x[axis] - c) < tol_x

    top_z = origin[2] + extent[2]
    loads = _Loads(bcs=[], prescribed_dofs=np.zeros(0, dtype=np.int32),
                   gz=dolfinx.fem.Constant(mesh, PETSc.ScalarType(0.0)), face_marker=face_marker)
    if config.get("Rigid body") is not None:
        tris, disp, tol_rb = flat_bottom_footprint(config, top_z)
        loads.uz_total = float(disp[2])
        if disp[0] != 0.0 or disp[1] != 0.0:
            notes.append("rigid body x/y displacement ignored (frictionless flat face)")
        xy_tol = max(tol_rb, tol_x)
        verts = dolfinx.mesh.locate_entities_boundary(
            mesh, 0, lambda x: (np.abs(x[2] - top_z) < tol_x) & in_triangles(x[:2].T, tris, xy_tol))
        if mesh.comm.allreduce(len(verts), op=MPI.SUM) == 0:
            raise InputError("Rigid body: its flat face does not cover any node of the body's top")
        loads.prescribed_dofs = dolfinx.fem.locate_dofs_topological(V.sub(2), 0, verts)
        loads.bcs.append(dolfinx.fem.dirichletbc(loads.gz, loads.prescribed_dofs, V.sub(2)))
    prescribed = loads.prescribed_dofs

    def without_prescribed(c, dofs, what):
        if c == 2 and np.intersect1d(dofs, prescribed).size:
            notes.append(f"{what}: the prescribed top displacement takes precedence")
            return np.setdiff1d(dofs, prescribed).astype(np.int32)
        return dofs

    bc_cfg = config.get("Boundary conditions") or {}
    zero = PETSc.ScalarType(0.0)
    gap_tol = PLANE_GAP * float(mesh_cfg["dx refined"])
    for plane, (axis, side) in PLANES.items():
        bc_kind = bc_cfg.get(plane, "free")
        if bc_kind not in ("roller", "fixed"):
            continue
        gap = abs(m_origin[axis] + side * m_size[axis] - (origin[axis] + side * extent[axis]))
        if gap > max(gap_tol, tol_x):
            notes.append(f"{plane} {bc_kind} skipped: the body's face is not on the mesh plane")
            continue
        if gap > tol_x:
            notes.append(f"{plane} {bc_kind}: the body's face is {gap:.3g} m from the mesh plane "
                         f"(within {PLANE_GAP:g} cells): taken as on it")
        facets = dolfinx.mesh.locate_entities_boundary(mesh, fdim, face_marker(axis, side))
        for c in ((axis,) if bc_kind == "roller" else (0, 1, 2)):
            dofs = dolfinx.fem.locate_dofs_topological(V.sub(c), fdim, facets)
            dofs = without_prescribed(c, dofs, f"{plane} {bc_kind}")
            loads.bcs.append(dolfinx.fem.dirichletbc(zero, dofs, V.sub(c)))
    for c, a in enumerate("xyz"):
        if bc_cfg.get(f"{a} dof", "free") == "fixed":
            cmap = mesh.topology.index_map(tdim)
            cells = np.arange(cmap.size_local + cmap.num_ghosts, dtype=np.int32)
            dofs = dolfinx.fem.locate_dofs_topological(V.sub(c), tdim, cells)
            dofs = without_prescribed(c, dofs, "z dof fixed")
            loads.bcs.append(dolfinx.fem.dirichletbc(zero, dofs, V.sub(c)))
    return loads


def _dead_loads(loads: _Loads, config: dict, mesh, origin: np.ndarray, extent: np.ndarray,
                density: float, gravity, traction, notes: list) -> None:
    """Into ``loads``: the body force density * g (``gravity``, else the config's) and the
    nominal traction ``(plane, vector)`` on that face of the body, as Constants set to zero."""
    g = gravity_vector(config, gravity)
    if g is not None and density != 0.0:
        loads.b_total = density * g
        loads.body_force = dolfinx.fem.Constant(mesh, np.zeros(3, dtype=PETSc.ScalarType))
    elif g is not None:
        notes.append("gravity given but the layer has no density: no body force")
    if traction is None:
        return
    plane, value = traction
    if plane not in PLANES:
        raise ValueError(f"traction plane {plane!r} is not one of {sorted(PLANES)}")
    fdim = mesh.topology.dim - 1
    facets = dolfinx.mesh.locate_entities_boundary(mesh, fdim, loads.face_marker(*PLANES[plane]))
    tags = dolfinx.mesh.meshtags(mesh, fdim, np.sort(facets).astype(np.int32),
                                 np.ones(len(facets), dtype=np.int32))
    loads.ds = ufl.Measure("ds", domain=mesh, subdomain_data=tags, subdomain_id=1,
                           metadata=forms.QUADRATURE_METADATA)
    loads.t_total = np.asarray(value, dtype=float).reshape(3)
    loads.t_vec = dolfinx.fem.Constant(mesh, np.zeros(3, dtype=PETSc.ScalarType))


def _newton_solver(comm, problem, solver_cfg: dict, force_scale: float, linear_solver: str):
    """dolfinx's Newton solver on ``problem``: the residual criterion at the input's tolerance
    (absolute 1e-14 of ``force_scale`` [N]), its iteration cap, LU (MUMPS when PETSc has it)."""
    solver = dolfinx.nls.petsc.NewtonSolver(comm, problem)
    solver.convergence_criterion = "residual"
    solver.rtol = float(solver_cfg.get("tolerance", 1e-9))
    solver.atol = 1e-14 * force_scale
    solver.max_it = int(solver_cfg.get("max iterations", 20))
    solver.error_on_nonconvergence = True
    solver.report = False
    ksp = solver.krylov_solver
    ksp.setType("preonly")
    pc = ksp.getPC()
    pc.setType("lu")
    if linear_solver in ("auto", "mumps") and PETSc.Sys.hasExternalPackage("mumps"):
        pc.setFactorSolverType("mumps")
    return solver


class _GaussPoints:
    """The owned cells' Gauss points: initial positions ``X`` (m, 3), reference volumes ``dV``
    (m,) [m^3] and the deformation gradient there (``F()``, (m, 3, 3))."""

    def __init__(self, mesh, u):
        pts, wts = basix.make_quadrature(basix.CellType.hexahedron, forms.QUADRATURE_DEGREE)
        cmap = mesh.topology.index_map(mesh.topology.dim)
        self.cells = np.arange(cmap.size_local, dtype=np.int32)
        self._F = dolfinx.fem.Expression(forms.deformation_gradient(u), pts)
        detJ = dolfinx.fem.Expression(abs(ufl.JacobianDeterminant(mesh)), pts).eval(self.cells)
        self.dV = (detJ * wts[None, :]).ravel()
        X = dolfinx.fem.Expression(ufl.SpatialCoordinate(mesh), pts).eval(self.cells)
        self.X = X.reshape(-1, 3)  # (cell, point, component) row-major, as dV
        self.identity = np.broadcast_to(np.eye(3), (len(self.dV), 3, 3)).copy()

    def F(self) -> np.ndarray:
        return self._F.eval(self.cells).reshape(-1, 3, 3)


def _solve_increment(solver, problem, u, bcs, update, k: int, t: float) -> int:
    """Newton on increment ``k`` (pseudo-time ``t``) from the new boundary values written into
    ``u`` (the Dirichlet rows of the residual are then zero); its iterations."""
    dolfinx.fem.petsc.set_bc(u.vector, bcs)
    u.x.scatter_forward()
    problem.history = []
    try:
        its, converged = solver.solve(u)
    except (RuntimeError, StepFailure) as exc:
        raise SolverError(f"FEM twin: increment {k + 1} (t = {t:.5g}) did not converge: {exc}") \
            from None
    if not converged:
        raise SolverError(f"FEM twin: increment {k + 1} (t = {t:.5g}) did not converge")
    if update is not None:
        update()  # the stress of the converged u (the solver's last form() call)
    return its


def _reaction(comm, residual_form, owned_prescribed: np.ndarray) -> float:
    """The z force [N] of the top constraint on the body: the unconstrained residual summed
    over the dofs the rigid body prescribes."""
    b = dolfinx.fem.petsc.assemble_vector(residual_form)
    b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
    rz = float(np.sum(b.array[owned_prescribed]))
    b.destroy()
    return comm.allreduce(rz, op=MPI.SUM)


def _record(result: ReferenceResult, k: int, t: float, uz: float, reaction_z: float, its: int,
            residuals: list, gauss: _GaussPoints, model, kernel, u, sampler) -> None:
    """Increment ``k``'s row of ``result``: the Cauchy sigma_zz at the Gauss points from mpmx's
    ``kernel`` (its volume-weighted mean over the current volume, min and max), the reaction,
    the top-centre displacement and the Newton history."""
    comm = u.function_space.mesh.comm
    Fg = gauss.F()
    Jg = np.linalg.det(Fg)
    _, tau, sigma, _ = kernel(model, Fg, gauss.identity[: len(Fg)], Jg, tangent=False)
    s_sum = comm.allreduce(float(np.sum(tau[:, 2, 2] * gauss.dV)), op=MPI.SUM)  # int sigma dv
    v_sum = comm.allreduce(float(np.sum(Jg * gauss.dV)), op=MPI.SUM)
    szz = sigma[:, 2, 2]
    result.time[k] = t
    result.prescribed_uz[k] = uz
    result.reaction[k] = (0.0, 0.0, reaction_z)
    result.sigma_zz_mean[k] = s_sum / v_sum
    result.sigma_zz_min[k] = comm.allreduce(float(szz.min()) if len(szz) else np.inf, op=MPI.MIN)
    result.sigma_zz_max[k] = comm.allreduce(float(szz.max()) if len(szz) else -np.inf, op=MPI.MAX)
    result.volume[k] = v_sum
    result.sigma_zz_gauss.append(szz.copy())
    result.iterations[k] = its
    result.residuals.append(list(residuals))
    result._displacements.append(u.x.array.copy())
    result.top_centre_displacement[k] = sampler(result.top_centre[None], u.x.array)[0]
