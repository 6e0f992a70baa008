"""Ghost penalty on the faces of partially filled cells (UFL).

    K_G(u, w) = gamma h^3/3 int_F [[grad(u) n]] . [[grad(w) n]] dS,   gamma = ghost_value / h^2,

on every interior face F whose two cells are active and at least one of which is partially
filled (the faces are chosen by the caller through the ``dS`` measure's facet tags).
``ghost_value`` [Pa] (printed as "minimum ghost value", ``ghost factor`` times the smallest
Young's modulus) makes the coefficient gamma h^3/3 = ghost_value h / 3 a stiffness: grad(phi) is
O(1/h) and the face O(h^2), so the integral is dimensionless and K_G is in N/m.
"""
from __future__ import annotations

import ufl


def ghost_penalty_form(V, ghost_value, h, dS):
    """Bilinear UFL form of the ghost penalty on the faces of the measure ``dS``.

    ``V`` vector Q1 space; ``ghost_value`` [Pa] and ``h`` [m] (cell edge) UFL Constants.
    """
    u, w = ufl.TrialFunction(V), ufl.TestFunction(V)
    n = ufl.FacetNormal(V.mesh)
    gamma = ghost_value / h**2
    return gamma * h**3 / 3.0 * ufl.inner(ufl.jump(ufl.grad(u), n), ufl.jump(ufl.grad(w), n)) * dS
