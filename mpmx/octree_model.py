"""The octree background mesh in a run (issue 14): the model, the refinement of every increment,
the GIMP splitting, and the step setup on the leaves, on one rank or several
(:mod:`mpmx.octree_parallel`: every rank builds the same tree; the rows and the GIMPs are split).

``"Mesh": {"adaptivity": ...}``:

- ``"uniform"``: every leaf at ``dx refined`` (the octree path on a uniform mesh: the same
  answer as ``"none"``, today's structured path, to round-off; tested);
- ``"rigid body surface"``: base cells of ``"base element size"``; the leaves that a rigid
  body's surface passes through, or that lie within ``"refinement buffer"`` of it, are refined
  to ``dx refined`` at every increment (from the body's position at the end of the increment),
  then the tree is 2:1 balanced across faces and edges. GIMPs start at ``GIMPs per element``
  per edge of the leaf that holds them (so a coarse leaf has coarse GIMPs); a GIMP that enters
  a leaf narrower than its domain is split in 2 along that axis (:func:`mpmx.octree.split_to_leaves`)
  and never merged back.

Under mpirun each rank holds a slab of the GIMPs and assembles their share
(:mod:`mpmx.octree_parallel`); the tree is every rank's. The hooks into the shared modules are
small: :func:`mpmx.model.build_model` calls
:func:`build_octree_model`, :func:`mpmx.simulation.setup_step` and
:func:`mpmx.simulation.locate_points` call :func:`setup_octree_step` and
:func:`locate_on_leaves`, :func:`mpmx.simulation.migrate` asks
:meth:`OctreeBackground.gimp_owner`, and the writer calls :func:`leaf_fill` and
:func:`mpmx.output.vtk.write_octree_leaves`.
"""
from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from mpmx.errors import StepFailure, collective
from mpmx.grid import StructuredGrid
from mpmx.octree import CORNERS, Octree, split_to_leaves
from mpmx.octree_parallel import GimpSlabs, localise, owned, summed
from mpmx.octree_loads import corners_on_leaves, point_loads
from mpmx.octree_system import OctreeMesh, OctreeStepSystem, ghost_face_entries, leaf_basis
from mpmx.points import GimpState, take

#: most levels below the base cells
MAX_LEVELS = 10


@dataclass
class OctreeRun:
    """What the load-step loop keeps about the octree between increments."""

    kind: str  # "uniform" or "rigid body surface"
    base: Octree  # the base cells (level 0 leaves)
    buffer: float  # [m] refined around the bodies' surfaces as well
    next_gid: int  # the global id of the next GIMP a split makes
    slabs: GimpSlabs  # which rank holds a GIMP
    per_cell: int = 2  # GIMPs per leaf edge that splitting keeps (`GIMPs per element`)
    mesh: OctreeMesh | None = None  # the current step's leaves
    solver: object = None  # the run's LinearSolver (its rigid modes follow the mesh)
    history: list = field(default_factory=list)  # (leaves, free nodes, GIMPs) per step
    stages: list = field(default_factory=list)  # (adaptivity, buffer [m]) per stage (Stages)
    layers: int = 0  # a leaf within this many of its widths of a surface is split (grading)

    @property
    def base_grid(self) -> StructuredGrid:
        """The base cells as a grid (the boundary planes' check, :func:`mpmx.simulation.simulate`)."""
        return StructuredGrid(origin=self.base.origin, h=self.base.base_h, n=self.base.n)

    def refinement(self, stage: int) -> tuple[str, float]:
        """(adaptivity, refinement buffer [m]) of ``stage`` (0-based): its own, or the Mesh's."""
        return self.stages[stage] if stage < len(self.stages) else (self.kind, self.buffer)


class OctreeBackground:
    """The attributes of :class:`mpmx.fem.Background` that the load-step loop reads, for the
    current octree mesh; :meth:`gimp_owner` for :func:`mpmx.simulation.migrate`."""

    def __init__(self, comm, grid: StructuredGrid, slabs: GimpSlabs):
        self.comm = comm
        self.grid = grid  # the finest lattice
        self.slabs = slabs
        self.setup_time = 0.0
        self.cell_owner = None
        self.mesh: OctreeMesh | None = None

    def gimp_owner(self, x: np.ndarray) -> np.ndarray:
        """(n,) the rank that holds the GIMPs centred at ``x`` (n, 3)."""
        return self.slabs.owner(x)

    def use(self, mesh: OctreeMesh) -> None:
        self.mesh = mesh

    @property
    def num_blocks(self) -> int:
        return self.mesh.num_blocks

    @property
    def num_dofs(self) -> int:
        return self.mesh.num_dofs

    @property
    def block_range(self) -> tuple[int, int]:
        return self.mesh.block_range

    @property
    def block_node(self) -> np.ndarray:
        return self.mesh.block_node

    def structured_mesh(self):
        return None  # the leaves are written by mpmx.output.vtk.write_octree_leaves


# ---------------------------------------------------------------------------------------- config
def octree_settings(config: dict) -> tuple[str, float, int] | None:
    """("uniform" | "rigid body surface", base cell edge [m], levels) or None for "none"."""
    mesh = config["Mesh"]
    kind = mesh.get("adaptivity", "none")
    if kind == "none":
        return None
    h = float(mesh["dx refined"])
    base = mesh.get("base element size")
    base = h if base is None else float(base)
    levels = int(round(np.log2(base / h)))
    return kind, base, levels


def _refine_around_bodies(tree: Octree, bodies: list, buffer: float, layers: int = 0) -> Octree:
    """Split, down to the finest level, the leaves a body's surface passes through or that lie
    within ``buffer`` [m] plus ``layers`` of their own widths of it: the closest surface point
    to the leaf centre lies in the leaf box grown by that much (max norm), or the signed
    distance changes sign between the leaf's corners and centre. Then 2:1 balance. With
    ``layers`` n, each coarser level begins about n of its own cells beyond the finer one (a
    graded mesh: the cells grow with the distance from the body). A leaf found clear stays
    clear in the next rounds: only the new (split) leaves are tested again. The corners are
    measured only for the leaves whose centre lies within half a diagonal of the surface
    (:func:`_leaf_hits`)."""
    missed = np.zeros(0, dtype=np.int64)  # keys of the leaves tested and not hit: they stay so
    while True:
        coarse = np.flatnonzero(tree.levels < tree.max_level)
        keys = tree.leaf_keys(coarse)
        new = ~np.isin(keys, missed)
        coarse, keys = coarse[new], keys[new]
        if coarse.size == 0 or not bodies:
            return tree.balance()
        hit = np.zeros(coarse.size, dtype=bool)
        for body in bodies:
            hit |= _leaf_hits(tree, coarse, body, buffer, layers)
        missed = np.concatenate([missed, keys[~hit]])
        if not hit.any():
            return tree.balance()
        mask = np.zeros(tree.num_leaves, dtype=bool)
        mask[coarse[hit]] = True
        tree = tree.refine(mask)


def _leaf_hits(tree: Octree, leaves: np.ndarray, body, buffer: float, layers: int = 0) -> np.ndarray:
    """(k,) bool: the surface of ``body`` passes through the ``leaves`` (k,) or lies within
    ``buffer`` [m] plus ``layers`` of their widths of them (:func:`_refine_around_bodies`).
    The signed distance g is 1-Lipschitz: a leaf whose centre is farther than half its diagonal from the surface
    (|g| > sqrt(3) s / 2) has the centre's sign at all its corners (no crossing), so only the
    others' corners are measured."""
    size = tree.sizes()[leaves]
    c = tree.centres()[leaves]
    sd = body.signed_distance(c)
    hit = np.max(np.abs(sd.closest - c), axis=1) <= (0.5 + layers) * size * (1.0 + 1e-9) + buffer
    close = np.flatnonzero(np.abs(sd.gap) <= 0.5 * np.sqrt(3.0) * size * (1.0 + 1e-6))
    if close.size:
        lo = tree.origin + tree.anchors[leaves[close]] * tree.h
        pts = (lo[:, None, :] + CORNERS[None].astype(float) * size[close, None, None]).reshape(-1, 3)
        g = body.signed_distance(pts).gap.reshape(-1, 8)
        hit[close] |= (np.min(g, axis=1) < 0.0) & (np.max(g, axis=1) > 0.0) \
            | (np.sign(sd.gap[close])[:, None] * g < 0.0).any(axis=1)
    return hit


def _refine_partial(tree: Octree, lo: np.ndarray, hi: np.ndarray) -> Octree:
    """Split the leaves that the box [lo, hi] covers only in part (to the finest level), so
    that each coarser leaf is inside or outside the GIMP box; then balance."""
    while True:
        a = tree.origin + tree.anchors * tree.h
        b = a + tree.sizes()[:, None]
        tol = 1e-9 * tree.h
        overlap = np.all((np.minimum(b, hi) - np.maximum(a, lo)) > tol, axis=1)
        inside = np.all((a >= lo - tol) & (b <= hi + tol), axis=1)
        mask = overlap & ~inside & (tree.levels < tree.max_level)
        if not mask.any():
            return tree.balance()
        tree = tree.refine(mask)


@contextmanager
def _serial_kernels():
    """numba's parallel kernels on the calling thread only, for a few small queries: on a busy
    machine each parallel launch waits ~5-10 ms for its second thread (the BVH's closest
    points of a round's leaves take ~0.2 ms in serial)."""
    from mpmx import compiled

    if not compiled.AVAILABLE:
        yield
        return
    import numba

    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        yield
    finally:
        numba.set_num_threads(threads)


def step_tree(run: OctreeRun, bodies: list, stage: int = 0) -> Octree:
    """The leaves of an increment of ``stage`` (its ``adaptivity``, :meth:`OctreeRun.refinement`):
    all at ``dx refined`` (uniform), refined around the bodies at their current places (rigid
    body surface), or the last increment's (none; the base cells at the start)."""
    kind, buffer = run.refinement(stage)
    if kind == "none":
        return run.mesh.tree if run.mesh is not None else run.base
    if kind == "uniform":
        tree = run.base
        for _ in range(tree.max_level):
            tree = tree.refine(np.ones(tree.num_leaves, dtype=bool))
        return tree
    with _serial_kernels():
        return _refine_around_bodies(run.base, bodies, buffer, run.layers)


def stage_refinements(config: dict) -> list[tuple[str, float]]:
    """(adaptivity, refinement buffer [m]) of each stage of ``config``: its own or the Mesh's
    (one entry without Stages)."""
    mesh = config["Mesh"]
    kind, buffer = mesh.get("adaptivity", "none"), float(mesh.get("refinement buffer", 0.0))
    stages = config.get("Stages") or [{}]
    return [(st.get("adaptivity") or kind, float(buffer if st.get("refinement buffer") is None
                                               else st["refinement buffer"])) for st in stages]


def gimps_on_leaves(tree: Octree, origin, extent, h: float, per_cell: int) -> GimpState:
    """GIMPs filling the box ``origin + [0, extent]``: ``per_cell`` per edge of each leaf coarser
    than ``h`` (such leaves lie inside the box, see :func:`_refine_partial`), and in the finest
    leaves the GIMPs of the uniform path (spacing ``h / per_cell`` from ``origin``) whose
    centres they hold. The box starts on the finest lattice (checked with the input), so the
    GIMPs tile the box. Built leaf by leaf, never at the fine spacing over the whole box."""
    origin, extent = np.asarray(origin, dtype=float), np.asarray(extent, dtype=float)
    sp = h / per_cell
    counts = np.maximum(np.rint(extent / sp).astype(np.int64), 1)
    lo = tree.origin + tree.anchors * tree.h
    size = tree.sizes()
    hi = lo + size[:, None]
    tol = 1e-9 * h
    overlap = np.all(np.minimum(hi, origin + counts * sp) - np.maximum(lo, origin) > tol, axis=1)
    fine = overlap & (tree.levels == tree.max_level)
    coarse = np.flatnonzero(overlap & ~fine)
    k = np.arange(per_cell)
    sub = np.stack(np.meshgrid(k, k, k, indexing="ij"), -1).reshape(-1, 3)[:, ::-1]  # x fastest
    xs = [lo[coarse][:, None, :] + (sub[None] + 0.5) * (size[coarse] / per_cell)[:, None, None]]
    hs = [np.repeat(0.5 * size[coarse] / per_cell, per_cell**3)]
    f = np.flatnonzero(fine)
    first = np.floor((lo[f] - origin) / sp + 1e-9).astype(np.int64)  # (p, 3) first GIMP index
    m = np.arange(per_cell + 1)
    cand = np.stack(np.meshgrid(m, m, m, indexing="ij"), -1).reshape(-1, 3)  # (c, 3)
    idx = first[:, None, :] + cand[None]  # (p, c, 3)
    centre = origin + (idx + 0.5) * sp
    keep = np.all((idx >= 0) & (idx < counts) & (centre >= lo[f][:, None, :] - tol)
                  & (centre < hi[f][:, None, :] - tol), axis=2)
    xs.append(centre[keep])
    hs.append(np.full(int(keep.sum()), 0.5 * sp))
    x = np.concatenate([a.reshape(-1, 3) for a in xs])
    half = np.concatenate(hs)
    order = np.lexsort((x[:, 0], x[:, 1], x[:, 2]))  # z slowest, as fill_block
    x, half = x[order], half[order]
    n = x.shape[0]
    l = np.repeat(half[:, None], 3, axis=1)
    v = 8.0 * half**3
    eye = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    return GimpState(x=x, X0=x.copy(), l=l, l0=l.copy(), v=v, v0=v.copy(), F=eye, be=eye.copy(),
                     sigma=np.zeros((n, 3, 3)), eps_p=np.zeros(n),
                     material=np.zeros(n, dtype=np.int64), gid=np.arange(n, dtype=np.int64),
                     velocity=np.zeros((n, 3)), acceleration=np.zeros((n, 3)))


# ---------------------------------------------------------------------------------------- model
def build_octree_model(config: dict, comm):
    """:func:`mpmx.model.build_model` on the octree: the same model with the leaves in place of
    the uniform grid (:class:`OctreeBackground`) and ``model.octree`` set."""
    from mpmx.dynamics.timeline import time_line
    from mpmx.loading import load_path
    from mpmx.model import (Model, friction_histories, initial_stress, layered_materials, rigid_bodies_of,
                            traction_of)

    kind, base_h, levels = octree_settings(config)
    mesh_cfg = config["Mesh"]
    origin = np.array([mesh_cfg[f"domain origin {a}"] for a in "xyz"], dtype=float)
    size = np.array([mesh_cfg[f"domain size {a}"] for a in "xyz"], dtype=float)
    n = np.rint(size / base_h).astype(np.int64)
    base = Octree.uniform(origin, n, base_h, levels)
    grid = StructuredGrid(origin=origin, h=base.h, n=n << levels)

    dist = config["Initial GIMP distribution"]
    g_origin = np.array([dist[f"Initial GIMP distribution origin {a}"] for a in "xyz"], dtype=float)
    g_extent = np.array([dist[f"Initial GIMP distribution {a}"] for a in "xyz"], dtype=float)
    per = int(dist["GIMPs per element"])
    top = float(g_origin[2] + g_extent[2])
    blocks, bodies = rigid_bodies_of(config, top)
    path = load_path(config, blocks)
    timeline = time_line(config, path)  # dynamic stages: their time steps become the increments
    for body, b in zip(bodies, path.body_translation(0.0)):
        body.move_to(b)
    slabs = GimpSlabs.of_box(g_origin, g_extent, comm)
    run = OctreeRun(kind=kind, base=base, buffer=float(mesh_cfg.get("refinement buffer", 0.0)), next_gid=0,
                    slabs=slabs, per_cell=per, stages=stage_refinements(config),
                    layers=int(mesh_cfg.get("refinement layers", 0)))
    tree = _refine_partial(step_tree(run, bodies), g_origin, g_origin + g_extent)
    state = gimps_on_leaves(tree, g_origin, g_extent, base.h, per)  # every rank: all of them
    run.next_gid = state.size
    traction = traction_of(config, state)  # (from every GIMP)
    state = slabs.own(state, comm.rank)
    state.velocity[:] = [dist.get(f"initial velocity {a}", 0.0) for a in "xyz"]  # [m/s]

    materials, density, gravity = layered_materials(config, state, top)
    initial_stress(config, state, materials, density, gravity, top, comm)
    background = OctreeBackground(comm, grid, slabs)
    background.use(OctreeMesh(tree, comm, slabs))
    friction = friction_histories(bodies)
    model = Model(config=config, grid=grid, background=background, state=state, materials=materials,
                  bodies=bodies, bc_dofs=np.zeros(0, dtype=np.int64),
                  penalty_factor=bodies[0].normal_penalty if bodies else 0.0,
                  ghost_value=config["Solver"]["ghost factor"] * min(m.E for m in materials),
                  ghost_fill=float(config["Solver"]["ghost fill threshold"]), gravity=gravity,
                  density=density, path=path, traction=traction, friction=friction,
                  timeline=timeline)
    model.octree = run
    run.mesh = background.mesh
    return model


def fixed_dofs(bcs: dict, mesh: OctreeMesh, supported: np.ndarray) -> np.ndarray:
    """Reduced dofs held at zero: rollers and clamps on the domain faces, fixed components, and
    the free nodes that no GIMP supports (``supported`` (f,) bool)."""
    from mpmx.fem.background import PLANES

    dofs = [np.zeros(0, dtype=np.int64)]
    for plane, (axis, side) in PLANES.items():
        kind = bcs.get(plane, "free")
        if kind == "roller":
            dofs.append(mesh.plane_dofs(axis, side, axis))
        elif kind == "fixed":
            dofs.extend(mesh.plane_dofs(axis, side, c) for c in range(3))
    for c, a in enumerate("xyz"):
        if bcs.get(f"{a} dof", "free") == "fixed":
            dofs.append(3 * np.arange(mesh.num_blocks) + c)
    dofs.append((3 * np.flatnonzero(~supported)[:, None] + np.arange(3)).ravel())
    return np.unique(np.concatenate(dofs)).astype(np.int64)


# ---------------------------------------------------------------------------------------- steps
@dataclass
class LeafLocation:
    basis: object  # OctreeBasis
    active: np.ndarray  # (m,) bool
    cut: np.ndarray  # (m,) bool
    fill: np.ndarray  # (m,) fill fraction
    n_isolated: int


def _leaf_pieces(model, mesh: OctreeMesh):
    """:func:`mpmx.octree_system.leaf_basis` of this rank's GIMPs (the reduced basis, the leaf
    and weight of each piece); StepFailure when a GIMP domain has left the mesh."""
    st, tree = model.state, mesh.tree
    top = tree.origin + tree.n * tree.base_h
    gone = np.any((st.x - 0.75 * st.l < tree.origin) | (st.x + 0.75 * st.l > top), axis=1)
    if gone.any():  # beyond a quarter of its half-width the GIMP has left the mesh (as mpmx.gimp)
        raise StepFailure(f"{int(gone.sum())} GIMP domain(s) left the background mesh "
                          f"(first id {int(st.gid[gone][0])})")
    try:
        return leaf_basis(mesh, st.x, st.l)
    except ValueError as exc:
        raise StepFailure(str(exc)) from None


def locate_on_leaves(model, mesh: OctreeMesh | None = None) -> LeafLocation:
    """Stage 1 on the leaves: the reduced basis of this rank's GIMPs; active and cut leaves,
    fill fractions and the isolated GIMPs (sharing no leaf with another GIMP) of all ranks
    (collective)."""
    mesh = mesh or model.octree.mesh
    st, tree, comm = model.state, mesh.tree, mesh.comm
    basis, leaf, w = collective(comm, _leaf_pieces, model, mesh)
    has = w > 0.0
    fill = summed(comm, np.bincount(leaf[has], weights=(w * st.v[:, None])[has], minlength=tree.num_leaves))
    fill /= tree.sizes() ** 3
    n = max(st.size, 1)
    pairs = np.unique(leaf[has] * n + np.nonzero(has)[0])  # distinct (leaf, GIMP)
    per_leaf = summed(comm, np.bincount(pairs // n, minlength=tree.num_leaves))
    shared = np.bincount(pairs % n, weights=per_leaf[pairs // n] > 1, minlength=st.size)[:st.size] > 0
    active = fill > 0.0
    return LeafLocation(basis=basis, active=active,
                        cut=active & (fill < model.ghost_fill), fill=fill,
                        n_isolated=int(summed(comm, int((~shared).sum()))))


def leaf_fill(model) -> np.ndarray:
    """(m,) fill fraction of the current leaves by the GIMPs of every rank (collective); zero
    when a GIMP left the mesh in the last update (the next step says so)."""
    try:
        return locate_on_leaves(model).fill
    except StepFailure:
        return np.zeros(model.octree.mesh.tree.num_leaves)


def _split(model, tree: Octree) -> int:
    """Split the GIMPs that entered smaller leaves (every rank its own; the ids as in serial),
    kept sorted by global id; returns how many the splits made (collective)."""
    run, comm = model.octree, model.background.comm
    before = int(summed(comm, model.state.size))
    model.state = split_to_leaves(tree, model.state, run.next_gid, run.per_cell, comm)
    made = int(summed(comm, model.state.size)) - before
    run.next_gid += made
    if made:
        model.state = take(model.state, np.argsort(model.state.gid, kind="stable"))
        model.eig_hint = None  # the GIMPs are reordered
    return made


def setup_octree_step(model, t_end: float, dt: float, log):
    """:func:`mpmx.simulation.setup_step` on the octree: refine around the bodies at ``t_end``,
    split the GIMPs that entered smaller leaves, then this rank's share of the step's system
    on the leaves (collective)."""
    from mpmx.contact import free_body
    from mpmx.dynamics.stepping import step_system
    from mpmx.rigid_modes import owned_modes
    from mpmx.simulation import StepSetup, contact_search, place_bodies, traction_forces

    run, timer, comm = model.octree, model.timer, model.background.comm
    with timer("octree"):
        placed = place_bodies(model, t_end, dt) if model.bodies else None  # at t_end: turned, a
        # free body at its predicted pose (the refinement follows them)
        tree = step_tree(run, model.bodies, model.path.stage_of(t_end - dt))
        made = _split(model, tree)
        mesh = OctreeMesh(tree, comm, run.slabs)
        if run.mesh is not None and not np.array_equal(run.mesh.block_node, mesh.block_node):
            model.last_increment = None  # the predictor's increment is on other nodes
        run.mesh = mesh
        model.background.use(mesh)
    with timer("locate"):
        loc = locate_on_leaves(model, mesh)
    log.isolated(loc.n_isolated)
    sizes = np.bincount(tree.levels, minlength=tree.max_level + 1)
    count = int(summed(comm, model.state.size))
    log.line(f"octree: {tree.num_leaves} leaves (by level {'/'.join(map(str, sizes))}), "
             f"{mesh.num_blocks} nodes, {mesh.num_dofs} dofs, {count} GIMPs"
             + (f" ({made} from splits)" if made else ""))
    run.history.append((tree.num_leaves, mesh.num_blocks, count))
    with timer("contact"):
        corners = collective(comm, corners_on_leaves, mesh, contact_search(model, t_end, dt, placed), None,
                             model.state)
    log.contact_search()
    ghost = None
    with timer("ghost"):
        if model.ghost_value > 0.0:
            ghost = ghost_face_entries(mesh, loc.active, loc.cut, model.ghost_value)
    log.ghost(model.ghost_value)
    body_force = None
    if np.any(model.gravity != 0.0):
        mass = model.density[model.state.material] * model.state.v0
        body_force = model.path.gravity_factor(t_end) * mass[:, None] * model.gravity[None, :]
    supported = np.zeros(mesh.num_blocks, dtype=bool)
    for g in loc.basis.groups:
        supported[g.stencils.ravel()] = True
    supported = summed(comm, supported)
    touched, basis, corners, ghost = localise(mesh, loc.basis, corners, ghost)
    system = OctreeStepSystem(model.state, model.materials, mesh, basis, ghost, corners,
                              model.bodies, timer=timer, body_force=body_force, eig_hint=model.eig_hint,
                              touched=touched)
    points = traction_forces(model, t_end)
    if points is not None:  # a traction: forces at points of the GIMPs' faces
        system.f_body += point_loads(mesh, touched, *points[1:])
    if model.free_steps:  # the free bodies' dofs join the Newton system
        system = free_body.CoupledSystem(system, model.bodies, model.free_steps, comm)
    log.contact_sparse()
    fixed = owned(fixed_dofs(model.config.get("Boundary conditions", {}), mesh, supported), mesh)
    if model.free_steps:
        fixed = np.unique(np.concatenate([fixed, system.fixed_dofs()]))
    if run.solver is not None:
        run.solver.modes = free_body.pad_modes(owned_modes(model.background), model.bodies, comm)
        run.solver.resize(system.num_dofs)  # a KSP cannot change its size: the mesh changed
    system = step_system(model, system, fixed, t_end, dt)  # + the inertia in a dynamic stage
    return StepSetup(system=system, fixed=fixed, active_cells=loc.active, fill=loc.fill,
                     n_isolated=loc.n_isolated)


def restore_leaves(model, levels: np.ndarray, anchors: np.ndarray, next_gid: int, history) -> None:
    """A restart (:func:`mpmx.checkpoint.read_checkpoint`): the leaves of the checkpointed
    increment (a stage with ``adaptivity`` ``none`` keeps them), the next split GIMP's id and
    the leaf counts so far."""
    from dataclasses import replace

    run = model.octree
    tree = replace(run.base, levels=np.asarray(levels, dtype=np.int64),
                   anchors=np.asarray(anchors, dtype=np.int64))
    run.mesh = OctreeMesh(tree, model.background.comm, run.slabs)
    model.background.use(run.mesh)
    run.next_gid = next_gid
    run.history = [tuple(int(v) for v in row) for row in np.asarray(history).reshape(-1, 3)]
