"""Compiled (numba) kernel of the elasto-plastic GIMPs: von Mises, Drucker-Prager and Hencky
elasticity, with or without F-bar (:func:`principal_group`).

It fuses, GIMP by GIMP, what the numpy path does (its twin; ``tests/test_plastic_kernel.py``
checks that both give the same r, K and trial state):

- the return map in principal logarithmic strain: :func:`mpmx.materials.von_mises.return_map`,
  :func:`mpmx.materials.drucker_prager.return_map` (:func:`principal_return` here);
- the stress and tangent of :func:`mpmx.materials.hencky.principal_update`;
- the internal force, the F-bar terms and the element matrices of
  :meth:`mpmx.assembly.StepSystem._gimp_chunk` and :class:`mpmx.fbar.FBarCells`.

The element matrices are summed per stencil run (:func:`mpmx.kernel_runs.kernel_runs`) and
added to PETSc's AIJ values as :func:`mpmx.compiled.hencky_group` does. Unlike that kernel
(Hencky elasticity without F-bar: a symmetric tangent, half of each element matrix) this one
builds whole element matrices: F-bar and non-associated flow make the tangent non-symmetric.

Materials are coded per GIMP by a row of ``props`` (:func:`material_table`).
"""
from __future__ import annotations

import numpy as np

from mpmx.compiled import _eigh3_from, _njit

#: codes of the materials in :func:`material_table`'s first column
HENCKY, VON_MISES, DRUCKER_PRAGER = 0, 1, 2


def material_table(materials) -> np.ndarray | None:
    """(n_materials, 7) rows [kind, lambda, mu, yield stress, alpha, beta, k] of the models
    this kernel supports (Hencky, VonMises, DruckerPrager; Pa), or None if one is another."""
    from mpmx.materials import DruckerPrager, Hencky, VonMises

    rows = []
    for m in materials:
        lam, mu = m.lame
        if type(m) is Hencky:
            rows.append([HENCKY, lam, mu, np.inf, 0.0, 0.0, 0.0])
        elif type(m) is VonMises:
            rows.append([VON_MISES, lam, mu, m.yield_stress, 0.0, 0.0, 0.0])
        elif type(m) is DruckerPrager:
            alpha, beta, k = m.cone
            rows.append([DRUCKER_PRAGER, lam, mu, np.inf, alpha, beta, k])
        else:
            return None
    return np.array(rows, dtype=np.float64).reshape(-1, 7)


@_njit
def principal_return(prop, eps, tau, eps_e, D):
    """The return map of the material row ``prop`` (7,) for the principal trial strains ``eps``
    (3,): principal Kirchhoff stresses ``tau``, elastic strains ``eps_e`` and the consistent
    tangent d tau / d eps_trial ``D`` (3, 3) written; returns the plastic multiplier."""
    kind, lam, mu = prop[0], prop[1], prop[2]
    K = lam + 2.0 * mu / 3.0
    tr = eps[0] + eps[1] + eps[2]
    for a in range(3):
        tau[a] = lam * tr + 2.0 * mu * eps[a]
        eps_e[a] = eps[a]
        for c in range(3):
            D[a, c] = lam + (2.0 * mu if a == c else 0.0)
    if kind == HENCKY:
        return 0.0
    p = (tau[0] + tau[1] + tau[2]) / 3.0
    s0, s1, s2 = tau[0] - p, tau[1] - p, tau[2] - p
    q = np.sqrt(1.5 * (s0 * s0 + s1 * s1 + s2 * s2))
    s = (s0, s1, s2)
    if kind == VON_MISES:
        ys = prop[3]
        if not q > ys * (1.0 + 1e-12):
            return 0.0
        ratio = ys / q
        dgamma = (q - ys) / (3.0 * mu)
        for a in range(3):
            tau[a] = p + s[a] * ratio
            eps_e[a] = eps[a] - 1.5 * (dgamma / q) * s[a]
            for c in range(3):
                dev = (1.0 if a == c else 0.0) - 1.0 / 3.0
                D[a, c] = K + 2.0 * mu * ratio * (dev - 1.5 * s[a] * s[c] / (q * q))
        return dgamma
    # Drucker-Prager (compression cone, non-associated)
    alpha, beta, k = prop[4], prop[5], prop[6]
    G = mu
    f = q + alpha * p - k
    if not f > 1e-12 * max(k, 1.0) + 1e-12 * abs(p):
        return 0.0
    H = 3.0 * G + alpha * beta * K
    dg = f / H
    if alpha > 0 and 3.0 * G * dg >= q:  # the apex (alpha = 0: a cylinder, none)
        p_apex = k / alpha if alpha > 0 else 0.0
        for a in range(3):
            tau[a] = p_apex
            for c in range(3):
                D[a, c] = 0.0
        dgamma = q / (3.0 * G)
    else:
        norm = np.sqrt(s0 * s0 + s1 * s1 + s2 * s2)
        u = (s0 / norm, s1 / norm, s2 / norm)
        qn = q - 3.0 * G * dg
        pn = p - K * beta * dg
        for a in range(3):
            tau[a] = pn + np.sqrt(2.0 / 3.0) * qn * u[a]
        for a in range(3):
            for c in range(3):
                g_c = (np.sqrt(6.0) * G * u[c] + alpha * K) / H
                uu = u[a] * u[c]
                dev = (1.0 if a == c else 0.0) - 1.0 / 3.0
                D[a, c] = (K - K * beta * g_c + 2.0 * G * uu - np.sqrt(6.0) * G * u[a] * g_c
                           + 2.0 * G * (qn / q) * (dev - uu))
        dgamma = dg
    pm = (tau[0] + tau[1] + tau[2]) / 3.0
    for a in range(3):
        eps_e[a] = pm / (3.0 * K) + (tau[a] - pm) / (2.0 * G)
    return dgamma


@_njit(fastmath=True)
def principal_group(du, local_block, gradS, idx, be_n, F_n, v_n, mat, props, anchor, lin, codes,
                    posmap, stride, ncodes, tangent, f_int, data, F_out, J_out, be_out, sigma_out,
                    deps_out, Q_hint, Q_out, order, guest_gradS, guest_idx, guest_anchor, guest_lo,
                    fbar, scale_bar, J_bar, cell_row, fidx, guest_fidx, H, G_cell, v_cell, held):
    """One stencil group of GIMPs (sorted by anchor), with guests: the arguments of
    :func:`mpmx.compiled.hencky_group`, with the material of each GIMP (by state index) as a row
    ``mat[q]`` of ``props`` (:func:`material_table`) instead of its Lame constants, the plastic
    multipliers written to ``deps_out``, and F-bar:

    ``fbar`` on: the stress follows dF_bar = ``scale_bar[q]`` dF (the cell's mean dilation
    ``J_bar[q]``, :meth:`mpmx.fbar.FBarCells.start`), the force uses the volume v_n J_bar; the
    tangent loses the GIMP's own dilation (a_ijkl -= B_ij delta_kl, B = v_0 A_ijkk / 3) and the
    cell sums H_c = sum_p grad_x S_p B_p^T, sum_p v_p grad_x S_p and sum_p v_p are added to
    ``H``, ``G_cell`` (flat, at ``fidx`` (m, s) / ``guest_fidx`` (m_g, s_g) of each stencil node)
    and ``v_cell`` (at ``cell_row[q]``), for :meth:`mpmx.fbar.FBarCells.assemble`.

    The tangent a_ijkl = v/J c_ijkl + v sigma_jl delta_ik (- B_ij delta_kl) with c the spatial
    elasticity of the principal frame of b_e,trial (see :func:`mpmx.compiled.hencky_group`), now
    with the consistent principal tangent D_alg of the return map. ``held`` as in
    :func:`mpmx.compiled.hencky_group` (F-bar's cell terms keep every component). Returns the
    position in ``order`` of the first inverted GIMP or -1.
    """
    s = gradS.shape[1]
    buf = np.zeros((s, 3, 3, s))  # summed element matrix [u, i, k, t]
    T = np.zeros((3, 3, 3, s))  # [i, j, k, t] = sum_l a_ijkl gx_tl
    dof = np.empty(s, dtype=np.int64)
    dF = np.empty((3, 3)); dFs = np.empty((3, 3)); Fs = np.empty((3, 3))
    be = np.empty((3, 3)); tmp = np.empty((3, 3)); w = np.empty(3); Q = np.empty((3, 3))
    inv = np.empty((3, 3)); gx = np.empty((s, 3)); a = np.empty((3, 3, 3, 3))
    eps = np.empty(3); tau_p = np.empty(3); eps_e = np.empty(3); lam_e = np.empty(3); Dalg = np.empty((3, 3))
    Dt = np.empty((3, 3)); Gs = np.empty(3); C = np.empty((6, 6)); B = np.empty((3, 3))
    Nv = np.empty((3, 6)); Sv = np.empty((3, 6)); X = np.empty((3, 6)); tau = np.empty((3, 3))
    VI = np.array([0, 1, 2, 0, 1, 0]); VJ = np.array([0, 1, 2, 1, 2, 2])  # Voigt pairs
    V = np.array([[0, 3, 5], [3, 1, 4], [5, 4, 2]])  # Voigt index of (i, j)
    PA = np.array([0, 1, 0]); PB = np.array([1, 2, 2])  # principal pairs a < b
    scratch = np.empty((3, 3))
    current = -1
    lo_run, hi_run = s, 0  # the stencil nodes the current run's buffer holds
    for e in range(order.shape[0]):
        entry = order[e]
        if entry >= 0:
            p = entry
            Gr = gradS
            q = idx[p]
            an = anchor[p]
            lo = 0
            FI = fidx
        else:
            p = -1 - entry
            Gr = guest_gradS
            q = guest_idx[p]
            an = guest_anchor[p]
            lo = guest_lo[p]
            FI = guest_fidx
        sp = Gr.shape[1]
        for k in range(sp):
            dof[k] = 3 * local_block[an + lin[lo + k]]
        # dF = I + sum_s du_s (x) grad S_s; F = dF F_n, J = det F
        for i in range(3):
            for j in range(3):
                dF[i, j] = 1.0 if i == j else 0.0
        for k in range(sp):
            for i in range(3):
                u = du[dof[k] + i]
                for j in range(3):
                    dF[i, j] += u * Gr[p, k, j]
        for i in range(3):
            for j in range(3):
                acc = 0.0
                for k in range(3):
                    acc += dF[i, k] * F_n[q, k, j]
                F_out[q, i, j] = acc
        J = _det(F_out[q])
        if J <= 0.0:
            return e
        J_out[q] = J
        # the stress's deformation: dF_bar = scale dF with F-bar, dF without
        sc = scale_bar[q] if fbar else 1.0
        for i in range(3):
            for j in range(3):
                dFs[i, j] = sc * dF[i, j]
        if fbar:  # det(dF_bar F_n) as the numpy path forms it (sc^3 J differs in round-off, which
            # turns one of the strip footing's cycling increments into a cut)
            for i in range(3):
                for j in range(3):
                    acc = 0.0
                    for k in range(3):
                        acc += dFs[i, k] * F_n[q, k, j]
                    Fs[i, j] = acc
            Js = _det(Fs)
            if Js <= 0.0:
                return e
        else:
            Js = J
        # b_e,trial = dFs b_e,n dFs^T (symmetrised), its principal frame, the return map
        for i in range(3):
            for j in range(3):
                acc = 0.0
                for k in range(3):
                    acc += dFs[i, k] * be_n[q, k, j]
                tmp[i, j] = acc
        for i in range(3):
            for j in range(3):
                acc = 0.0
                for k in range(3):
                    acc += tmp[i, k] * dFs[j, k]
                be[i, j] = acc
        for i in range(3):
            for j in range(i + 1, 3):
                x = 0.5 * (be[i, j] + be[j, i])
                be[i, j] = x
                be[j, i] = x
        for i in range(3):
            for j in range(3):
                Q[i, j] = Q_hint[q, i, j]
        _eigh3_from(be, w, Q, scratch)
        if w[0] <= 0.0 or w[1] <= 0.0 or w[2] <= 0.0:
            return e
        for i in range(3):
            for j in range(3):
                Q_out[q, i, j] = Q[i, j]
        for c in range(3):
            eps[c] = 0.5 * np.log(w[c])
        deps_out[q] = principal_return(props[mat[q]], eps, tau_p, eps_e, Dalg)
        for c in range(3):
            lam_e[c] = np.exp(2.0 * eps_e[c])  # eigenvalues of the elastic b_e
        for i in range(3):
            for j in range(3):
                acc = 0.0
                acc_b = 0.0
                for c in range(3):
                    acc += Q[i, c] * tau_p[c] * Q[j, c]
                    acc_b += Q[i, c] * lam_e[c] * Q[j, c]
                tau[i, j] = acc
                sigma_out[q, i, j] = acc / Js
                be_out[q, i, j] = acc_b
        # current volume and spatial gradients grad S . dF^-1 (of the GIMP's own dF)
        det = _det(dF)
        _inv(dF, det, inv)
        v_own = v_n[q] * det
        for k in range(sp):
            for j in range(3):
                acc = 0.0
                for l in range(3):
                    acc += Gr[p, k, l] * inv[l, j]
                gx[k, j] = acc
        if fbar:
            v = v_n[q] * J_bar[q]
            J_stress = J / det * J_bar[q]
        else:
            v = v_own
            J_stress = Js
        # internal force f_(k, i) += sum_j gx_kj v sigma_ij
        for k in range(sp):
            for i in range(3):
                acc = 0.0
                for j in range(3):
                    acc += gx[k, j] * sigma_out[q, i, j]
                f_int[dof[k] + i] += v * acc
        if not tangent:
            continue
        # principal moduli of c, times v / J: D_alg - 2 diag(tau) and the shear moduli G'_ab
        scale = v / J_stress
        for ca in range(3):
            for cc in range(3):
                Dt[ca, cc] = scale * (Dalg[ca, cc] - (2.0 * tau_p[ca] if ca == cc else 0.0))
        for r in range(3):
            ca, cb = PA[r], PB[r]
            la, lb = w[ca], w[cb]
            if abs(la - lb) <= 1e-10 * max(abs(la), abs(lb)):  # the limit for equal eigenvalues
                Gab = Dalg[ca, ca] * 0.5 / la - Dalg[ca, cb] * 0.5 / lb
            else:
                Gab = (tau_p[ca] - tau_p[cb]) / (la - lb)
            Gs[r] = scale * (Gab * lb - tau_p[cb])
        for I in range(6):
            i, j = VI[I], VJ[I]
            for ca in range(3):
                Nv[ca, I] = Q[i, ca] * Q[j, ca]
            for r in range(3):
                ca, cb = PA[r], PB[r]
                Sv[r, I] = Q[i, ca] * Q[j, cb] + Q[i, cb] * Q[j, ca]
        for ca in range(3):
            for J6 in range(6):
                X[ca, J6] = Dt[ca, 0] * Nv[0, J6] + Dt[ca, 1] * Nv[1, J6] + Dt[ca, 2] * Nv[2, J6]
        for I in range(6):
            for J6 in range(6):
                C[I, J6] = (Nv[0, I] * X[0, J6] + Nv[1, I] * X[1, J6] + Nv[2, I] * X[2, J6]
                            + Gs[0] * Sv[0, I] * Sv[0, J6] + Gs[1] * Sv[1, I] * Sv[1, J6]
                            + Gs[2] * Sv[2, I] * Sv[2, J6])
        for i in range(3):
            for j in range(3):
                for k in range(3):
                    for l in range(3):
                        a[i, j, k, l] = C[V[i, j], V[k, l]] + (v * sigma_out[q, j, l] if i == k else 0.0)
        if fbar:  # B_ij = v_0 A_ijkk / 3, A_ijkk = c_ijkk + 2 tau_ij; a_ijkl -= B_ij delta_kl
            for i in range(3):
                for j in range(3):
                    I = V[i, j]
                    B[i, j] = (C[I, 0] + C[I, 1] + C[I, 2] + 2.0 * scale * tau[i, j]) / 3.0
                    for k in range(3):
                        a[i, j, k, k] -= B[i, j]
            for k in range(sp):
                f = FI[p, k]
                for i in range(3):
                    G_cell[f + i] += v_own * gx[k, i]
                    acc = 0.0
                    for j in range(3):
                        acc += gx[k, j] * B[i, j]
                    H[f + i] += acc
            v_cell[cell_row[q]] += v_own
        # element matrix Ke[u, t, i, k] = sum_j gx_uj T[i, j, k, t], summed per stencil run
        if an != current:
            if current >= 0:
                _flush_full(buf, lo_run, hi_run, current, lin, codes, posmap, stride, ncodes, data)
            current = an
            lo_run, hi_run = s, 0
        lo_run, hi_run = min(lo_run, lo), max(hi_run, lo + sp)
        for i in range(3):
            if held[i]:
                continue
            for j in range(3):
                for k in range(3):
                    if held[k]:
                        continue
                    a0, a1, a2 = a[i, j, k, 0], a[i, j, k, 1], a[i, j, k, 2]
                    for t in range(sp):
                        T[i, j, k, lo + t] = a0 * gx[t, 0] + a1 * gx[t, 1] + a2 * gx[t, 2]
        for kk in range(sp):
            u = lo + kk
            g0, g1, g2 = gx[kk, 0], gx[kk, 1], gx[kk, 2]
            for i in range(3):
                if held[i]:
                    continue
                for k in range(3):
                    if held[k]:
                        continue
                    for t in range(lo, lo + sp):
                        buf[u, i, k, t] += g0 * T[i, 0, k, t] + g1 * T[i, 1, k, t] + g2 * T[i, 2, k, t]
    if tangent and current >= 0:
        _flush_full(buf, lo_run, hi_run, current, lin, codes, posmap, stride, ncodes, data)
    return -1


@_njit
def _det(M):
    return (M[0, 0] * (M[1, 1] * M[2, 2] - M[1, 2] * M[2, 1])
            - M[0, 1] * (M[1, 0] * M[2, 2] - M[1, 2] * M[2, 0])
            + M[0, 2] * (M[1, 0] * M[2, 1] - M[1, 1] * M[2, 0]))


@_njit
def _inv(M, det, out):
    out[0, 0] = (M[1, 1] * M[2, 2] - M[1, 2] * M[2, 1]) / det
    out[0, 1] = (M[0, 2] * M[2, 1] - M[0, 1] * M[2, 2]) / det
    out[0, 2] = (M[0, 1] * M[1, 2] - M[0, 2] * M[1, 1]) / det
    out[1, 0] = (M[1, 2] * M[2, 0] - M[1, 0] * M[2, 2]) / det
    out[1, 1] = (M[0, 0] * M[2, 2] - M[0, 2] * M[2, 0]) / det
    out[1, 2] = (M[0, 2] * M[1, 0] - M[0, 0] * M[1, 2]) / det
    out[2, 0] = (M[1, 0] * M[2, 1] - M[1, 1] * M[2, 0]) / det
    out[2, 1] = (M[0, 1] * M[2, 0] - M[0, 0] * M[2, 1]) / det
    out[2, 2] = (M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0]) / det


@_njit
def _flush_full(buf, lo, hi, anchor, lin, codes, posmap, stride, ncodes, data):
    """Add the summed element matrix ``buf`` (s, 3, 3, s) [u, i, k, t] (nodes [lo, hi) of the
    stencil at ``anchor`` written) to the matrix values ``data`` (PETSc's AIJ layout, as
    :func:`mpmx.compiled._flush`) and clear it."""
    for u in range(lo, hi):
        node = anchor + lin[u]
        row = node * ncodes
        rs = stride[node]
        for t in range(lo, hi):
            base = np.int64(posmap[row + codes[u, t]])
            for i in range(3):
                for k in range(3):
                    data[base + rs * i + k] += buf[u, i, k, t]
                    buf[u, i, k, t] = 0.0
