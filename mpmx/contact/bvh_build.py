"""The construction of the bounding-volume hierarchy of :mod:`mpmx.contact.bvh` (whose module
docstring describes the tree: heap order, median splits by centroid, axis-aligned and oriented
boxes in single precision, rounded outwards): :func:`build`, compiled, and its numpy twin
:func:`build_numpy`. The query, and the kernels it calls, stay in :mod:`mpmx.contact.bvh`
(numba's cache notices changes to a kernel's own file only, so a kernel and the kernels it
calls share a file: the build's here, the query's there)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mpmx import compiled
from mpmx.compiled import _njit

#: at most this many triangles per leaf (at least half as many, or all of them when fewer)
LEAF_SIZE = 8
#: boxes are widened by this times the surface's size [-] (far points round their distances
#: by ~1e-16 of them: exact up to 10^5 sizes away) ...
PAD = 1e-10
#: ... and this times its largest coordinate [-] (the rounding of the closest points)
PAD_COORD = 1e-12
#: a node's box along its principal axes is kept where its volume is below this times that of
#: its axis-aligned box
OBB_GAIN = 0.9
#: single-precision box sizes and bounds are moved outwards by this relative amount (float32
#: rounds by at most 2^-24 = 6e-8)
ROUND = 2.5e-7


@dataclass(frozen=True)
class BVH:
    """A bounding-box tree over a surface's triangles (module doc)."""

    origin: np.ndarray  # (3,) the boxes' origin: the centre of the surface's bounding box [m]
    aabb: np.ndarray  # (m, 8) float32 axis-aligned boxes: lo (3), hi (3), oriented (1 or 0), 0 [m]
    obb: np.ndarray  # (m, 16) float32 oriented boxes: centre (3), axes (3 rows), half sizes (3), 0 [m]
    order: np.ndarray  # (nf,) int64 triangle in each leaf slot
    starts: np.ndarray  # (2^depth + 1,) int64 leaf j holds slots starts[j]:starts[j + 1]
    triangles: np.ndarray  # (nf, 3, 3) the triangles in leaf-slot order [m]
    depth: int  # m = 2^(depth + 1) - 1 nodes

    @property
    def first_leaf(self) -> int:
        return (1 << self.depth) - 1

    def ranges(self) -> tuple[np.ndarray, np.ndarray]:
        """First and end slot (m,) of every node's triangles."""
        i = np.arange(len(self.aabb))
        level = np.floor(np.log2(i + 1)).astype(np.int64)
        j, nf = i - ((1 << level) - 1), len(self.order)
        return (j * nf) >> level, ((j + 1) * nf) >> level


def tree_depth(nf: int, leaf_size: int = LEAF_SIZE) -> int:
    """Levels below the root for ``nf`` triangles: the smallest d with ceil(nf / 2^d) <= leaf_size."""
    d = 0
    while -(-nf // (1 << d)) > leaf_size:
        d += 1
    return d


def _inputs(vertices, faces):
    vertices = np.asarray(vertices, dtype=float)
    faces = np.asarray(faces, dtype=np.int64)
    if len(faces) == 0:
        raise ValueError("a BVH needs at least one triangle")
    tri = np.ascontiguousarray(vertices[faces])  # (nf, 3, 3)
    centroids = np.ascontiguousarray(tri.sum(axis=1) / 3.0)
    lo, hi = tri.reshape(-1, 3).min(axis=0), tri.reshape(-1, 3).max(axis=0)
    pad = PAD * float(np.max(hi - lo)) + PAD_COORD * float(np.abs(tri).max())
    return tri, centroids, 0.5 * (lo + hi), pad, tree_depth(len(faces))


def build(vertices: np.ndarray, faces: np.ndarray) -> BVH:
    """The tree of the triangles ``vertices[faces]`` (``vertices`` (nv, 3) [m], ``faces`` (nf, 3)):
    compiled when numba is present, else :func:`build_numpy`."""
    if not compiled.AVAILABLE:
        return build_numpy(vertices, faces)
    tri, centroids, origin, pad, depth = _inputs(vertices, faces)
    order = np.arange(len(tri), dtype=np.int64)
    starts = np.empty((1 << depth) + 1, dtype=np.int64)
    _split(centroids, depth, order, starts)
    triangles = np.ascontiguousarray(tri[order])
    aabb = np.empty(((2 << depth) - 1, 8), dtype=np.float32)
    obb = np.empty(((2 << depth) - 1, 16), dtype=np.float32)
    _boxes(triangles - origin, depth, pad, aabb, obb)
    return BVH(origin=origin, aabb=aabb, obb=obb, order=order, starts=starts, triangles=triangles, depth=depth)


def build_numpy(vertices: np.ndarray, faces: np.ndarray) -> BVH:
    """:func:`build` with numpy, level by level: the same triangles in the same leaves (each node
    sorted instead of split at its median, which puts the same triangles on each side)."""
    tri, centroids, origin, pad, depth = _inputs(vertices, faces)
    nf = len(tri)
    order = np.arange(nf, dtype=np.int64)
    for k in range(depth):
        bounds = (np.arange((1 << k) + 1, dtype=np.int64) * nf) >> k
        c = centroids[order]
        extent = np.maximum.reduceat(c, bounds[:-1]) - np.minimum.reduceat(c, bounds[:-1])
        seg = np.repeat(np.arange(1 << k), np.diff(bounds))
        key = c[np.arange(nf), np.argmax(extent, axis=1)[seg]]
        order = order[np.lexsort((order, key, seg))]
    starts = (np.arange((1 << depth) + 1, dtype=np.int64) * nf) >> depth
    seg = np.repeat(np.arange(1 << depth), np.diff(starts))
    order = order[np.lexsort((order, seg))]  # each leaf by triangle index
    triangles = np.ascontiguousarray(tri[order])
    aabb = np.empty(((2 << depth) - 1, 8), dtype=np.float32)
    obb = np.empty(((2 << depth) - 1, 16), dtype=np.float32)
    for k in range(depth + 1):
        bounds = (np.arange((1 << k) + 1, dtype=np.int64) * nf) >> k
        level = slice((1 << k) - 1, (2 << k) - 1)
        aabb[level], obb[level] = _boxes_numpy(triangles - origin, bounds, pad)
    return BVH(origin=origin, aabb=aabb, obb=obb, order=order, starts=starts, triangles=triangles, depth=depth)


def _outwards(x: np.ndarray, up: bool) -> np.ndarray:
    """float32 of ``x`` moved outwards (up or down) by more than float32's rounding."""
    return (x + ROUND * np.abs(x) if up else x - ROUND * np.abs(x)).astype(np.float32)


def _boxes_numpy(triangles: np.ndarray, bounds: np.ndarray, pad: float) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned (m, 8) and oriented (m, 16) boxes of the m nodes holding slots
    bounds[i]:bounds[i + 1] (:func:`_box`)."""
    seg = np.repeat(np.arange(len(bounds) - 1), np.diff(bounds))
    lo = np.minimum.reduceat(triangles.min(axis=1), bounds[:-1])
    hi = np.maximum.reduceat(triangles.max(axis=1), bounds[:-1])
    c0 = 0.5 * (lo + hi)
    x = triangles - c0[seg][:, None]
    cov = np.add.reduceat(np.einsum("nvi,nvj->nij", x, x), bounds[:-1])
    vec = np.linalg.eigh(cov)[1]  # ascending eigenvalues: the largest spread last
    u, w = vec[:, :, 2], vec[:, :, 0]
    R = np.stack([u, np.cross(w, u), w], axis=1)  # (m, 3, 3) rows: the box's axes
    local = np.einsum("nkj,nvj->nvk", R[seg], x)
    l_lo = np.minimum.reduceat(local.min(axis=1), bounds[:-1])
    l_hi = np.maximum.reduceat(local.max(axis=1), bounds[:-1])
    oriented = np.prod(l_hi - l_lo + 2.0 * pad, axis=1) < OBB_GAIN * np.prod(hi - lo + 2.0 * pad, axis=1)
    aabb = np.zeros((len(lo), 8), dtype=np.float32)
    aabb[:, :3], aabb[:, 3:6], aabb[:, 6] = _outwards(lo - pad, False), _outwards(hi + pad, True), oriented
    obb = np.zeros((len(lo), 16), dtype=np.float32)
    obb[:, :3] = np.where(oriented[:, None], c0 + np.einsum("nkj,nk->nj", R, 0.5 * (l_lo + l_hi)), c0)
    obb[:, 3:12] = np.where(oriented[:, None], R.reshape(-1, 9), np.eye(3).ravel())
    # the half sizes in the stored (single precision) centre and axes, rounded up
    x = triangles - obb[seg, None, :3].astype(float)
    local = np.abs(np.einsum("nkj,nvj->nvk", obb[seg, 3:12].astype(float).reshape(-1, 3, 3), x))
    obb[:, 12:15] = _outwards(np.maximum.reduceat(local.max(axis=1), bounds[:-1]) + pad, True)
    return aabb, obb


# ------------------------------------------------------------------------------- kernels
@_njit
def _before(centroids, axis, a, b):
    """Triangle a comes before b along ``axis``: a smaller centroid, or the same and a < b."""
    ca, cb = centroids[a, axis], centroids[b, axis]
    return ca < cb or (ca == cb and a < b)


@_njit
def _select(order, s, e, k, centroids, axis):
    """Rearrange ``order[s:e]`` so that ``order[s:k]`` are its k - s first triangles along
    ``axis`` (:func:`_before`) and ``order[k:e]`` the others (quickselect, median of three)."""
    lo, hi = s, e - 1
    while lo < hi:
        mid = (lo + hi) // 2
        a, b, c = order[lo], order[mid], order[hi]
        if _before(centroids, axis, a, b):
            if _before(centroids, axis, b, c):
                pi = mid
            elif _before(centroids, axis, a, c):
                pi = hi
            else:
                pi = lo
        else:
            if _before(centroids, axis, a, c):
                pi = lo
            elif _before(centroids, axis, b, c):
                pi = hi
            else:
                pi = mid
        pivot = order[pi]
        order[pi], order[hi] = order[hi], pivot
        store = lo
        for i in range(lo, hi):
            if _before(centroids, axis, order[i], pivot):
                order[i], order[store] = order[store], order[i]
                store += 1
        order[store], order[hi] = order[hi], order[store]
        if store == k:
            return
        if store < k:
            lo = store + 1
        else:
            hi = store - 1


@_njit
def _split(centroids, depth, order, starts):
    """The leaves (module doc) into ``order`` (nf,) (the identity on entry) and ``starts``."""
    nf = centroids.shape[0]
    for k in range(depth):
        for j in range(1 << k):
            s, e, mid = (j * nf) >> k, ((j + 1) * nf) >> k, ((2 * j + 1) * nf) >> (k + 1)
            ext0 = ext1 = ext2 = 0.0
            for a in range(3):
                cmin, cmax = np.inf, -np.inf
                for i in range(s, e):
                    v = centroids[order[i], a]
                    cmin, cmax = min(cmin, v), max(cmax, v)
                if a == 0:
                    ext0 = cmax - cmin
                elif a == 1:
                    ext1 = cmax - cmin
                else:
                    ext2 = cmax - cmin
            axis = 0
            if ext1 > ext0:
                axis = 1
            if ext2 > max(ext0, ext1):
                axis = 2
            _select(order, s, e, mid, centroids, axis)
    for j in range((1 << depth) + 1):
        starts[j] = (j * nf) >> depth
    for j in range(1 << depth):
        s, e = starts[j], starts[j + 1]
        for i in range(s + 1, e):  # the leaf by triangle index
            t = order[i]
            m = i
            while m > s and order[m - 1] > t:
                order[m] = order[m - 1]
                m -= 1
            order[m] = t


@_njit
def _jacobi3(a, v):
    """Eigenvectors of the symmetric (3, 3) ``a`` into the columns of ``v`` and its eigenvalues
    onto its diagonal (cyclic Jacobi rotations, in place)."""
    for r in range(3):
        for c in range(3):
            v[r, c] = 1.0 if r == c else 0.0
    for sweep in range(50):
        off = a[0, 1] ** 2 + a[0, 2] ** 2 + a[1, 2] ** 2
        if off <= 1e-32 * (a[0, 0] ** 2 + a[1, 1] ** 2 + a[2, 2] ** 2):
            return
        for p in range(2):
            for q in range(p + 1, 3):
                if a[p, q] == 0.0:
                    continue
                theta = (a[q, q] - a[p, p]) / (2.0 * a[p, q])
                t = 1.0 / (abs(theta) + np.sqrt(theta * theta + 1.0))
                if theta < 0.0:
                    t = -t
                c = 1.0 / np.sqrt(t * t + 1.0)
                s = t * c
                for k in range(3):
                    akp, akq = a[k, p], a[k, q]
                    a[k, p], a[k, q] = c * akp - s * akq, s * akp + c * akq
                for k in range(3):
                    apk, aqk = a[p, k], a[q, k]
                    a[p, k], a[q, k] = c * apk - s * aqk, s * apk + c * aqk
                for k in range(3):
                    vkp, vkq = v[k, p], v[k, q]
                    v[k, p], v[k, q] = c * vkp - s * vkq, s * vkp + c * vkq


@_njit
def _box(T, s, e, pad, aabb, obb, i, a, v, R):
    """The two boxes of node i, holding the triangles ``T[s:e]`` (module doc), into ``aabb[i]``
    and ``obb[i]``; ``a``, ``v``, ``R`` (3, 3) scratch."""
    lo0 = lo1 = lo2 = np.inf
    hi0 = hi1 = hi2 = -np.inf
    for f in range(s, e):
        for c in range(3):
            lo0, hi0 = min(lo0, T[f, c, 0]), max(hi0, T[f, c, 0])
            lo1, hi1 = min(lo1, T[f, c, 1]), max(hi1, T[f, c, 1])
            lo2, hi2 = min(lo2, T[f, c, 2]), max(hi2, T[f, c, 2])
    c0, c1, c2 = 0.5 * (lo0 + hi0), 0.5 * (lo1 + hi1), 0.5 * (lo2 + hi2)
    a[:, :] = 0.0
    for f in range(s, e):
        for c in range(3):
            x0, x1, x2 = T[f, c, 0] - c0, T[f, c, 1] - c1, T[f, c, 2] - c2
            a[0, 0] += x0 * x0
            a[0, 1] += x0 * x1
            a[0, 2] += x0 * x2
            a[1, 1] += x1 * x1
            a[1, 2] += x1 * x2
            a[2, 2] += x2 * x2
    a[1, 0], a[2, 0], a[2, 1] = a[0, 1], a[0, 2], a[1, 2]
    _jacobi3(a, v)
    big, small = 0, 0
    for k in range(1, 3):
        if a[k, k] > a[big, big]:
            big = k
        if a[k, k] <= a[small, small]:
            small = k
    if small == big:  # all the same spread
        small = (big + 1) % 3
    for k in range(3):
        R[0, k], R[2, k] = v[k, big], v[k, small]  # u: the largest spread, w: the smallest
    R[1, 0] = R[2, 1] * R[0, 2] - R[2, 2] * R[0, 1]  # w x u
    R[1, 1] = R[2, 2] * R[0, 0] - R[2, 0] * R[0, 2]
    R[1, 2] = R[2, 0] * R[0, 1] - R[2, 1] * R[0, 0]
    l_lo0 = l_lo1 = l_lo2 = np.inf
    l_hi0 = l_hi1 = l_hi2 = -np.inf
    for f in range(s, e):
        for c in range(3):
            x0, x1, x2 = T[f, c, 0] - c0, T[f, c, 1] - c1, T[f, c, 2] - c2
            l0 = R[0, 0] * x0 + R[0, 1] * x1 + R[0, 2] * x2
            l1 = R[1, 0] * x0 + R[1, 1] * x1 + R[1, 2] * x2
            l2 = R[2, 0] * x0 + R[2, 1] * x1 + R[2, 2] * x2
            l_lo0, l_hi0 = min(l_lo0, l0), max(l_hi0, l0)
            l_lo1, l_hi1 = min(l_lo1, l1), max(l_hi1, l1)
            l_lo2, l_hi2 = min(l_lo2, l2), max(l_hi2, l2)
    vol_obb = (l_hi0 - l_lo0 + 2.0 * pad) * (l_hi1 - l_lo1 + 2.0 * pad) * (l_hi2 - l_lo2 + 2.0 * pad)
    vol_box = (hi0 - lo0 + 2.0 * pad) * (hi1 - lo1 + 2.0 * pad) * (hi2 - lo2 + 2.0 * pad)
    oriented = vol_obb < OBB_GAIN * vol_box
    aabb[i, 0] = (lo0 - pad) - ROUND * abs(lo0 - pad)
    aabb[i, 1] = (lo1 - pad) - ROUND * abs(lo1 - pad)
    aabb[i, 2] = (lo2 - pad) - ROUND * abs(lo2 - pad)
    aabb[i, 3] = (hi0 + pad) + ROUND * abs(hi0 + pad)
    aabb[i, 4] = (hi1 + pad) + ROUND * abs(hi1 + pad)
    aabb[i, 5] = (hi2 + pad) + ROUND * abs(hi2 + pad)
    aabb[i, 6], aabb[i, 7] = 1.0 if oriented else 0.0, 0.0
    if oriented:
        m0, m1, m2 = 0.5 * (l_lo0 + l_hi0), 0.5 * (l_lo1 + l_hi1), 0.5 * (l_lo2 + l_hi2)
        obb[i, 0] = c0 + R[0, 0] * m0 + R[1, 0] * m1 + R[2, 0] * m2
        obb[i, 1] = c1 + R[0, 1] * m0 + R[1, 1] * m1 + R[2, 1] * m2
        obb[i, 2] = c2 + R[0, 2] * m0 + R[1, 2] * m1 + R[2, 2] * m2
        for j in range(3):
            for k in range(3):
                obb[i, 3 + 3 * j + k] = R[j, k]
    else:
        obb[i, 0], obb[i, 1], obb[i, 2] = c0, c1, c2
        for j in range(3):
            for k in range(3):
                obb[i, 3 + 3 * j + k] = 1.0 if j == k else 0.0
    # the half sizes in the stored (single precision) centre and axes, rounded up
    e0 = e1 = e2 = 0.0
    n0, n1, n2 = np.float64(obb[i, 0]), np.float64(obb[i, 1]), np.float64(obb[i, 2])
    for f in range(s, e):
        for c in range(3):
            x0, x1, x2 = T[f, c, 0] - n0, T[f, c, 1] - n1, T[f, c, 2] - n2
            e0 = max(e0, abs(np.float64(obb[i, 3]) * x0 + np.float64(obb[i, 4]) * x1 + np.float64(obb[i, 5]) * x2))
            e1 = max(e1, abs(np.float64(obb[i, 6]) * x0 + np.float64(obb[i, 7]) * x1 + np.float64(obb[i, 8]) * x2))
            e2 = max(e2, abs(np.float64(obb[i, 9]) * x0 + np.float64(obb[i, 10]) * x1 + np.float64(obb[i, 11]) * x2))
    obb[i, 12] = (e0 + pad) * (1.0 + ROUND)
    obb[i, 13] = (e1 + pad) * (1.0 + ROUND)
    obb[i, 14] = (e2 + pad) * (1.0 + ROUND)
    obb[i, 15] = 0.0


@_njit
def _boxes(T, depth, pad, aabb, obb):
    """The boxes of all nodes of the tree of the triangles ``T`` (nf, 3, 3) in leaf-slot order."""
    nf = T.shape[0]
    a, v, R = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    for k in range(depth + 1):
        for j in range(1 << k):
            _box(T, (j * nf) >> k, ((j + 1) * nf) >> k, pad, aabb, obb, (1 << k) - 1 + j, a, v, R)
