"""The quadrature path of the FEM twins (:mod:`mpmx.fem.reference`, :mod:`mpmx.fem.indentation`):
a material that UFL cannot write (Hencky) enters the forms as its first Piola stress and tangent
in quadrature spaces, filled at the Gauss points by mpmx's own kernel before every assembly."""
from __future__ import annotations

import numpy as np

import basix
import dolfinx
import dolfinx.fem
import dolfinx.fem.petsc

from mpmx.errors import StepFailure
from mpmx.forms import reference as forms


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


class MaterialProblem(dolfinx.fem.petsc.NonlinearProblem):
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
