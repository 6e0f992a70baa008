"""The numpy GIMP element: what one Newton iteration computes per GIMP, vectorised over GIMPs.

These are the checked twins of the compiled kernels (:mod:`mpmx.compiled`,
:mod:`mpmx.plastic_kernel`) and the path of any material they do not cover
(:meth:`mpmx.assembly.StepSystem._gimp_chunk`, :meth:`mpmx.octree_system.OctreeStepSystem._group_numpy`):

    F      = dF F_n,  J = det F                        (dF = I + sum_v du_v (x) grad S_v)
    f_int  = sum_p v_p sigma_p grad_x S_p               (:func:`internal_force`)
    a_ijkl = v (A_ijkl / J - sigma_il delta_jk)          (:func:`volume_tangent`)
    K_e    = grad_x S . a . grad_x S                     (:func:`element_matrices`)
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from mpmx.errors import StepFailure
from mpmx.materials import update as material_kernel
from mpmx.points import GimpState


def sum_runs(values: np.ndarray, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sum the rows of ``values`` (m, k) over runs of equal consecutive ``keys`` (m,): returns
    the first key of each run and the sums (runs, k). A 0/1 sparse matrix product, several
    times faster than ``np.add.reduceat`` along axis 0."""
    new_run = np.r_[True, keys[1:] != keys[:-1]]
    run = np.cumsum(new_run) - 1
    m = keys.size
    S = sp.csr_matrix((np.ones(m), (run, np.arange(m))), shape=(int(run[-1]) + 1 if m else 0, m))
    return keys[new_run], S @ values


@dataclass
class TrialState:
    """GIMP quantities at the current Newton iterate (committed on convergence)."""

    F: np.ndarray  # (N, 3, 3)
    J: np.ndarray  # (N,)
    be: np.ndarray  # (N, 3, 3)
    sigma: np.ndarray  # (N, 3, 3) Cauchy stress [Pa]
    deps_p: np.ndarray  # (N,) increment of equivalent plastic strain
    Q: np.ndarray | None = None  # (N, 3, 3) eigenvectors of b_e (compiled Hencky path), or None


def material_update(state: GimpState, materials, dF: np.ndarray, sel: np.ndarray | None = None,
                    tangent: bool = True, dF_stress: np.ndarray | None = None):
    """Stress (and tangent A) of the GIMPs ``sel`` (all if None) for their ``dF`` (n, 3, 3);
    the stress from ``dF_stress`` instead when given (F-bar).

    Returns F, J, be, tau, sigma, A (n, 3, 3, 3, 3) or None, and deps_p (n,).
    """
    idx = np.arange(state.size) if sel is None else sel
    F = dF @ state.F[idx]
    J = np.linalg.det(F)
    if np.any(J <= 0.0):
        raise StepFailure(f"{int(np.sum(J <= 0))} GIMP(s) inverted (det F <= 0), "
                          f"first id {int(state.gid[idx][J <= 0][0])}")
    J_real = J
    if dF_stress is not None:
        dF = dF_stress
        J = np.linalg.det(dF_stress @ state.F[idx])
    n = idx.size
    be = np.empty((n, 3, 3)); tau = np.empty((n, 3, 3)); sigma = np.empty((n, 3, 3))
    A = np.empty((n, 3, 3, 3, 3)) if tangent else None
    deps_p = np.zeros(n)
    mat = state.material[idx]
    for m, model in enumerate(materials):
        s = np.flatnonzero(mat == m)
        if s.size == 0:
            continue
        out = material_kernel(model, dF[s], state.be[idx][s], J[s], tangent=tangent)
        be[s], tau[s], sigma[s] = out[:3]
        deps_p[s] = out[4]
        if tangent:
            A[s] = out[3]
    return F, J_real, be, tau, sigma, A, deps_p


def internal_force(d: np.ndarray, gradx: np.ndarray, v: np.ndarray, sigma: np.ndarray,
                   num_dofs: int) -> np.ndarray:
    """(num_dofs,) f_int = sum_p v_p sigma_p grad_x S of GIMPs with dofs ``d`` (m, s, 3),
    spatial basis gradients ``gradx`` (m, s, 3), current volumes ``v`` (m,) [m^3] and Cauchy
    stresses ``sigma`` (m, 3, 3) [Pa] [N]."""
    return np.bincount(d.ravel(), minlength=num_dofs,
                       weights=(gradx @ (v[:, None, None] * sigma).transpose(0, 2, 1)).ravel())


def volume_tangent(A: np.ndarray, sigma: np.ndarray, v: np.ndarray, J: np.ndarray) -> np.ndarray:
    """(m, 3, 3, 3, 3) the spatial tangent times the volume, a_ijkl = v (A_ijkl / J -
    sigma_il delta_jk), from A = d tau / d grad_x du (m, 3, 3, 3, 3) [Pa]."""
    a = A * (v / J)[:, None, None, None, None]
    for j in range(3):
        a[:, :, j, j, :] -= v[:, None, None] * sigma
    return a


def element_matrices(gradx: np.ndarray, a: np.ndarray) -> np.ndarray:
    """(m, s, s, 9) Ke[p, s, t, (i, k)] = sum_jl gradx[p, s, j] a[p, i, j, k, l] gradx[p, t, l]
    [N/m]: the GIMPs' stiffness blocks from ``gradx`` (m, s, 3) and :func:`volume_tangent`."""
    m, s, _ = gradx.shape
    a_jlik = a.transpose(0, 2, 4, 1, 3).reshape(m, 3, 27)
    T = (gradx @ a_jlik).reshape(m, s, 3, 9)  # [p, s, l, (i, k)]
    return (gradx[:, None] @ T).reshape(m, s, s, 9)
