"""Constitutive kernels, vectorised over points: ``update(model, dF, be_n, J, tangent)`` returns
``(be, tau, sigma, A)`` with A = d tau / d grad_x du (see :mod:`mpmx.materials.hencky`)."""
from mpmx.materials.hencky import Hencky, hencky_update  # noqa: F401
from mpmx.materials.neohookean import NeoHookean, neohookean_update  # noqa: F401

#: input ``"type"`` of a layer -> model class
MODELS = {"Elastic": Hencky, "Hencky": Hencky, "NeoHookean": NeoHookean}
#: model class -> its stress update kernel
KERNELS = {Hencky: hencky_update, NeoHookean: neohookean_update}


def update(model, dF, be_n, J, tangent: bool = True):
    """The stress update of ``model``'s kind (Hencky, neo-Hookean)."""
    return KERNELS[type(model)](model, dF, be_n, J, tangent=tangent)
