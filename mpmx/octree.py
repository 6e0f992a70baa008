"""Octree background mesh: leaves, 2:1 balance and hanging-node constraints (issue 14, step 1).

The domain is a block of ``n`` base cells of edge ``H = h 2^L`` (``h`` = ``dx refined``, ``L``
the number of levels below the base). A leaf of level ``l`` (0 = base, ``L`` = finest) is a cube
of edge ``H / 2^l``; it is stored by its level and its *anchor*, the integer coordinates of its
lowest corner on the finest lattice (spacing ``h``), so that a leaf of level ``l`` spans
``2^(L - l)`` lattice steps per axis. Nodes are leaf corners, on the same lattice.

Balance: neighbouring leaves across a face or an edge differ by at most one level (2:1), so a
leaf face meets at most 4 smaller faces. A node that lies inside an edge or a face of a larger
leaf is *hanging*: the Q1 field on that larger leaf fixes its value, as the mean of the 2 edge
ends or of the 4 face corners. :meth:`Octree.constraints` returns u = T u_hat, which makes the
Q1 field conforming (continuous) across every hanging face; chains (a master that is itself
hanging on a coarser leaf) are resolved by substitution.

Everything is vectorised over leaves; the loops run over the (few) levels, neighbour
directions, and substitution rounds.
"""
from __future__ import annotations

from dataclasses import dataclass
from itertools import product

import numpy as np
import scipy.sparse as sp

from mpmx.points import GimpState, halve

#: (8, 3) corner offsets of a cube, x fastest (the tensor-product order of mpmx.grid)
CORNERS = np.array([[i, j, k] for k in (0, 1) for j in (0, 1) for i in (0, 1)], dtype=np.int64)
#: (18, 3) face and edge neighbour directions (the 6 face and 12 edge neighbours)
FACE_EDGE_DIRECTIONS = np.array([d for d in product((-1, 0, 1), repeat=3)
                                 if 1 <= np.count_nonzero(d) <= 2], dtype=np.int64)


@dataclass
class Octree:
    """The leaves of an octree over ``n`` (3,) base cells of edge ``base_h`` [m] from ``origin``.

    ``levels`` (m,) int64 in 0..``max_level``; ``anchors`` (m, 3) int64 lowest corner of each
    leaf on the finest lattice (spacing ``h = base_h / 2^max_level``).
    """

    origin: np.ndarray
    base_h: float
    n: np.ndarray
    max_level: int
    levels: np.ndarray
    anchors: np.ndarray

    # ------------------------------------------------------------------ construction
    @classmethod
    def uniform(cls, origin, n, base_h: float, max_level: int) -> "Octree":
        """All base cells as leaves (level 0)."""
        n = np.asarray(n, dtype=np.int64)
        ijk = np.stack(np.meshgrid(*[np.arange(k) for k in n], indexing="ij"), axis=-1).reshape(-1, 3)
        ijk = ijk[np.lexsort((ijk[:, 0], ijk[:, 1], ijk[:, 2]))]  # x fastest
        return cls(origin=np.asarray(origin, dtype=float), base_h=float(base_h), n=n,
                   max_level=int(max_level), levels=np.zeros(len(ijk), dtype=np.int64),
                   anchors=ijk << max_level)

    @property
    def h(self) -> float:
        """Edge of the finest cells [m] (``dx refined``)."""
        return self.base_h / 2**self.max_level

    @property
    def num_leaves(self) -> int:
        return int(self.levels.size)

    def span(self, levels: np.ndarray | None = None) -> np.ndarray:
        """Lattice steps per axis of leaves of ``levels`` (default: every leaf)."""
        return np.left_shift(1, self.max_level - (self.levels if levels is None else levels))

    def sizes(self) -> np.ndarray:
        """(m,) edge of each leaf [m]."""
        return self.span() * self.h

    def centres(self) -> np.ndarray:
        """(m, 3) centre of each leaf [m]."""
        return self.origin + (self.anchors + 0.5 * self.span()[:, None]) * self.h

    def refine(self, mask: np.ndarray) -> "Octree":
        """A new tree with the leaves of ``mask`` (m,) bool (below the finest level) split in 8."""
        mask = np.asarray(mask, dtype=bool) & (self.levels < self.max_level)
        keep = ~mask
        lv = self.levels[mask] + 1
        child_span = self.span(lv)
        kids = (self.anchors[mask][:, None, :] + CORNERS[None] * child_span[:, None, None]).reshape(-1, 3)
        levels = np.concatenate([self.levels[keep], np.repeat(lv, 8)])
        anchors = np.concatenate([self.anchors[keep], kids])
        order = np.lexsort((anchors[:, 0], anchors[:, 1], anchors[:, 2], levels))
        return Octree(self.origin, self.base_h, self.n, self.max_level, levels[order], anchors[order])

    def refine_near(self, distance, buffer: float = 0.0) -> "Octree":
        """The balanced tree whose leaves within ``buffer`` [m] of a surface are at the finest
        level: leaves are split while the unsigned distance from their centre to the surface,
        ``distance(points (k, 3)) -> (k,)`` [m], is at most their half-diagonal plus ``buffer``
        (so every leaf the surface passes through is refined, AMPSSIE's `rigid body surface`)."""
        tree = self
        while True:
            coarse = np.flatnonzero(tree.levels < tree.max_level)
            reach = 0.5 * np.sqrt(3.0) * tree.sizes()[coarse] + buffer
            near = np.abs(distance(tree.centres()[coarse])) <= reach
            if not near.any():
                return tree.balance()
            mask = np.zeros(tree.num_leaves, dtype=bool)
            mask[coarse[near]] = True
            tree = tree.refine(mask)

    def locate(self, points: np.ndarray, compiled: bool | None = None) -> np.ndarray:
        """(k,) leaf holding each of ``points`` (k, 3) [m] (-1 outside the domain)."""
        cells = np.floor((np.asarray(points) - self.origin) / self.h).astype(np.int64)
        return self.locate_lattice(cells, compiled)

    # ------------------------------------------------------------------ point location
    def _cell_keys(self, levels: np.ndarray, cells: np.ndarray) -> np.ndarray:
        """(k,) unique int64 key of the cells ``cells`` (k, 3), in units of their ``levels``."""
        m = self.n[None, :] << levels[:, None]  # cells per axis at each level
        return ((cells[:, 2] * m[:, 1] + cells[:, 1]) * m[:, 0] + cells[:, 0]) * (self.max_level + 1) + levels

    def leaf_keys(self, leaves: np.ndarray | None = None) -> np.ndarray:
        """(k,) unique int64 key (level and cell) of ``leaves`` (default: every leaf); the same
        leaf has the same key in every tree over the same base cells."""
        lv = self.levels if leaves is None else self.levels[leaves]
        an = self.anchors if leaves is None else self.anchors[leaves]
        return self._cell_keys(lv, an >> (self.max_level - lv)[:, None])

    def _lookup(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The leaves sorted by cell key (order, sorted keys) and the levels present, finest
        first (cached: a tree is not changed in place)."""
        cache = self.__dict__.get("_lookup_cache")
        if cache is None or cache[0] is not self.levels:
            keys = self.leaf_keys()
            order = np.argsort(keys)
            cache = (self.levels, order, keys[order], np.ascontiguousarray(np.unique(self.levels)[::-1]))
            self.__dict__["_lookup_cache"] = cache
        return cache[1:]

    def locate_lattice(self, points: np.ndarray, compiled: bool | None = None) -> np.ndarray:
        """(k,) index of the leaf holding each lattice cell ``points`` (k, 3) int64 (the lattice
        cell whose lowest corner is the point), -1 outside the domain. ``compiled`` (default:
        when numba is there): :func:`mpmx.octree_compiled.locate_cells`, point by point; this
        method's numpy code is its twin."""
        from mpmx import octree_compiled

        points = np.asarray(points, dtype=np.int64)
        order, sorted_keys, present = self._lookup()
        if octree_compiled.AVAILABLE if compiled is None else compiled:
            out = np.empty(len(points), dtype=np.int64)
            octree_compiled.locate_cells(np.ascontiguousarray(points.reshape(-1, 3)), self.n, self.max_level,
                                         sorted_keys, order, present, self.anchors, self.levels, out)
            return out
        out = np.full(len(points), -1, dtype=np.int64)
        inside = np.all((points >= 0) & (points < (self.n << self.max_level)), axis=1)
        for level in present:
            todo = np.flatnonzero(inside & (out < 0))
            if todo.size == 0:
                break
            k = self._cell_keys(np.full(todo.size, level, dtype=np.int64),
                                points[todo] >> (self.max_level - level))
            pos = np.clip(np.searchsorted(sorted_keys, k), 0, len(sorted_keys) - 1)
            hit = sorted_keys[pos] == k
            out[todo[hit]] = order[pos[hit]]
        return out

    # ------------------------------------------------------------------ balance
    def balance(self) -> "Octree":
        """The 2:1 balanced tree across faces and edges: leaves are split until every face or
        edge neighbour of a leaf of level l has a level of at least l - 1."""
        tree = self
        while True:
            mask = tree.unbalanced()
            if not mask.any():
                return tree
            tree = tree.refine(mask)

    def unbalanced(self) -> np.ndarray:
        """(m,) bool: leaves coarser by more than one level than a face or edge neighbour."""
        mask = np.zeros(self.num_leaves, dtype=bool)
        fine = np.flatnonzero(self.levels >= 2)  # only these can have a neighbour 2 levels up
        span = self.span()[fine]
        # the same-size neighbour cell of each leaf in each direction d, located at once
        probe = self.anchors[fine][None] + FACE_EDGE_DIRECTIONS[:, None, :] * span[None, :, None]  # (18, k, 3)
        owner = self.locate_lattice(probe.reshape(-1, 3))
        levels = np.tile(self.levels[fine], len(FACE_EDGE_DIRECTIONS))
        ok = owner >= 0
        mask[owner[ok][self.levels[owner[ok]] < levels[ok] - 1]] = True
        return mask

    def is_balanced(self) -> bool:
        return not self.unbalanced().any()

    # ------------------------------------------------------------------ nodes and constraints
    def _node_keys(self, lattice: np.ndarray) -> np.ndarray:
        """(k,) int64 key of lattice points (k, 3) (their id on the finest node lattice)."""
        m = (self.n << self.max_level) + 1
        return (lattice[..., 2] * m[1] + lattice[..., 1]) * m[0] + lattice[..., 0]

    def nodes(self) -> tuple[np.ndarray, np.ndarray]:
        """Unique leaf corners: (q, 3) lattice coordinates (sorted by key: z slowest) and
        (m, 8) node index of each leaf's corners (tensor-product order)."""
        corners = self.anchors[:, None, :] + CORNERS[None] * self.span()[:, None, None]
        keys, inverse = np.unique(self._node_keys(corners.reshape(-1, 3)), return_inverse=True)
        m = (self.n << self.max_level) + 1
        lattice = np.stack([keys % m[0], (keys // m[0]) % m[1], keys // (m[0] * m[1])], axis=1)
        return lattice, inverse.reshape(-1, 8)

    def node_coordinates(self, lattice: np.ndarray) -> np.ndarray:
        """(q, 3) coordinates [m] of lattice points."""
        return self.origin + lattice * self.h

    def _find_nodes(self, lattice: np.ndarray, points: np.ndarray) -> np.ndarray:
        """(k,) index into ``lattice`` (sorted by key, as :meth:`nodes` returns it) of
        ``points`` (k, 3), -1 where a point is not a node."""
        keys = self._node_keys(lattice)
        k = self._node_keys(points)
        pos = np.clip(np.searchsorted(keys, k), 0, len(keys) - 1)
        return np.where(keys[pos] == k, pos, -1)

    def hanging(self, lattice: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Direct constraints of the hanging nodes: (c,) hanging node, (c, 4) master nodes and
        (c, 4) weights (an edge midpoint has 2 masters of weight 1/2; the padding repeats the
        first master with weight 0).

        A node is hanging when it is the midpoint of an edge or the centre of a face of a leaf;
        in a 2:1 tree these are the only places a node can sit on a leaf's boundary without
        being one of its corners. The Q1 field of that leaf is linear along the edge (bilinear
        on the face), so its value there is the mean of the edge's ends (the face's corners)."""
        big = np.flatnonzero(self.levels < self.max_level)
        span = self.span()[big]
        anchors = self.anchors[big]
        # every edge midpoint / face centre of every big leaf, with its 2 ends / 4 corners
        mids = np.stack([m for m, _ in _EDGE_AND_FACE_POINTS])  # (18, 3) half-leaf units
        ends = np.stack([[es[min(i, len(es) - 1)] for i in range(4)] for _, es in _EDGE_AND_FACE_POINTS])  # (18, 4, 3)
        w = np.array([[1.0 / len(es) if i < len(es) else 0.0 for i in range(4)] for _, es in _EDGE_AND_FACE_POINTS])
        found = self._find_nodes(lattice, anchors[None] + (mids[:, None, :] * span[None, :, None]) // 2)  # (18, b)
        which, leaf = np.nonzero(found >= 0)  # point kind, big leaf (kind slowest: the loop's order)
        if which.size == 0:
            return np.zeros(0, dtype=np.int64), np.zeros((0, 4), dtype=np.int64), np.zeros((0, 4))
        q = anchors[leaf][:, None, :] + (ends[which] * span[leaf][:, None, None]) // 2  # (c, 4, 3)
        rows = found[which, leaf]
        masters = self._find_nodes(lattice, q.reshape(-1, 3)).reshape(-1, 4)
        weights = w[which]
        first = np.unique(rows, return_index=True)[1]  # a node hanging on two leaves: one rule
        return rows[first], masters[first], weights[first]

    def constraints(self, lattice: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray]:
        """T (q, f) sparse and the (f,) free (not hanging) nodes: the nodal values u = T u_hat
        make the Q1 field conforming. A hanging node's master may hang itself on a coarser
        leaf; such chains are substituted until T acts on free nodes only."""
        q = len(lattice)
        hang, masters, weights = self.hanging(lattice)
        keep = np.ones(q)
        keep[hang] = 0.0
        C = (sp.diags(keep) + sp.csr_matrix((weights.ravel(), (np.repeat(hang, 4), masters.ravel())),
                                            shape=(q, q))).tocsr()
        for _ in range(self.max_level + 2):  # each round substitutes one link of the chains
            nxt = (C @ C).tocsr()
            if (abs(nxt - C)).max() == 0.0 if nxt.nnz else True:
                break
            C = nxt
        free = np.setdiff1d(np.arange(q), hang)
        T = C[:, free].tocsr()
        T.eliminate_zeros()
        return T, free


def _edge_and_face_points():
    """The 12 edge midpoints and 6 face centres of a cube, with their 2 ends / 4 corners, in
    half-edge units (coordinates 0, 1, 2)."""
    out = []
    for axis in range(3):
        a, b = [d for d in range(3) if d != axis]
        for s0, s1 in product((0, 2), repeat=2):  # edges along `axis`
            mid = np.zeros(3, dtype=np.int64); mid[axis] = 1; mid[a] = s0; mid[b] = s1
            lo, hi = mid.copy(), mid.copy(); lo[axis], hi[axis] = 0, 2
            out.append((mid, [lo, hi]))
        for s in (0, 2):  # faces normal to `axis`
            c = np.ones(3, dtype=np.int64); c[axis] = s
            ends = []
            for t0, t1 in product((0, 2), repeat=2):
                e = c.copy(); e[a] = t0; e[b] = t1
                ends.append(e)
            out.append((c, ends))
    return out


_EDGE_AND_FACE_POINTS = _edge_and_face_points()
#: (27, 3) sample points of a GIMP domain in units of its half-widths
_SAMPLES = np.array(list(product((-1.0, 0.0, 1.0), repeat=3)))


def split_to_leaves(tree: Octree, state: GimpState, first_gid: int, per_cell: int = 1,
                    comm=None, compiled: bool | None = None) -> GimpState:
    """Split the GIMPs that overlap a leaf smaller than ``per_cell`` times their initial domain
    (a GIMP entering refined cells) in half, axis by axis, until each initial domain is at most
    that leaf over ``per_cell`` wide, so that refined leaves hold ``per_cell``^3 GIMPs as the
    GIMPs born in them do; AMPSSIE never merges them back. ``per_cell``: the run's `GIMPs per
    element` (with 1 per leaf edge a leaf has a one-point rule, whose hourglass modes make the
    Newton matrix singular). The initial domain (``l0``), not the current one, decides: a GIMP
    stretched wider than its leaf over ``per_cell`` is left alone, as on the uniform grid, and
    one that was born in a coarse leaf of exactly the refined leaf's size is split all the same.
    The state moves with the GIMP (see :func:`mpmx.points.halve`), so mass, volume and the
    stress integral are conserved.

    New global ids count up from ``first_gid``, in each round in the order of the parents'
    global ids. With ``comm`` (each rank holding a part of the GIMPs) the rounds' axes and the
    new ids are agreed over the ranks (collective), so that the GIMPs split, and their ids, are
    those of the serial run whatever the rank count. ``compiled`` (default: when numba is
    there): the samples are located by :func:`mpmx.octree_compiled.locate_samples`."""
    while True:
        wide = np.zeros((state.size, 3), dtype=bool)
        # only a GIMP born wider than the finest leaf over per_cell can need a split
        cand = np.flatnonzero(np.any(2.0 * state.l0 > tree.h / per_cell * (1.0 + 1e-9), axis=1))
        if cand.size:
            leaf = _sample_leaves(tree, state.x, state.l, cand, compiled)
            smallest = np.where(leaf >= 0, tree.sizes()[np.maximum(leaf, 0)], np.inf).min(axis=1)
            wide[cand] = 2.0 * state.l0[cand] > smallest[:, None] / per_cell * (1.0 + 1e-9)  # (N, 3)
        counts = wide.sum(axis=0)
        if comm is not None and comm.size > 1:
            counts = comm.allreduce(counts)
        if not counts.any():
            return state
        axis = int(np.argmax(counts))
        which = wide[:, axis]
        state = halve(state, which, axis, first_gid, _new_gids(state.gid[which], first_gid, comm))
        first_gid += int(counts[axis])


def _sample_leaves(tree: Octree, x: np.ndarray, l: np.ndarray, cand: np.ndarray,
                   compiled: bool | None = None) -> np.ndarray:
    """(k, 27) the leaf holding each point of a 3 x 3 x 3 sample of the boxes ``cand`` (k,) of
    ``x`` +/- ``l`` (N, 3) [m] (corners pulled in by round-off: they stay inside), -1 outside
    the domain (:func:`mpmx.octree_compiled.locate_samples`, or this function's numpy code)."""
    from mpmx import octree_compiled

    offsets = _SAMPLES * (1.0 - 1e-9)
    if octree_compiled.AVAILABLE if compiled is None else compiled:
        leaf = np.empty((cand.size, len(offsets)), dtype=np.int64)
        order, sorted_keys, present = tree._lookup()
        octree_compiled.locate_samples(np.ascontiguousarray(x, dtype=float), np.ascontiguousarray(l, dtype=float),
                                       cand.astype(np.int64), offsets, tree.origin, float(tree.h), tree.n,
                                       tree.max_level, sorted_keys, order, present, tree.anchors, tree.levels, leaf)
        return leaf
    pts = x[cand, None, :] + l[cand, None, :] * offsets[None]
    return tree.locate(pts.reshape(-1, 3), compiled=False).reshape(cand.size, -1)


def _new_gids(parents: np.ndarray, first_gid: int, comm=None) -> np.ndarray:
    """(k,) the ids of the second children of the GIMPs ``parents`` (k,) (their global ids):
    ``first_gid`` plus the place of each among the parents of every rank, in id order."""
    every = parents
    if comm is not None and comm.size > 1:
        every = np.concatenate(comm.allgather(np.asarray(parents, dtype=np.int64)))
    return first_gid + np.searchsorted(np.sort(every), parents).astype(np.int64)


def clipped_boxes(tree: Octree, x: np.ndarray, l: np.ndarray,
                  compiled: bool | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The GIMP boxes ``x +/- l`` (N, 3) clipped to the domain (centres, half-widths: the basis
    is spread over what remains, as in mpmx.gimp) and the (N, 8) leaves of their corners
    (pulled in by ``CORNER_PULL`` h of :mod:`mpmx.octree_compiled`, corner c at offset (c & 1,
    c >> 1 & 1, c >> 2 & 1)); ValueError when a
    box lies outside the octree. ``compiled`` (default: when numba is there): the corners are
    located by :func:`mpmx.octree_compiled.locate_corners`."""
    from mpmx import octree_compiled

    top = tree.origin + tree.n * tree.base_h
    lo, hi = np.maximum(x - l, tree.origin), np.minimum(x + l, top)
    x, l = 0.5 * (lo + hi), 0.5 * (hi - lo)
    if octree_compiled.AVAILABLE if compiled is None else compiled:
        leaf = np.empty((x.shape[0], 8), dtype=np.int64)
        order, sorted_keys, present = tree._lookup()
        octree_compiled.locate_corners(x, l, tree.origin, float(tree.h), tree.n, tree.max_level, sorted_keys,
                                       order, present, tree.anchors, tree.levels, leaf)
    else:
        reach = np.maximum(l - octree_compiled.CORNER_PULL * tree.h, 0.0)
        pts = x[:, None, :] + reach[:, None, :] * (2.0 * CORNERS[None] - 1.0)
        leaf = tree.locate(pts.reshape(-1, 3), compiled=False).reshape(x.shape[0], 8)
    if np.any(leaf < 0) or np.any(l <= 0.0):
        bad = np.any(leaf < 0, axis=1) | np.any(l <= 0.0, axis=1)
        raise ValueError(f"{int(bad.sum())} GIMP domain(s) lie outside the octree")
    return x, l, leaf


def gimp_basis(tree: Octree, conn: np.ndarray, x: np.ndarray, l: np.ndarray, pieces: bool = False,
               compiled: bool | None = None):
    """The GIMP basis on the leaves: for each GIMP box ``x +/- l`` (N, 3), the leaf nodes it
    touches (N, 64) (padding repeats a node with zero weight), S (N, 64) and grad S (N, 64, 3)
    [1/m], ``conn`` (m, 8) the leaves' nodes (:meth:`Octree.nodes`).

    The box is cut at the leaf faces. A box no wider than the smallest leaf it overlaps (see
    :func:`split_to_leaves`) is cut by at most one plane per axis: two leaf faces normal to x
    crossing it would bound a leaf narrower than the box. So it falls into at most 2 x 2 x 2
    pieces, each inside one leaf, and as on the uniform grid the volume-weighted Q1 basis of
    the pieces' leaves at the pieces' centroids *is* the GIMP basis (a trilinear function
    averages to its centroid value over a box). With ``pieces``, also the (N, 8) leaf and
    volume fraction of each piece (zero for the empty second piece of an uncut axis).
    ``compiled`` (default: when numba is there): :func:`mpmx.octree_compiled.leaf_pieces`,
    the same arithmetic GIMP by GIMP; this function's numpy code is its twin."""
    n = x.shape[0]
    x0, l0 = x, l
    x, l, leaf = clipped_boxes(tree, x, l, compiled)
    h = tree.h
    from mpmx import octree_compiled

    if octree_compiled.AVAILABLE if compiled is None else compiled:
        nodes, S, G = np.empty((n, 64), dtype=np.int64), np.empty((n, 64)), np.empty((n, 64, 3))
        piece_leaf, piece_w = np.empty((n, 8), dtype=np.int64), np.empty((n, 8))
        octree_compiled.leaf_pieces(np.ascontiguousarray(x), np.ascontiguousarray(l), leaf,
                                    tree.origin + tree.anchors * h, tree.sizes().astype(float),
                                    np.ascontiguousarray(conn, dtype=np.int64), float(h),
                                    nodes, S, G, piece_leaf, piece_w)
        return (nodes, S, G, piece_leaf, piece_w) if pieces else (nodes, S, G)
    lo = np.maximum(x0 - l0, tree.origin)  # the clipped box
    hi = np.minimum(x0 + l0, tree.origin + tree.n * tree.base_h)
    leaf_lo = tree.origin + tree.anchors[leaf] * h  # (n, 8, 3)
    leaf_hi = leaf_lo + tree.sizes()[leaf][..., None]
    cut = np.full((n, 3), np.nan)
    for faces in (leaf_lo, leaf_hi):
        tol = octree_compiled.FACE_TOLERANCE * h
        inside = (faces > lo[:, None, :] + tol) & (faces < hi[:, None, :] - tol)
        cand = np.where(inside, faces, np.nan)
        cut = np.where(np.isnan(cut), np.nanmax(np.where(np.isnan(cand), -np.inf, cand), axis=1), cut)
        cut[np.isinf(cut)] = np.nan
    # piece bounds per axis: [lo, cut], [cut, hi] (a second piece of zero length when uncut)
    a = np.where(np.isnan(cut), hi, cut)
    bounds = np.stack([np.stack([lo, a], -1), np.stack([a, hi], -1)], axis=-2)  # (n, 3, 2, 2)
    nodes = np.zeros((n, 64), dtype=np.int64)
    S = np.zeros((n, 64))
    G = np.zeros((n, 64, 3))
    volume = np.prod(2.0 * l, axis=1)
    piece_leaf = np.zeros((n, 8), dtype=np.int64)
    piece_w = np.zeros((n, 8))
    for p, (i, j, k) in enumerate(product((0, 1), repeat=3)):
        b = np.stack([bounds[:, 0, i], bounds[:, 1, j], bounds[:, 2, k]], axis=1)  # (n, 3, 2)
        length = b[..., 1] - b[..., 0]
        w = np.prod(length, axis=1) / volume  # piece volume fraction
        centre = 0.5 * (b[..., 0] + b[..., 1])
        where = leaf[:, i + 2 * j + 4 * k]  # the piece holds the box corner of its octant
        size = tree.sizes()[where]
        xi = (centre - (tree.origin + tree.anchors[where] * h)) / size[:, None]
        f = np.where(CORNERS[None] == 1, xi[:, None, :], 1.0 - xi[:, None, :])  # (n, 8, 3)
        sgn = 2.0 * CORNERS - 1.0
        N = np.prod(f, axis=2)
        dN = np.stack([sgn[None, :, d] * np.prod(np.delete(f, d, axis=2), axis=2) for d in range(3)],
                      axis=2) / size[:, None, None]
        cols = slice(8 * p, 8 * p + 8)
        nodes[:, cols] = conn[where]
        S[:, cols] = w[:, None] * N
        G[:, cols] = w[:, None, None] * dN
        piece_leaf[:, p], piece_w[:, p] = where, w
    if pieces:
        return nodes, S, G, piece_leaf, piece_w
    return nodes, S, G
