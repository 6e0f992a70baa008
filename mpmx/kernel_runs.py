"""The passes of the compiled Hencky kernel over a step's stencil groups (:func:`kernel_runs`):
GIMPs whose stencil lies inside a larger group's join its runs as guests, so one scatter
serves both (:func:`mpmx.compiled.hencky_group`)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mpmx.gimp import StencilGroup
from mpmx.grid import StructuredGrid


@dataclass
class KernelRun:
    """One pass of the compiled Hencky kernel: the GIMPs of ``group`` listed in ``order``, and
    the guests from ``guest`` that join its stencil runs (see :func:`kernel_runs`)."""

    group: StencilGroup
    order: np.ndarray  # (k,) int64, run by run: e >= 0 GIMP e of group, e < 0 guest -1 - e
    guest: StencilGroup  # a group of smaller stencils (its unused arrays when there is none)
    guest_anchor: np.ndarray  # (m_g,) int64, anchor node of the run each guest joins
    guest_lo: np.ndarray  # (m_g,) int64, first node of the guest's stencil in the run's

    @classmethod
    def alone(cls, group: StencilGroup, order: np.ndarray | None = None) -> "KernelRun":
        """The GIMPs ``order`` (default: all) of ``group`` on their own, without guests."""
        none = np.zeros(0, dtype=np.int64)
        order = np.arange(group.size, dtype=np.int64) if order is None else order.astype(np.int64)
        return cls(group, order, group, none, none)


def kernel_runs(groups: list[StencilGroup], grid: StructuredGrid) -> list[KernelRun]:
    """Passes of the compiled kernel over the stencil groups of a step.

    The kernel sums the element matrices of the GIMPs sharing a stencil and scatters the sum once
    per stencil (the scatter into the matrix dominates a straddling GIMP's cost). A GIMP of shape
    (mx, my, mz) (cells per axis) lies in the stencil of shape (mx, my, mz + 1) at its own first
    cell or at the cell below: its nodes are the first or the last (mx+1)(my+1)(mz+1) nodes of
    that stencil (nodes run x fastest, z slowest). So when a run of that larger shape exists
    there, the GIMP joins it as a guest, and the run's scatter serves both: in a compressed body
    the GIMPs of a cell are half inside it and half straddling its top or bottom face, and the
    cell's 8 GIMPs then pay one scatter instead of two. Guests without such a run, and groups
    with no larger neighbour, run on their own.
    """
    by_shape = {g.shape: g for g in groups}
    host_of, hosts = {}, set()
    for shape in sorted(by_shape, key=lambda sh: (sh[2], sh)):
        host = (shape[0], shape[1], shape[2] + 1)
        if host in by_shape and shape not in hosts:
            host_of[shape] = host
            hosts.add(host)
    guest_for = {h: by_shape[g] for g, h in host_of.items()}
    runs = []
    for g in groups:
        if g.shape in host_of:
            continue  # done with its host (below)
        guest = guest_for.get(g.shape)
        if guest is None:
            runs.append(KernelRun.alone(g))
            continue
        starts = np.flatnonzero(np.r_[True, g.anchor_node[1:] != g.anchor_node[:-1]])
        run_key = grid.visit_key(g.anchor[starts])  # ascending: groups are sorted by it
        layer = (g.shape[0] + 1) * (g.shape[1] + 1)  # nodes per z layer of a stencil
        below = int(grid.node_id(np.array([0, 0, 1])))
        ga = guest.anchor_node

        def find(cells):
            key = grid.visit_key(cells)
            i = np.minimum(np.searchsorted(run_key, key), run_key.size - 1)
            return i, (run_key[i] == key) & (cells[:, 2] >= 0)

        i0, same = find(guest.anchor)  # the run at the guest's own first cell: its first nodes
        i1, under = find(guest.anchor - np.array([0, 0, 1]))  # at the cell below: its last nodes
        under &= ~same
        joined = same | under
        run_of = np.where(same, i0, i1)[joined]
        host_run = np.repeat(np.arange(starts.size), np.diff(np.r_[starts, g.size]))
        key = np.concatenate([2 * host_run, 2 * run_of + 1])  # host GIMPs first in each run
        entries = np.concatenate([np.arange(g.size), -1 - np.flatnonzero(joined)])
        order = entries[np.argsort(key, kind="stable")].astype(np.int64)
        guest_anchor = np.where(same, ga, ga - below).astype(np.int64)
        guest_lo = np.where(same, 0, layer).astype(np.int64)
        runs.append(KernelRun(g, order, guest, guest_anchor, guest_lo))
        if not joined.all():
            runs.append(KernelRun.alone(guest, np.flatnonzero(~joined)))
    return runs
