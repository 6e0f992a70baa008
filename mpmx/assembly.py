"""Residual and consistent tangent of one Newton iteration, vectorised over GIMPs and corners.

Unknown: the nodal displacement increment ``du`` since the start of the step (dolfinx dof order).

    dF_p      = I + sum_v du_v (x) grad S_vp                       (grad in the start-of-step mesh)
    f_int,v   = sum_p v_p sigma_p grad_x S_vp,   grad_x S = dF^-T grad S,   v_p = det(dF) v_p,n
    K_vw      = sum_p v_p  grad_x S_v . a_p . grad_x S_w,   a_ijkl = A_ijkl / J - sigma_il delta_jk
    r         = f_int + K_G du - f_contact

The GIMP basis couples every node of the cells a GIMP overlaps (its stencil, 27 nodes for a GIMP
within 2x2x2 cells), so the matrix pattern is built here, not taken from dolfinx's Q1 pattern.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from mpmx.contact.penalty import ContactCorners, ContactState, narrow_phase
from mpmx.contact.rigid import RigidBody
from mpmx.gimp import GimpBasis
from mpmx.materials.hencky import hencky_update
from mpmx.points import GimpState

#: GIMPs per chunk of element matrices (an 81x81 block is 52 kB).
CHUNK = 2048


@dataclass
class TrialState:
    """GIMP quantities at the current Newton iterate (committed on convergence)."""

    dF: np.ndarray  # (N, 3, 3)
    F: np.ndarray  # (N, 3, 3)
    J: np.ndarray  # (N,)
    be: np.ndarray  # (N, 3, 3)
    tau: np.ndarray  # (N, 3, 3) Kirchhoff stress [Pa]
    sigma: np.ndarray  # (N, 3, 3) Cauchy stress [Pa]
    A: np.ndarray | None  # (N, 3, 3, 3, 3) d tau / d grad_x du [Pa]


def material_update(state: GimpState, materials, dF: np.ndarray, tangent: bool = True) -> TrialState:
    """Stress (and tangent) of every GIMP for relative deformation gradients ``dF`` (N, 3, 3)."""
    F = dF @ state.F
    J = np.linalg.det(F)
    if np.any(J <= 0.0):
        raise FloatingPointError(f"{int(np.sum(J <= 0))} GIMP(s) inverted (det F <= 0)")
    n = state.size
    be = np.empty((n, 3, 3)); tau = np.empty((n, 3, 3)); sigma = np.empty((n, 3, 3))
    A = np.empty((n, 3, 3, 3, 3)) if tangent else None
    for m, model in enumerate(materials):
        sel = np.flatnonzero(state.material == m)
        if sel.size == 0:
            continue
        out = hencky_update(model, dF[sel], state.be[sel], J[sel], tangent=tangent)
        be[sel], tau[sel], sigma[sel] = out[:3]
        if tangent:
            A[sel] = out[3]
    return TrialState(dF=dF, F=F, J=J, be=be, tau=tau, sigma=sigma, A=A)


class StepSystem:
    """Everything fixed during one load step; :meth:`evaluate` gives r and K for a ``du``.

    The matrix pattern (GIMP stencils, every broad-phase corner, ghost faces) is built once per
    step; each iteration only scatters values into it.
    """

    def __init__(self, state: GimpState, materials, basis: GimpBasis, node_dofs,
                 num_dofs: int, ghost: sp.csr_matrix | None,
                 corners: ContactCorners | None, body: RigidBody | None):
        self.state = state
        self.materials = materials
        self.basis = basis
        self.num_dofs = num_dofs
        self.stencil_dofs = node_dofs(basis.nodes)  # (N, ns, 3)
        self.ghost = ghost
        self.corners = corners if corners is not None and corners.size else None
        self.body = body
        self.corner_dofs = node_dofs(self.corners.nodes) if self.corners is not None else None
        self._build_pattern()

    # ------------------------------------------------------------------ matrix pattern
    @staticmethod
    def _block_keys(dofs: np.ndarray, n: int) -> np.ndarray:
        """Linear keys row * n + col of the dense blocks coupling ``dofs`` (m, k): (m, k, k)."""
        dofs = dofs.astype(np.int64)
        return dofs[:, :, None] * n + dofs[:, None, :]

    def _build_pattern(self) -> None:
        n = self.num_dofs
        parts = [self._block_keys(self.stencil_dofs.reshape(self.state.size, -1), n).ravel()]
        if self.corner_dofs is not None:
            parts.append(self._block_keys(self.corner_dofs.reshape(self.corners.size, -1), n).ravel())
        if self.ghost is not None:
            g = self.ghost.tocoo()
            parts.append(g.row.astype(np.int64) * n + g.col)
        keys, slots = np.unique(np.concatenate(parts), return_inverse=True)
        sizes = np.cumsum([len(p) for p in parts])[:-1]
        slot_parts = np.split(slots, sizes)
        self._slots_gimp = slot_parts[0]
        self._slots_contact = slot_parts[1] if self.corner_dofs is not None else None
        self.nnz = len(keys)
        self._indices = (keys % n).astype(np.int32)
        self._indptr = np.searchsorted(keys // n, np.arange(n + 1)).astype(np.int32)
        self._ghost_data = None
        if self.ghost is not None:
            self._ghost_data = np.bincount(slot_parts[-1], weights=self.ghost.tocoo().data,
                                           minlength=self.nnz)

    def _matrix(self, data: np.ndarray) -> sp.csr_matrix:
        K = sp.csr_matrix((data, self._indices, self._indptr), shape=(self.num_dofs, self.num_dofs))
        K.has_sorted_indices = True
        return K

    # ------------------------------------------------------------------ kinematics
    def relative_deformation(self, du: np.ndarray) -> np.ndarray:
        """dF (N, 3, 3) = I + sum_v du_v (x) grad S_v."""
        du_s = du[self.stencil_dofs]  # (N, ns, 3)
        return np.eye(3) + np.einsum("psi,psj->pij", du_s, self.basis.gradS)

    def contact(self, du: np.ndarray) -> ContactState | None:
        if self.corners is None:
            return None
        return narrow_phase(self.corners, du[self.corner_dofs], self.body)

    # ------------------------------------------------------------------ residual and tangent
    def evaluate(self, du: np.ndarray, tangent: bool = True):
        """Residual ``r`` (num_dofs,), the internal and external force vectors, the tangent
        (scipy CSR or None), the trial GIMP state and the contact state at increment ``du``."""
        dF = self.relative_deformation(du)
        trial = material_update(self.state, self.materials, dF, tangent=tangent)
        v = self.state.v * np.linalg.det(dF)  # current volumes
        dFinv = np.linalg.inv(dF)
        gradx = self.basis.gradS @ dFinv  # (N, ns, 3): row vector grad S . dF^-1
        f_int = np.bincount(self.stencil_dofs.ravel(),
                            weights=np.einsum("p,pij,psj->psi", v, trial.sigma, gradx).ravel(),
                            minlength=self.num_dofs)
        if self.ghost is not None:
            f_int = f_int + self.ghost @ du
        f_ext = np.zeros(self.num_dofs)
        contact = self.contact(du)
        if contact is not None:
            f_ext += np.bincount(self.corner_dofs.ravel(),
                                 weights=np.einsum("ca,ci->cai", self.corners.N, contact.force).ravel(),
                                 minlength=self.num_dofs)
        K = None
        if tangent:
            data = self._gimp_tangent(trial, v, gradx)
            if self._ghost_data is not None:
                data += self._ghost_data
            if contact is not None:
                data += np.bincount(self._slots_contact, weights=self._contact_blocks(contact).ravel(),
                                    minlength=self.nnz)
            K = self._matrix(data)
        return f_int - f_ext, f_int, f_ext, K, trial, contact

    def _gimp_tangent(self, trial: TrialState, v: np.ndarray, gradx: np.ndarray) -> np.ndarray:
        """Values of the GIMP stiffness on the step's pattern (nnz,)."""
        n, ns, _ = gradx.shape
        eye = np.eye(3)
        block = (ns * 3) ** 2
        data = np.zeros(self.nnz)
        for lo in range(0, n, CHUNK):
            sl = slice(lo, min(lo + CHUNK, n))
            a = trial.A[sl] / trial.J[sl, None, None, None, None] \
                - np.einsum("pil,jk->pijkl", trial.sigma[sl], eye)
            g = gradx[sl]
            m = g.shape[0]
            tmp = np.einsum("psj,pijkl->psikl", g, a).reshape(m, ns * 9, 3)
            Ke = (tmp @ g.transpose(0, 2, 1)).reshape(m, ns, 3, 3, ns)  # [p, s, i, k, t]
            Ke = Ke.transpose(0, 1, 2, 4, 3) * v[sl, None, None, None, None]  # [p, s, i, t, k]
            data += np.bincount(self._slots_gimp[lo * block:(lo + m) * block], weights=Ke.ravel(),
                                minlength=self.nnz)
        return data

    def _contact_blocks(self, contact: ContactState) -> np.ndarray:
        """(nc, 24, 24) corner stiffness eps_N N_a N_b n n^T, zero for corners not in contact."""
        k = np.where(contact.active, self.corners.eps_N, 0.0)
        nn = np.einsum("c,ci,ck->cik", k, contact.normal, contact.normal)
        N = self.corners.N
        return np.einsum("ca,cb,cik->caibk", N, N, nn).reshape(-1, 24, 24)

    def contact_tangent(self, contact: ContactState) -> sp.csr_matrix:
        """The contact part of the tangent alone (for checks)."""
        return self._matrix(np.bincount(self._slots_contact, weights=self._contact_blocks(contact).ravel(),
                                        minlength=self.nnz))
