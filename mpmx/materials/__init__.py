"""Constitutive kernels, vectorised over points: ``update(model, dF, be_n, J, tangent)`` returns
``(be, tau, sigma, A)`` with A = d tau / d grad_x du (see :mod:`mpmx.materials.hencky`)."""
import numpy as np

from mpmx.materials.hencky import Hencky, hencky_update  # noqa: F401
from mpmx.materials.neohookean import NeoHookean, neohookean_update  # noqa: F401
from mpmx.materials.von_mises import VonMises, von_mises_update  # noqa: F401
from mpmx.materials.drucker_prager import DruckerPrager, drucker_prager_update  # noqa: F401

#: input ``"type"`` of a layer -> model class
MODELS = {"Elastic": Hencky, "Hencky": Hencky, "NeoHookean": NeoHookean, "VonMises": VonMises,
          "DruckerPrager": DruckerPrager}
#: model class -> its stress update kernel
KERNELS = {Hencky: hencky_update, NeoHookean: neohookean_update, VonMises: von_mises_update,
           DruckerPrager: drucker_prager_update}


def from_layer(layer: dict, where: str = "Material.layers[0]"):
    """The model of one input layer (its ``"type"`` and ``"assigned material properties"``)."""
    from mpmx.errors import InputError

    props = layer["assigned material properties"]
    kind = layer.get("type", "Elastic")
    cls = MODELS[kind]
    if cls is VonMises:
        if not props.get("yield stress", 0.0) > 0.0:
            raise InputError(f"{where}.assigned material properties.yield stress: required for "
                             "\"type\": \"VonMises\" (a number > 0, Pa)")
        return VonMises(E=float(props["E"]), nu=float(props["nu"]),
                        yield_stress=float(props["yield stress"]))
    if cls is DruckerPrager:
        return DruckerPrager(E=float(props["E"]), nu=float(props["nu"]),
                             phi=float(props["friction angle"]), psi=float(props["dilation angle"]),
                             c=float(props["cohesion"]))
    return cls(E=float(props["E"]), nu=float(props["nu"]))


def update(model, dF, be_n, J, tangent: bool = True):
    """The stress update of ``model``'s kind: ``(be, tau, sigma, A, deps_p)`` with ``deps_p``
    (N,) the increment of equivalent plastic strain (zeros for the elastic models)."""
    out = KERNELS[type(model)](model, dF, be_n, J, tangent=tangent)
    return out if len(out) == 5 else (*out, np.zeros(dF.shape[0]))
