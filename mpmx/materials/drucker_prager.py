"""Hencky elasto-plasticity with a Drucker–Prager cone and non-associated flow (sand).

Principal Kirchhoff stresses, tension positive: p = tr(tau) / 3, s = dev tau, q = sqrt(3/2 s.s).

    yield      f = q + alpha p - k,    alpha = 6 sin(phi) / (3 - sin(phi)),
                                       k = 6 c cos(phi) / (3 - sin(phi))   (compression cone)
    potential  g = q + beta p,         beta = 6 sin(psi) / (3 - sin(psi))  (dilation angle psi)

Return mapping in principal logarithmic strain (as :mod:`mpmx.materials.von_mises`): on the cone
dgamma = f_trial / (3G + alpha beta K), q = q_tr - 3G dgamma, p = p_tr - K beta dgamma, the
deviatoric direction kept; where that would give q < 0 the stress returns to the apex
p = k / alpha, q = 0. The elastic strain is D^-1 tau. The consistent principal tangent

    d tau / d eps_tr = K 1 1^T - K beta 1 (x) g + 2G u u^T - sqrt(6) G u (x) g
                       + 2G (q / q_tr) (I_dev - u u^T),    g = (sqrt(6) G u + alpha K 1) / H,

(u the unit deviatoric trial direction) on the cone, 0 at the apex; the spatial tangent follows
from :func:`mpmx.materials.hencky.isotropic_tangent`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mpmx.materials.elastic import IsotropicElastic, k0_bounds
from mpmx.materials.hencky import principal_update


@dataclass(frozen=True)
class DruckerPrager(IsotropicElastic):
    """Hencky elasticity (``E`` [Pa], ``nu``), friction angle ``phi`` and dilation angle ``psi``
    [degrees], cohesion ``c`` [Pa]."""

    phi: float = 30.0
    psi: float = 0.0
    c: float = 0.0

    @property
    def symmetric_tangent(self) -> bool:
        """Non-associated flow (psi != phi) makes the consistent tangent non-symmetric."""
        return self.psi == self.phi

    yield_surface = "Drucker-Prager"
    k0_rule = "Jaky's 1 - sin(phi)"

    @property
    def default_k0(self) -> float:
        """Jaky's K0 = 1 - sin(phi) of a normally consolidated sand; always inside the cone."""
        return 1.0 - float(np.sin(np.radians(self.phi)))

    def k0_range(self, sigma_v: float) -> tuple[float, float]:
        """The K0 inside the cone at sigma_zz = sigma_v [Pa] (see
        :func:`mpmx.materials.elastic.k0_bounds`)."""
        alpha, _, k = self.cone
        return k0_bounds(alpha, k, sigma_v)

    @property
    def cone(self) -> tuple[float, float, float]:
        """(alpha, beta, k) of the compression-matched cone."""
        sp, ss = np.sin(np.radians(self.phi)), np.sin(np.radians(self.psi))
        alpha = 6.0 * sp / (3.0 - sp)
        beta = 6.0 * ss / (3.0 - ss)
        k = 6.0 * self.c * np.cos(np.radians(self.phi)) / (3.0 - sp)
        return alpha, beta, k


def return_map(model: DruckerPrager, eps_trial: np.ndarray):
    """Principal trial strains (N, 3) -> principal Kirchhoff stresses (N, 3), elastic strains
    (N, 3), consistent tangent (N, 3, 3) and the plastic multiplier (N,)."""
    lam, mu = model.lame
    K = lam + 2.0 * mu / 3.0
    G = mu
    alpha, beta, k = model.cone
    D = lam * np.ones((3, 3)) + 2.0 * mu * np.eye(3)
    n = eps_trial.shape[0]
    tau = eps_trial @ D.T
    p_tr = tau.mean(axis=1)
    s_tr = tau - p_tr[:, None]
    q_tr = np.sqrt(1.5 * np.sum(s_tr * s_tr, axis=1))
    f = q_tr + alpha * p_tr - k
    plastic = f > 1e-12 * max(k, 1.0) + 1e-12 * np.abs(p_tr)
    Dalg = np.broadcast_to(D, (n, 3, 3)).copy()
    dgamma = np.zeros(n)
    H = 3.0 * G + alpha * beta * K
    dg = np.where(plastic, f / H, 0.0)
    # a cone (alpha > 0) has an apex; alpha = 0 (phi = 0) is a cylinder (q returns to k): none
    apex = plastic & (3.0 * G * dg >= q_tr) & (alpha > 0)
    cone = plastic & ~apex
    one = np.ones(3)
    if np.any(cone):
        i = np.flatnonzero(cone)
        u = s_tr[i] / np.linalg.norm(s_tr[i], axis=1)[:, None]
        q = q_tr[i] - 3.0 * G * dg[i]
        p = p_tr[i] - K * beta * dg[i]
        tau[i] = p[:, None] + np.sqrt(2.0 / 3.0) * q[:, None] * u
        g = (np.sqrt(6.0) * G * u + alpha * K) / H  # d dgamma / d eps_tr
        uu = u[:, :, None] * u[:, None, :]
        I_dev = np.eye(3) - np.ones((3, 3)) / 3.0
        Dalg[i] = (K * np.ones((3, 3)) - K * beta * one[None, :, None] * g[:, None, :]
                   + 2.0 * G * uu - np.sqrt(6.0) * G * u[:, :, None] * g[:, None, :]
                   + 2.0 * G * (q / q_tr[i])[:, None, None] * (I_dev - uu))
        dgamma[i] = dg[i]
    if np.any(apex):
        i = np.flatnonzero(apex)
        p_apex = k / alpha if alpha > 0 else 0.0
        tau[i] = p_apex
        Dalg[i] = 0.0
        dgamma[i] = q_tr[i] / (3.0 * G)  # the deviatoric strain removed
    eps_e = np.where(plastic[:, None], tau.mean(axis=1, keepdims=True) / (3.0 * K)
                     + (tau - tau.mean(axis=1, keepdims=True)) / (2.0 * G), eps_trial)
    return tau, eps_e, Dalg, dgamma


def drucker_prager_update(model: DruckerPrager, dF: np.ndarray, be_n: np.ndarray, J: np.ndarray,
                          tangent: bool = True):
    """Stress update with the interface of :func:`mpmx.materials.hencky.hencky_update`, plus
    the plastic multiplier (see :func:`mpmx.materials.hencky.principal_update`)."""
    return principal_update(return_map, model, dF, be_n, J, tangent)
