"""The ghost penalty on the octree's leaf faces (issue 14): equal faces and the 2:1 faces between
leaves of different sizes, integrated over the smaller face with h of the smaller leaf, then
reduced to the free nodes as T^T K_G T (:mod:`mpmx.octree_system`)."""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp

from mpmx.octree import CORNERS, Octree

if TYPE_CHECKING:
    from mpmx.octree_system import OctreeMesh


def leaf_faces(tree: Octree) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Faces between leaves: (k,) the smaller (or, on equal faces, the lower) leaf, (k,) the
    leaf across its face, (k,) the axis, (k,) the side (+1: the neighbour is above). Each face
    is the full face of the first leaf (2:1: a quarter of the other's face, or all of it)."""
    span = tree.span()
    small, big, axes, sides = [], [], [], []
    dirs = [(axis, side) for axis in range(3) for side in (-1, 1)]
    probes = []
    for axis, side in dirs:
        d = np.zeros(3, dtype=np.int64)
        d[axis] = side
        probes.append(tree.anchors + np.where(d > 0, d * span[:, None], d))  # a lattice cell across
    owners = tree.locate_lattice(np.concatenate(probes)).reshape(len(dirs), -1)  # one search
    for (axis, side), other in zip(dirs, owners):
        ok = other >= 0
        lv_o = np.where(ok, tree.levels[np.maximum(other, 0)], -1)
        # the face belongs to this leaf when the neighbour is coarser, or equal (once: side +1)
        mine = ok & ((lv_o < tree.levels) | ((lv_o == tree.levels) & (side > 0)))
        idx = np.flatnonzero(mine)
        small.append(idx); big.append(other[idx])
        axes.append(np.full(idx.size, axis)); sides.append(np.full(idx.size, side))
    return tuple(np.concatenate(a).astype(np.int64) for a in (small, big, axes, sides))


_GAUSS = np.array([0.5 - 0.5 / np.sqrt(3.0), 0.5 + 0.5 / np.sqrt(3.0)])


def _normal_derivatives(tree: Octree, leaf: np.ndarray, points: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """(k, 8) derivative along ``axis`` of the Q1 basis of ``leaf`` (k,) at ``points`` (k, 3)."""
    size = tree.sizes()[leaf]
    xi = (points - (tree.origin + tree.anchors[leaf] * tree.h)) / size[:, None]
    f = np.where(CORNERS[None] == 1, xi[:, None, :], 1.0 - xi[:, None, :])  # (k, 8, 3)
    sgn = 2.0 * CORNERS - 1.0  # (8, 3)
    out = np.empty((leaf.size, 8))
    for d in range(3):
        sel = axis == d
        others = [e for e in range(3) if e != d]
        out[sel] = sgn[None, :, d] * f[sel][:, :, others[0]] * f[sel][:, :, others[1]] / size[sel, None]
    return out


def ghost_face_entries(mesh: OctreeMesh, active: np.ndarray, cut: np.ndarray, ghost_value: float):
    """The ghost penalty ghost_value h/3 int_F [[du,n]] [[w,n]] dS (forms/ghost.py) on the faces
    between two ``active`` leaves of which one is ``cut`` ((m,) bool), integrated over the
    smaller face with h the smaller leaf's edge (2 x 2 Gauss points: exact, the jumps are
    bilinear on the face). Returns the scalar K_G (f, f) on the free nodes (acting alike on
    x, y, z), or None when no face carries it."""
    tree = mesh.tree
    a, b, axis, side = leaf_faces(tree)
    on = active[a] & active[b] & (cut[a] | cut[b])
    a, b, axis, side = a[on], b[on], axis[on], side[on]
    if a.size == 0:
        return None
    h = tree.sizes()[a]
    lo = tree.origin + tree.anchors[a] * tree.h
    K = np.zeros((a.size, 16, 16))
    for g0 in _GAUSS:
        for g1 in _GAUSS:
            xi = np.empty((a.size, 3))
            for d in range(3):
                t = [e for e in range(3) if e != d]
                sel = axis == d
                xi[sel, d] = np.where(side[sel] > 0, 1.0, 0.0)
                xi[sel, t[0]], xi[sel, t[1]] = g0, g1
            pts = lo + xi * h[:, None]
            # jump = dN_a/dn - dN_b/dn along the axis (the sign of n drops out of the product)
            j = np.concatenate([_normal_derivatives(tree, a, pts, axis),
                                -_normal_derivatives(tree, b, pts, axis)], axis=1)  # (k, 16)
            K += 0.25 * j[:, :, None] * j[:, None, :]
    K *= (ghost_value * h / 3.0 * h**2)[:, None, None]
    nodes = np.concatenate([mesh.conn[a], mesh.conn[b]], axis=1)  # (k, 16) leaf nodes
    q = len(mesh.lattice)
    K_full = sp.csr_matrix((K.ravel(), (np.repeat(nodes, 16, axis=1).ravel(), np.tile(nodes, (1, 16)).ravel())),
                           shape=(q, q))
    KG = (mesh.T.T @ K_full @ mesh.T).tocsr()  # T^T K T on the free nodes
    KG.sum_duplicates()
    KG.eliminate_zeros()
    return KG


