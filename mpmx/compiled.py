"""Compiled (numba) kernels for the hot loops of a load step, used when numba is present.

:func:`hencky_group` fuses, GIMP by GIMP, what :meth:`mpmx.assembly.StepSystem._gimp_chunk`
does with numpy for Hencky elasticity: dF, b_e, its spectral decomposition, the Kirchhoff
stress, the consistent tangent, the internal force and the element matrix, summed per stencil
run (the GIMPs sharing a stencil and their guests, :func:`mpmx.kernel_runs.kernel_runs`) and added
to the matrix values (PETSc's AIJ layout). It follows the same formulas
(``mpmx/materials/hencky.py``, ``mpmx/assembly.py``); ``tests/test_compiled.py`` checks that
both give the same r and K. Only the blocks t >= 4 (u // 4) of each element matrix are
computed: Hencky hyperelasticity with its geometric term has a symmetric tangent
(|K - K^T| / |K| = 1e-18, also tested). The other kernels serve the ghost faces, the
contact corners' blocks and the end-of-increment update. Kernels of other domains live beside
the numpy code they mirror: stage 1's (the GIMP basis from the domains) in
:mod:`mpmx.gimp_compiled`, the matrix pattern's in :mod:`mpmx.pattern_compiled`, the broad
phase's in :mod:`mpmx.contact.penalty`, the closest-point search in :mod:`mpmx.contact.bvh`,
the signed distance in :mod:`mpmx.contact.features`, the octree's in :mod:`mpmx.octree_compiled`.

Measured (bench/mpm_vs_fem.py, 32^3 cells, 262,144 GIMPs, first step): material + assembly
1.78 s with numpy, 0.4-0.64 s with this kernel on a shared machine. Numba compiles every kernel
once (about 20 s; ``python -m mpmx.warmup``) into ``mpmx/__pycache__``.
"""
from __future__ import annotations

import numpy as np

try:
    import numba
except ImportError:  # pragma: no cover - numba is a Debian package of the set-up
    numba = None

AVAILABLE = numba is not None


def enabled() -> bool:
    """Whether the compiled kernels run: numba present and not switched off
    (``MPMX_COMPILED=0``, which selects their numpy twins)."""
    import os

    return AVAILABLE and os.environ.get("MPMX_COMPILED", "1") != "0"


def _njit(f=None, fastmath=False, parallel=False):
    if f is None:
        return lambda g: _njit(g, fastmath, parallel)
    if numba is None:
        return f
    return numba.njit(cache=True, nogil=True, fastmath=fastmath, parallel=parallel)(f)


@_njit
def eigh3(A, w, Q):
    """Eigenvalues ``w`` (3,) and eigenvectors (columns of ``Q`` (3, 3)) of the symmetric
    ``A`` (3, 3), by cyclic Jacobi rotations (to round-off)."""
    for i in range(3):
        for j in range(3):
            Q[i, j] = 1.0 if i == j else 0.0
    eigh3_from(A, w, Q)


@_njit
def eigh3_from(A, w, Q):
    """:func:`eigh3` started from the orthonormal basis in ``Q`` (3, 3) (overwritten by the
    eigenvectors): Jacobi rotations of Q^T A Q. From the eigenvectors of a nearby matrix (the
    last Newton iterate's b_e) it converges in a sweep or two instead of four or five; the
    result does not depend on the start beyond round-off."""
    _eigh3_from(A, w, Q, np.empty((3, 3)))


@_njit
def _eigh3_from(A, w, Q, a):
    """:func:`eigh3_from` with the scratch (3, 3) ``a`` given: the kernels pass theirs, so that
    a call allocates nothing (an allocation per GIMP cost 40-70 ns of its 110-130 ns; inlining
    the function instead would double the kernel's compile time)."""
    for i in range(3):
        for j in range(i, 3):
            acc = 0.0
            for k in range(3):
                for l in range(3):
                    acc += Q[k, i] * A[k, l] * Q[l, j]
            a[i, j] = acc
            a[j, i] = acc
    for sweep in range(50):
        off = a[0, 1] ** 2 + a[0, 2] ** 2 + a[1, 2] ** 2
        scale = a[0, 0] ** 2 + a[1, 1] ** 2 + a[2, 2] ** 2
        if off <= 1e-34 * scale or off == 0.0:
            break
        for p in range(2):
            for q in range(p + 1, 3):
                apq = a[p, q]
                if apq == 0.0:
                    continue
                theta = (a[q, q] - a[p, p]) / (2.0 * apq)
                t = (1.0 if theta >= 0.0 else -1.0) / (abs(theta) + np.sqrt(theta * theta + 1.0))
                c = 1.0 / np.sqrt(t * t + 1.0)
                s = t * c
                for k in range(3):  # a <- J^T a J
                    akp, akq = a[k, p], a[k, q]
                    a[k, p] = c * akp - s * akq
                    a[k, q] = s * akp + c * akq
                for k in range(3):
                    apk, aqk = a[p, k], a[q, k]
                    a[p, k] = c * apk - s * aqk
                    a[q, k] = s * apk + c * aqk
                for k in range(3):
                    qkp, qkq = Q[k, p], Q[k, q]
                    Q[k, p] = c * qkp - s * qkq
                    Q[k, q] = s * qkp + c * qkq
    for i in range(3):
        w[i] = a[i, i]


def _inline(f):
    """A helper inlined into its caller (numba IR level): the caller's loop indices stay
    provably non-negative, so the 8 written-out lanes are consecutive addresses that LLVM's SLP
    vectoriser packs into SIMD loads, FMAs and stores."""
    return numba.njit(inline="always", fastmath=True)(f) if numba is not None else f


@_inline
def _comb3_4(dst, i, j, k, b, src, a0, a1, a2):
    """dst[i, j, k, b, :] = a0 src[0, b, :] + a1 src[1, b, :] + a2 src[2, b, :] (4 lanes)."""
    dst[i, j, k, b, 0] = a0 * src[0, b, 0] + a1 * src[1, b, 0] + a2 * src[2, b, 0]
    dst[i, j, k, b, 1] = a0 * src[0, b, 1] + a1 * src[1, b, 1] + a2 * src[2, b, 1]
    dst[i, j, k, b, 2] = a0 * src[0, b, 2] + a1 * src[1, b, 2] + a2 * src[2, b, 2]
    dst[i, j, k, b, 3] = a0 * src[0, b, 3] + a1 * src[1, b, 3] + a2 * src[2, b, 3]


@_inline
def _axpy3_4(dst, u, i, k, b, src, g0, g1, g2):
    """dst[u, i, k, b, :] += g0 src[i, 0, k, b, :] + g1 src[i, 1, k, b, :] + g2 src[i, 2, k, b, :]
    (4 lanes; all loads before the stores)."""
    x0 = dst[u, i, k, b, 0] + g0 * src[i, 0, k, b, 0] + g1 * src[i, 1, k, b, 0] + g2 * src[i, 2, k, b, 0]
    x1 = dst[u, i, k, b, 1] + g0 * src[i, 0, k, b, 1] + g1 * src[i, 1, k, b, 1] + g2 * src[i, 2, k, b, 1]
    x2 = dst[u, i, k, b, 2] + g0 * src[i, 0, k, b, 2] + g1 * src[i, 1, k, b, 2] + g2 * src[i, 2, k, b, 2]
    x3 = dst[u, i, k, b, 3] + g0 * src[i, 0, k, b, 3] + g1 * src[i, 1, k, b, 3] + g2 * src[i, 2, k, b, 3]
    dst[u, i, k, b, 0] = x0; dst[u, i, k, b, 1] = x1; dst[u, i, k, b, 2] = x2; dst[u, i, k, b, 3] = x3


@_njit(fastmath=True)
def hencky_group(du, local_block, gradS, idx, be_n, F_n, v_n, lam, mu, anchor, lin, codes, posmap, stride, ncodes,
                 tangent, f_int, data, F_out, J_out, be_out, sigma_out, Q_hint, Q_out,
                 order, guest_gradS, guest_idx, guest_anchor, guest_lo, held):
    """One stencil group of Hencky GIMPs (sorted by anchor), with guests; see the module docstring.

    Inputs per GIMP p of the group (m of them, state index ``idx[p]``): ``gradS`` (m, s, 3),
    ``anchor`` (m,) structured node of the stencil's first node (stencil node k is
    anchor + lin[k], its dofs 3 local_block[anchor + lin[k]] + (0, 1, 2)); by state index:
    ``be_n``, ``F_n`` (N, 3, 3), ``v_n`` (N,) start-of-step volume, ``lam``, ``mu`` (N,) Lame
    constants; ``Q_hint`` (N, 3, 3) a start for the eigenvectors of b_e (the last iterate's;
    the new ones are written to ``Q_out``, which may be ``Q_hint`` itself). The trial state is
    written by state index too. The stencil's node shifts ``lin`` (s,) and pattern codes
    ``codes`` (s, s); ``posmap`` and ``ncodes`` of the step's pattern. Adds to ``f_int`` and
    (``tangent``) ``data``; writes the trial state.

    ``order`` lists the GIMPs to do, run by run (a run: one stencil anchor): e >= 0 is GIMP e
    of the group, e < 0 the guest -1 - e. A guest is a GIMP of another group whose stencil is
    the contiguous node range [guest_lo, guest_lo + s_g) of this group's stencil at
    ``guest_anchor`` (e.g. a GIMP inside one cell, 8 nodes, in the 12-node stencil of GIMPs
    straddling that cell's top face): its element matrix is summed into the run's and
    scattered with it, so the run pays one scatter for both (``guest_gradS`` (m_g, s_g, 3),
    ``guest_idx``, ``guest_anchor``, ``guest_lo`` (m_g,)). Returns the position in ``order`` of
    the first inverted GIMP or -1.

    The tangent a_ijkl = v/J c_ijkl + v sigma_jl delta_ik, with c = A - tau_il delta_jk -
    tau_jl delta_ik the fully symmetric spatial elasticity of the numpy path's A, is built in
    Voigt form from the principal frame of b_e: c = sum_ac (D_ac - 2 tau_a delta_ac) N_a (x) N_c
    + sum_(a<b) G'_ab S_ab (x) S_ab, N_a = n_a n_a^T, S_ab = n_a n_b^T + n_b n_a^T,
    G'_ab = lam_b (tau_a - tau_b) / (lam_a - lam_b) - tau_b. The element matrix
    Ke[u, t, i, k] = sum_jl gx_uj a_ijkl gx_tl runs over the stencil nodes t in blocks of 4 SIMD
    lanes (zero gradients outside the GIMP's nodes), from the block that holds u on: Ke is
    symmetric (Ke[u, t, i, k] = Ke[t, u, k, i]), and the flush mirrors the blocks left out.

    ``held`` (3,) int: a displacement component held at every node of the step (1: the y of a
    plane-strain slice on rollers) has no element-matrix entries computed, in its rows or its
    columns (they stay zero; the solver zeroes those rows and columns all the same).
    """
    s = gradS.shape[1]
    nb = (s + 3) // 4
    buf = np.zeros((s, 3, 3, nb, 4))  # summed element matrix [u, i, k, t], t >= 4 (u // 4)
    T = np.zeros((3, 3, 3, nb, 4))  # [i, j, k, t] = sum_l a_ijkl gx_tl
    gxT = np.zeros((3, nb, 4))  # spatial gradients [j, t], zero outside the GIMP's nodes
    dof = np.empty(s, dtype=np.int64)
    dF = np.empty((3, 3)); be = np.empty((3, 3)); tmp = np.empty((3, 3))
    w = np.empty(3); Q = np.empty((3, 3)); inv = np.empty((3, 3))
    gx = np.empty((s, 3)); a = np.empty((3, 3, 3, 3)); tau_p = np.empty(3)
    Dt = np.empty((3, 3)); Gs = np.empty(3); C = np.empty((6, 6))
    Nv = np.empty((3, 6)); Sv = np.empty((3, 6)); X = np.empty((3, 6))
    VI = np.array([0, 1, 2, 0, 1, 0]); VJ = np.array([0, 1, 2, 1, 2, 2])  # Voigt pairs
    V = np.array([[0, 3, 5], [3, 1, 4], [5, 4, 2]])  # Voigt index of (i, j)
    PA = np.array([0, 1, 0]); PB = np.array([1, 2, 2])  # principal pairs a < b
    scratch = np.empty((3, 3))
    current = -1
    for e in range(order.shape[0]):
        entry = order[e]
        if entry >= 0:
            p = entry
            G = gradS
            q = idx[p]
            an = anchor[p]
            lo = 0
        else:
            p = -1 - entry
            G = guest_gradS
            q = guest_idx[p]
            an = guest_anchor[p]
            lo = guest_lo[p]
        sp = G.shape[1]
        b0, b1 = lo // 4, (lo + sp + 3) // 4  # the lane blocks the GIMP's nodes occupy
        for k in range(sp):
            dof[k] = 3 * local_block[an + lin[lo + k]]
        # dF = I + sum_s du_s (x) grad S_s
        for i in range(3):
            for j in range(3):
                dF[i, j] = 1.0 if i == j else 0.0
        for k in range(sp):
            for i in range(3):
                u = du[dof[k] + i]
                for j in range(3):
                    dF[i, j] += u * G[p, k, j]
        # F = dF F_n, J = det F
        for i in range(3):
            for j in range(3):
                acc = 0.0
                for k in range(3):
                    acc += dF[i, k] * F_n[q, k, j]
                F_out[q, i, j] = acc
        J = (F_out[q, 0, 0] * (F_out[q, 1, 1] * F_out[q, 2, 2] - F_out[q, 1, 2] * F_out[q, 2, 1])
             - F_out[q, 0, 1] * (F_out[q, 1, 0] * F_out[q, 2, 2] - F_out[q, 1, 2] * F_out[q, 2, 0])
             + F_out[q, 0, 2] * (F_out[q, 1, 0] * F_out[q, 2, 1] - F_out[q, 1, 1] * F_out[q, 2, 0]))
        if J <= 0.0:
            return e
        J_out[q] = J
        # b_e = dF b_e,n dF^T (symmetrised)
        for i in range(3):
            for j in range(3):
                acc = 0.0
                for k in range(3):
                    acc += dF[i, k] * be_n[q, k, j]
                tmp[i, j] = acc
        for i in range(3):
            for j in range(3):
                acc = 0.0
                for k in range(3):
                    acc += tmp[i, k] * dF[j, k]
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
        tr = 0.5 * (np.log(w[0]) + np.log(w[1]) + np.log(w[2]))
        for c in range(3):
            tau_p[c] = lam[q] * tr + 2.0 * mu[q] * 0.5 * np.log(w[c])
        for i in range(3):
            for j in range(3):
                acc = 0.0
                for c in range(3):
                    acc += Q[i, c] * tau_p[c] * Q[j, c]
                sigma_out[q, i, j] = acc / J
                be_out[q, i, j] = be[i, j]
        # current volume and spatial gradients grad S . dF^-1
        det = (dF[0, 0] * (dF[1, 1] * dF[2, 2] - dF[1, 2] * dF[2, 1])
               - dF[0, 1] * (dF[1, 0] * dF[2, 2] - dF[1, 2] * dF[2, 0])
               + dF[0, 2] * (dF[1, 0] * dF[2, 1] - dF[1, 1] * dF[2, 0]))
        inv[0, 0] = (dF[1, 1] * dF[2, 2] - dF[1, 2] * dF[2, 1]) / det
        inv[0, 1] = (dF[0, 2] * dF[2, 1] - dF[0, 1] * dF[2, 2]) / det
        inv[0, 2] = (dF[0, 1] * dF[1, 2] - dF[0, 2] * dF[1, 1]) / det
        inv[1, 0] = (dF[1, 2] * dF[2, 0] - dF[1, 0] * dF[2, 2]) / det
        inv[1, 1] = (dF[0, 0] * dF[2, 2] - dF[0, 2] * dF[2, 0]) / det
        inv[1, 2] = (dF[0, 2] * dF[1, 0] - dF[0, 0] * dF[1, 2]) / det
        inv[2, 0] = (dF[1, 0] * dF[2, 1] - dF[1, 1] * dF[2, 0]) / det
        inv[2, 1] = (dF[0, 1] * dF[2, 0] - dF[0, 0] * dF[2, 1]) / det
        inv[2, 2] = (dF[0, 0] * dF[1, 1] - dF[0, 1] * dF[1, 0]) / det
        v = v_n[q] * det
        for j in range(3):
            for b in range(b0, b1):
                gxT[j, b, 0] = 0.0; gxT[j, b, 1] = 0.0; gxT[j, b, 2] = 0.0; gxT[j, b, 3] = 0.0
        for k in range(sp):
            t = lo + k
            for j in range(3):
                acc = 0.0
                for l in range(3):
                    acc += G[p, k, l] * inv[l, j]
                gx[k, j] = acc
                gxT[j, t // 4, t % 4] = acc
        # internal force f_(k, i) += sum_j gx_kj v sigma_ij
        for k in range(sp):
            for i in range(3):
                acc = 0.0
                for j in range(3):
                    acc += gx[k, j] * sigma_out[q, i, j]
                f_int[dof[k] + i] += v * acc
        if not tangent:
            continue
        # principal moduli of c, times v / J: D - 2 diag(tau) and the shear moduli G'_ab
        scale = v / J
        for ca in range(3):
            for cc in range(3):
                Dt[ca, cc] = scale * (lam[q] + (2.0 * mu[q] - 2.0 * tau_p[ca] if ca == cc else 0.0))
        for r in range(3):
            ca, cb = PA[r], PB[r]
            la, lb = w[ca], w[cb]
            if abs(la - lb) <= 1e-10 * max(abs(la), abs(lb)):  # the limit for equal eigenvalues
                Gab = (lam[q] + 2.0 * mu[q]) * 0.5 / la - lam[q] * 0.5 / lb
            else:
                Gab = (tau_p[ca] - tau_p[cb]) / (la - lb)
            Gs[r] = scale * (Gab * lb - tau_p[cb])
        # Voigt vectors of N_a and S_ab, then C = sum Dt_ac N_a N_c^T + sum G'_r S_r S_r^T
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
            for J6 in range(I, 6):
                x = (Nv[0, I] * X[0, J6] + Nv[1, I] * X[1, J6] + Nv[2, I] * X[2, J6]
                     + Gs[0] * Sv[0, I] * Sv[0, J6] + Gs[1] * Sv[1, I] * Sv[1, J6]
                     + Gs[2] * Sv[2, I] * Sv[2, J6])
                C[I, J6] = x
                C[J6, I] = x
        for i in range(3):
            for j in range(3):
                for k in range(3):
                    for l in range(3):
                        a[i, j, k, l] = C[V[i, j], V[k, l]] + (v * sigma_out[q, j, l] if i == k else 0.0)
        # element matrix Ke[u, t, i, k] = sum_j gx_uj T[i, j, k, t], summed per stencil
        if an != current:
            if current >= 0:
                _flush(buf, current, lin, codes, posmap, stride, ncodes, data)
            current = an
        for i in range(3):
            if held[i]:
                continue
            for j in range(3):
                for k in range(3):
                    if held[k]:
                        continue
                    for b in range(b0, b1):
                        _comb3_4(T, i, j, k, b, gxT, a[i, j, k, 0], a[i, j, k, 1], a[i, j, k, 2])
        for k in range(sp):
            u = lo + k
            g0, g1, g2 = gx[k, 0], gx[k, 1], gx[k, 2]
            for i in range(3):
                if held[i]:
                    continue
                for kk in range(3):
                    if held[kk]:
                        continue
                    for b in range(u // 4, b1):
                        _axpy3_4(buf, u, i, kk, b, T, g0, g1, g2)
    if tangent and current >= 0:
        _flush(buf, current, lin, codes, posmap, stride, ncodes, data)
    return -1


@_njit
def _flush(buf, anchor, lin, codes, posmap, stride, ncodes, data):
    """Add the summed element matrix ``buf`` (s, 3, 3, nb, 4) [u, i, k, t] of the stencil at
    ``anchor`` to the matrix values ``data`` and clear it (block (u, t) entry (i, k) at
    posmap + i * stride[row node] + k: PETSc's AIJ layout). Only t >= 4 (u // 4) is in ``buf``;
    the other blocks are the mirror Ke[u, t, i, k] = Ke[t, u, k, i]."""
    s, nb = buf.shape[0], buf.shape[3]
    for u in range(s):
        node = anchor + lin[u]
        row = node * ncodes
        rs = stride[node]
        first = 4 * (u // 4)
        ub, ul = u // 4, u % 4
        for t in range(first):  # mirrored: Ke[u, t, i, k] = Ke[t, u, k, i]
            base = np.int64(posmap[row + codes[u, t]])
            for i in range(3):
                for k in range(3):
                    data[base + rs * i + k] += buf[t, k, i, ub, ul]
        for t in range(first, s):
            base = np.int64(posmap[row + codes[u, t]])
            tb, tl = t // 4, t % 4
            for i in range(3):
                for k in range(3):
                    data[base + rs * i + k] += buf[u, i, k, tb, tl]
    for u in range(s):  # clear what the kernel wrote
        for i in range(3):
            for k in range(3):
                for b in range(u // 4, nb):
                    buf[u, i, k, b, 0] = 0.0
                    buf[u, i, k, b, 1] = 0.0
                    buf[u, i, k, b, 2] = 0.0
                    buf[u, i, k, b, 3] = 0.0


@_njit
def stretch_diagonal(F, out):
    """``out`` (n, 3): the diagonal of U = sqrt(F^T F) for each F (n, 3, 3)."""
    C = np.empty((3, 3)); w = np.empty(3); Q = np.empty((3, 3))
    for p in range(F.shape[0]):
        for i in range(3):
            for j in range(3):
                acc = 0.0
                for k in range(3):
                    acc += F[p, k, i] * F[p, k, j]
                C[i, j] = acc
        eigh3(C, w, Q)
        for i in range(3):
            acc = 0.0
            for a in range(3):
                acc += Q[i, a] * Q[i, a] * np.sqrt(w[a])
            out[p, i] = acc


@_njit
def add_corner_blocks(sel, N, K, anchor, lin, codes, posmap, stride, ncodes, data):
    """data += N_a N_b K_c [a, b, (i, k)] for the contact corners ``sel``: ``N`` (nc, 8) their Q1
    basis, ``K`` (nc, 3, 3) their stiffness, ``anchor`` (nc,) the first node of their cell."""
    for r in range(sel.shape[0]):
        c = sel[r]
        for a in range(8):
            node = anchor[c] + lin[a]
            row = node * ncodes
            rs = stride[node]
            for b in range(8):
                base = np.int64(posmap[row + codes[a, b]])
                w = N[c, a] * N[c, b]
                for i in range(3):
                    for k in range(3):
                        data[base + rs * i + k] += w * K[c, i, k]


@_njit
def move_points(x, sel, S, anchor, lin, local_block, du):
    """x[sel[p]] += sum_k S[p, k] du(node anchor[p] + lin[k]) for one stencil group; ``du`` by
    local dof (3 local_block[node] + component)."""
    for p in range(sel.shape[0]):
        q = sel[p]
        for k in range(lin.shape[0]):
            b = 3 * local_block[anchor[p] + lin[k]]
            w = S[p, k]
            for i in range(3):
                x[q, i] += w * du[b + i]


@_njit
def add_scalar_blocks(anchor, lin, codes, posmap, stride, ncodes, K, data):
    """data += K[a, b] I3 on the node pairs (a, b) of the stencils at ``anchor`` (f,) (node
    shifts ``lin`` (s,), pattern codes ``codes`` (s, s)): the ghost-penalty faces."""
    s = lin.shape[0]
    for f in range(anchor.shape[0]):
        for a in range(s):
            node = anchor[f] + lin[a]
            row = node * ncodes
            rs = stride[node]
            for b in range(s):
                k = K[a, b]
                if k != 0.0:
                    base = np.int64(posmap[row + codes[a, b]])
                    data[base] += k
                    data[base + rs + 1] += k
                    data[base + 2 * rs + 2] += k


@_njit
def scalar_blocks_matvec(anchor, lin, local_block, K, du, out):
    """out += (sum over the stencils at ``anchor`` of K (x) I3) du, by local dof."""
    s = lin.shape[0]
    for f in range(anchor.shape[0]):
        for a in range(s):
            ra = 3 * local_block[anchor[f] + lin[a]]
            for b in range(s):
                k = K[a, b]
                if k != 0.0:
                    rb = 3 * local_block[anchor[f] + lin[b]]
                    out[ra] += k * du[rb]
                    out[ra + 1] += k * du[rb + 1]
                    out[ra + 2] += k * du[rb + 2]

