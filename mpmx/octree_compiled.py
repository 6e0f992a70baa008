"""Compiled (numba) kernels of the octree's step setup, each with its numpy twin
(``tests/test_octree_system.py`` checks them against each other): the GIMP basis on the leaves
(:func:`mpmx.octree.gimp_basis`) and its reduction through T
(:meth:`mpmx.octree_system.OctreeMesh.reduce`), fused in :func:`folded_pieces`; the point
location (:meth:`mpmx.octree.Octree.locate_lattice`) and the split test's samples
(:func:`mpmx.octree.split_to_leaves`); the stencil grouping; the contact corners' weights,
their positions and the scatter of their forces in each evaluation
(:class:`mpmx.octree_loads.LeafCorners`). The block pattern and AIJ layout of the Newton
matrix are in :mod:`mpmx.octree_pattern`."""
from __future__ import annotations

import numpy as np

from mpmx.compiled import AVAILABLE, _njit  # noqa: F401 (AVAILABLE: re-exported)

#: a leaf face within FACE_TOLERANCE h (h: the finest leaf size) of a GIMP box's face does not
#: cut the box (:func:`_gimp_pieces`) ...
FACE_TOLERANCE = 1e-9
#: ... so the box's corners are located this far inside it (more than FACE_TOLERANCE h): the
#: piece of an uncut axis is then in the leaf that holds the box, never in the neighbour that a
#: face within the tolerance separates off (where its basis was extrapolated: cells filled
#: 0.27 to 2.1 times, and a wrong equilibrium, when GIMP faces sat 1e-10 h past leaf faces)
CORNER_PULL = 2e-9


@_njit
def _gimp_pieces(x, l, leaf, leaf_lo, leaf_size, conn, h, bounds, nodes, S, G, piece_leaf, piece_w,
                 live_only):
    """One GIMP of :func:`leaf_pieces`: box ``x`` +/- ``l`` (3,), corner leaves ``leaf`` (8,);
    writes ``nodes`` (64,), ``S`` (64,), ``G`` (64, 3) (with ``live_only``, only those of the
    pieces of positive volume), ``piece_leaf``, ``piece_w`` (8,); ``bounds`` (3, 3) scratch."""
    vol = 1.0
    for d in range(3):
        lo = x[d] - l[d]
        hi = x[d] + l[d]
        vol *= hi - lo
        cut = -np.inf
        for c in range(8):
            e = leaf[c]
            for face in (leaf_lo[e, d], leaf_lo[e, d] + leaf_size[e]):
                if face > lo + FACE_TOLERANCE * h and face < hi - FACE_TOLERANCE * h and face > cut:
                    cut = face
        bounds[d, 0] = lo
        bounds[d, 1] = cut if cut > -np.inf else hi
        bounds[d, 2] = hi
    for i in range(2):
        for j in range(2):
            for k in range(2):
                p = 4 * i + 2 * j + k
                w = 1.0
                a0, b0 = bounds[0, i], bounds[0, i + 1]
                a1, b1 = bounds[1, j], bounds[1, j + 1]
                a2, b2 = bounds[2, k], bounds[2, k + 1]
                w *= b0 - a0
                w *= b1 - a1
                w *= b2 - a2
                w /= vol
                e = leaf[i + 2 * j + 4 * k]
                sz = leaf_size[e]
                xi0 = (0.5 * (a0 + b0) - leaf_lo[e, 0]) / sz
                xi1 = (0.5 * (a1 + b1) - leaf_lo[e, 1]) / sz
                xi2 = (0.5 * (a2 + b2) - leaf_lo[e, 2]) / sz
                piece_leaf[p] = e
                piece_w[p] = w
                if live_only and w <= 0.0:
                    continue
                for a in range(8):
                    o0, o1, o2 = a & 1, (a >> 1) & 1, (a >> 2) & 1
                    f0 = xi0 if o0 else 1.0 - xi0
                    f1 = xi1 if o1 else 1.0 - xi1
                    f2 = xi2 if o2 else 1.0 - xi2
                    s0 = 1.0 if o0 else -1.0
                    s1 = 1.0 if o1 else -1.0
                    s2 = 1.0 if o2 else -1.0
                    col = 8 * p + a
                    nodes[col] = conn[e, a]
                    S[col] = w * f0 * f1 * f2
                    G[col, 0] = w * s0 * f1 * f2 / sz
                    G[col, 1] = w * f0 * s1 * f2 / sz
                    G[col, 2] = w * f0 * f1 * s2 / sz


@_njit
def leaf_pieces(x, l, leaf, leaf_lo, leaf_size, conn, h, nodes, S, G, piece_leaf, piece_w):
    """Per GIMP box x +/- l (n, 3) whose 8 (pulled-in) corners lie in the leaves ``leaf``
    (n, 8), corner c at offset (c & 1, c >> 1 & 1, c >> 2 & 1): the cut plane per axis (a face
    of a corner's leaf strictly inside the box), the 8 pieces and the volume-weighted Q1 basis
    of their leaves at their centroids, written to ``nodes`` (n, 64), ``S`` (n, 64), ``G``
    (n, 64, 3), ``piece_leaf``, ``piece_w`` (n, 8); piece p = 4 i + 2 j + k holds corner
    i + 2 j + 4 k (the order of the numpy twin)."""
    bounds = np.empty((3, 3))  # per axis: lo, cut (or hi), hi
    for q in range(x.shape[0]):
        _gimp_pieces(x[q], l[q], leaf[q], leaf_lo, leaf_size, conn, h, bounds, nodes[q], S[q], G[q],
                     piece_leaf[q], piece_w[q], False)


@_njit
def _fold_one(nodes, S, G, piece_w, indptr, indices, data, out_nodes, out_vals):
    """(S, grad S) T of one GIMP (the numpy twin: :meth:`mpmx.octree_system.OctreeMesh.reduce`):
    the entries of its live pieces (``piece_w`` (k / 8,) > 0) on leaf ``nodes`` (k,) with values
    ``S`` (k,) and ``G`` (k, 3) folded through T (CSR ``indptr``, ``indices``, ``data``) onto
    free nodes, duplicates summed, sorted by free node, into ``out_nodes`` (w,) and
    ``out_vals`` (w, 4) (S, then grad S): the number of free nodes, -1 beyond w."""
    w = out_nodes.shape[0]
    m = 0
    for e in range(nodes.shape[0]):
        if piece_w[e // 8] <= 0.0:
            continue
        a = nodes[e]
        for t in range(indptr[a], indptr[a + 1]):
            j = indices[t]
            wt = data[t]
            r = 0
            while r < m and out_nodes[r] != j:
                r += 1
            if r == m:
                if m == w:
                    return -1
                out_nodes[m] = j
                for v in range(4):
                    out_vals[m, v] = 0.0
                m += 1
            out_vals[r, 0] += S[e] * wt
            for v in range(3):
                out_vals[r, 1 + v] += G[e, v] * wt
    for r in range(1, m):  # insertion sort by free node
        r2 = r
        while r2 > 0 and out_nodes[r2 - 1] > out_nodes[r2]:
            tmp = out_nodes[r2 - 1]
            out_nodes[r2 - 1] = out_nodes[r2]
            out_nodes[r2] = tmp
            for v in range(4):
                x = out_vals[r2 - 1, v]
                out_vals[r2 - 1, v] = out_vals[r2, v]
                out_vals[r2, v] = x
            r2 -= 1
    return m


@_njit
def folded_pieces(x, l, leaf, leaf_lo, leaf_size, conn, h, indptr, indices, data, width,
                  piece_leaf, piece_w, count):
    """:func:`leaf_pieces` then :func:`_fold_one`, GIMP by GIMP, without the (n, 64) arrays:
    ``piece_leaf``, ``piece_w`` (n, 8) and ``count`` (n,) are written, and the reduced
    stencils are returned packed, GIMP after GIMP: (sum count,) free nodes and (sum count, 4)
    values (S, grad S). ``width``: the most free nodes of one GIMP (64 times the longest row
    of T is safe)."""
    n = x.shape[0]
    bounds = np.empty((3, 3))
    nodes, S, G = np.empty(64, dtype=np.int64), np.empty(64), np.empty((64, 3))
    bn, bv = np.empty(width, dtype=np.int64), np.empty((width, 4))
    cols, vals = np.empty(max(27 * n, 64), dtype=np.int64), np.empty((max(27 * n, 64), 4))
    pos = 0
    for q in range(n):
        _gimp_pieces(x[q], l[q], leaf[q], leaf_lo, leaf_size, conn, h, bounds, nodes, S, G,
                     piece_leaf[q], piece_w[q], True)
        m = _fold_one(nodes, S, G, piece_w[q], indptr, indices, data, bn, bv)
        cols, vals = _append(cols, vals, pos, bn, bv, m)
        pos += m
        count[q] = m
    return cols[:pos], vals[:pos]


@_njit
def _append(cols, vals, pos, bn, bv, m):
    """``cols``, ``vals`` with the m entries of ``bn``, ``bv`` written at ``pos`` (grown,
    doubled, when full)."""
    if pos + m > cols.size:
        c2, v2 = np.empty(2 * cols.size + m, dtype=np.int64), np.empty((2 * cols.size + m, 4))
        c2[:pos], v2[:pos] = cols[:pos], vals[:pos]
        cols, vals = c2, v2
    cols[pos:pos + m] = bn[:m]
    vals[pos:pos + m] = bv[:m]
    return cols, vals


@_njit
def fold_packed(nodes, S, G, piece_w, indptr, indices, data, width, count):
    """:func:`_fold_one` of each row of ``nodes`` (n, k), ``S``, ``G``, ``piece_w``, packed GIMP
    after GIMP: (sum count,) free nodes and (sum count, 4) values; ``count`` (n,) written.
    ``width``: the most free nodes of a row (k times the longest row of T is safe)."""
    n = nodes.shape[0]
    bn, bv = np.empty(width, dtype=np.int64), np.empty((width, 4))
    cols, vals = np.empty(max(8 * n, 64), dtype=np.int64), np.empty((max(8 * n, 64), 4))
    pos = 0
    for q in range(n):
        m = _fold_one(nodes[q], S[q], G[q], piece_w[q], indptr, indices, data, bn, bv)
        cols, vals = _append(cols, vals, pos, bn, bv, m)
        pos += m
        count[q] = m
    return cols[:pos], vals[:pos]


@_njit
def locate_cells(points, n, max_level, sorted_keys, order, present, anchors, levels, out):
    """The leaf holding each lattice cell ``points`` (k, 3) int64 (-1 outside the domain of
    ``n`` (3,) base cells), written to ``out`` (k,) (the numpy twin:
    :meth:`mpmx.octree.Octree.locate_lattice`): per point, the cell key at each level of
    ``present`` (finest first) is looked up in the leaves' ``sorted_keys`` (``order``: their
    leaf index), after a check of the previous point's leaf (``anchors`` (m, 3), ``levels``
    (m,)), which the corners of one GIMP box usually share."""
    k = points.shape[0]
    nk = sorted_keys.size
    last = -1
    for q in range(k):
        p0, p1, p2 = points[q, 0], points[q, 1], points[q, 2]
        if (p0 < 0 or p1 < 0 or p2 < 0 or p0 >= (n[0] << max_level) or p1 >= (n[1] << max_level)
                or p2 >= (n[2] << max_level)):
            out[q] = -1
            continue
        if last >= 0:
            s = 1 << (max_level - levels[last])
            a = anchors[last]
            if a[0] <= p0 < a[0] + s and a[1] <= p1 < a[1] + s and a[2] <= p2 < a[2] + s:
                out[q] = last
                continue
        found = -1
        for level in present:
            sh = max_level - level
            m0, m1 = n[0] << level, n[1] << level
            key = (((p2 >> sh) * m1 + (p1 >> sh)) * m0 + (p0 >> sh)) * (max_level + 1) + level
            pos = np.searchsorted(sorted_keys, key)
            if pos < nk and sorted_keys[pos] == key:
                found = order[pos]
                break
        out[q] = found
        if found >= 0:
            last = found


@_njit
def locate_corners(x, l, origin, h, n, max_level, sorted_keys, order, present, anchors, levels, out):
    """:func:`locate_cells` of the 8 corners of each box ``x`` +/- ``l`` (N, 3) pulled in by
    ``CORNER_PULL`` h (corner c at offset (c & 1, c >> 1 & 1, c >> 2 & 1)), into ``out`` (N, 8);
    the arithmetic of :func:`mpmx.octree.clipped_boxes` and :meth:`mpmx.octree.Octree.locate`."""
    pull = CORNER_PULL * h
    cells = np.empty((8 * x.shape[0], 3), dtype=np.int64)
    for q in range(x.shape[0]):
        for c in range(8):
            for d in range(3):
                f = 2.0 * ((c >> d) & 1) - 1.0
                reach = max(l[q, d] - pull, 0.0)
                cells[8 * q + c, d] = np.int64(np.floor((x[q, d] + reach * f - origin[d]) / h))
    locate_cells(cells, n, max_level, sorted_keys, order, present, anchors, levels, out.reshape(-1))


@_njit
def locate_samples(x, l, cand, offsets, origin, h, n, max_level, sorted_keys, order, present, anchors, levels,
                   out):
    """:func:`locate_cells` of the points x[q] + l[q] * offsets[j] (``offsets`` (S, 3), in
    units of the half-widths) of the boxes ``cand`` (k,) of ``x``, ``l`` (N, 3), into ``out``
    (k, S); the arithmetic of :func:`mpmx.octree.split_to_leaves` and
    :meth:`mpmx.octree.Octree.locate` (the numpy twin)."""
    ns = offsets.shape[0]
    cells = np.empty((ns, 3), dtype=np.int64)
    for t in range(cand.shape[0]):
        q = cand[t]
        for j in range(ns):
            for d in range(3):
                cells[j, d] = np.int64(np.floor((x[q, d] + l[q, d] * offsets[j, d] - origin[d]) / h))
        locate_cells(cells, n, max_level, sorted_keys, order, present, anchors, levels, out[t])


@_njit
def distinct_rows(col, first, gimps, s):
    """The distinct stencils among the rows ``col[first[g]:first[g] + s]`` of the GIMPs
    ``gimps`` (m,), by a hash table on the rows' contents: (m,) the distinct row of each, in
    order of first appearance, and (c,) the first GIMP (index into ``gimps``) of each."""
    m = gimps.size
    size = 1
    while size < 2 * m:
        size *= 2
    table = np.full(size, -1, dtype=np.int64)
    ids = np.empty(m, dtype=np.int64)
    reps = np.empty(m, dtype=np.int64)
    c = 0
    for e in range(m):
        a = first[gimps[e]]
        h = np.int64(s)
        for k in range(s):
            h = h * np.int64(1000003) ^ col[a + k]
        slot = h & (size - 1)
        while True:
            d = table[slot]
            if d < 0:
                table[slot] = c
                reps[c] = e
                ids[e] = c
                c += 1
                break
            b = first[gimps[reps[d]]]
            same = True
            for k in range(s):
                if col[b + k] != col[a + k]:
                    same = False
                    break
            if same:
                ids[e] = d
                break
            slot = (slot + 1) & (size - 1)
    return ids, reps[:c].copy()


@_njit
def gather_group(col, val, first, gimps, which, c, s, order, S, G):
    """``order`` (m,): the GIMPs of a group by stencil ``which`` (m,) in 0..c-1, stable (a
    counting sort); ``S`` (m, s), ``G`` (m, s, 3): their packed values ``val`` (S, grad S) in
    that order."""
    m = gimps.size
    start = np.zeros(c + 1, dtype=np.int64)
    for e in range(m):
        start[which[e] + 1] += 1
    for d in range(c):
        start[d + 1] += start[d]
    for e in range(m):
        order[start[which[e]]] = e
        start[which[e]] += 1
    for i in range(m):
        a = first[gimps[order[i]]]
        for k in range(s):
            S[i, k] = val[a + k, 0]
            for v in range(3):
                G[i, k, v] = val[a + k, 1 + v]


_HASH = np.random.default_rng(14).integers(1, 2**62, size=128, dtype=np.int64) | 1


def unique_rows(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """np.unique(rows, axis=0, return_inverse=True) for (m, s) int64 rows, through a 64-bit
    hash of each row (checked: a collision falls back to the row sort); the numpy twin of
    :func:`distinct_rows` (:func:`stencil_group`)."""
    if rows.shape[1] > _HASH.size:
        u, inv = np.unique(rows, axis=0, return_inverse=True)
        return u, inv.ravel()
    with np.errstate(over="ignore"):
        key = (rows * _HASH[:rows.shape[1]]).sum(axis=1)  # wraps modulo 2^64
    ukey, first, inv = np.unique(key, return_index=True, return_inverse=True)
    uniq = rows[first]
    if not np.array_equal(uniq[inv], rows):  # a collision
        u, inv = np.unique(rows, axis=0, return_inverse=True)
        return u, inv.ravel()
    order = np.lexsort(uniq.T[::-1])  # the distinct rows in np.unique's (lexicographic) order
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    return uniq[order], rank[inv]


def stencil_group(col: np.ndarray, val: np.ndarray, first: np.ndarray, gimps: np.ndarray, s: int):
    """One stencil size of :func:`mpmx.octree_system.group_stencils`: the GIMPs ``gimps`` (m,)
    whose packed stencils start at ``first[gimps]`` sorted by stencil, their stencil index
    (m,), the distinct stencils (c, s) in lexicographic order, S (m, s) and grad S (m, s, 3)."""
    ids, reps = distinct_rows(col, first, gimps, s)
    stencils = col[first[gimps[reps]][:, None] + np.arange(s)]
    lex = np.lexsort(stencils.T[::-1])  # np.unique's (lexicographic) order
    rank = np.empty_like(lex)
    rank[lex] = np.arange(lex.size)
    which = rank[ids]
    m = gimps.size
    order, S, G = np.empty(m, dtype=np.int64), np.empty((m, s)), np.empty((m, s, 3))
    gather_group(col, val, first, gimps, which, lex.size, s, order, S, G)
    return gimps[order], which[order], stencils[lex], S, G


def fold_entries(T, nodes: np.ndarray, S: np.ndarray, G: np.ndarray, piece_w: np.ndarray):
    """:meth:`mpmx.octree_system.OctreeMesh.reduce` of (S, grad S) (N, k), (N, k, 3) on leaf
    ``nodes`` (N, k) through T (scipy CSR) by :func:`fold_packed`, the pieces of ``piece_w``
    (N, k / 8) <= 0 left out: (row, free node, values (., 4)), sorted by row then free node."""
    n = nodes.shape[0]
    count = np.empty(n, dtype=np.int64)
    col, val = fold_packed(np.ascontiguousarray(nodes, dtype=np.int64), np.ascontiguousarray(S),
                           np.ascontiguousarray(G), np.ascontiguousarray(piece_w), T.indptr.astype(np.int64),
                           T.indices.astype(np.int64), T.data.astype(float),
                           nodes.shape[1] * max(int(np.diff(T.indptr).max()), 1), count)
    return np.repeat(np.arange(n, dtype=np.int64), count), col, val


@_njit
def corner_weights(xi, leaf, conn, indptr, indices, data, width, nodes, N):
    """The contact corners' Q1 basis folded through T, padded (the numpy twin:
    :meth:`mpmx.octree_system.OctreeMesh.reduce_padded`): corner q at local coordinates
    ``xi`` (nc, 3) of leaf ``leaf`` (nc,) (nodes ``conn`` (m, 8)); ``nodes`` (nc, w) and ``N``
    (nc, w) get its free nodes (ascending) and weights, padded to w with its first free node at
    weight 0 (nothing is written when ``nodes`` is (nc, 0): a first pass for w). Returns the
    most free nodes of a corner. ``width``: a bound of that (8 times the longest row of T)."""
    nc = xi.shape[0]
    bn, bv = np.empty(width, dtype=np.int64), np.empty((width, 4))
    S, G, one = np.empty(8), np.zeros((8, 3)), np.ones(1)
    most = 0
    for q in range(nc):
        for a in range(8):
            f0 = xi[q, 0] if a & 1 else 1.0 - xi[q, 0]
            f1 = xi[q, 1] if (a >> 1) & 1 else 1.0 - xi[q, 1]
            f2 = xi[q, 2] if (a >> 2) & 1 else 1.0 - xi[q, 2]
            S[a] = f0 * f1 * f2
        m = _fold_one(conn[leaf[q]], S, G, one, indptr, indices, data, bn, bv)
        most = max(most, m)
        if nodes.shape[1] == 0:
            continue
        for r in range(nodes.shape[1]):
            nodes[q, r] = bn[r] if r < m else bn[0]
            N[q, r] = bv[r, 0] if r < m else 0.0
    return most


@_njit
def add_corner_stiffness(active, row, N, K, slots, data):
    """data[slots[row[c], a, b, k]] += N[c, a] N[c, b] K[c, k] for the corners ``active``: the
    contact corners' stiffness N N^T (x) K_c on the AIJ values ``data`` (the numpy twin:
    :meth:`mpmx.octree_loads.LeafCorners.stiffness` with ``compiled`` False);
    ``row`` (nc,) the row of each corner's leaf in ``slots`` (L, w, w, 9), ``K`` (nc, 3, 3)."""
    w = N.shape[1]
    for t in range(active.shape[0]):
        c = active[t]
        r = row[c]
        for a in range(w):
            na = N[c, a]
            if na == 0.0:
                continue
            for b in range(w):
                nab = na * N[c, b]
                if nab == 0.0:
                    continue
                for i in range(3):
                    for j in range(3):
                        data[slots[r, a, b, 3 * i + j]] += nab * K[c, i, j]


@_njit
def corner_positions(X, N, nodes, du, x):
    """x[c] = X[c] + sum_a N[c, a] du[3 nodes[c, a] : +3]: the contact corners' current
    positions (nc, 3) [m] from their start-of-step ``X`` (nc, 3), folded basis ``N`` (nc, w)
    on free ``nodes`` (nc, w) and the free dofs ``du`` (3 f,) (the numpy twin:
    :func:`mpmx.contact.penalty.narrow_phase`'s einsum)."""
    for c in range(X.shape[0]):
        s0 = 0.0
        s1 = 0.0
        s2 = 0.0
        for a in range(N.shape[1]):
            na = N[c, a]
            k = 3 * nodes[c, a]
            s0 += na * du[k]
            s1 += na * du[k + 1]
            s2 += na * du[k + 2]
        x[c, 0] = X[c, 0] + s0
        x[c, 1] = X[c, 1] + s1
        x[c, 2] = X[c, 2] + s2


@_njit
def add_corner_forces(nodes, N, force, f):
    """f[3 nodes[c, a] + i] += N[c, a] force[c, i]: the contact corners' forces ``force``
    (nc, 3) [N] spread on the dofs ``f`` (3 f,) with the folded basis ``N`` (nc, w) on free
    ``nodes`` (nc, w) (the numpy twin: the bincount of
    :meth:`mpmx.octree_loads.LeafCorners.evaluate` with ``compiled`` False)."""
    for c in range(N.shape[0]):
        for a in range(N.shape[1]):
            na = N[c, a]
            k = 3 * nodes[c, a]
            for i in range(3):
                f[k + i] += na * force[c, i]
