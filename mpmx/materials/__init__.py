"""Constitutive kernels, vectorised over points: ``update(model, dF, be_n, J, tangent)`` returns
``(be, tau, sigma, A)`` with A = d tau / d grad_x du (see :mod:`mpmx.materials.hencky`)."""
from mpmx.materials.hencky import Hencky, hencky_update  # noqa: F401
from mpmx.materials.neohookean import NeoHookean, neohookean_update  # noqa: F401
