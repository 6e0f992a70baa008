"""Ghost penalty on the faces of partially filled cells (UFL).

    K_G(u, w) = gamma h^3/3 int_F [[grad(u) n]] . [[grad(w) n]] dS,   gamma = ghost_value / h^2,

on every interior face F whose two cells are active and at least one of which is partially
filled. ``ghost_value`` [Pa] (printed as "minimum ghost value", ``ghost factor`` times the smallest
Young's modulus) makes the coefficient gamma h^3/3 = ghost_value h / 3 a stiffness: grad(phi) is
O(1/h) and the face O(h^2), so the integral is dimensionless and K_G is in N/m. The face
selection is carried by two DG0 indicator fields, so the compiled form is reused every step.
"""
from __future__ import annotations

import ufl


def ghost_penalty_form(V, active, partial, ghost_value, h):
    """Bilinear UFL form of the ghost penalty.

    ``V`` vector Q1 space; ``active``, ``partial`` DG0 Functions (1 or 0 per cell);
    ``ghost_value`` [Pa] and ``h`` [m] (cell edge) UFL Constants.
    """
    u, w = ufl.TrialFunction(V), ufl.TestFunction(V)
    n = ufl.FacetNormal(V.mesh)
    face_on = active("+") * active("-") * (partial("+") + partial("-") - partial("+") * partial("-"))
    gamma = ghost_value / h**2
    return face_on * gamma * h**3 / 3.0 * ufl.inner(ufl.jump(ufl.grad(u), n), ufl.jump(ufl.grad(w), n)) * ufl.dS
