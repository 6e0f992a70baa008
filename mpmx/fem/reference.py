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
from mpmx.forms import reference as forms
from mpmx.materials.hencky import Hencky, hencky_update
from mpmx.materials.neohookean import NeoHookean, neohookean_update

for _name in ("ffcx", "UFL", "FFCX", "dolfinx"):
    logging.getLogger(_name).setLevel(logging.WARNING)

#: material "type" -> (model class, kernel, default path)
MATERIALS = {
    "Elastic": (Hencky, hencky_update, "quadrature"),
    "Hencky": (Hencky, hencky_update, "quadrature"),
    "NeoHookean": (NeoHookean, neohookean_update, "ufl"),
}

#: ``"neg x-plane"`` etc. -> (axis, side): side 0 the minimum face, 1 the maximum face
PLANES = {f"{s} {a}-plane": (i, j) for i, a in enumerate("xyz") for j, s in enumerate(("neg", "pos"))}

#: a body face closer than this many cells (``Mesh."dx refined"``) to a constrained mesh plane
#: is taken to lie on it
PLANE_GAP = 1e-2


# ------------------------------------------------------------------------------------ kernels
def piola_and_tangent(F: np.ndarray, tau: np.ndarray, A: np.ndarray):
    """First Piola stress and its derivative from a spatial kernel's output.

    ``F`` (N, 3, 3), ``tau`` (N, 3, 3) Kirchhoff stress, ``A`` (N, 3, 3, 3, 3) = d tau / d grad_x du
    (perturbation F -> (I + H) F, so dF = H F). Returns ``P`` (N, 3, 3) = tau F^-T and
    ``dPdF`` (N, 3, 3, 3, 3) with

        dP_iJ / dF_kL = (A_ijkl - tau_il delta_jk) F^-1_Jj F^-1_Ll

    (from dP = dtau F^-T + tau dF^-T, dtau = A : (dF F^-1), dF^-T = -F^-T dF^T F^-T).
    """
    Finv = np.linalg.inv(F)
    P = tau @ Finv.transpose(0, 2, 1)
    a = A - np.einsum("nil,jk->nijkl", tau, np.eye(3))
    dPdF = np.einsum("nijkl,nJj,nLl->niJkL", a, Finv, Finv, optimize=True)
    return P, dPdF


def material_from_layer(layer: dict):
    """(model, kernel, default path, type name) of a ``Material.layers[i]`` entry."""
    kind = layer.get("type", "Elastic")
    if kind not in MATERIALS:
        raise InputError(f"Material.layers[0].type: the FEM twin has no model {kind!r}; "
                         f"known: {', '.join(sorted(MATERIALS))}")
    cls, kernel, path = MATERIALS[kind]
    props = layer["assigned material properties"]
    return cls(E=float(props["E"]), nu=float(props["nu"])), kernel, path, kind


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


# ------------------------------------------------------------------------------------ helpers
def _cells_per_axis(extent: np.ndarray, dx: float, n_cells) -> list[int]:
    if n_cells is None:
        return [max(1, int(round(e / dx))) for e in extent]
    if np.isscalar(n_cells):
        longest = float(np.max(extent))
        return [max(1, int(round(int(n_cells) * e / longest))) for e in extent]
    n = [int(k) for k in n_cells]
    if len(n) != 3 or min(n) < 1:
        raise ValueError(f"n_cells must be an int or three positive ints, got {n_cells!r}")
    return n


def _gravity(config: dict, gravity):
    """Gravity vector [m/s^2]: the ``gravity`` argument, else a top-level ``"gravity"`` entry of
    the config (a 3-list or a dict with x/y/z or "gravity x/y/z" keys), else none."""
    if gravity is None and any(config.get("Solver", {}).get(f"gravity {a}", 0.0) for a in "xyz"):
        gravity = [config["Solver"][f"gravity {a}"] for a in "xyz"]
    g = gravity if gravity is not None else config.get("gravity", config.get("Gravity"))
    if g is None:
        return None
    if isinstance(g, dict):
        g = [g.get(a, g.get(f"gravity {a}", 0.0)) for a in "xyz"]
    g = np.asarray(g, dtype=float).reshape(3)
    return g if np.any(g != 0.0) else None


def _flat_bottom_footprint(config: dict, top_z: float):
    """Triangles (k, 3, 2) in x-y of the rigid body's flat lowest face, placed as mpmx places it
    (lowest point on the body's top, x and y as in the file)."""
    from mpmx.contact.rigid import RigidBody

    rb = config["Rigid body"]
    disp = [rb.get(f"prescribed displacement {a}", 0.0) for a in "xyz"]
    body = RigidBody.from_block(rb, top_z)
    V, T = body.vertices, body.faces
    tri = V[T]  # (nf, 3, 3)
    span = float(np.ptp(V, axis=0).max())
    zmin = float(V[:, 2].min())
    tol = 1e-6 * span
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    nn = np.linalg.norm(normals, axis=1)
    keep = (np.all(np.abs(tri[:, :, 2] - zmin) < tol, axis=1) & (nn > 0)
            & (normals[:, 2] < -0.999999 * nn))
    if not keep.any():
        raise InputError("Rigid body.geometry: the FEM twin needs a rigid body whose lowest part is "
                         "a flat face (normal -z); this one has none")
    return tri[keep][:, :, :2], np.asarray(disp, dtype=float), tol


def _in_triangles(xy: np.ndarray, tris: np.ndarray, tol: float) -> np.ndarray:
    """(m,) bool: points ``xy`` (m, 2) inside (or within ``tol`` of) any triangle (k, 3, 2)."""
    inside = np.zeros(len(xy), dtype=bool)
    for a, b, c in tris:
        m = np.array([[b[0] - a[0], c[0] - a[0]], [b[1] - a[1], c[1] - a[1]]])
        lam = np.linalg.solve(m, (xy - a).T).T  # barycentric (l1, l2)
        scale = tol / max(np.linalg.norm(b - a), np.linalg.norm(c - a), 1e-300)
        inside |= (lam[:, 0] >= -scale) & (lam[:, 1] >= -scale) & (lam.sum(axis=1) <= 1 + 2 * scale)
    return inside


def quadrature_material(u, model, kernel, body_force=None, traction=None, ds=None, dx=None):
    """The quadrature path of a material UFL cannot write: ``(R, Jac, update)``, the residual
    and Jacobian of :func:`mpmx.forms.reference.quadrature_forms` and ``update()``, which fills
    their first Piola stress and tangent at the Gauss points of every local cell from ``u``
    with mpmx's ``kernel`` (e.g. :func:`mpmx.materials.hencky.hencky_update`) for ``model``;
    raises :class:`~mpmx.errors.StepFailure` on an inverted Gauss point. Loads as in
    :func:`~mpmx.forms.reference.external_work`."""
    mesh = u.function_space.mesh
    pts, _ = basix.make_quadrature(basix.CellType.hexahedron, forms.QUADRATURE_DEGREE)
    cmap = mesh.topology.index_map(mesh.topology.dim)
    n_cells, npts = cmap.size_local + cmap.num_ghosts, len(pts)
    cells = np.arange(n_cells, dtype=np.int32)
    F_expr = dolfinx.fem.Expression(forms.deformation_gradient(u), pts)
    identity = np.broadcast_to(np.eye(3), (n_cells * npts, 3, 3)).copy()
    eP, eC, _ = forms.quadrature_elements(mesh.ufl_cell())
    VP, VC = dolfinx.fem.FunctionSpace(mesh, eP), dolfinx.fem.FunctionSpace(mesh, eC)
    P_q, C_q = dolfinx.fem.Function(VP), dolfinx.fem.Function(VC)
    order_P = VP.dofmap.list.array.reshape(n_cells, npts).ravel()
    order_C = VC.dofmap.list.array.reshape(n_cells, npts).ravel()
    R, Jac = forms.quadrature_forms(u, P_q, C_q, body_force, traction, ds, dx)

    def update():
        Fg = F_expr.eval(cells).reshape(-1, 3, 3)
        Jg = np.linalg.det(Fg)
        if np.any(Jg <= 0.0):
            raise StepFailure("inverted element (det F <= 0 at a Gauss point)")
        _, tau, _, A = kernel(model, Fg, identity, Jg, tangent=True)
        P, dPdF = piola_and_tangent(Fg, tau, A)
        P_q.x.array.reshape(-1, 9)[order_P] = P.reshape(-1, 9)
        C_q.x.array.reshape(-1, 81)[order_C] = dPdF.reshape(-1, 81)

    return R, Jac, update


class _Problem(dolfinx.fem.petsc.NonlinearProblem):
    """NonlinearProblem with a material update before every assembly and a residual history."""

    def __init__(self, R, u, bcs, J, update=None):
        super().__init__(R, u, bcs, J)
        self._update = update
        self.history = []

    def form(self, x):
        super().form(x)
        if self._update is not None:
            self._update()

    def F(self, x, b):
        super().F(x, b)  # Dirichlet rows hold x - g = 0: the norm is that of the free rows
        self.history.append(b.norm())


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
    if len(config["Material"]["layers"]) > 1:
        raise InputError("Material.layers: the FEM twin takes one layer; this input has "
                         f"{len(config['Material']['layers'])}")
    for key, why in (("Rigid bodies", "one 'Rigid body'"), ("Stages", "one stage")):
        if config.get(key) is not None:
            raise InputError(f"{key}: the FEM twin takes {why}; compare a simpler input")
    rb = config.get("Rigid body")
    if rb is not None and (rb.get("friction coefficient", 0.0) > 0 or rb.get("placement", "on top") != "on top"):
        raise InputError("Rigid body: the FEM twin takes a frictionless body placed 'on top'")
    if rb is not None and (any(rb.get(f"prescribed rotation {a}", 0.0) != 0.0 for a in "xyz") or any(
            rb.get(k, "prescribed") != "prescribed" for k in [f"{a} dof" for a in "xyz"]
            + [f"{a} rotation dof" for a in "xyz"])):
        raise InputError("Rigid body: the FEM twin takes a body that translates on its prescribed "
                         "path (no rotation, no free or fixed dof)")
    if config.get("Solver", {}).get("solve type", "static") != "static":
        raise InputError("Solver.solve type: the FEM twin is quasi-static; compare a static input")
    if config.get("Solver", {}).get("initial stress", "none") != "none":
        raise InputError("Solver.initial stress: the FEM twin starts stress free")
    solver_block = config.get("Solver", {})
    if traction is None and solver_block.get("traction plane", "none") != "none":
        traction = (solver_block["traction plane"], tuple(solver_block[f"traction {a}"] for a in "xyz"))
    notes: list[str] = []
    mesh_cfg = config["Mesh"]
    dist = config["Initial GIMP distribution"]
    solver_cfg = config["Solver"]
    origin = np.array([dist[f"Initial GIMP distribution origin {a}"] for a in "xyz"], dtype=float)
    extent = np.array([dist[f"Initial GIMP distribution {a}"] for a in "xyz"], dtype=float)
    m_origin = np.array([mesh_cfg.get(f"domain origin {a}", 0.0) for a in "xyz"], dtype=float)
    m_size = np.array([mesh_cfg[f"domain size {a}"] for a in "xyz"], dtype=float)
    n = _cells_per_axis(extent, float(mesh_cfg["dx refined"]), n_cells)
    n_inc = int(increments if increments is not None else solver_cfg["number of increments"])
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
    lam_, mu_ = model.lame
    density = float(layers[0]["assigned material properties"].get("density", 0.0))

    # ---- mesh and space
    mesh = dolfinx.mesh.create_box(comm, [origin, origin + extent], n,
                                   dolfinx.mesh.CellType.hexahedron)
    tdim, fdim = mesh.topology.dim, mesh.topology.dim - 1
    V = dolfinx.fem.VectorFunctionSpace(mesh, ("Lagrange", 1))
    bs = V.dofmap.index_map_bs
    n_owned = V.dofmap.index_map.size_local * bs
    u = dolfinx.fem.Function(V)
    dx = forms.measure(mesh)
    tol_x = 1e-8 * float(extent.max())

    # ---- constraints
    def face_marker(axis, side):
        c = origin[axis] + side * extent[axis]
        return lambda x: np.abs(x[axis] - c) < tol_x

    top_z = origin[2] + extent[2]
    prescribed_dofs = np.zeros(0, dtype=np.int32)
    uz_total = 0.0
    gz = dolfinx.fem.Constant(mesh, PETSc.ScalarType(0.0))
    bcs = []
    if config.get("Rigid body") is not None:
        tris, disp, tol_rb = _flat_bottom_footprint(config, top_z)
        uz_total = float(disp[2])
        if disp[0] != 0.0 or disp[1] != 0.0:
            notes.append("rigid body x/y displacement ignored (frictionless flat face)")
        xy_tol = max(tol_rb, tol_x)
        verts = dolfinx.mesh.locate_entities_boundary(
            mesh, 0, lambda x: (np.abs(x[2] - top_z) < tol_x) & _in_triangles(x[:2].T, tris, xy_tol))
        if comm.allreduce(len(verts), op=MPI.SUM) == 0:
            raise InputError("Rigid body: its flat face does not cover any node of the body's top")
        prescribed_dofs = dolfinx.fem.locate_dofs_topological(V.sub(2), 0, verts)
        bcs.append(dolfinx.fem.dirichletbc(gz, prescribed_dofs, V.sub(2)))

    bc_cfg = config.get("Boundary conditions") or {}
    zero = PETSc.ScalarType(0.0)
    gap_tol = PLANE_GAP * float(mesh_cfg["dx refined"])
    for plane, (axis, side) in PLANES.items():
        bc_kind = bc_cfg.get(plane, "free")
        if bc_kind not in ("roller", "fixed"):
            continue
        plane_coord = m_origin[axis] + side * m_size[axis]
        face_coord = origin[axis] + side * extent[axis]
        gap = abs(plane_coord - face_coord)
        if gap > max(gap_tol, tol_x):
            notes.append(f"{plane} {bc_kind} skipped: the body's face is not on the mesh plane")
            continue
        if gap > tol_x:
            notes.append(f"{plane} {bc_kind}: the body's face is {gap:.3g} m from the mesh plane "
                         f"(within {PLANE_GAP:g} cells): taken as on it")
        facets = dolfinx.mesh.locate_entities_boundary(mesh, fdim, face_marker(axis, side))
        for c in ((axis,) if bc_kind == "roller" else (0, 1, 2)):
            dofs = dolfinx.fem.locate_dofs_topological(V.sub(c), fdim, facets)
            if c == 2 and np.intersect1d(dofs, prescribed_dofs).size:
                dofs = np.setdiff1d(dofs, prescribed_dofs).astype(np.int32)
                notes.append(f"{plane} {bc_kind}: the prescribed top displacement takes precedence")
            bcs.append(dolfinx.fem.dirichletbc(zero, dofs, V.sub(c)))
    for c, a in enumerate("xyz"):
        if bc_cfg.get(f"{a} dof", "free") == "fixed":
            cells = np.arange(mesh.topology.index_map(tdim).size_local
                              + mesh.topology.index_map(tdim).num_ghosts, dtype=np.int32)
            dofs = dolfinx.fem.locate_dofs_topological(V.sub(c), tdim, cells)
            if c == 2 and np.intersect1d(dofs, prescribed_dofs).size:
                dofs = np.setdiff1d(dofs, prescribed_dofs).astype(np.int32)
                notes.append("z dof fixed: the prescribed top displacement takes precedence")
            bcs.append(dolfinx.fem.dirichletbc(zero, dofs, V.sub(c)))

    # ---- loads (dead, ramped by t)
    # the load values are Constants (set per increment), so the compiled forms do not depend on
    # them and are reused from the JIT cache
    g = _gravity(config, gravity)
    body_force, b_total = None, None
    if g is not None and density != 0.0:
        b_total = density * g
        body_force = dolfinx.fem.Constant(mesh, np.zeros(3, dtype=PETSc.ScalarType))
    elif g is not None:
        notes.append("gravity given but the layer has no density: no body force")
    t_vec, ds = None, None
    if traction is not None:
        plane, value = traction
        if plane not in PLANES:
            raise ValueError(f"traction plane {plane!r} is not one of {sorted(PLANES)}")
        facets = dolfinx.mesh.locate_entities_boundary(mesh, fdim, face_marker(*PLANES[plane]))
        tags = dolfinx.mesh.meshtags(mesh, fdim, np.sort(facets).astype(np.int32),
                                     np.ones(len(facets), dtype=np.int32))
        ds = ufl.Measure("ds", domain=mesh, subdomain_data=tags, subdomain_id=1,
                         metadata=forms.QUADRATURE_METADATA)
        t_total = np.asarray(value, dtype=float).reshape(3)
        t_vec = dolfinx.fem.Constant(mesh, np.zeros(3, dtype=PETSc.ScalarType))

    # ---- forms and the Gauss-point machinery
    pts, wts = basix.make_quadrature(basix.CellType.hexahedron, forms.QUADRATURE_DEGREE)
    cmap = mesh.topology.index_map(tdim)
    n_local_cells = cmap.size_local + cmap.num_ghosts
    all_cells = np.arange(n_local_cells, dtype=np.int32)
    owned_cells = all_cells[: cmap.size_local]
    npts = len(wts)
    F_expr = dolfinx.fem.Expression(forms.deformation_gradient(u), pts)
    detJ = dolfinx.fem.Expression(abs(ufl.JacobianDeterminant(mesh)), pts).eval(owned_cells)
    dV = (detJ * wts[None, :]).ravel()  # reference volume per owned Gauss point
    X_gauss = dolfinx.fem.Expression(ufl.SpatialCoordinate(mesh), pts).eval(owned_cells)
    X_gauss = X_gauss.reshape(-1, 3)  # (cell, point, component) row-major, as dV
    I_all = np.broadcast_to(np.eye(3), (n_local_cells * npts, 3, 3)).copy()

    update = None
    if path == "ufl":
        mu_c = dolfinx.fem.Constant(mesh, PETSc.ScalarType(mu_))
        lam_c = dolfinx.fem.Constant(mesh, PETSc.ScalarType(lam_))
        R, Jac = forms.neohookean_forms(u, mu_c, lam_c, body_force, t_vec, ds, dx)
    else:
        R, Jac, update = quadrature_material(u, model, kernel, body_force, t_vec, ds, dx)

    problem = _Problem(R, u, bcs, Jac, update=update)
    solver = dolfinx.nls.petsc.NewtonSolver(comm, problem)
    solver.convergence_criterion = "residual"
    solver.rtol = float(solver_cfg.get("tolerance", 1e-9))
    force_scale = model.E * float(np.prod(np.sort(extent)[1:]))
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

    residual_form = dolfinx.fem.form(R)
    # locate_dofs_topological on V.sub(c) returns dofs of V (bs * block + c); keep the owned ones
    owned_prescribed = prescribed_dofs[prescribed_dofs < n_owned]
    top_centre = np.array([origin[0] + extent[0] / 2, origin[1] + extent[1] / 2, top_z])
    sampler = _make_sampler(mesh, V)

    result = ReferenceResult(
        material=kind, path=path, n_cells=tuple(n), body_origin=origin, body_extent=extent,
        top_centre=top_centre, time=np.zeros(n_inc), prescribed_uz=np.zeros(n_inc),
        reaction=np.zeros((n_inc, 3)), top_centre_displacement=np.zeros((n_inc, 3)),
        sigma_zz_mean=np.zeros(n_inc), sigma_zz_min=np.zeros(n_inc), sigma_zz_max=np.zeros(n_inc),
        residuals=[], iterations=np.zeros(n_inc, dtype=int), volume=np.zeros(n_inc),
        notes=notes, gauss_points=X_gauss, gauss_volume=dV, _sampler=sampler)

    for k in range(n_inc):
        t = (k + 1) / n_inc
        gz.value = t * uz_total
        if body_force is not None:
            body_force.value = t * b_total
        if t_vec is not None:
            t_vec.value = t * t_total
        # start from the new boundary values: Dirichlet rows of the residual are then zero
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

        # reaction: the unconstrained residual at the dofs the rigid body prescribes
        b = dolfinx.fem.petsc.assemble_vector(residual_form)
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        rz = float(np.sum(b.array[owned_prescribed]))
        b.destroy()
        # Cauchy stress at the Gauss points of the owned cells, from mpmx's kernel
        Fg = F_expr.eval(owned_cells).reshape(-1, 3, 3)
        Jg = np.linalg.det(Fg)
        _, tau, sigma, _ = kernel(model, Fg, I_all[: len(Fg)], Jg, tangent=False)
        s_sum = comm.allreduce(float(np.sum(tau[:, 2, 2] * dV)), op=MPI.SUM)  # int sigma dv
        v_sum = comm.allreduce(float(np.sum(Jg * dV)), op=MPI.SUM)
        szz = sigma[:, 2, 2]
        result.time[k] = t
        result.prescribed_uz[k] = t * uz_total
        result.reaction[k] = (0.0, 0.0, comm.allreduce(rz, op=MPI.SUM))
        result.sigma_zz_mean[k] = s_sum / v_sum
        result.sigma_zz_min[k] = comm.allreduce(float(szz.min()) if len(szz) else np.inf, op=MPI.MIN)
        result.sigma_zz_max[k] = comm.allreduce(float(szz.max()) if len(szz) else -np.inf, op=MPI.MAX)
        result.volume[k] = v_sum
        result.sigma_zz_gauss.append(szz.copy())
        result.iterations[k] = its
        result.residuals.append(list(problem.history))
        result._displacements.append(u.x.array.copy())
        result.top_centre_displacement[k] = sampler(top_centre[None], u.x.array)[0]
    return result
