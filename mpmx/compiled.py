"""Compiled (numba) kernels for the hot loop of a Newton iteration, used when numba is present.

:func:`hencky_group` fuses, GIMP by GIMP, what :meth:`mpmx.assembly.StepSystem._gimp_chunk`
does with numpy for Hencky elasticity: dF, b_e, its spectral decomposition, the Kirchhoff
stress, the consistent tangent, the internal force and the element matrix, summed per stencil
(cell) and added to the BAIJ values. It follows the same formulas (``mpmx/materials/hencky.py``,
``mpmx/assembly.py``); ``tests/test_compiled.py`` checks that both give the same r and K. Only
the upper blocks (t >= u) of each element matrix are computed: Hencky hyperelasticity with
its geometric term has a symmetric tangent (|K - K^T| / |K| = 1e-18, also tested).

Measured (bench/mpm_vs_fem.py, 32^3 cells, 262,144 GIMPs): material + assembly 1.78 s with numpy.
"""
from __future__ import annotations

import numpy as np

try:
    import numba
except ImportError:  # pragma: no cover - numba is a Debian package of the set-up
    numba = None

AVAILABLE = numba is not None


def _njit(f=None, fastmath=False):
    if f is None:
        return lambda g: _njit(g, fastmath)
    return numba.njit(cache=True, nogil=True, fastmath=fastmath)(f) if numba is not None else f


@_njit
def eigh3(A, w, Q):
    """Eigenvalues ``w`` (3,) and eigenvectors (columns of ``Q`` (3, 3)) of the symmetric
    ``A`` (3, 3), by cyclic Jacobi rotations (to round-off)."""
    a = A.copy()
    for i in range(3):
        for j in range(3):
            Q[i, j] = 1.0 if i == j else 0.0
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


@_njit(fastmath=True)
def hencky_group(du, dofs, gradS, idx, be_n, F_n, v_n, lam, mu, anchor, lin, codes, posmap, ncodes,
                 tangent, f_int, data, dF_out, F_out, J_out, be_out, tau_out, sigma_out):
    """One stencil group of Hencky GIMPs (sorted by anchor); see the module docstring.

    Inputs per GIMP p of the group (m of them, state index ``idx[p]``): ``dofs`` (m, s, 3)
    local dofs of its stencil, ``gradS`` (m, s, 3), ``anchor`` (m,) structured node of the
    stencil's first node; by state index: ``be_n``, ``F_n`` (N, 3, 3), ``v_n`` (N,)
    start-of-step volume, ``lam``, ``mu`` (N,) Lame constants. The trial state is written by
    state index too. The
    stencil's node shifts ``lin`` (s,) and pattern codes ``codes`` (s, s); ``posmap`` and
    ``ncodes`` of the step's pattern. Adds to ``f_int`` and (``tangent``) ``data``; writes the
    trial state. Returns the index of the first inverted GIMP or -1.
    """
    m, s = dofs.shape[0], dofs.shape[1]
    buf = np.zeros((s, s, 3, 3))
    dF = np.empty((3, 3)); be = np.empty((3, 3)); tmp = np.empty((3, 3))
    w = np.empty(3); Q = np.empty((3, 3)); inv = np.empty((3, 3))
    gx = np.empty((s, 3)); a = np.empty((3, 3, 3, 3)); T = np.empty((3, s, 3, 3))
    Nq = np.empty((3, 3, 3)); tau_p = np.empty(3); dtl = np.empty((3, 3)); P = np.empty((3, 3))
    current = -1
    for p in range(m):
        q = idx[p]
        # dF = I + sum_s du_s (x) grad S_s
        for i in range(3):
            for j in range(3):
                dF[i, j] = 1.0 if i == j else 0.0
        for k in range(s):
            for i in range(3):
                u = du[dofs[p, k, i]]
                for j in range(3):
                    dF[i, j] += u * gradS[p, k, j]
        # F = dF F_n, J = det F
        for i in range(3):
            for j in range(3):
                acc = 0.0
                for k in range(3):
                    acc += dF[i, k] * F_n[q, k, j]
                F_out[q, i, j] = acc
                dF_out[q, i, j] = dF[i, j]
        Fp = F_out[q]
        J = (Fp[0, 0] * (Fp[1, 1] * Fp[2, 2] - Fp[1, 2] * Fp[2, 1])
             - Fp[0, 1] * (Fp[1, 0] * Fp[2, 2] - Fp[1, 2] * Fp[2, 0])
             + Fp[0, 2] * (Fp[1, 0] * Fp[2, 1] - Fp[1, 1] * Fp[2, 0]))
        if J <= 0.0:
            return p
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
        eigh3(be, w, Q)
        if w[0] <= 0.0 or w[1] <= 0.0 or w[2] <= 0.0:
            return p
        tr = 0.5 * (np.log(w[0]) + np.log(w[1]) + np.log(w[2]))
        for c in range(3):
            tau_p[c] = lam[q] * tr + 2.0 * mu[q] * 0.5 * np.log(w[c])
        for i in range(3):
            for j in range(3):
                acc = 0.0
                for c in range(3):
                    acc += Q[i, c] * tau_p[c] * Q[j, c]
                tau_out[q, i, j] = acc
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
        for k in range(s):
            for j in range(3):
                acc = 0.0
                for l in range(3):
                    acc += gradS[p, k, l] * inv[l, j]
                gx[k, j] = acc
        # internal force f_(k, i) += sum_j gx_kj v sigma_ij
        for k in range(s):
            for i in range(3):
                acc = 0.0
                for j in range(3):
                    acc += gx[k, j] * sigma_out[q, i, j]
                f_int[dofs[p, k, i]] += v * acc
        if not tangent:
            continue
        # spectral tangent: M_aacc = d tau_a / d lam_c, M_abab = M_abba = G_ab / 2 (a != b);
        # A_ijkl = 2 C_ijkn b_nl with C = Q M Q (four indices); a = A v / J - v sigma_il d_jk
        for c in range(3):
            for d in range(3):
                dtl[c, d] = (lam[q] + (2.0 * mu[q] if c == d else 0.0)) * 0.5 / w[d]
        for c in range(3):
            for i in range(3):
                for j in range(3):
                    Nq[c, i, j] = Q[i, c] * Q[j, c]
        for i in range(3):
            for j in range(3):
                for k in range(3):
                    for l in range(3):
                        a[i, j, k, l] = 0.0
        # C . b_e: N_c b_e = lam_c N_c, so the diagonal part is sum_a N_a (x) P_a with
        # P_a = sum_c 2 (d tau_a / d lam_c) lam_c N_c; then the off-diagonal pairs
        for ca in range(3):
            for k in range(3):
                for l in range(3):
                    acc = 0.0
                    for cc in range(3):
                        acc += 2.0 * dtl[ca, cc] * w[cc] * Nq[cc, k, l]
                    P[k, l] = acc
            for i in range(3):
                for j in range(3):
                    x = Nq[ca, i, j]
                    for k in range(3):
                        for l in range(3):
                            a[i, j, k, l] += x * P[k, l]
        for ca in range(3):
            for cb in range(ca + 1, 3):
                la, lb = w[ca], w[cb]
                if abs(la - lb) <= 1e-10 * max(abs(la), abs(lb)):
                    G = dtl[ca, ca] - dtl[ca, cb]
                else:
                    G = (tau_p[ca] - tau_p[cb]) / (la - lb)
                # 2 * (G / 2) * S_ab (x) (S_ab b_e),  S_ab = q_a q_b^T + q_b q_a^T
                for i in range(3):
                    for j in range(3):
                        Sij = Q[i, ca] * Q[j, cb] + Q[i, cb] * Q[j, ca]
                        if Sij == 0.0:
                            continue
                        for k in range(3):
                            for l in range(3):
                                Sb = Q[k, ca] * Q[l, cb] * lb + Q[k, cb] * Q[l, ca] * la
                                a[i, j, k, l] += G * Sij * Sb
        scale = v / J
        for i in range(3):
            for j in range(3):
                for k in range(3):
                    for l in range(3):
                        a[i, j, k, l] *= scale
        for i in range(3):
            for l in range(3):
                x = v * sigma_out[q, i, l]
                for j in range(3):
                    a[i, j, j, l] -= x
        # element matrix Ke[u, t, i, k] = sum_jl gx_uj a_ijkl gx_tl, summed per stencil
        if anchor[p] != current:
            if current >= 0:
                _flush(buf, current, lin, codes, posmap, ncodes, data)
            current = anchor[p]
        for j in range(3):  # T[j, t, i, k] = sum_l a_ijkl gx_tl
            for t in range(s):
                for i in range(3):
                    for k in range(3):
                        T[j, t, i, k] = (a[i, j, k, 0] * gx[t, 0] + a[i, j, k, 1] * gx[t, 1]
                                         + a[i, j, k, 2] * gx[t, 2])
        for u in range(s):  # buf[u, t, i, k] += sum_j gx_uj T[j, t, i, k], t >= u (Ke symmetric)
            g0, g1, g2 = gx[u, 0], gx[u, 1], gx[u, 2]
            for t in range(u, s):
                for i in range(3):
                    for k in range(3):
                        buf[u, t, i, k] += g0 * T[0, t, i, k] + g1 * T[1, t, i, k] + g2 * T[2, t, i, k]
    if tangent and current >= 0:
        _flush(buf, current, lin, codes, posmap, ncodes, data)
    return -1


@_njit
def _flush(buf, anchor, lin, codes, posmap, ncodes, data):
    """Add the summed element matrix ``buf`` (s, s, 3, 3) of the stencil at ``anchor``."""
    s = buf.shape[0]
    for u in range(s):
        row = (anchor + lin[u]) * ncodes
        for t in range(s):
            base = np.int64(posmap[row + codes[u, t]]) * 9
            if t >= u:
                for i in range(3):
                    for k in range(3):
                        data[base + 3 * i + k] += buf[u, t, i, k]
            else:  # the lower blocks mirror the upper ones: Ke[u, t, i, k] = Ke[t, u, k, i]
                for i in range(3):
                    for k in range(3):
                        data[base + 3 * i + k] += buf[t, u, k, i]
    for u in range(s):
        for t in range(u, s):
            for i in range(3):
                for k in range(3):
                    buf[u, t, i, k] = 0.0


@_njit
def closest_on_triangles(points, triangles, closest, tri):
    """For each of ``points`` (n, 3) the closest point on any of ``triangles`` (nf, 3, 3),
    written to ``closest`` (n, 3), and that triangle's index ``tri`` (n,): the first one at the
    smallest distance (Ericson, Real-Time Collision Detection, 5.1.5, by Voronoi regions)."""
    n, nf = points.shape[0], triangles.shape[0]
    q = np.empty(3)
    for i in range(n):
        px, py, pz = points[i, 0], points[i, 1], points[i, 2]
        best = np.inf
        for f in range(nf):
            ax, ay, az = triangles[f, 0, 0], triangles[f, 0, 1], triangles[f, 0, 2]
            bx, by, bz = triangles[f, 1, 0], triangles[f, 1, 1], triangles[f, 1, 2]
            cx, cy, cz = triangles[f, 2, 0], triangles[f, 2, 1], triangles[f, 2, 2]
            abx, aby, abz = bx - ax, by - ay, bz - az
            acx, acy, acz = cx - ax, cy - ay, cz - az
            apx, apy, apz = px - ax, py - ay, pz - az
            d1 = abx * apx + aby * apy + abz * apz
            d2 = acx * apx + acy * apy + acz * apz
            bpx, bpy, bpz = px - bx, py - by, pz - bz
            d3 = abx * bpx + aby * bpy + abz * bpz
            d4 = acx * bpx + acy * bpy + acz * bpz
            cpx, cpy, cpz = px - cx, py - cy, pz - cz
            d5 = abx * cpx + aby * cpy + abz * cpz
            d6 = acx * cpx + acy * cpy + acz * cpz
            vc = d1 * d4 - d3 * d2
            vb = d5 * d2 - d1 * d6
            va = d3 * d6 - d5 * d4
            if d1 <= 0.0 and d2 <= 0.0:
                q[0], q[1], q[2] = ax, ay, az
            elif d3 >= 0.0 and d4 <= d3:
                q[0], q[1], q[2] = bx, by, bz
            elif vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
                v = d1 / (d1 - d3)
                q[0], q[1], q[2] = ax + v * abx, ay + v * aby, az + v * abz
            elif d6 >= 0.0 and d5 <= d6:
                q[0], q[1], q[2] = cx, cy, cz
            elif vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
                w = d2 / (d2 - d6)
                q[0], q[1], q[2] = ax + w * acx, ay + w * acy, az + w * acz
            elif va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
                w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
                q[0], q[1], q[2] = bx + w * (cx - bx), by + w * (cy - by), bz + w * (cz - bz)
            else:
                denom = 1.0 / (va + vb + vc)
                v = vb * denom
                w = vc * denom
                q[0] = ax + abx * v + acx * w
                q[1] = ay + aby * v + acy * w
                q[2] = az + abz * v + acz * w
            d = (q[0] - px) ** 2 + (q[1] - py) ** 2 + (q[2] - pz) ** 2
            if d < best:
                best = d
                closest[i, 0], closest[i, 1], closest[i, 2] = q[0], q[1], q[2]
                tri[i] = f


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
def corners_near_box(x, l, signs, lo, hi, out):
    """Flat ids 8 p + c of the corners x_p + l_p * signs_c (8 of each of the n GIMPs) inside the
    box [lo, hi] (3,), written to ``out`` (8 n,); returns how many."""
    count = 0
    for p in range(x.shape[0]):
        for c in range(8):
            inside = True
            for d in range(3):
                y = x[p, d] + l[p, d] * signs[c, d]
                if y < lo[d] or y > hi[d]:
                    inside = False
                    break
            if inside:
                out[count] = 8 * p + c
                count += 1
    return count


@_njit
def gimp_basis_group(sel, xi, volume, v, mx, my, mz, h, S, gradS):
    """The loop of :func:`mpmx.gimp.gimp_basis` for one stencil group (GIMPs ``sel``, shape
    (mx, my, mz)), in the same order of operations: ``S`` (n, s), ``gradS`` (n, s, 3)."""
    sx, sy = mx + 1, my + 1
    g1 = np.array([-1.0, 1.0]) / h
    for r in range(sel.shape[0]):
        p = sel[r]
        for kz in range(mz):
            for ky in range(my):
                for kx in range(mx):
                    w = volume[p, kx, ky, kz] / v[p]
                    x0, x1, x2 = xi[p, kx, ky, kz, 0], xi[p, kx, ky, kz, 1], xi[p, kx, ky, kz, 2]
                    for a in range(8):
                        ox, oy, oz = a & 1, (a >> 1) & 1, (a >> 2) & 1
                        fx = x0 if ox else 1.0 - x0
                        fy = x1 if oy else 1.0 - x1
                        fz = x2 if oz else 1.0 - x2
                        gx, gy, gz = g1[ox], g1[oy], g1[oz]
                        k = ((kz + oz) * sy + (ky + oy)) * sx + (kx + ox)
                        S[r, k] += w * (fx * fy * fz)
                        gradS[r, k, 0] += w * (gx * fy * fz)
                        gradS[r, k, 1] += w * (fx * gy * fz)
                        gradS[r, k, 2] += w * (fx * fy * gz)


@_njit
def add_corner_blocks(sel, N, K, anchor, lin, codes, posmap, ncodes, data):
    """data += N_a N_b K_c [a, b, (i, k)] for the contact corners ``sel``: ``N`` (nc, 8) their Q1
    basis, ``K`` (nc, 3, 3) their stiffness, ``anchor`` (nc,) the first node of their cell."""
    for r in range(sel.shape[0]):
        c = sel[r]
        for a in range(8):
            row = (anchor[c] + lin[a]) * ncodes
            for b in range(8):
                base = np.int64(posmap[row + codes[a, b]]) * 9
                w = N[c, a] * N[c, b]
                for i in range(3):
                    for k in range(3):
                        data[base + 3 * i + k] += w * K[c, i, k]
