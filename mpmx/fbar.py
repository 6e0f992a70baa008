"""F-bar on the uniform grid: the mean dilation of the GIMPs of each cell (:class:`FBarCells`),
used by :class:`mpmx.assembly.StepSystem` (``"F-bar": "yes"``)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from mpmx.compiled import _njit
from mpmx.errors import StepFailure
from mpmx.gimp import GimpBasis, stencil_offsets
from mpmx.grid import StructuredGrid
from mpmx.points import GimpState

if TYPE_CHECKING:
    from mpmx.assembly import StepSystem

@dataclass
class Box:
    """Cells whose GIMPs' stencils fill boxes of the same ``shape`` (cells per axis)."""

    shape: tuple
    cells: np.ndarray  # (m,) local cell rows
    anchor: np.ndarray  # (m, 3) first node (structured ijk) of each box
    offsets: np.ndarray  # (b, 3) node offsets of the box


class FBarCells:
    """F-bar over the cells that hold the GIMP centres (Coombs, Charlton, Cortis and Augarde
    2018, CMAME 333): dF_bar_p = (J_bar_c / J_p)^(1/3) dF_p with J_p = det dF_p and J_bar_c the
    mean of J over the GIMPs of cell c weighted by their start-of-step volumes (so J_bar_c is the
    cell's volume ratio). The stress follows dF_bar; forces are sum v_n J_bar sigma_bar grad_x S.

    Linearised, the mean dilation couples every node of the GIMPs of a cell: with
    B_p = v_0 A_ijkk / 3 and g_c = sum_q v_q grad_x S_q / sum_q v_q (the derivative of ln J_bar_c),

        K = sum_p grad_x S . (a - B (x) I) . grad_x S  +  sum_c H_c (x) g_c,   H_c = sum_p grad_x S_p B_p

    The GIMPs of a cell live on the rank that owns the cell, so all of it is local.
    """

    def __init__(self, state: GimpState, basis: GimpBasis, grid: StructuredGrid):
        n = state.size
        cell = grid.cell_id(grid.locate(state.x)[0])
        cells, self.row = np.unique(cell, return_inverse=True)
        self.num_cells = nc = cells.size
        lo = np.empty((n, 3), dtype=np.int64)
        hi = np.empty((n, 3), dtype=np.int64)
        for g in basis.groups:
            lo[g.gimps] = g.anchor
            hi[g.gimps] = g.anchor + np.array(g.shape)
        box_lo = np.full((nc, 3), np.iinfo(np.int64).max)
        box_hi = np.full((nc, 3), np.iinfo(np.int64).min)
        np.minimum.at(box_lo, self.row, lo)
        np.maximum.at(box_hi, self.row, hi)
        shape = box_hi - box_lo  # cells per axis of each cell's box
        shapes, which = np.unique(shape, axis=0, return_inverse=True)
        self.boxes = []
        for b, sh in enumerate(shapes):
            sel = np.flatnonzero(which.ravel() == b)
            self.boxes.append(Box(shape=tuple(int(x) for x in sh), cells=sel, anchor=box_lo[sel],
                                   offsets=stencil_offsets(tuple(sh))))
        dims = shape + 1
        self.nodes_per_cell = np.prod(dims, axis=1)
        self.offset = np.concatenate([[0], np.cumsum(3 * self.nodes_per_cell)])[:-1]
        self.size = int(3 * self.nodes_per_cell.sum())
        self._group = {id(g): i for i, g in enumerate(basis.groups)}
        self.index = []  # per stencil group (n, s): flat H/G position of each stencil node
        for g in basis.groups:
            r = self.row[g.gimps]
            rel = g.anchor[:, None, :] + g.offsets[None] - box_lo[r][:, None, :]
            d = dims[r]
            lin = rel[..., 0] + d[:, None, 0] * (rel[..., 1] + d[:, None, 1] * rel[..., 2])
            self.index.append(self.offset[r][:, None] + 3 * lin)
        self.v_n = np.bincount(self.row, weights=state.v, minlength=nc)  # start-of-step volumes

    def start(self, system: "StepSystem", du: np.ndarray, tangent: bool) -> None:
        """J_bar and dF_bar of every GIMP at increment ``du``; resets the accumulators."""
        st = system.state
        dF = np.empty((st.size, 3, 3))
        for g, dofs in zip(system.basis.groups, system.group_dofs):
            dF[g.gimps] = np.eye(3) + du[dofs].transpose(0, 2, 1) @ g.gradS
        J = np.linalg.det(dF)
        if np.any(J <= 0.0):
            raise StepFailure(f"{int(np.sum(J <= 0))} GIMP(s) inverted (det dF <= 0), "
                              f"first id {int(st.gid[J <= 0][0])}")
        J_cell = np.bincount(self.row, weights=st.v * J, minlength=self.num_cells) / self.v_n
        self.J_bar = J_cell[self.row]
        self.dF = dF
        self.scale = np.cbrt(self.J_bar / J)  # dF_bar = scale dF
        self.dF_bar = dF * self.scale[:, None, None]
        self.H = np.zeros(self.size)
        self.G = np.zeros(self.size)
        self.v_cell = np.zeros(self.num_cells)

    def _scatter(self, g, sl: slice, values: np.ndarray) -> np.ndarray:
        idx = self.index[self._group[id(g)]][sl]  # (m, s)
        return np.bincount((idx[:, :, None] + np.arange(3)).ravel(), weights=values.ravel(),
                           minlength=self.size)

    def gather(self, g, sl: slice, gradx: np.ndarray, v: np.ndarray) -> None:
        """Accumulate sum v grad_x S and the current volumes of one chunk, per cell."""
        self.G += self._scatter(g, sl, v[:, None, None] * gradx)
        self.v_cell += np.bincount(self.row[g.gimps[sl]], weights=v, minlength=self.num_cells)

    def add_h(self, g, sl: slice, gradx: np.ndarray, B: np.ndarray) -> None:
        """Accumulate H_c = sum_p grad_x S_p . B_p^T [node, i] of one chunk."""
        self.H += self._scatter(g, sl, gradx @ B.transpose(0, 2, 1))

    def assemble(self, system: "StepSystem", data: np.ndarray) -> None:
        """Add the cells' H_c (x) g_c blocks to the matrix values ``data`` (compiled:
        :func:`add_cell_blocks`; numpy: its twin, with the AIJ slots kept for the step)."""
        from mpmx import compiled

        G = self.G / np.repeat(self.v_cell, 3 * self.nodes_per_cell)
        if compiled.enabled():
            for box in self.boxes:
                lin, codes = system._stencil_tables(box.offsets)
                add_cell_blocks(box.cells, self.offset, self.H, G,
                                system._anchor_node(box.anchor).astype(np.int64), lin, codes,
                                system.posmap, system.node_stride, system.codes, data)
            return
        for box in self.boxes:
            b = len(box.offsets)
            step = max(1, (1 << 22) // (9 * b * b))
            for lo in range(0, box.cells.size, step):
                c = box.cells[lo:lo + step]
                cols = self.offset[c][:, None] + np.arange(3 * b)
                Hm, Gm = self.H[cols].reshape(-1, b, 3), G[cols].reshape(-1, b, 3)
                K = Hm[:, :, None, :, None] * Gm[:, None, :, None, :]  # [c, u, w, i, k]
                slots = system.kept_slots(("F-bar", id(box), lo), system._anchor_node(box.anchor[lo:lo + step]),
                                          box.offsets)
                data += np.bincount(slots.ravel(), weights=K.ravel(), minlength=data.size)


@_njit
def add_cell_blocks(cells, offset, H, G, anchor, lin, codes, posmap, stride, ncodes, data):
    """data += H_c[u, i] G_c[w, k] for the box cells ``cells`` (m,): H and G flat at
    ``offset[c] + 3 node + i`` (:class:`FBarCells`), ``anchor`` (m,) the box's first node, the
    box stencil's node shifts ``lin`` and pattern ``codes`` (PETSc's AIJ layout as
    :func:`mpmx.compiled._flush`)."""
    b = lin.shape[0]
    for r in range(cells.shape[0]):
        off = offset[cells[r]]
        for u in range(b):
            node = anchor[r] + lin[u]
            row = node * ncodes
            rs = stride[node]
            for w in range(b):
                base = np.int64(posmap[row + codes[u, w]])
                for i in range(3):
                    h = H[off + 3 * u + i]
                    for k in range(3):
                        data[base + rs * i + k] += h * G[off + 3 * w + k]
