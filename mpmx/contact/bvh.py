"""Bounding-volume hierarchy over the triangles of a rigid surface: the exact closest triangle,
point and feature of many points, at a cost per point that grows like log(triangles).

The tree is built once per surface (:mod:`mpmx.contact.bvh_build`), at its placed position
(queries shift the points by the body's translation, so it never needs a rebuild), and kept in
flat arrays, in heap order:

* ``depth`` is the smallest d with at most :data:`LEAF_SIZE` triangles per leaf when the nf
  triangles are split evenly over 2^d leaves; node i (0 the root) has children 2i + 1, 2i + 2,
  the leaves are nodes 2^d - 1 ... 2^(d+1) - 2, and node j of level k holds the leaf slots
  ``[floor(j nf / 2^k), floor((j + 1) nf / 2^k))``: leaves of LEAF_SIZE / 2 to LEAF_SIZE
  triangles, no child pointers;
* a node's triangles are split at that index (the median) by their centroids along the longest
  axis of the node's centroid box (ties: the lower axis; equal centroids: the lower triangle), so
  the tree is a function of the surface alone; each leaf lists its triangles by index;
* every node has two boxes holding its triangles: the axis-aligned one (``aabb``) and the box
  along the principal axes of its vertices (``obb``: a thin slab where the surface is nearly
  flat, whatever its tilt, where an axis-aligned box is as thick as it is wide), kept where its
  volume is below :data:`OBB_GAIN` times the other's. Both are single precision, relative to
  the centre of the surface's bounding box (``origin``, so that a surface far from (0, 0, 0)
  loses no precision), widened by :data:`PAD` times the surface's size (and :data:`PAD_COORD`
  times its largest coordinate) and rounded outwards; the oriented one's distance is lowered by
  :data:`SHRINK` for its single-precision axes: the distances are lower bounds.

The query (:func:`closest`) is a depth-first traversal with a stack, nearer child first (by the
axis-aligned boxes), that skips every node whose axis-aligned box, or then (once a triangle has
been measured) its oriented box, lies farther than the best squared distance so far; nodes *at*
that distance are still visited. The exact point-triangle routine :func:`_point_triangle` runs
at the leaves. The answer is the exhaustive search's, bit for bit: the smallest distance, and
among triangles at exactly that distance (a point nearest to a shared edge or vertex) the lowest
index, whose feature code then gives the signed distance (:mod:`mpmx.contact.features`). The
points are shared out over numba's threads.

The oriented boxes are what keeps the cost logarithmic away from the surface: a point at a
distance h from a surface with triangles of size s passes about h / s axis-aligned leaf boxes of
a tilted, nearly flat patch (each as thick as it is wide), and a few oriented ones.
bench/contact_search.py (10^5 points in a shell 0.95 < r < 1.05 around a unit sphere): 38 boxes
and triangles measured per point at 804 triangles, 110 at 1.3 million (6.5 more per doubling);
0.9 to 5.6 us per point in random order (memory: 0.5 to 2.2 us with the points in spatial
order), 7 to 33 times faster than trimesh's r-tree and a k-d tree (804 to 81,920 triangles).

:func:`build_numpy` and :func:`closest_numpy` are the numpy twins (the fallback without numba,
and the tests' reference): the same leaves, level by level (numpy's eigenvectors: boxes that
may differ in the last digits, or in direction where two spreads are alike); the query
breadth-first over all points at once from an upper bound found by a greedy descent.

The compiled point-triangle routine (:func:`_point_triangle`, twin of
:func:`mpmx.contact.features.closest_on_triangle_numpy`) and the exhaustive search
(:func:`closest_on_triangles`, for the smallest surfaces) live here too, beside the traversal
that calls them: numba's cache of a kernel notices changes to its own file only, not to a
jitted function it calls from another module.
"""
from __future__ import annotations

import numpy as np

from mpmx import compiled
from mpmx.compiled import _njit
from mpmx.contact.bvh_build import (BVH, LEAF_SIZE, OBB_GAIN, PAD, PAD_COORD, ROUND,  # noqa: F401
                                    build, build_numpy, tree_depth)
from mpmx.contact.features import closest_on_triangle_numpy

try:
    from numba import get_num_threads, prange
except ImportError:  # pragma: no cover - numba is a Debian package of the set-up
    prange = range

    def get_num_threads():
        return 1

#: distances^2 to oriented boxes are lowered by this factor: the single-precision axes R are
#: orthonormal to about 1e-7, |R y|^2 <= (1 + 2.2e-7) |y|^2
SHRINK = 1.0 - 5e-7


def closest(bvh: BVH, points: np.ndarray, work: np.ndarray | None = None
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closest point (n, 3) on the surface of ``bvh`` of each of ``points`` (n, 3) [m], its
    triangle (n,) (the lowest index at the smallest distance) and feature code (n,): compiled
    when numba is present, else :func:`closest_numpy`. ``work`` (n, 3) int64, if given (and
    compiled): the axis-aligned boxes, oriented boxes and triangles measured for each point."""
    if not compiled.AVAILABLE:
        return closest_numpy(bvh, points)
    n = len(points)
    out = np.empty((n, 3)), np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
    if work is None:
        work = np.empty((n, 3), dtype=np.int64)
    _closest(np.ascontiguousarray(points, dtype=float), bvh.origin, bvh.aabb, bvh.obb, bvh.starts, bvh.order,
             bvh.triangles, bvh.depth, max(1, min(get_num_threads(), n)), *out, work)
    return out


def _box_d2_numpy(p: np.ndarray, aabb: np.ndarray, obb: np.ndarray) -> np.ndarray:
    """A lower bound (n,) of the squared distance of points ``p`` (n, 3) to the nodes of boxes
    ``aabb`` (n, 8), ``obb`` (n, 16): the larger of the two boxes' (as the kernel's)."""
    aabb, obb = aabb.astype(float), obb.astype(float)
    t = np.maximum(np.maximum(aabb[:, :3] - p, p - aabb[:, 3:6]), 0.0)
    d_aabb = t[:, 0] * t[:, 0] + t[:, 1] * t[:, 1] + t[:, 2] * t[:, 2]
    local = np.einsum("nkj,nj->nk", obb[:, 3:12].reshape(-1, 3, 3), p - obb[:, :3])
    t = np.maximum(np.abs(local) - obb[:, 12:15], 0.0)
    d_obb = (t[:, 0] * t[:, 0] + t[:, 1] * t[:, 1] + t[:, 2] * t[:, 2]) * SHRINK
    return np.where(aabb[:, 6] > 0.0, np.maximum(d_aabb, d_obb), d_aabb)


def _norm2(r: np.ndarray) -> np.ndarray:
    """|r|^2 (n,) of rows r (n, 3), summed in the kernels' order (the same rounding)."""
    return r[:, 0] * r[:, 0] + r[:, 1] * r[:, 1] + r[:, 2] * r[:, 2]


def _leaf_pairs(bvh: BVH, owner: np.ndarray, leaf: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(owner, slot) for every triangle slot of each leaf ``leaf[i]`` of ``owner[i]``."""
    first, counts = bvh.starts[leaf], bvh.starts[leaf + 1] - bvh.starts[leaf]
    offsets = np.cumsum(counts) - counts
    slot = np.arange(counts.sum()) - np.repeat(offsets - first, counts)
    return np.repeat(owner, counts), slot


def closest_numpy(bvh: BVH, points: np.ndarray, chunk: int = 4096) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`closest` with numpy: per chunk of points, an upper bound of each point's squared
    distance from the leaf a greedy descent (nearer box first) reaches, then all (point, node)
    pairs level by level, keeping the nodes within that bound, and the exact step on the leaves'
    triangles (the smallest distance, then the lowest triangle index)."""
    points = np.asarray(points, dtype=float)
    n = len(points)
    out = np.empty((n, 3)), np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
    d2 = lambda p, i: _box_d2_numpy(p - bvh.origin, bvh.aabb[i], bvh.obb[i])  # noqa: E731
    for lo in range(0, n, chunk):
        p = points[lo:lo + chunk]
        m = len(p)
        node = np.zeros(m, dtype=np.int64)
        for _ in range(bvh.depth):
            left = 2 * node + 1
            node = np.where(d2(p, left) <= d2(p, left + 1), left, left + 1)
        owner, slot = _leaf_pairs(bvh, np.arange(m), node - bvh.first_leaf)
        q, _ = closest_on_triangle_numpy(p[owner], bvh.triangles[slot])
        bound = np.full(m, np.inf)
        np.fmin.at(bound, owner, _norm2(q - p[owner]))
        owner, node = np.arange(m), np.zeros(m, dtype=np.int64)
        for level in range(bvh.depth + 1):
            keep = d2(p[owner], node) <= bound[owner]
            owner, node = owner[keep], node[keep]
            if level < bvh.depth:
                owner, node = np.repeat(owner, 2), (2 * node[:, None] + [1, 2]).ravel()
        owner, slot = _leaf_pairs(bvh, owner, node - bvh.first_leaf)
        q, code = closest_on_triangle_numpy(p[owner], bvh.triangles[slot])
        dist2 = _norm2(q - p[owner])
        tri = bvh.order[slot]
        pick = np.lexsort((tri, dist2, owner))  # by point, distance (NaN last), triangle
        pick = pick[np.unique(owner[pick], return_index=True)[1]]
        out[0][lo:lo + m], out[1][lo:lo + m], out[2][lo:lo + m] = q[pick], tri[pick], code[pick]
    return out


# ------------------------------------------------------------------------------- kernels
@_njit
def _point_triangle(px, py, pz, T, f):
    """Closest point (qx, qy, qz) of p on the triangle T[f] (3, 3) and its feature code
    (:mod:`mpmx.contact.features`: 0 face, 1 + k vertex k, 4 + k edge k -> k + 1), by Voronoi
    regions (Ericson, Real-Time Collision Detection, 5.1.5). A degenerate triangle (a zero-length
    edge, or zero area) never divides by zero: a zero-length edge is no region of its own, and a
    point that reaches the interior of a zero-area triangle gets vertex 0 (a point of the
    triangle; on a closed surface its points are its neighbours', which give the distance)."""
    ax, ay, az = T[f, 0, 0], T[f, 0, 1], T[f, 0, 2]
    bx, by, bz = T[f, 1, 0], T[f, 1, 1], T[f, 1, 2]
    cx, cy, cz = T[f, 2, 0], T[f, 2, 1], T[f, 2, 2]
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
        return ax, ay, az, 1
    if d3 >= 0.0 and d4 <= d3:
        return bx, by, bz, 2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0 and d1 - d3 > 0.0:
        v = d1 / (d1 - d3)
        return ax + v * abx, ay + v * aby, az + v * abz, 4
    if d6 >= 0.0 and d5 <= d6:
        return cx, cy, cz, 3
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0 and d2 - d6 > 0.0:
        w = d2 / (d2 - d6)
        return ax + w * acx, ay + w * acy, az + w * acz, 6
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0 and (d4 - d3) + (d5 - d6) > 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return bx + w * (cx - bx), by + w * (cy - by), bz + w * (cz - bz), 5
    if not va + vb + vc > 0.0:
        return ax, ay, az, 1
    denom = 1.0 / (va + vb + vc)
    v = vb * denom
    w = vc * denom
    return ax + abx * v + acx * w, ay + aby * v + acy * w, az + abz * v + acz * w, 0


@_njit
def closest_on_triangles(points, triangles, closest, tri, feature):
    """For each of ``points`` (n, 3) the closest point on any of ``triangles`` (nf, 3, 3),
    written to ``closest`` (n, 3), that triangle's index ``tri`` (n,) (the first one at the
    smallest distance) and the feature code of the point in it, ``feature`` (n,)."""
    for i in range(points.shape[0]):
        px, py, pz = points[i, 0], points[i, 1], points[i, 2]
        best = np.inf
        for f in range(triangles.shape[0]):
            qx, qy, qz, code = _point_triangle(px, py, pz, triangles, f)
            d = (qx - px) ** 2 + (qy - py) ** 2 + (qz - pz) ** 2
            if d < best:
                best = d
                closest[i, 0], closest[i, 1], closest[i, 2] = qx, qy, qz
                tri[i] = f
                feature[i] = code


@_njit
def closest_feature(points, triangles, closest, feature):
    """For each of ``points`` (n, 3) the closest point on its own triangle ``triangles[i]``
    (n, 3, 3), written to ``closest`` (n, 3), and its feature code ``feature`` (n,) (the
    classification after a candidate search)."""
    for i in range(points.shape[0]):
        qx, qy, qz, code = _point_triangle(points[i, 0], points[i, 1], points[i, 2], triangles, i)
        closest[i, 0], closest[i, 1], closest[i, 2] = qx, qy, qz
        feature[i] = code


@_njit
def _aabb_d2(aabb, i, px, py, pz):
    """The squared distance of p to the axis-aligned box of node i (a lower bound)."""
    d = 0.0
    t = max(np.float64(aabb[i, 0]) - px, px - np.float64(aabb[i, 3]))
    if t > 0.0:
        d += t * t
    t = max(np.float64(aabb[i, 1]) - py, py - np.float64(aabb[i, 4]))
    if t > 0.0:
        d += t * t
    t = max(np.float64(aabb[i, 2]) - pz, pz - np.float64(aabb[i, 5]))
    if t > 0.0:
        d += t * t
    return d


@_njit
def _obb_d2(obb, i, px, py, pz):
    """A lower bound of the squared distance of p to the oriented box of node i (module doc)."""
    dx = px - np.float64(obb[i, 0])
    dy = py - np.float64(obb[i, 1])
    dz = pz - np.float64(obb[i, 2])
    d = 0.0
    t = abs(np.float64(obb[i, 3]) * dx + np.float64(obb[i, 4]) * dy + np.float64(obb[i, 5]) * dz) \
        - np.float64(obb[i, 12])
    if t > 0.0:
        d += t * t
    t = abs(np.float64(obb[i, 6]) * dx + np.float64(obb[i, 7]) * dy + np.float64(obb[i, 8]) * dz) \
        - np.float64(obb[i, 13])
    if t > 0.0:
        d += t * t
    t = abs(np.float64(obb[i, 9]) * dx + np.float64(obb[i, 10]) * dy + np.float64(obb[i, 11]) * dz) \
        - np.float64(obb[i, 14])
    if t > 0.0:
        d += t * t
    return d * SHRINK


@_njit
def _closest_one(px, py, pz, origin, aabb, obb, starts, order, triangles, depth, stack, stack_d2, closest, tri,
                 feature, work, i):
    """The closest triangle of p (module doc) into row i of ``closest``, ``tri``, ``feature``,
    and the boxes and triangles measured into ``work[i]``."""
    bx, by, bz = px - origin[0], py - origin[1], pz - origin[2]  # p in the boxes' frame
    first = (1 << depth) - 1
    best, best_tri = np.inf, -1
    top = 1
    stack[0], stack_d2[0] = 0, _aabb_d2(aabb, 0, bx, by, bz)
    n_aabb, n_obb, n_tri = 1, 0, 0
    while top > 0:
        top -= 1
        node = stack[top]
        if stack_d2[top] > best:
            continue
        if best < np.inf and aabb[node, 6] > 0.0:  # the oriented box, once there is a best
            n_obb += 1
            if _obb_d2(obb, node, bx, by, bz) > best:
                continue
        if node >= first:
            leaf = node - first
            n_tri += starts[leaf + 1] - starts[leaf]
            for j in range(starts[leaf], starts[leaf + 1]):
                qx, qy, qz, code = _point_triangle(px, py, pz, triangles, j)
                d = (qx - px) ** 2 + (qy - py) ** 2 + (qz - pz) ** 2
                t = order[j]
                if d < best or (d == best and t < best_tri):
                    best, best_tri = d, t
                    closest[i, 0], closest[i, 1], closest[i, 2] = qx, qy, qz
                    tri[i], feature[i] = t, code
        else:
            left = 2 * node + 1
            dl = _aabb_d2(aabb, left, bx, by, bz)
            dr = _aabb_d2(aabb, left + 1, bx, by, bz)
            n_aabb += 2
            near, far, dn, df = left, left + 1, dl, dr
            if dr < dl:
                near, far, dn, df = left + 1, left, dr, dl
            if df <= best:
                stack[top], stack_d2[top] = far, df
                top += 1
            if dn <= best:
                stack[top], stack_d2[top] = near, dn
                top += 1
    work[i, 0], work[i, 1], work[i, 2] = n_aabb, n_obb, n_tri


@_njit(parallel=True)
def _closest(points, origin, aabb, obb, starts, order, triangles, depth, nthreads, closest, tri, feature, work):
    """:func:`closest` into ``closest`` (n, 3), ``tri`` (n,), ``feature`` (n,), ``work`` (n, 3):
    thread t takes the points t, t + nthreads, ... (near and far points shared out evenly)."""
    n = points.shape[0]
    for t in prange(nthreads):
        stack = np.empty(depth + 2, dtype=np.int64)
        stack_d2 = np.empty(depth + 2)
        for i in range(t, n, nthreads):
            _closest_one(points[i, 0], points[i, 1], points[i, 2], origin, aabb, obb, starts, order, triangles,
                         depth, stack, stack_d2, closest, tri, feature, work, i)
