"""Residual and consistent tangent of one Newton iteration, vectorised over GIMPs and corners.

Unknown: the nodal displacement increment ``du`` since the start of the step (dolfinx dof order).

    dF_p      = I + sum_v du_v (x) grad S_vp                       (grad in the start-of-step mesh)
    f_int,v   = sum_p v_p sigma_p grad_x S_vp,   grad_x S = dF^-T grad S,   v_p = det(dF) v_p,n
    K_vw      = sum_p v_p  grad_x S_v . a_p . grad_x S_w,   a_ijkl = A_ijkl / J - sigma_il delta_jk
    r         = f_int + K_G du - f_contact - f_body,   f_body,v = sum_p m_p g S_vp (gravity)

The matrix pattern. A GIMP couples every node of the cells it overlaps (8 nodes inside one cell,
27 straddling a cell corner), wider than dolfinx's Q1 pattern. On the structured grid two nodes
coupled by any GIMP, corner or ghost face are at most 2 nodes apart per axis, so the node-level
pattern is a boolean table (num_nodes, 125) over the offsets [-2, 2]^3 ((2R+1)^3 in a step where a
stretched GIMP spans R > 2 cells along an axis), filled once per step;
its CSR positions are looked up arithmetically per iteration (no sorting, no stored index per
matrix entry). The matrix is PETSc AIJ (block size 3) in dolfinx's node (block) numbering, its values
written straight into the arrays PETSc uses (see :meth:`StepSystem._to_scalar_csr`).
"""
from __future__ import annotations

from functools import cached_property

import numpy as np

from mpmx.contact.corners import moved_corners
from mpmx.contact.penalty import ContactCorners, ContactState, narrow_phase
from mpmx.contact.rigid import RigidBody
from mpmx.fbar import FBarCells
from mpmx.gimp import GimpBasis, StencilGroup, stencil_offsets
from mpmx.gimp_element import (TrialState, element_matrices, internal_force, material_update,  # noqa: F401
                                sum_runs, volume_tangent)
from mpmx.grid import StructuredGrid
from mpmx.kernel_runs import (KernelRun, hencky_passes, kernel_runs, kernel_threads, plastic_passes,
                               slab_split)
from mpmx.points import GimpState
from mpmx.tensor import det_inv3
from mpmx.timing import Timer

#: GIMPs per chunk of element matrices and material tangents (bounds the working memory).
CHUNK = 4096
#: node offsets [-R, R]^3 coded as 0..(2R+1)^3 - 1, x fastest: a larger code is a larger
#: structured id. R = 2 unless a GIMP spans more than 2 cells along an axis (a stretched GIMP).
OFFSET_RANGE = 2


def offset_code(d: np.ndarray, reach: int = OFFSET_RANGE) -> np.ndarray:
    """Code (...) of integer node offsets ``d`` (..., 3) in [-reach, reach]^3."""
    w = 2 * reach + 1
    d = d + reach
    return d[..., 0] + w * (d[..., 1] + w * d[..., 2])


def code_offset(code: np.ndarray, reach: int = OFFSET_RANGE) -> np.ndarray:
    """Inverse of :func:`offset_code`: (..., 3)."""
    w = 2 * reach + 1
    return np.stack([code % w, (code // w) % w, code // w**2], axis=-1) - reach


class StepSystem:
    """Everything fixed during one load step on one rank; :meth:`evaluate` gives this rank's
    share of r and K for a ``du``.

    Local numbering: the blocks (nodes) this rank's GIMPs, corners and ghost faces touch, plus
    the nodes it owns, sorted by global block; dof = 3 * local block + component. In serial it
    is the global numbering.
    """

    def __init__(self, state: GimpState, materials, basis: GimpBasis, background,
                 ghost, corners: ContactCorners | None, bodies: list,
                 timer: Timer | None = None, body_force: np.ndarray | None = None,
                 point_forces=None, fbar: bool = False, eig_hint: np.ndarray | None = None):
        self.state = state
        # eigenvectors of b_e from the last evaluation (or the last step): where the Jacobi
        # iterations of the compiled kernel start (identity when unknown; speed only). Each
        # evaluation overwrites them in place with the new ones (also a failed one, partly).
        self.eig_hint = eig_hint if eig_hint is not None and eig_hint.shape == (state.size, 3, 3) else None
        self.materials = materials
        self.basis = basis
        self.bg = background
        self.grid: StructuredGrid = background.grid
        self.ghost_faces = ghost  # mpmx.fem.background.GhostFaces (face stencils) or None
        #: (3,) int: displacement components held at every node of the step (:func:`held_components`;
        #: set by the step's set-up): the compiled kernels leave their matrix entries out
        self.held_components = np.zeros(3, dtype=np.int64)
        self.corners = corners if corners is not None and corners.size else None
        self.bodies: list[RigidBody] = list(bodies or [])
        self.timer = timer or Timer()
        if self.corners is not None:
            self.corner_anchor = self.grid.cell_ijk(self.corners.cell)
        self.fbar = FBarCells(state, basis, self.grid) if fbar and state.size else None
        self._kept_slots, self._kept_bytes = {}, 0  # :meth:`kept_slots`
        with self.timer("pattern"):
            self._build_pattern()
        if self.corners is not None:
            self.corner_dofs = self.local_dofs(self.corners.nodes)  # (nc, 8, 3)
        # dead loads, fixed during the step: gravity f_v = sum_p m_p g S_vp, and forces at points
        # of GIMP domains (traction), spread with the Q1 basis of the GIMP's stencil nodes
        self.f_body = np.zeros(self.num_dofs)
        dead_loads = body_force is not None or point_forces is not None
        for g, dofs in zip(basis.groups, self.group_dofs if dead_loads else []):
            if body_force is not None:
                self.f_body += np.bincount(dofs.ravel(), minlength=self.num_dofs,
                                           weights=(g.S[:, :, None] * body_force[g.gimps][:, None, :]).ravel())
            if point_forces is not None:
                gimp, x, f = point_forces
                where = np.full(state.size, -1)
                where[g.gimps] = np.arange(g.size)
                row = where[gimp]
                k = row >= 0
                if k.any():
                    X = self.grid.origin + self.grid.node_ijk(g.nodes[row[k]]) * self.grid.h  # (k, s, 3)
                    N = np.prod(np.clip(1.0 - np.abs(x[k][:, None, :] - X) / self.grid.h, 0.0, None), axis=2)
                    self.f_body += np.bincount(dofs[row[k]].ravel(), minlength=self.num_dofs,
                                               weights=(N[:, :, None] * f[k][:, None, :]).ravel())

    @cached_property
    def group_dofs(self) -> list[np.ndarray]:
        """Per stencil group, (n, s, 3) local dofs of each GIMP's stencil (the numpy paths; the
        compiled kernels find them from the anchor node and :attr:`local_block`)."""
        return [self.local_dofs(g.nodes) for g in self.basis.groups]

    def moved_corners(self, state: GimpState, du: np.ndarray) -> np.ndarray:
        """(N, 8, 3) the contact corners of ``state`` (the step's start) moved by the local dofs
        ``du`` (:func:`mpmx.contact.corners.moved_corners`)."""
        return moved_corners(self.grid, state.x, state.l, state.corners, self.local_block, du)

    def local_dofs(self, nodes: np.ndarray) -> np.ndarray:
        """(..., 3) local dofs of structured ``nodes`` (...)."""
        return (3 * self.local_block[nodes][..., None] + np.arange(3)).astype(np.int32)

    # ------------------------------------------------------------------ matrix pattern
    def _anchor_node(self, anchor_ijk: np.ndarray) -> np.ndarray:
        return self.grid.node_id(anchor_ijk)

    def _stencil_tables(self, offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For a stencil with node ``offsets`` (s, 3): the structured node id shift of each node
        (s,) and the pattern code of each node pair w - u (s, s), both int64."""
        lin = self.grid.node_id(offsets)  # linear in the offsets
        codes = offset_code(offsets[None, :, :] - offsets[:, None, :], self.reach)
        return lin.astype(np.int64), codes.astype(np.int64)

    def _mark_blocks(self, mask: np.ndarray, anchor_node: np.ndarray, offsets: np.ndarray) -> None:
        """Mark the node pairs of stencils with ``offsets`` (s, 3) anchored at ``anchor_node``."""
        from mpmx import compiled, pattern_compiled

        lin, codes = self._stencil_tables(offsets)
        if compiled.AVAILABLE:
            pattern_compiled.mark_stencils(mask, np.asarray(anchor_node, dtype=np.int64), lin, codes, self.codes)
            return
        anchors = np.unique(anchor_node)
        for u in range(len(offsets)):
            rows = (anchors + lin[u]) * self.codes
            for w in range(len(offsets)):
                mask[rows + codes[u, w]] = True

    def _build_pattern(self) -> None:
        from mpmx import compiled, pattern_compiled

        grid, bg = self.grid, self.bg
        n_nodes = grid.num_nodes
        # node offsets within one stencil reach as far as its cells per axis
        self.reach = max([OFFSET_RANGE] + [max(g.shape) for g in self.basis.groups]
                         + ([max(b.shape) for b in self.fbar.boxes] if self.fbar is not None else []))
        self.codes = CODES = (2 * self.reach + 1) ** 3
        mask = np.zeros(n_nodes * CODES, dtype=bool)
        mask[bg.owned_nodes * CODES + CODES // 2] = True  # diagonal of every owned row (Dirichlet rows)
        for g in self.basis.groups:
            self._mark_blocks(mask, g.anchor_node, g.offsets)
        if self.fbar is not None:  # F-bar couples every node of the GIMPs of a cell
            for box in self.fbar.boxes:
                self._mark_blocks(mask, self._anchor_node(box.anchor), box.offsets)
        if self.corners is not None:
            self._mark_blocks(mask, self._anchor_node(self.corner_anchor), stencil_offsets((1, 1, 1)))
        if self.ghost_faces is not None:
            for anchor, offsets, _ in self.ghost_faces.groups:
                self._mark_blocks(mask, anchor, offsets)
        # the structured node id shift of each pattern code
        shift = grid.node_id(code_offset(np.arange(CODES), self.reach)).astype(np.int64)
        # local numbering: touched nodes sorted by global block
        if compiled.AVAILABLE:
            present = np.zeros(n_nodes, dtype=bool)
            pattern_compiled.touched_nodes(mask, CODES, shift, present)
        else:
            keys = np.flatnonzero(mask)
            a = keys // CODES
            b = a + shift[keys % CODES]
            present = np.zeros(n_nodes, dtype=bool)
            present[a] = True
            present[b] = True
        touched = np.flatnonzero(present)
        touched = touched[np.argsort(bg.node_block[touched])]
        self.touched_blocks = bg.node_block[touched]
        self.local_block = np.full(n_nodes, -1, dtype=np.int64)
        self.local_block[touched] = np.arange(touched.size)
        self.num_blocks = touched.size
        self.num_dofs = 3 * touched.size
        self.posmap = np.full(n_nodes * CODES, -1, dtype=np.int32)  # int32: memory per node
        if compiled.AVAILABLE:  # one pass per node, columns sorted within each row
            self.indptr, self.indices = pattern_compiled.pattern_csr(mask, CODES, shift, self.local_block,
                                                                     self.num_blocks, self.posmap)
            self.nnzb = self.indices.size
        else:
            rows, cols = self.local_block[a], self.local_block[b]
            order = np.argsort(rows * np.int64(self.num_blocks) + cols)  # CSR: by row, then column
            self.posmap[keys[order]] = np.arange(keys.size)
            self.nnzb = keys.size
            self.indices = cols[order].astype(np.int32)
            self.indptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=self.num_blocks))]
                                         ).astype(np.int32)
        self._to_scalar_csr(n_nodes)
        self._ghost_sparse = None
        self._ghost_compiled = compiled.AVAILABLE
        if self.ghost_faces is not None and not compiled.AVAILABLE:
            # numpy path: the K_G entries (fixed during the step) once, as distinct AIJ positions
            # and values; the compiled path adds them from the face stencils (a few per cent of
            # the matrix) at each tangent instead of keeping a matrix-sized copy
            pos, val = [], []
            for anchor, offsets, K in self.ghost_faces.groups:
                if anchor.size:  # K (x) I3 on each face's blocks
                    slots = self._slots(anchor, offsets)  # (f, s, s, 9)
                    blocks = np.broadcast_to(K[:, :, None] * np.eye(3).ravel(), slots.shape)
                    keep = blocks != 0.0
                    pos.append(slots[keep])
                    val.append(blocks[keep])
            if pos:
                upos, inv = np.unique(np.concatenate(pos), return_inverse=True)
                self._ghost_sparse = (upos, np.bincount(inv, weights=np.concatenate(val)))

    def _add_ghost_tangent(self, data: np.ndarray) -> None:
        """data += the ghost-penalty matrix K_G (K (x) I3 on the blocks of each face stencil)."""
        from mpmx import compiled

        if self._ghost_compiled:
            for anchor, offsets, K in self.ghost_faces.groups:
                lin, codes = self._stencil_tables(offsets)
                compiled.add_scalar_blocks(anchor, lin, codes, self.posmap, self.node_stride,
                                           self.codes, K, data)
        elif self._ghost_sparse is not None:
            upos, values = self._ghost_sparse
            data[upos] += values  # distinct positions

    def _to_scalar_csr(self, n_nodes: int) -> None:
        """The block pattern as PETSc's scalar CSR (AIJ): scalar row 3 a + i holds, for each block
        column b of block row a, the columns 3 b + (0, 1, 2). Each matrix value is written straight
        to its AIJ position (no conversion, no copy): :attr:`posmap` holds the AIJ offset of a
        block's (0, 0) entry, and entry (i, k) of a block in the row of node ``a`` is at
        posmap + i * node_stride[a] + k."""
        from mpmx import compiled, pattern_compiled

        per_row = np.diff(self.indptr).astype(np.int64)  # blocks per block row
        self.node_stride = np.zeros(n_nodes, dtype=np.int64)
        touched = self.local_block >= 0
        self.node_stride[touched] = 3 * per_row[self.local_block[touched]]
        if compiled.AVAILABLE:  # pattern_csr wrote AIJ offsets already
            self.aij_indptr, self.aij_indices = pattern_compiled.scalar_csr(self.indptr, self.indices)
            return
        start = self.indptr[:-1].astype(np.int64)
        row_of_block = np.repeat(np.arange(self.num_blocks), per_row)
        block_base = 9 * start[row_of_block] + 3 * (np.arange(self.nnzb) - start[row_of_block])
        set_ = self.posmap >= 0
        self.posmap[set_] = block_base[self.posmap[set_]]
        self.aij_indptr = np.concatenate([[0], np.cumsum(np.repeat(3 * per_row, 3))]).astype(np.int32)
        cols = (3 * self.indices.astype(np.int64)[:, None] + np.arange(3)).ravel()  # 3 per block
        length = np.repeat(3 * per_row, 3)  # scalar row 3a+i repeats the columns of block row a
        idx = (np.arange(9 * self.nnzb) - np.repeat(self.aij_indptr[:-1].astype(np.int64), length)
               + np.repeat(np.repeat(3 * start, 3), length))
        self.aij_indices = cols[idx].astype(np.int32)

    #: the numpy path keeps the AIJ slots of its stencil runs and F-bar boxes for the step, up
    #: to this many bytes (they are the same in every Newton evaluation of the step; finding
    #: them took 11 % of the strip footing's run)
    KEPT_SLOT_BYTES = 1 << 28

    def kept_slots(self, key: tuple, anchor_node: np.ndarray, offsets: np.ndarray) -> np.ndarray:
        """:meth:`_slots`, kept under ``key`` (the same stencils in every evaluation of the
        step) while the kept slots fit in :attr:`KEPT_SLOT_BYTES`."""
        slots = self._kept_slots.get(key)
        if slots is None:
            slots = self._slots(anchor_node, offsets)
            if slots.size and slots.max() < np.iinfo(np.int32).max:
                slots = slots.astype(np.int32)
            if self._kept_bytes + slots.nbytes <= self.KEPT_SLOT_BYTES:
                self._kept_slots[key] = slots
                self._kept_bytes += slots.nbytes
        return slots

    def _slots(self, anchor_node: np.ndarray, offsets: np.ndarray) -> np.ndarray:
        """(n, s, s, 9) positions in the AIJ value array of the stencil blocks [u, w, (i, k)]."""
        lin, codes = self._stencil_tables(offsets)
        rows = anchor_node[:, None] + lin[None, :]  # (n, s) row nodes
        pos = self.posmap[(rows * self.codes)[:, :, None] + codes[None]].astype(np.int64)  # (n, s, s)
        i, k = np.divmod(np.arange(9), 3)
        return pos[..., None] + i * self.node_stride[rows][:, :, None, None] + k

    def matrix(self, data: np.ndarray):
        """This rank's local PETSc matrix: AIJ with block size 3 on the values ``data``
        (nnzb * 9,) in place (:func:`mpmx.fem.distributed.block_matrix`)."""
        from mpmx.fem.distributed import block_matrix

        return block_matrix(self.aij_indptr, self.aij_indices, data)

    # ------------------------------------------------------------------ residual and tangent
    def evaluate(self, du: np.ndarray, tangent: bool = True):
        """At increment ``du`` (local dofs): this rank's share of the residual, internal and
        contact force vectors (local dofs), its local tangent (PETSc matrix, or None), the trial
        GIMP state and the contact state. Purely local: no communication."""
        n = self.state.size
        trial = TrialState(F=np.empty((n, 3, 3)), J=np.empty(n), be=np.empty((n, 3, 3)),
                           sigma=np.empty((n, 3, 3)), deps_p=np.empty(n))
        compiled = self.compiled
        plastic = not compiled and self.compiled_plastic
        if compiled or plastic:
            if self.eig_hint is None:
                self.eig_hint = np.empty((n, 3, 3))
                self.eig_hint[:] = np.eye(3)
            # the kernel reads each GIMP's start and writes its eigenvectors in its place
            trial.Q = self.eig_hint
        f_int = np.zeros(self.num_dofs)
        data = np.zeros(self.nnzb * 9) if tangent else None
        if self.fbar is not None:
            with self.timer("material"):
                self.fbar.start(self, du, tangent)
        if compiled:
            with self.timer("assembly"):
                hencky_passes(self, du, trial, f_int, data)
        elif plastic:
            with self.timer("assembly"):
                plastic_passes(self, du, trial, f_int, data)
        else:
            for g, dofs in zip(self.basis.groups, self.group_dofs):
                for lo in range(0, g.size, CHUNK):
                    self._gimp_chunk(g, dofs, slice(lo, min(lo + CHUNK, g.size)), du, trial, f_int, data)
        if self.fbar is not None and tangent:
            with self.timer("assembly"):
                self.fbar.assemble(self, data)
        with self.timer("ghost"):
            if self.ghost_faces is not None:  # f_int += K_G du
                from mpmx import compiled as _compiled

                for anchor, offsets, K in self.ghost_faces.groups:
                    lin = self._stencil_tables(offsets)[0]
                    if self._ghost_compiled:
                        _compiled.scalar_blocks_matvec(anchor, lin, self.local_block, K, du, f_int)
                    elif anchor.size:
                        dofs = self.local_dofs(anchor[:, None] + lin)  # (f, s, 3)
                        f_int += np.bincount(dofs.ravel(), minlength=self.num_dofs,
                                             weights=np.einsum("ab,fbi->fai", K, du[dofs]).ravel())
                if tangent:
                    self._add_ghost_tangent(data)
        f_ext = self.f_body.copy()
        contact = None
        with self.timer("contact"):
            if self.corners is not None:
                contact = narrow_phase(self.corners, du[self.corner_dofs], self.bodies,
                                       predictor=not np.any(du))
                f_ext += np.bincount(self.corner_dofs.ravel(), minlength=self.num_dofs,
                                     weights=np.einsum("ca,ci->cai", self.corners.N, contact.force).ravel())
                if tangent:
                    self._contact_data(contact, data)
        K = None
        if tangent:
            with self.timer("assembly"):
                K = self.matrix(data)
        return f_int - f_ext, f_int, f_ext, K, trial, contact

    @property
    def compiled(self) -> bool:
        """Use the compiled Hencky kernel (:mod:`mpmx.compiled`): numba present, every material
        plain Hencky elasticity, no F-bar, and not switched off (``MPMX_COMPILED=0``)."""
        from mpmx import compiled
        from mpmx.materials import Hencky

        return (compiled.enabled() and self.fbar is None
                and all(type(m) is Hencky for m in self.materials))

    @cached_property
    def lame(self) -> tuple[np.ndarray, np.ndarray]:
        """(N,) Lame constants lambda, mu [Pa] of each GIMP's material, for the step (the
        compiled Hencky kernel's)."""
        lame = np.array([m.lame for m in self.materials])[self.state.material]  # (N, 2)
        return np.ascontiguousarray(lame[:, 0]), np.ascontiguousarray(lame[:, 1])

    @cached_property
    def material_rows(self) -> np.ndarray:
        """(N,) int64 each GIMP's row of :attr:`_material_table`, for the step."""
        return np.ascontiguousarray(self.state.material, dtype=np.int64)

    @cached_property
    def _material_table(self) -> np.ndarray | None:
        """The materials as rows of :func:`mpmx.plastic_kernel.material_table` (None if the
        plastic kernel does not support one of them)."""
        from mpmx.plastic_kernel import material_table

        return material_table(self.materials)

    @property
    def compiled_plastic(self) -> bool:
        """Use the compiled elasto-plastic kernel (:mod:`mpmx.plastic_kernel`) where the Hencky
        kernel does not serve: numba present, every material Hencky, VonMises or
        DruckerPrager (F-bar or not), and not switched off (``MPMX_COMPILED=0``)."""
        from mpmx import compiled

        return compiled.enabled() and self._material_table is not None

    @cached_property
    def kernel_runs(self) -> list["KernelRun"]:
        """The compiled kernel's passes of this step (:func:`kernel_runs`)."""
        return kernel_runs(self.basis.groups, self.grid)

    def kernel_plan(self) -> tuple[list["KernelRun"], list, list, int]:
        """:attr:`kernel_runs`, their stencil tables (:meth:`_stencil_tables`), their entries in
        slabs (:func:`slab_split`) and the threads of this rank (:func:`kernel_threads`); made
        once for the runs."""
        runs = self.kernel_runs
        plan = self.__dict__.get("_kernel_plan")
        if plan is None or plan[0] is not runs:
            tables = [self._stencil_tables(run.group.offsets) for run in runs]
            plan = (runs, tables, slab_split(runs, self.grid), kernel_threads(self.bg.comm.size))
            self.__dict__["_kernel_plan"] = plan
        return plan

    def _gimp_chunk(self, g: StencilGroup, dofs: np.ndarray, sl: slice, du: np.ndarray,
                    trial: TrialState, f_int: np.ndarray, data: np.ndarray | None) -> None:
        """Stress update, internal force and element matrices of one chunk of a stencil group."""
        timer = self.timer
        idx = g.gimps[sl]
        with timer("material"):
            gradS = g.gradS[sl]
            d = dofs[sl]  # (m, s, 3)
            fb = self.fbar
            # I + sum_s du_s (x) grad S_s (F-bar computed it for every GIMP already)
            dF = fb.dF[idx] if fb is not None else np.eye(3) + du[d].transpose(0, 2, 1) @ gradS
            F, J, be, tau, sigma, A, deps_p = material_update(
                self.state, self.materials, dF, idx, tangent=data is not None,
                dF_stress=None if fb is None else fb.dF_bar[idx])
            trial.F[idx], trial.J[idx], trial.deps_p[idx] = F, J, deps_p
            trial.be[idx], trial.sigma[idx] = be, sigma
        with timer("assembly"):
            det_dF, dF_inv = det_inv3(dF)
            v = self.state.v[idx] * det_dF  # current volumes
            gradx = gradS @ dF_inv  # (m, s, 3): row vector grad S . dF^-1
            if fb is not None:  # F-bar: sigma holds for the cell's mean volume change
                fb.gather(g, sl, gradx, v)
                v = self.state.v[idx] * fb.J_bar[idx]
                J_stress = J / det_dF * fb.J_bar[idx]
            else:
                J_stress = J
            f_int += internal_force(d, gradx, v, sigma, self.num_dofs)
            if data is None:
                return
            a = volume_tangent(A, sigma, v, J_stress)
            if fb is not None:  # F-bar: the deviatoric-only response to the GIMP's own dilation
                B = np.einsum("pijkk->pij", A) * (v / J_stress)[:, None, None] / 3.0  # v0 A_ijkk / 3
                for k in range(3):
                    a[:, :, :, k, k] -= B
                fb.add_h(g, sl, gradx, B)
            Ke = element_matrices(gradx, a).reshape(len(gradx), -1)  # [p, (s, t, i, k)]
            # sum the matrices of GIMPs sharing a stencil (sorted by anchor), then scatter
            anchor, Ke = sum_runs(Ke, self._anchor_node(g.anchor[sl]))
            slots = self.kept_slots(("gimps", id(g), sl.start, sl.stop), anchor, g.offsets)
            data += np.bincount(slots.ravel(), weights=Ke.ravel(), minlength=data.size)

    def _contact_blocks(self, contact: ContactState, sel: np.ndarray) -> np.ndarray:
        """(n, 8, 8, 9) stiffness N_a N_b K_c [a, b, (i, k)] of the corners ``sel`` (K_c: the
        corner stiffness of :mod:`mpmx.contact.penalty`, row i force, column k motion)."""
        Kc = contact.stiffness[sel].reshape(-1, 1, 1, 9)
        N = self.corners.N[sel]
        return N[:, :, None, None] * N[:, None, :, None] * Kc

    def _contact_data(self, contact: ContactState, data: np.ndarray | None = None) -> np.ndarray:
        """Contact stiffness on the step's pattern (nnzb * 9,), added to ``data`` (a new array if
        None): penetrating corners only, summed per cell before the scatter, in chunks (bounded
        memory); compiled when numba is there."""
        from mpmx import compiled

        data = np.zeros(self.nnzb * 9) if data is None else data
        active = np.flatnonzero(contact.active)
        if compiled.AVAILABLE:
            lin, codes = self._stencil_tables(stencil_offsets((1, 1, 1)))
            compiled.add_corner_blocks(active, self.corners.N, np.ascontiguousarray(contact.stiffness),
                                       self._anchor_node(self.corner_anchor).astype(np.int64),
                                       lin, codes, self.posmap, self.node_stride, self.codes, data)
            return data
        active = active[np.argsort(self.corners.cell[active], kind="stable")]
        offsets = stencil_offsets((1, 1, 1))
        for lo in range(0, active.size, CHUNK):
            sel = active[lo:lo + CHUNK]
            Ke = self._contact_blocks(contact, sel).reshape(sel.size, -1)
            anchor, Ke = sum_runs(Ke, self._anchor_node(self.corner_anchor[sel]))
            data += np.bincount(self._slots(anchor, offsets).ravel(), weights=Ke.ravel(),
                                minlength=data.size)
        return data

    def contact_tangent(self, contact: ContactState):
        """The contact part of the tangent alone, as a PETSc matrix (for checks)."""
        return self.matrix(self._contact_data(contact))
