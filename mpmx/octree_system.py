"""The Newton system of one load step on an octree background mesh (issue 14).

Unknowns: the nodal increments du_hat of the *free* (not hanging) octree nodes; the nodal
values of every leaf corner are u = T u_hat (:meth:`mpmx.octree.Octree.constraints`). The
hanging nodes are eliminated per stencil, which is T^T K T and T^T r assembled directly: the
GIMP basis of a GIMP on its leaf nodes, S (N, 64) and grad S, is folded through the rows of T
into its *reduced stencil* (the free nodes it depends on), S_hat = S T, and the element matrices
and forces are built on those (:func:`reduce_stencils`). Contact corners and ghost faces go the
same way. The Newton matrix is PETSc AIJ (block size 3) in the free-node numbering; its block
pattern is the set of node pairs of the reduced stencils.

GIMPs are grouped by reduced stencil size ``s`` and, within a group, by identical stencil, so
that the GIMPs sharing a stencil sum their element matrices before the scatter. The compiled
path reuses the uniform path's Hencky kernel (:func:`mpmx.compiled.hencky_group`) with one
"anchor" per distinct stencil: stencil node k of stencil c is table entry c s + k, and the
AIJ offset of block (u, t) is ``posmap[(c s + u) s + t]``. The numpy path
(:meth:`OctreeStepSystem._group_numpy`, any material) is its checked twin.

The system offers what :func:`mpmx.simulation.newton` and :func:`mpmx.simulation.update_points`
read from a :class:`mpmx.assembly.StepSystem` (``bg``, ``touched_blocks``, ``evaluate``,
``corners``, ``basis.groups`` with ``gimps``, ``S``, ``anchor_node``, ``node_shift``, and
``local_block``). Under mpirun it is a rank's share, on the free nodes it touches
(:mod:`mpmx.octree_parallel`).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from mpmx.gimp_element import TrialState, element_matrices, internal_force, material_update, volume_tangent
from mpmx.contact.penalty import ContactCorners
from mpmx.errors import StepFailure
from mpmx.grid import StructuredGrid
from mpmx.octree import Octree, clipped_boxes, gimp_basis
from mpmx.octree_ghost import ghost_face_entries, leaf_faces  # noqa: F401 (re-exported)
from mpmx.octree_parallel import block_range, free_numbering
from mpmx.points import GimpState
from mpmx.tensor import det_inv3
from mpmx.timing import Timer

#: GIMPs per chunk of the numpy path's element matrices (bounds the working memory).
CHUNK = 2048


# ---------------------------------------------------------------------------------------- mesh
@dataclass
class OctreeMesh:
    """The leaves of a step's octree with their nodes and the reduced (free-node) numbering.

    ``lattice`` (q, 3) node lattice coordinates, ``conn`` (m, 8) leaf nodes, ``T`` (q, f)
    sparse, u = T u_hat, ``free`` (f,) the free nodes (indices into ``lattice``). Also the
    attributes :func:`mpmx.simulation.newton` reads from a background: ``comm``,
    ``num_blocks`` (= f), ``block_range``, ``block_node`` (finest-lattice node id of each free
    node) and ``grid`` (the finest lattice as a :class:`StructuredGrid`). With ``slabs``
    (:class:`mpmx.octree_parallel.GimpSlabs`, several ranks) the free nodes are numbered slab
    by slab, and each rank owns its slab's (:func:`mpmx.octree_parallel.free_numbering`)."""

    tree: Octree
    comm: object
    slabs: object = None
    lattice: np.ndarray = field(init=False)
    conn: np.ndarray = field(init=False)
    T: sp.csr_matrix = field(init=False)
    free: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.lattice, self.conn = self.tree.nodes()
        self.T, self.free, self.ranges = free_numbering(self.tree, self.lattice, self.slabs)
        self.grid = StructuredGrid(origin=np.asarray(self.tree.origin, dtype=float), h=self.tree.h,
                                   n=self.tree.n << self.tree.max_level)
        self.block_node = self.grid.node_id(self.lattice[self.free]).astype(np.int64)

    @property
    def num_blocks(self) -> int:
        return int(self.free.size)

    @property
    def num_dofs(self) -> int:
        return 3 * self.num_blocks

    @property
    def block_range(self) -> tuple[int, int]:
        """The free nodes this rank owns (:func:`mpmx.octree_parallel.block_range`)."""
        return block_range(self.num_blocks, self.comm, self.ranges)

    def free_coordinates(self) -> np.ndarray:
        """(f, 3) coordinates [m] of the free nodes."""
        return self.tree.node_coordinates(self.lattice[self.free])

    def plane_dofs(self, axis: int, side: int, component: int) -> np.ndarray:
        """Reduced dofs of ``component`` at the free nodes on the domain face ``axis``, ``side``
        (0 min, 1 max). A hanging node on the face hangs on nodes of the same face."""
        end = 0 if side == 0 else int(self.grid.n[axis])
        on = np.flatnonzero(self.lattice[self.free, axis] == end)
        return 3 * on + component

    def reduce(self, nodes: np.ndarray, values: np.ndarray, mask: np.ndarray | None = None,
               compiled: bool | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Fold per-row weights on leaf nodes through T: ``nodes`` (n, k) int and ``values``
        (n, k, c) (only the entries of ``mask`` (n, k), default all) give the entries (row
        (e,), free node (e,), summed values (e, c)) of values T, sorted by row then free node,
        duplicates summed (``compiled``, default: when numba is there, without a mask, c <= 4
        and k = 8: by :func:`mpmx.octree_compiled.fold_entries`)."""
        from mpmx import octree_compiled

        n, k = nodes.shape
        c = values.shape[2]
        T = self.T
        if (octree_compiled.AVAILABLE if compiled is None else compiled) and mask is None and c <= 4 and k == 8:
            v = np.zeros((n, k, 4))
            v[..., :c] = values
            row, col, val = octree_compiled.fold_entries(T, nodes, v[..., 0], v[..., 1:], np.ones((n, 1)))
            return row, col, val[:, :c]
        rows = np.broadcast_to(np.arange(n, dtype=np.int64)[:, None], (n, k))
        if mask is None:
            flat, rows, values = nodes.ravel(), rows.ravel(), values.reshape(-1, c)
        else:
            flat, rows, values = nodes[mask], rows[mask], values[mask]
        if np.all(np.diff(T.indptr) == 1) and np.array_equal(T.indices, np.arange(T.shape[1])):
            cnt = None  # no hanging node: T is the identity
        else:
            cnt = np.diff(T.indptr)[flat]
        if cnt is None:
            row, col, val = rows, flat.astype(np.int64), values
        else:
            start = np.repeat(T.indptr[flat], cnt)
            pos = start + np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt)
            row = np.repeat(rows, cnt)
            col = T.indices[pos].astype(np.int64)
            val = np.repeat(values, cnt, axis=0) * T.data[pos][:, None]
        key = row * self.num_blocks + col
        ukey, inv = np.unique(key, return_inverse=True)
        summed = np.stack([np.bincount(inv, weights=val[:, j], minlength=ukey.size) for j in range(c)], 1)
        return ukey // self.num_blocks, ukey % self.num_blocks, summed

    def reduce_padded(self, nodes: np.ndarray, values: np.ndarray,
                      compiled: bool | None = None) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`reduce` as dense (n, w) free nodes and (n, w, c) values, padded (a repeated
        node with zero weight) to the widest row."""
        row, col, val = self.reduce(nodes, values, compiled=compiled)
        n = nodes.shape[0]
        count = np.bincount(row, minlength=n)
        width = int(count.max()) if n else 1
        first = np.concatenate([[0], np.cumsum(count)[:-1]])
        slot = np.arange(row.size) - first[row]
        out_n = np.repeat(col[first][:, None] if row.size else np.zeros((n, 1), np.int64), width, axis=1)
        out_v = np.zeros((n, width, values.shape[2]))
        out_n[row, slot] = col
        out_v[row, slot] = val
        return out_n, out_v


# ---------------------------------------------------------------------------------------- stencils
@dataclass
class OctreeGroup:
    """GIMPs whose reduced stencils have ``s`` free nodes, sorted by stencil.

    ``stencils`` (c, s) the distinct stencils (free nodes, ascending); GIMP e of the group
    (state index ``gimps[e]``) uses stencil ``which[e]``; ``S`` (n, s), ``gradS`` (n, s, 3)
    [1/m] its reduced basis. ``anchor_node`` = which * s and ``node_shift`` = 0..s-1 index the
    flat table ``stencils.ravel()`` (the layout :func:`mpmx.compiled.move_points` and
    :func:`mpmx.compiled.hencky_group` read through ``local_block``)."""

    s: int
    gimps: np.ndarray
    which: np.ndarray
    stencils: np.ndarray
    S: np.ndarray
    gradS: np.ndarray
    table_offset: int = 0  # where this group's stencils start in the system's flat table

    @property
    def size(self) -> int:
        return int(self.gimps.size)

    @property
    def nodes(self) -> np.ndarray:
        """(n, s) free nodes of each GIMP's stencil."""
        return self.stencils[self.which]

    @property
    def anchor_node(self) -> np.ndarray:
        return (self.table_offset + self.which * self.s).astype(np.int64)

    @property
    def node_shift(self) -> np.ndarray:
        return np.arange(self.s, dtype=np.int64)


@dataclass
class OctreeBasis:
    groups: list
    num_gimps: int


def reduce_stencils(mesh: OctreeMesh, nodes: np.ndarray, S: np.ndarray, G: np.ndarray,
                    piece_w: np.ndarray | None = None, compiled: bool | None = None) -> OctreeBasis:
    """The reduced GIMP basis: ``nodes`` (N, k) leaf nodes of each GIMP's pieces, ``S`` (N, k)
    and ``G`` (N, k, 3) their weights (:func:`mpmx.octree.gimp_basis`; repeated nodes are
    summed), folded through T and grouped by stencil size and stencil. ``piece_w`` (N, k / 8):
    the pieces' volume fractions, to skip the empty pieces' nodes. ``compiled`` (default: when
    numba is there): fold with :func:`mpmx.octree_compiled.fold_entries`."""
    from mpmx import octree_compiled

    n = nodes.shape[0]
    if octree_compiled.AVAILABLE if compiled is None else compiled:
        w = np.ones((n, nodes.shape[1] // 8)) if piece_w is None else piece_w
        out = octree_compiled.fold_entries(mesh.T, nodes, S, G, w)
    else:
        mask = None if piece_w is None else np.repeat(piece_w > 0.0, 8, axis=1)
        out = mesh.reduce(nodes, np.concatenate([S[..., None], G], axis=2), mask, compiled=False)
    row, col, val = out
    return group_stencils(np.bincount(row, minlength=n), col, val, compiled)


def group_stencils(count: np.ndarray, col: np.ndarray, val: np.ndarray, compiled: bool | None = None) -> OctreeBasis:
    """The reduced stencils of N GIMPs, ``count`` (N,) free nodes each, packed GIMP after GIMP
    (free nodes ascending) as ``col`` (E,) and ``val`` (E, 4) (S, grad S), grouped by stencil
    size and stencil (``compiled``, default: when numba is there:
    :func:`mpmx.octree_compiled.stencil_group`; the numpy twin is here)."""
    from mpmx import octree_compiled as oc

    first = np.concatenate([[0], np.cumsum(count)[:-1]]).astype(np.int64)
    groups, offset = [], 0
    for s in np.unique(count):
        gimps = np.flatnonzero(count == s)
        if oc.AVAILABLE if compiled is None else compiled:
            gimps, which, stencils, S, G = oc.stencil_group(col, val, first, gimps, int(s))
        else:
            take = first[gimps][:, None] + np.arange(s)  # (m, s)
            stencils, which = oc.unique_rows(col[take])
            order = np.argsort(which, kind="stable")
            gimps, which, take = gimps[order], which[order].astype(np.int64), take[order]
            v = val[take]
            S, G = np.ascontiguousarray(v[..., 0]), np.ascontiguousarray(v[..., 1:])
        groups.append(OctreeGroup(s=int(s), gimps=gimps, which=which, stencils=stencils.astype(np.int64),
                                  S=S, gradS=G, table_offset=offset))
        offset += stencils.size
    return OctreeBasis(groups=groups, num_gimps=count.size)


def leaf_basis(mesh: OctreeMesh, x: np.ndarray, l: np.ndarray,
               compiled: bool | None = None) -> tuple[OctreeBasis, np.ndarray, np.ndarray]:
    """The reduced GIMP basis of the boxes ``x +/- l`` (N, 3) with the (N, 8) leaf and volume
    fraction of each piece: :func:`mpmx.octree.gimp_basis` then :func:`reduce_stencils`, or
    (``compiled``, default: when numba is there) both GIMP by GIMP in
    :func:`mpmx.octree_compiled.folded_pieces`. ValueError when a box lies outside the tree."""
    from mpmx import octree_compiled

    tree = mesh.tree
    if not (octree_compiled.AVAILABLE if compiled is None else compiled):
        nodes, S, G, leaf, w = gimp_basis(tree, mesh.conn, x, l, pieces=True, compiled=False)
        return reduce_stencils(mesh, nodes, S, G, w, compiled=False), leaf, w
    x, l, corner_leaf = clipped_boxes(tree, x, l)
    n, T = x.shape[0], mesh.T
    leaf, w, count = np.empty((n, 8), dtype=np.int64), np.empty((n, 8)), np.empty(n, dtype=np.int64)
    col, val = octree_compiled.folded_pieces(
        np.ascontiguousarray(x), np.ascontiguousarray(l), corner_leaf, tree.origin + tree.anchors * tree.h,
        tree.sizes().astype(float), np.ascontiguousarray(mesh.conn, dtype=np.int64), float(tree.h),
        T.indptr.astype(np.int64), T.indices.astype(np.int64), T.data.astype(float),
        64 * max(int(np.diff(T.indptr).max()), 1), leaf, w, count)
    return group_stencils(count, col, val, compiled), leaf, w


# ---------------------------------------------------------------------------------------- system
class OctreeStepSystem:
    """This rank's share of r and K of one load step on the octree; see the module docstring.
    ``touched`` (t,): the free nodes of the local numbering that ``basis``, ``ghost`` and
    ``corners`` use (:func:`mpmx.octree_parallel.localise`; default: all, serial)."""

    def __init__(self, state: GimpState, materials, mesh: OctreeMesh, basis: OctreeBasis,
                 ghost: sp.csr_matrix | None, corners: ContactCorners | None, bodies: list,
                 timer: Timer | None = None, body_force: np.ndarray | None = None,
                 eig_hint: np.ndarray | None = None, compiled: bool | None = None,
                 touched: np.ndarray | None = None):
        self.state, self.materials, self.bg, self.basis = state, materials, mesh, basis
        self.ghost = ghost
        self.corners = corners if corners is not None and corners.size else None
        self.bodies = list(bodies or [])
        self.timer = timer or Timer()
        self.eig_hint = eig_hint if eig_hint is not None and eig_hint.shape == (state.size, 3, 3) else None
        self.touched_blocks = np.arange(mesh.num_blocks, dtype=np.int64) if touched is None else touched
        self.num_blocks = int(self.touched_blocks.size)
        self.num_dofs = 3 * self.num_blocks
        self.local_block = np.concatenate([g.stencils.ravel() for g in basis.groups] or
                                          [np.zeros(0, dtype=np.int64)]).astype(np.int64)
        self._use_compiled = compiled
        self._leaf_corners = None  # :attr:`leaf_corners`
        with self.timer("pattern"):
            self._build_pattern()
        self.f_body = np.zeros(self.num_dofs)
        if body_force is not None:
            for g in basis.groups:
                self.f_body += np.bincount(self.dofs(g.nodes).ravel(), minlength=self.num_dofs,
                                           weights=(g.S[:, :, None] * body_force[g.gimps][:, None, :]).ravel())

    @staticmethod
    def dofs(nodes: np.ndarray) -> np.ndarray:
        """(..., 3) dofs of free ``nodes`` (...)."""
        return 3 * np.asarray(nodes, dtype=np.int64)[..., None] + np.arange(3)

    @property
    def grid(self) -> StructuredGrid:
        """The finest lattice (its ``h``: the refined cell size)."""
        return self.bg.grid

    def moved_corners(self, state: GimpState, du: np.ndarray) -> np.ndarray:
        """(N, 8, 3) the contact corners of ``state`` (the step's start) moved by the local dofs
        ``du`` (:func:`mpmx.octree_loads.moved_leaf_corners`)."""
        from mpmx.octree_loads import moved_leaf_corners

        return moved_leaf_corners(self.bg, self.touched_blocks, state.x, state.l, state.corners, du)

    @property
    def corner_dofs(self) -> np.ndarray:
        """(nc, w, 3) the dofs of each contact corner's (padded) free nodes (as the uniform
        path's, for :class:`mpmx.contact.free_body.CoupledSystem`)."""
        return self.dofs(self.corners.nodes)

    @property
    def group_dofs(self) -> list[np.ndarray]:
        """Per group, (n, s, 3) dofs (the numpy path of :func:`mpmx.simulation.update_points`)."""
        return [self.dofs(g.nodes) for g in self.basis.groups]

    # ------------------------------------------------------------------ pattern
    def _build_pattern(self) -> None:
        """The block pattern (the node pairs of every stencil and contact corner, the ghost's
        entries, the diagonal), its AIJ layout and the groups' block offsets; compiled
        (:func:`mpmx.octree_pattern.block_layout`) unless ``compiled`` is False."""
        from mpmx import octree_compiled
        from mpmx import octree_pattern as oc

        fast = octree_compiled.AVAILABLE and self._use_compiled is not False
        cliques = [g.stencils for g in self.basis.groups]
        if self.corners is not None:  # the corners of one leaf share their nodes: one clique each
            cliques.append(self.corners.nodes[np.unique(self.corners.cell, return_index=True)[1]])
        for name, value in oc.block_layout(self.num_blocks, cliques, self.ghost, fast).items():
            setattr(self, name, value)
        self.nnzb = self.keys.size
        self.row_stride = 3 * np.diff(self.indptr).astype(np.int64)
        # per group: AIJ offset of every stencil block (u, t), flat over (stencil, u, t)
        slots = oc.stencil_slots if fast else oc.slots_numpy
        self.group_posmap = [slots(self.indptr, self.indices, self.block_base, g.stencils)
                             for g in self.basis.groups]
        self.table_stride = self.row_stride[self.local_block] if self.local_block.size else np.zeros(0, np.int64)

    def slots(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """(..., 9) AIJ positions of the blocks (rows, cols) (free nodes, broadcast)."""
        rows, cols = np.broadcast_arrays(np.asarray(rows, np.int64), np.asarray(cols, np.int64))
        base = self.block_base[np.searchsorted(self.keys, rows * self.num_blocks + cols)]
        i, k = np.divmod(np.arange(9), 3)
        return base[..., None] + i * self.row_stride[rows][..., None] + k

    def matrix(self, data: np.ndarray):
        """The PETSc AIJ matrix (block size 3) on the values ``data`` (nnzb * 9,)."""
        from mpmx.fem.distributed import block_matrix

        return block_matrix(self.aij_indptr, self.aij_indices, data)

    # ------------------------------------------------------------------ evaluation
    @property
    def compiled(self) -> bool:
        """The compiled kernels: numba, every material one that :mod:`mpmx.plastic_kernel`
        supports (plain Hencky everywhere: :func:`mpmx.compiled.hencky_group`), not switched off
        (``MPMX_COMPILED=0``), unless the constructor's ``compiled`` says otherwise."""
        from mpmx import compiled
        from mpmx.plastic_kernel import material_table

        supported = material_table(self.materials) is not None
        if self._use_compiled is not None:
            return bool(self._use_compiled) and compiled.AVAILABLE and supported
        return compiled.enabled() and supported

    def evaluate(self, du: np.ndarray, tangent: bool = True):
        """At ``du`` (free dofs): residual, internal and external forces, the PETSc tangent (or
        None), the trial state and the contact state (as :meth:`StepSystem.evaluate`)."""
        n = self.state.size
        trial = TrialState(F=np.empty((n, 3, 3)), J=np.empty(n), be=np.empty((n, 3, 3)),
                           sigma=np.empty((n, 3, 3)), deps_p=np.zeros(n))
        f_int = np.zeros(self.num_dofs)
        data = np.zeros(self.nnzb * 9) if tangent else None
        if self.compiled:
            if self.eig_hint is None:
                self.eig_hint = np.empty((n, 3, 3))
                self.eig_hint[:] = np.eye(3)
            trial.Q = self.eig_hint
            with self.timer("assembly"):
                self._gimps_compiled(du, trial, f_int, data)
        else:
            for gi, g in enumerate(self.basis.groups):
                for lo in range(0, g.size, CHUNK):
                    self._group_numpy(gi, slice(lo, min(lo + CHUNK, g.size)), du, trial, f_int, data)
        with self.timer("ghost"):
            if self.ghost is not None:
                f_int += (self.ghost @ du.reshape(-1, 3)).ravel()
                if tangent:
                    coo = self.ghost.tocoo()
                    s = self.slots(coo.row, coo.col)
                    for c in (0, 4, 8):
                        np.add.at(data, s[:, c], coo.data)
        f_ext = self.f_body.copy()
        contact = None
        with self.timer("contact"):
            if self.corners is not None:
                contact = self.leaf_corners.evaluate(du, self.bodies, f_ext, data)
        K = self.matrix(data) if tangent else None
        return f_int - f_ext, f_int, f_ext, K, trial, contact

    @property
    def leaf_corners(self):
        """The step's contact corners with what each evaluation reuses
        (:class:`mpmx.octree_loads.LeafCorners`, made on the first use)."""
        if self._leaf_corners is None:
            from mpmx.octree_loads import LeafCorners

            self._leaf_corners = LeafCorners(self.corners, self.slots, self.num_dofs, self._use_compiled)
        return self._leaf_corners

    def kernel_plan(self) -> tuple[list, list, int]:
        """Per stencil group the compiled kernel's tables (anchor, flat stencil table, lin,
        codes, AIJ offsets, row strides), the GIMPs in slabs that threads do side by side
        (:func:`mpmx.kernel_runs.table_slab_split`) and this rank's threads
        (:func:`mpmx.kernel_runs.kernel_threads`); made once for the step."""
        from mpmx.kernel_runs import kernel_threads, table_slab_split

        plan = self.__dict__.get("_kernel_plan")
        if plan is None:
            tables = []
            for g, posmap in zip(self.basis.groups, self.group_posmap):
                lin = np.arange(g.s, dtype=np.int64)
                codes = np.ascontiguousarray(np.broadcast_to(lin[None, :], (g.s, g.s)))
                # the kernel's row index is (anchor + u) * ncodes: here the flat table position
                table = g.stencils.ravel().astype(np.int64)
                tables.append(((g.which * g.s).astype(np.int64), table, lin, codes, posmap,
                               self.row_stride[table]))
            layer = self.bg.lattice[self.bg.free[self.touched_blocks]]
            split = table_slab_split([(g.stencils, g.which) for g in self.basis.groups], layer)
            plan = (tables, split, kernel_threads(self.bg.comm.size))
            self.__dict__["_kernel_plan"] = plan
        return plan

    def _gimps_compiled(self, du, trial, f_int, data) -> None:
        """The GIMPs through :func:`mpmx.compiled.hencky_group` (every material plain Hencky)
        or :func:`mpmx.plastic_kernel.principal_group`, one pass per stencil group and slab
        (:meth:`kernel_plan`)."""
        from mpmx.compiled import hencky_group
        from mpmx.kernel_runs import run_split
        from mpmx.materials import Hencky
        from mpmx.plastic_kernel import material_table, principal_group

        st = self.state
        none, none_f, none_2 = np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros((0, 0), dtype=np.int64)
        props = None
        if all(type(m) is Hencky for m in self.materials):
            lame = np.array([m.lame for m in self.materials])[st.material]
            lam, mu = np.ascontiguousarray(lame[:, 0]), np.ascontiguousarray(lame[:, 1])
        else:
            props, mat = material_table(self.materials), np.ascontiguousarray(st.material, dtype=np.int64)
        tables, split, threads = self.kernel_plan()
        tangent, values = data is not None, data if data is not None else np.zeros(0)
        nothing_held = np.zeros(3, dtype=np.int64)  # (the kernels' held components: none here)

        def call(gi, order):
            g, (anchor, table, lin, codes, posmap, stride) = self.basis.groups[gi], tables[gi]
            common = (anchor, lin, codes, posmap, stride, g.s, tangent, f_int, values,
                      trial.F, trial.J, trial.be, trial.sigma)
            if props is None:
                bad = hencky_group(du, table, g.gradS, g.gimps, st.be, st.F, st.v, lam, mu, *common,
                                   trial.Q, trial.Q, order, g.gradS[:0], none, none, none, nothing_held)
            else:  # no F-bar on the octree
                bad = principal_group(du, table, g.gradS, g.gimps, st.be, st.F, st.v, mat, props, *common,
                                      trial.deps_p, trial.Q, trial.Q, order, g.gradS[:0], none, none, none,
                                      False, none_f, none_f, none, none_2, none_2, none_f, none_f, none_f,
                                      nothing_held)
            if bad >= 0:
                raise StepFailure(f"GIMP {int(st.gid[g.gimps[order[bad]]])} inverted (det F <= 0 or a "
                                  "non-positive eigenvalue of b_e)")

        run_split(split, call, threads)

    def _group_numpy(self, gi: int, sl: slice, du, trial, f_int, data) -> None:
        """Stress update, internal force and element matrices of a chunk of group ``gi``."""
        g = self.basis.groups[gi]
        idx = g.gimps[sl]
        nodes = g.nodes[sl]
        d = self.dofs(nodes)
        gradS = g.gradS[sl]
        with self.timer("material"):
            dF = np.eye(3) + du[d].transpose(0, 2, 1) @ gradS
            F, J, be, tau, sigma, A, deps_p = material_update(self.state, self.materials, dF, idx,
                                                              tangent=data is not None)
            trial.F[idx], trial.J[idx], trial.deps_p[idx] = F, J, deps_p
            trial.be[idx], trial.sigma[idx] = be, sigma
        with self.timer("assembly"):
            det_dF, dF_inv = det_inv3(dF)
            v = self.state.v[idx] * det_dF
            gradx = gradS @ dF_inv
            f_int += internal_force(d, gradx, v, sigma, self.num_dofs)
            if data is None:
                return
            Ke = element_matrices(gradx, volume_tangent(A, sigma, v, J))
            slots = self.slots(nodes[:, :, None], nodes[:, None, :])
            data += np.bincount(slots.ravel(), weights=Ke.ravel(), minlength=data.size)

    def mass_values(self, mass: np.ndarray) -> np.ndarray:
        """(nnzb * 9,) the consistent mass sum_p m_p S_p S_p^T (x) I3 on the step's pattern
        (for :func:`mpmx.dynamics.newmark.mass_values`); ``mass`` (N,) [kg]."""
        data = np.zeros(self.nnzb * 9)
        for g in self.basis.groups:
            for lo in range(0, g.size, CHUNK):
                sl = slice(lo, min(lo + CHUNK, g.size))
                nodes, S = g.nodes[sl], g.S[sl]
                Me = mass[g.gimps[sl]][:, None, None] * S[:, :, None] * S[:, None, :]  # (n, s, s)
                diag = self.slots(nodes[:, :, None], nodes[:, None, :])[..., [0, 4, 8]]
                data += np.bincount(diag.ravel(), minlength=data.size,
                                    weights=np.repeat(Me[..., None], 3, axis=-1).ravel())
        return data

    # ------------------------------------------------------------------ helpers for checks
    def node_values(self, u_hat: np.ndarray) -> np.ndarray:
        """(q, 3) values at every leaf node of the free-node field ``u_hat`` (f * 3,)."""
        return self.bg.T @ u_hat.reshape(-1, 3)


# ---------------------------------------------------------------------------------------- contact
