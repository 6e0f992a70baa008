"""Forces at points on the octree's leaves: the contact corners' basis and a traction's point
loads, each point's Q1 weights in the leaf holding it folded through the hanging-node
constraints T (u = T u_hat) onto free nodes."""
from __future__ import annotations

import numpy as np

from mpmx.contact.penalty import ContactCorners
from mpmx.errors import StepFailure
from mpmx.octree import CORNERS
from mpmx.octree_system import OctreeMesh


def leaf_weights(mesh: OctreeMesh, points: np.ndarray, compiled: bool | None = None):
    """The leaf holding each of ``points`` (n, 3) [m] (a point on, or just beyond, a face: the
    leaf inside), and its Q1 weights folded through T: (n,) leaves, (n, w) free nodes (padded)
    and (n, w) weights; ``compiled`` (default: when numba is there):
    :func:`mpmx.octree_compiled.corner_weights`. StepFailure for a point outside the octree."""
    from mpmx import octree_compiled

    tree = mesh.tree
    eps = 1e-12 * tree.n * tree.base_h
    X = np.clip(points, tree.origin + eps, tree.origin + tree.n * tree.base_h - eps)
    leaf = tree.locate(X)
    if np.any(leaf < 0):
        raise StepFailure(f"{int(np.sum(leaf < 0))} GIMP corner(s) outside the octree")
    size = tree.sizes()[leaf]
    xi = (points - (tree.origin + tree.anchors[leaf] * tree.h)) / size[:, None]
    if octree_compiled.AVAILABLE if compiled is None else compiled:
        T = mesh.T
        width = 8 * max(int(np.diff(T.indptr).max()), 1)  # a bound of the free nodes per point
        nodes, N = np.empty((len(leaf), width), dtype=np.int64), np.empty((len(leaf), width))
        w = octree_compiled.corner_weights(np.ascontiguousarray(xi), leaf, np.ascontiguousarray(mesh.conn, dtype=np.int64),
                                           T.indptr.astype(np.int64), T.indices.astype(np.int64), T.data.astype(float),
                                           width, nodes, N)  # one pass, padded to the bound: cut to w
        return leaf, np.ascontiguousarray(nodes[:, :w]), np.ascontiguousarray(N[:, :w])
    N8 = np.prod(np.where(CORNERS[None] == 1, xi[:, None, :], 1.0 - xi[:, None, :]), axis=2)
    nodes, N = mesh.reduce_padded(mesh.conn[leaf], N8[:, :, None], compiled=False)
    return leaf, nodes, N[:, :, 0]


def corners_on_leaves(mesh: OctreeMesh, corners: ContactCorners | None,
                      compiled: bool | None = None) -> ContactCorners | None:
    """The broad phase's corners (found on any grid) with their Q1 basis on the octree: the
    leaf holding each corner (``cell``), its 8 nodes folded through T into free nodes
    (``nodes`` (nc, w), padded) and weights ``N`` (nc, w) (:func:`leaf_weights`)."""
    if corners is None or corners.size == 0:
        return corners
    corners.cell, corners.nodes, corners.N = leaf_weights(mesh, corners.X, compiled)
    return corners


def point_loads(mesh: OctreeMesh, touched: np.ndarray, x: np.ndarray, f: np.ndarray) -> np.ndarray:
    """(3 t,) the forces ``f`` (k, 3) [N] at the points ``x`` (k, 3) [m] (a traction's, on this
    rank's GIMPs' faces) on the dofs of the free nodes ``touched`` (t,) (:func:`leaf_weights`).
    A point's leaf is one its GIMP overlaps, so its nodes are among the touched ones; a node
    weighted zero (a point on a leaf face) may not be, and is dropped."""
    out = np.zeros(3 * touched.size)
    if x.shape[0] == 0:
        return out
    _, nodes, N = leaf_weights(mesh, x)
    pos = np.clip(np.searchsorted(touched, nodes), 0, touched.size - 1)
    w = np.where(touched[pos] == nodes, N, 0.0)
    dofs = 3 * pos[:, :, None] + np.arange(3)
    return np.bincount(dofs.ravel(), weights=(w[:, :, None] * f[:, None, :]).ravel(), minlength=out.size)
