"""Forces at points on the octree's leaves: the contact corners' basis and a traction's point
loads, each point's Q1 weights in the leaf holding it folded through the hanging-node
constraints T (u = T u_hat) onto free nodes; the contact corners' part of an evaluation of
:class:`mpmx.octree_system.OctreeStepSystem` (:class:`LeafCorners`)."""
from __future__ import annotations

import numpy as np

from mpmx.contact.penalty import ContactCorners, corner_contact, narrow_phase
from mpmx.errors import StepFailure
from mpmx.octree import CORNERS
from mpmx.octree_system import OctreeMesh


def leaf_weights(mesh: OctreeMesh, points: np.ndarray, compiled: bool | None = None,
                 leaf: np.ndarray | None = None):
    """The leaf holding each of ``points`` (n, 3) [m] (a point on, or just beyond, a face: the
    leaf inside; or the given ``leaf`` (n,), extrapolated beyond it), and its Q1 weights folded
    through T: (n,) leaves, (n, w) free nodes (padded) and (n, w) weights; ``compiled``
    (default: when numba is there): :func:`mpmx.octree_compiled.corner_weights`. StepFailure
    for a point outside the octree."""
    from mpmx import octree_compiled

    tree = mesh.tree
    if leaf is None:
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


def box_corner_leaves(mesh: OctreeMesh, x: np.ndarray, l: np.ndarray) -> np.ndarray:
    """(N, 8) the leaf of each corner of the GIMP boxes ``x +/- l`` (N, 3) (pulled into the box:
    :func:`mpmx.octree.clipped_boxes`): where each contact corner takes its basis from (the
    octree's rule of :mod:`mpmx.contact.corners`)."""
    from mpmx.octree import clipped_boxes

    try:
        return clipped_boxes(mesh.tree, x, l)[2]
    except ValueError as exc:
        raise StepFailure(str(exc)) from None


def corners_on_leaves(mesh: OctreeMesh, corners: ContactCorners | None, compiled: bool | None = None,
                      state=None) -> ContactCorners | None:
    """The broad phase's corners (found on any grid) with their Q1 basis on the octree: the
    leaf of each corner (``cell``: that of its GIMP's box corner, :func:`box_corner_leaves`, with
    the GIMPs' ``state``; else the leaf holding it), its 8 nodes folded through T into free
    nodes (``nodes`` (nc, w), padded) and weights ``N`` (nc, w) (:func:`leaf_weights`)."""
    if corners is None or corners.size == 0:
        return corners
    leaf = None
    if state is not None:
        leaf = box_corner_leaves(mesh, state.x[corners.owner], state.l[corners.owner])
        leaf = leaf[np.arange(corners.size), corners.key % 8]
    corners.cell, corners.nodes, corners.N = leaf_weights(mesh, corners.X, compiled, leaf)
    return corners


def moved_leaf_corners(mesh: OctreeMesh, touched: np.ndarray, x: np.ndarray, l: np.ndarray,
                       C: np.ndarray, du: np.ndarray, chunk: int = 1 << 15) -> np.ndarray:
    """(N, 8, 3) the contact corners ``C`` (N, 8, 3) [m] of the GIMP boxes ``x +/- l`` moved by
    the displacement of the free nodes ``touched`` (t,) (``du`` (3 t,)), each with the folded
    basis of its box corner's leaf (:func:`box_corner_leaves`; a node not on this rank is taken
    as still), ``chunk`` corners at a time."""
    leaf = box_corner_leaves(mesh, x, l).ravel()
    P = C.reshape(-1, 3)
    out, u = P.copy(), np.asarray(du, dtype=float).reshape(-1, 3)
    for s in range(0, P.shape[0], chunk):
        part = slice(s, s + chunk)
        _, nodes, N = leaf_weights(mesh, P[part], leaf=leaf[part])
        pos = np.clip(np.searchsorted(touched, nodes), 0, max(touched.size - 1, 0))
        w = np.where(touched[pos] == nodes, N, 0.0) if touched.size else np.zeros_like(N)
        out[part] += np.einsum("ka,kai->ki", w, u[pos] if u.size else np.zeros(pos.shape + (3,)))
    return out.reshape(C.shape)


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


class LeafCorners:
    """The contact corners of a step on the leaves (``corners``, :func:`corners_on_leaves`,
    localised) and what each Newton evaluation of the step reuses: their free nodes and weights
    as contiguous arrays, the leaves holding them and their AIJ slots (``slots(rows, cols)``:
    :meth:`mpmx.octree_system.OctreeStepSystem.slots`). ``num_dofs``: the system's dofs.
    ``compiled`` (default: when numba is there): the kernels of :mod:`mpmx.octree_compiled`,
    else their numpy twins."""

    def __init__(self, corners: ContactCorners, slots, num_dofs: int, compiled: bool | None = None):
        from mpmx import octree_compiled

        self.corners, self._slots, self.num_dofs = corners, slots, num_dofs
        self.compiled = octree_compiled.AVAILABLE and compiled is not False
        self._arrays = self._leaf_slots = None

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """The corners' free nodes (nc, w) int64 and weights (nc, w), contiguous (made once)."""
        if self._arrays is None:
            c = self.corners
            self._arrays = (np.ascontiguousarray(c.nodes, dtype=np.int64), np.ascontiguousarray(c.N, dtype=float))
        return self._arrays

    def leaf_slots(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(L,) the leaves holding contact corners, sorted, (L, w, w, 9) the AIJ slots of their
        folded nodes' blocks and (nc,) each corner's row in them (made once)."""
        if self._leaf_slots is None:
            leaves, first, row = np.unique(self.corners.cell, return_index=True, return_inverse=True)
            nodes = self.corners.nodes[first]
            self._leaf_slots = (leaves, self._slots(nodes[:, :, None], nodes[:, None, :]), row.astype(np.int64))
        return self._leaf_slots

    def evaluate(self, du: np.ndarray, bodies: list, f_ext: np.ndarray, data: np.ndarray | None):
        """The contact state of the corners at the free dofs ``du`` (3 f,) against ``bodies``;
        their forces [N] added to ``f_ext`` (3 f,) and (``data`` not None) their stiffness to
        the AIJ values ``data``. Compiled corner positions and force scatter
        (:func:`mpmx.octree_compiled.corner_positions`, :func:`~mpmx.octree_compiled.
        add_corner_forces`), or the numpy gather and bincount."""
        from mpmx import octree_compiled

        c = self.corners
        predictor = not np.any(du)
        if self.compiled:
            nodes, N = self.arrays()
            x = np.empty((c.size, 3))
            octree_compiled.corner_positions(np.ascontiguousarray(c.X, dtype=float), N, nodes,
                                             np.ascontiguousarray(du, dtype=float), x)
            contact = corner_contact(c, x, bodies, predictor)
            octree_compiled.add_corner_forces(nodes, N, np.ascontiguousarray(contact.force), f_ext)
        else:
            cd = 3 * np.asarray(c.nodes, dtype=np.int64)[..., None] + np.arange(3)
            contact = narrow_phase(c, du[cd], bodies, predictor=predictor)
            f_ext += np.bincount(cd.ravel(), minlength=self.num_dofs,
                                 weights=np.einsum("ca,ci->cai", c.N, contact.force).ravel())
        if data is not None:
            self.stiffness(contact, data)
        return contact

    def stiffness(self, contact, data: np.ndarray) -> None:
        """The penetrating corners' stiffness N N^T (x) K_c on the AIJ values ``data``: corner by
        corner (:func:`mpmx.octree_compiled.add_corner_stiffness`), or summed per leaf (the
        corners of a leaf share its folded nodes) before the scatter (numpy)."""
        from mpmx import octree_compiled

        act = np.flatnonzero(contact.active)
        if act.size == 0:
            return
        leaves, slots, row = self.leaf_slots()
        if self.compiled:
            octree_compiled.add_corner_stiffness(act, row, self.arrays()[1], np.ascontiguousarray(contact.stiffness),
                                                 slots, data)
            return
        cell = self.corners.cell[act]
        order = np.argsort(cell, kind="stable")
        act, cell = act[order], cell[order]
        N = self.corners.N[act]
        Ke = N[:, :, None, None] * N[:, None, :, None] * contact.stiffness[act].reshape(-1, 1, 1, 9)
        starts = np.flatnonzero(np.r_[True, cell[1:] != cell[:-1]])
        s = slots[np.searchsorted(leaves, cell[starts])]
        data += np.bincount(s.ravel(), weights=np.add.reduceat(Ke, starts, axis=0).ravel(), minlength=data.size)
