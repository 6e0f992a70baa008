"""The passes of the compiled kernels over a step's stencil groups (:func:`kernel_runs`):
GIMPs whose stencil lies inside a larger group's join its runs as guests, so one scatter
serves both (:func:`mpmx.compiled.hencky_group`, :func:`mpmx.plastic_kernel.principal_group`);
:func:`hencky_passes` and :func:`plastic_passes` run them for a
:class:`mpmx.assembly.StepSystem`, on the rank's threads (:func:`kernel_threads`) in slabs that
never share a matrix row within a phase (:func:`slab_split`, :func:`run_split`)."""
from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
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


def kernel_threads(ranks: int = 1) -> int:
    """Threads for the compiled passes: ``MPMX_THREADS`` if set (InputError unless a whole
    number >= 1), else the cores this process may run on shared among the ``ranks`` of the run
    (mpirun on one machine), at least 1."""
    value = os.environ.get("MPMX_THREADS", "").strip()
    if value:
        if not value.isdigit() or int(value) < 1:
            from mpmx.errors import InputError

            raise InputError(f"environment variable MPMX_THREADS: expected a whole number of "
                             f"threads, 1 or more, got {value!r}")
        return int(value)
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        cores = os.cpu_count() or 1
    return max(cores // max(ranks, 1), 1)


#: GIMP entries below which the passes keep the plain visit order (one thread): the tutorial's
#: 64 GIMPs, where a thread costs more than it saves, keep their numbers to the last digit
MIN_SPLIT_ENTRIES = 1024
#: slabs per phase the split aims at (more than the threads of a machine, for the balance)
SLABS_PER_PHASE = 8


def slab_split(runs: list[KernelRun], grid: StructuredGrid) -> list[list[list[tuple[int, np.ndarray]]]]:
    """The entries of the passes' ``order`` arrays in slabs that threads can do side by side.

    The anchors of the entries' runs are cut into slabs of ``thickness`` node layers along
    the axis over which they spread most, thicker than the widest stencil (w cells): an entry
    at layer c touches the node layers [c, c + w], so two slabs that are not neighbours never
    touch the same matrix rows, force rows or F-bar cells. The even slabs form the first phase,
    the odd ones the second. Each entry is done by one slab, in its order of the run, and each
    matrix entry receives its sums phase after phase, slab by slab: the result does not depend
    on how many threads share a phase (one gives the same bits as eight).

    Returns phases -> slabs -> [(run index, positions in its order)]: a single phase of a
    single slab, the plain order, below :data:`MIN_SPLIT_ENTRIES` entries."""
    plain = [[[(r, np.arange(run.order.size)) for r, run in enumerate(runs)]]]
    if not runs or sum(run.order.size for run in runs) < MIN_SPLIT_ENTRIES:
        return plain
    layers = []
    for run in runs:  # the anchor node (ijk) of each entry's run
        e = run.order
        node = np.where(e >= 0, run.group.anchor_node[np.maximum(e, 0)],
                        run.guest_anchor[np.maximum(-1 - e, 0)] if run.guest_anchor.size else 0)
        layers.append(grid.node_ijk(node))
    return _cut(layers, lambda axis: max(int(run.group.shape[axis]) for run in runs)) or plain


def table_slab_split(passes: list[tuple[np.ndarray, np.ndarray]],
                     layer: np.ndarray) -> list[list[list[tuple[int, np.ndarray]]]]:
    """:func:`slab_split` for passes over stencils given as node tables (the octree's
    :class:`mpmx.octree_system.OctreeGroup`): ``passes`` [(stencils (c, s) local nodes,
    which (k,) the stencil of each entry of the pass, in its order)], ``layer`` (nodes, 3) the
    integer lattice coordinates of the local nodes. A stencil belongs to the slab of its lowest
    node layer along the axis over which the stencils spread most; the slabs are thicker than
    the widest stencil there (on an octree a coarse leaf's stencil spans several fine layers),
    so that no two slabs of a phase share a node. The same phases -> slabs -> [(pass index,
    positions)]; the plain order below :data:`MIN_SPLIT_ENTRIES` entries, or when the stencils
    are too wide for two slabs."""
    plain = [[[(r, np.arange(which.size)) for r, (_, which) in enumerate(passes)]]]
    if not passes or sum(which.size for _, which in passes) < MIN_SPLIT_ENTRIES:
        return plain
    lows = [layer[st].min(axis=1) for st, _ in passes]  # (c, 3) each stencil's lowest layer
    widths = [layer[st].max(axis=1) - low for (st, _), low in zip(passes, lows)]
    return _cut([low[which] for low, (_, which) in zip(lows, passes)],
                lambda axis: max(int(w[:, axis].max()) if w.size else 0 for w in widths)) or plain


def _cut(lows: list[np.ndarray], width_of) -> list[list[list[tuple[int, np.ndarray]]]] | None:
    """The phases of :func:`slab_split` and :func:`table_slab_split` from the lowest node
    layer (k, 3) of each entry's stencil, pass by pass (``lows``), and ``width_of(axis)``: the
    widest stencil along ``axis`` in cells. Slabs along the axis over which the entries spread
    most, thicker than the widest stencil; None when that leaves fewer than two."""
    every = np.concatenate(lows)
    lo, span = every.min(axis=0), every.max(axis=0) - every.min(axis=0) + 1
    axis = int(np.argmax(span))
    thickness = max(width_of(axis) + 1, -(-int(span[axis]) // (2 * SLABS_PER_PHASE)))
    slabs = -(-int(span[axis]) // thickness)
    if slabs < 2:
        return None
    return _phases([(low[:, axis] - lo[axis]) // thickness for low in lows], slabs)


def _phases(slab_of: list[np.ndarray], slabs: int) -> list[list[list[tuple[int, np.ndarray]]]]:
    """Phases -> slabs -> [(pass index, positions)] from the slab of each entry of each pass
    (``slab_of``): each slab's entries in the pass's order, the even slabs first."""
    tasks = [[] for _ in range(slabs)]
    for r, slab in enumerate(slab_of):
        order = np.argsort(slab, kind="stable")  # by slab, each in the pass's order
        bounds = np.searchsorted(slab[order], np.arange(slabs + 1))
        for k in range(slabs):
            if bounds[k + 1] > bounds[k]:
                tasks[k].append((r, order[bounds[k]:bounds[k + 1]]))
    return [[t for t in tasks[first::2] if t] for first in (0, 1)]


_POOL: ThreadPoolExecutor | None = None


def _pool(threads: int) -> ThreadPoolExecutor:
    global _POOL
    if _POOL is None or _POOL._max_workers != threads:
        if _POOL is not None:
            _POOL.shutdown()
        _POOL = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="mpmx-kernel")
    return _POOL


def run_split(split, call, threads: int) -> None:
    """Run ``call(run index, positions)`` (the positions of that run's order entries) over the
    slabs of ``split`` (:func:`slab_split`), phase after phase, the slabs of a phase on up to
    ``threads`` threads side by side (the kernels release the GIL). Raises the first error of
    a phase once all its slabs are done."""
    def do(tasks):
        for r, positions in tasks:
            call(r, positions)

    for phase in split:
        if threads <= 1 or len(phase) == 1:
            for tasks in phase:
                do(tasks)
            continue
        futures = [_pool(threads).submit(do, tasks) for tasks in phase]
        errors = [f.exception() for f in futures]
        for error in errors:
            if error is not None:
                raise error


def _inverted(system, run: KernelRun, order: np.ndarray, bad: int) -> None:
    """Raise StepFailure naming the GIMP at position ``bad`` of ``order`` (a part of
    ``run.order``; a kernel's return value; -1: none)."""
    if bad < 0:
        return
    from mpmx.errors import StepFailure

    e = order[bad]
    gimp = run.group.gimps[e] if e >= 0 else run.guest.gimps[-1 - e]
    raise StepFailure(f"GIMP {int(system.state.gid[gimp])} inverted (det F <= 0 or a "
                      "non-positive eigenvalue of b_e)")


def hencky_passes(system, du: np.ndarray, trial, f_int: np.ndarray, data: np.ndarray | None) -> None:
    """:meth:`mpmx.assembly.StepSystem._gimp_chunk` for every (plain Hencky) GIMP of
    ``system``: :func:`mpmx.compiled.hencky_group` over each :class:`KernelRun`, shared among
    the threads of ``system.kernel_plan()`` (:func:`slab_split`)."""
    from mpmx.compiled import hencky_group

    st = system.state
    lam, mu = system.lame
    runs, tables, split, threads = system.kernel_plan()
    tangent, values = data is not None, data if data is not None else np.zeros(0)

    def call(r, positions):
        run = runs[r]
        g, guest = run.group, run.guest
        lin, codes = tables[r]
        order = run.order[positions]
        bad = hencky_group(du, system.local_block, g.gradS, g.gimps, st.be, st.F, st.v, lam, mu,
                           g.anchor_node, lin, codes,
                           system.posmap, system.node_stride, system.codes, tangent,
                           f_int, values, trial.F, trial.J, trial.be, trial.sigma, trial.Q, trial.Q,
                           order, guest.gradS, guest.gimps, run.guest_anchor, run.guest_lo,
                           system.held_components)
        _inverted(system, run, order, bad)

    run_split(split, call, threads)
    trial.deps_p[:] = 0.0


def plastic_passes(system, du: np.ndarray, trial, f_int: np.ndarray, data: np.ndarray | None) -> None:
    """The same with :func:`mpmx.plastic_kernel.principal_group` (von Mises, Drucker-Prager,
    Hencky; F-bar's cell sums to ``system.fbar``)."""
    from mpmx.plastic_kernel import principal_group

    st, fb = system.state, system.fbar
    mat = system.material_rows
    runs, tables, split, threads = system.kernel_plan()
    tangent, values = data is not None, data if data is not None else np.zeros(0)
    none_i, none_f = np.zeros((0, 0), dtype=np.int64), np.zeros(0)

    def call(r, positions):
        run = runs[r]
        g, guest = run.group, run.guest
        lin, codes = tables[r]
        if fb is not None:
            bar = (True, fb.scale, fb.J_bar, fb.row, fb.index[fb._group[id(g)]],
                   fb.index[fb._group[id(guest)]], fb.H, fb.G, fb.v_cell)
        else:
            bar = (False, none_f, none_f, np.zeros(0, dtype=np.int64), none_i, none_i, none_f, none_f, none_f)
        order = run.order[positions]
        bad = principal_group(du, system.local_block, g.gradS, g.gimps, st.be, st.F, st.v, mat,
                              system._material_table, g.anchor_node, lin, codes,
                              system.posmap, system.node_stride, system.codes, tangent,
                              f_int, values, trial.F, trial.J, trial.be, trial.sigma, trial.deps_p,
                              trial.Q, trial.Q, order, guest.gradS, guest.gimps, run.guest_anchor,
                              run.guest_lo, *bar, system.held_components)
        _inverted(system, run, order, bad)

    run_split(split, call, threads)
