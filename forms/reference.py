"""UFL forms of the total-Lagrangian FEM twin (:mod:`mpmx.fem.reference`).

Unknown: the displacement u from the reference configuration, vector Q1 on hexahedra;
F = I + Grad u. Every integral uses the same 2x2x2 Gauss rule (``quadrature_degree`` 2,
``quadrature_scheme`` "default": the basix Gauss-Jacobi rule, 8 points on a hexahedron).

Which material uses which path:

* ``"NeoHookean"`` -- pure UFL (:func:`neohookean_forms`). The strain energy per reference volume

      psi(F) = mu/2 (I1 - 3) - mu ln J + lam/2 (ln J)^2,   I1 = tr(F^T F), J = det F,

  is the model of :mod:`mpmx.materials.neohookean` (tau = 2 (dpsi/db) b = mu (b - I) + lam ln J I);
  the residual is the Gateaux derivative of the potential energy and the Jacobian
  ``ufl.derivative`` of the residual, so FFCx writes both.
* ``"Elastic"`` (Hencky) and any model UFL cannot write (spectral logarithms, later return
  mappings) -- quadrature-space coefficients (:func:`quadrature_forms`): the first Piola stress
  P (3x3) and its tangent dP/dF (81 components, stored as a length-81 vector; basix 0.5 has no
  rank-4 blocked element) live in "Quadrature" spaces of the same degree, and mpmx's own kernel
  fills them at the Gauss points each Newton iteration (:mod:`mpmx.fem.reference`):
  hencky_update(dF = F, be_n = I) gives tau and A = d tau / d grad_x du, then
  P = tau F^-T and dP_iJ/dF_kL = (A_ijkl - tau_il delta_jk) F^-1_Jj F^-1_Ll.

External loads, both dead loads in the reference configuration: a body force per reference
volume ``body_force`` = rho_0 g [N/m^3] over the body, and a nominal traction ``traction``
[N/m^2 of reference area] on the facets of ``ds`` (a tagged facet measure, e.g.
``ufl.ds(domain=mesh, subdomain_data=tags, subdomain_id=1)``).
"""
from __future__ import annotations

import ufl

#: Gauss rule of every integral: degree 2 on hexahedra = 2 x 2 x 2 points (also the rule of the
#: quadrature spaces, so a quadrature coefficient sits exactly on the integration points).
QUADRATURE_DEGREE = 2
QUADRATURE_METADATA = {"quadrature_degree": QUADRATURE_DEGREE, "quadrature_scheme": "default"}


def measure(mesh, degree: int = QUADRATURE_DEGREE):
    """Cell measure with the twin's Gauss rule."""
    return ufl.Measure("dx", domain=mesh,
                       metadata={"quadrature_degree": degree, "quadrature_scheme": "default"})


def deformation_gradient(u):
    """F = I + Grad u (u from the reference configuration)."""
    return ufl.Identity(len(u)) + ufl.grad(u)


def neohookean_energy(F, mu, lam):
    """psi = mu/2 (I1 - 3) - mu ln J + lam/2 (ln J)^2 [J/m^3 of reference volume]."""
    J = ufl.det(F)
    I1 = ufl.tr(F.T * F)
    return mu / 2 * (I1 - 3) - mu * ufl.ln(J) + lam / 2 * ufl.ln(J) ** 2


def neohookean_piola(F, mu, lam):
    """First Piola stress d psi / d F = mu (F - F^-T) + lam ln J F^-T [Pa]."""
    FinvT = ufl.inv(F).T
    return mu * (F - FinvT) + lam * ufl.ln(ufl.det(F)) * FinvT


def cauchy_from_piola(P, F):
    """sigma = P F^T / J [Pa]."""
    return P * F.T / ufl.det(F)


def external_work(v, body_force=None, traction=None, ds=None, dx=None):
    """Virtual work of the dead loads: int b . v dX + int t . v dA (``None`` terms omitted);
    returns ``None`` when there is no load."""
    terms = []
    if body_force is not None:
        terms.append(ufl.inner(body_force, v) * dx)
    if traction is not None:
        if ds is None:
            raise ValueError("a traction needs its facet measure ds")
        terms.append(ufl.inner(traction, v) * ds)
    if not terms:
        return None
    form = terms[0]
    for t in terms[1:]:
        form = form + t
    return form


def neohookean_forms(u, mu, lam, body_force=None, traction=None, ds=None, dx=None):
    """Residual R(u; v) and Jacobian dR/du of the neo-Hookean body, pure UFL.

    ``u`` the displacement Function (vector Q1), ``mu``, ``lam`` Lame constants (UFL Constants
    or floats), loads as in :func:`external_work`. Returns ``(R, J)``; R = dPi/du[v] with
    Pi = int psi dX - int b.u dX - int t.u dA.
    """
    V = u.function_space
    v, du = ufl.TestFunction(V), ufl.TrialFunction(V)
    dx = dx if dx is not None else measure(V.mesh)
    F = deformation_gradient(u)
    Pi = neohookean_energy(F, mu, lam) * dx
    R = ufl.derivative(Pi, u, v)
    W = external_work(v, body_force, traction, ds, dx)
    if W is not None:
        R = R - W
    return R, ufl.derivative(R, u, du)


def quadrature_elements(cell, degree: int = QUADRATURE_DEGREE):
    """UFL elements of the quadrature spaces: P (3x3 tensor), dP/dF (81-vector), scalar."""
    kw = dict(degree=degree, quad_scheme="default")
    return (ufl.TensorElement("Quadrature", cell, **kw),
            ufl.VectorElement("Quadrature", cell, dim=81, **kw),
            ufl.FiniteElement("Quadrature", cell, **kw))


def as_rank4(C81):
    """The (3, 3, 3, 3) tensor C_iJkL = C81[27 i + 9 J + 3 k + L] (row-major, as numpy reshapes)."""
    return ufl.as_tensor([[[[C81[27 * i + 9 * J + 3 * k + L] for L in range(3)] for k in range(3)]
                           for J in range(3)] for i in range(3)])


def quadrature_forms(u, P, C81, body_force=None, traction=None, ds=None, dx=None):
    """Residual and Jacobian with the stress and tangent given at the Gauss points.

    ``P`` the first Piola stress (3x3 quadrature Function) and ``C81`` dP/dF flattened row-major
    (81-vector quadrature Function), both refreshed by the caller from ``u`` before each
    assembly; ``dx`` must use the quadrature spaces' rule (:func:`measure`).
    Returns ``(R, J)``: R = int P : Grad v dX - W_ext, J = int Grad v : C : Grad du dX.
    """
    V = u.function_space
    v, du = ufl.TestFunction(V), ufl.TrialFunction(V)
    dx = dx if dx is not None else measure(V.mesh)
    i, J_, k, L = ufl.indices(4)
    R = ufl.inner(P, ufl.grad(v)) * dx
    W = external_work(v, body_force, traction, ds, dx)
    if W is not None:
        R = R - W
    C = as_rank4(C81)
    Jac = C[i, J_, k, L] * ufl.grad(du)[k, L] * ufl.grad(v)[i, J_] * dx
    return R, Jac
