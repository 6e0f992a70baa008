"""From a validated config to results: build the model (:mod:`mpmx.model`), run the load steps,
write the outputs (:mod:`mpmx.output`, with the records of :mod:`mpmx.records`).

One load step (updated Lagrangian, mesh reset), as in AMPLE, one function per stage:

1. :func:`locate_points`   split the GIMP domains at cell faces, tabulate the GIMP basis
2. :func:`contact_search`  move the rigid bodies, keep the GIMP corners near them (broad phase)
3. :func:`mpmx.newton.newton`  iterate du: stress update -> assemble r, K -> solve (narrow
                           phase inside)
4. :func:`update_points`   move the GIMPs, commit F, b_e, sigma, volumes and domain sizes
                           (and the corners' friction forces)

The background mesh never moves, so "reset" is simply starting the next step from du = 0 (or
from a prediction, :mod:`mpmx.predictor`). The loads follow :class:`mpmx.loading.LoadPath` over
the stages of the input; :class:`mpmx.stepper.Stepper` owns the increments, the pseudo-time and
the retries and cuts, and :func:`simulate` reads: build the model, then for each increment
solve it (stages 1-3), update the points (stage 4), record and write.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from mpi4py import MPI

from mpmx import records
from mpmx.assembly import StepSystem
from mpmx.gimp_element import TrialState
from mpmx.contact import free_body
from mpmx.contact.penalty import FrictionHistory, broad_phase
from mpmx.dynamics.newmark import end_step
from mpmx.dynamics.stepping import DynamicsTable, shown_time, step_system
from mpmx.errors import StepFailure, collective  # noqa: F401 (mpmx.simulation.collective)
from mpmx.gimp import count_isolated, locate_gimps
from mpmx.log import RunLog
from mpmx.model import Model, boundary_dofs, build_model  # noqa: F401 (mpmx.simulation.build_model)
from mpmx.points import GimpState, pack, take, unpack
from mpmx.newton import NewtonResult, newton, start_from_prediction  # noqa: F401 (re-exported)
from mpmx.records import SUMMARY_HEADER, IncrementRecord, RunResult  # noqa: F401 (mpmx.simulation.RunResult)
from mpmx.rigid_modes import check_planes, owned_modes
from mpmx.stepper import Stepper, log_solver_notes



# ---------------------------------------------------------------------------------------- load step
@dataclass
class StepSetup:
    system: StepSystem  # or a mpmx.dynamics.newmark.DynamicSystem wrapping it (dynamic stage)
    fixed: np.ndarray  # owned global dofs held at zero this step
    active_cells: np.ndarray  # (num_cells,) bool, global
    fill: np.ndarray  # (num_cells,) fill fraction, global
    n_isolated: int  # global


def corner_stiffness(model: Model, state: GimpState) -> np.ndarray:
    """(n_bodies, N) corner penalty stiffness per unit penalty factor [N/m] of each GIMP against
    each body (:meth:`RigidBody.corner_stiffness`)."""
    E = np.array([m.E for m in model.materials])[state.material]
    out = np.empty((len(model.bodies), state.size))  # (a rank may hold no GIMP)
    for j, body in enumerate(model.bodies):
        out[j] = body.corner_stiffness(E, state.v0)
    return out


def held_components(bg, supported: np.ndarray, fixed: np.ndarray) -> np.ndarray:
    """(3,) int: 1 for a displacement component that ``fixed`` (owned global dofs) holds at
    every ``supported`` node (structured ids) on every rank, such as the y of a plane-strain
    slice with rollers on both y faces (collective)."""
    dofs = bg.owned_node_dofs(supported).reshape(-1, 3)
    held = np.all(np.isin(dofs, fixed), axis=0).astype(np.int64)
    everywhere = np.empty_like(held)
    bg.comm.Allreduce(held, everywhere, op=MPI.MIN)
    return everywhere


def locate_points(model: Model):
    """Stage 1: GIMP basis (local); active cells, cut cells (filled less than the ghost fill
    threshold: their faces carry the ghost penalty) and fill fractions (global)."""
    if model.octree is not None:  # on the octree's leaves (issue 14)
        from mpmx.octree_model import locate_on_leaves

        loc = locate_on_leaves(model)
        return loc.basis, loc.active, loc.cut, loc.fill, loc.n_isolated
    st, grid, comm = model.state, model.grid, model.background.comm

    def local():
        located = locate_gimps(grid, st.x, st.l, st.v)
        if located.clipped.any():
            raise StepFailure(f"{int(located.clipped.sum())} GIMP domain(s) left the background "
                              f"mesh (first id {int(st.gid[located.clipped][0])})")
        return located

    located = collective(comm, local)
    fill = comm.allreduce(located.cell_volume) / grid.h**3
    per_cell = comm.allreduce(located.cell_gimps)
    n_isolated = comm.allreduce(count_isolated(grid, located, per_cell))
    active = fill > 0.0
    cut = active & (fill < model.ghost_fill)  # round-off leaves full cells at 0.99 to 1.01
    return located.basis, active, cut, fill, n_isolated


def place_bodies(model: Model, t_end: float, dt: float):
    """Put the rigid bodies at ``t_end`` (free ones at their predicted pose, ``model.free_steps``);
    returns their translation over the step (n_bodies, 3) [m], the contact search margins
    (n_bodies,) [m] and the motion of each body that turns (or None)."""
    from mpmx.contact.motion import step_motion
    from mpmx.dynamics.stepping import step_newmark

    db, step_move, motion = step_motion(model.bodies, model.path, t_end - dt, t_end)
    margins = 0.25 * model.grid.h + 2.0 * step_move  # corners further away cannot touch this step
    model.free_steps = free_body.body_steps(model.bodies, model.path, t_end - dt, t_end,
                                            model.gravity, model.grid.h,
                                            min(m.E for m in model.materials),
                                            step_newmark(model, t_end, dt))
    for fs in model.free_steps:  # their pose comes from the solve (contact.free_body)
        margins[fs.index], motion[fs.index] = fs.margin, None
    return db, margins, motion


def contact_search(model: Model, t_end: float, dt: float, placed: tuple | None = None):
    """Stage 2: place the rigid bodies at ``t_end`` (``placed``: what :func:`place_bodies`
    returned, when they are placed already); broad phase over this rank's GIMP corners."""
    if not model.bodies:
        return None
    db, margins, motion = placed if placed is not None else place_bodies(model, t_end, dt)
    st = model.state
    corners = broad_phase(model.grid, st.x, st.l, st.gid, corner_stiffness(model, st), model.bodies,
                          margins, db, model.friction, motion=motion, corners=st.corners)
    if model.contact_keys is not None and model.contact_keys.size:  # "first contact set":
        corners.start_set = np.isin(corners.key, model.contact_keys)  # "last converged"
    return corners


def remember_contact_set(model: Model, corners, contact) -> None:
    """With ``"first contact set": "last converged"``: keep the keys of the corners in contact
    at the end of this step (replicated on every rank; collective), whose first Newton
    evaluation of the next step holds every other corner out of contact."""
    if model.config["Solver"].get("first contact set", "penetrating") != "last converged":
        return
    keys = corners.key[contact.active] if contact is not None and corners is not None else np.zeros(0, dtype=np.int64)
    comm = model.background.comm
    if comm.size > 1:
        keys = np.concatenate(comm.allgather(keys))
    model.contact_keys = np.sort(keys)


def traction_forces(model: Model, t_end: float):
    """A uniform nominal traction t on the body's face: for each GIMP whose initial domain face
    lies on it, t A_0 / 4 at each of the 4 corners of its current face (the trapezoidal rule,
    exact for the bilinear basis on the face). Returns (GIMP index, points, forces) or None."""
    if model.traction is None:
        return None
    axis, side, coord, t = model.traction
    st = model.state
    sgn = 1.0 if side else -1.0
    on = np.flatnonzero(np.abs(st.X0[:, axis] + sgn * st.l0[:, axis] - coord) <= 1e-9 * model.grid.h)
    a, b = [d for d in range(3) if d != axis]
    area0 = 4.0 * st.l0[on, a] * st.l0[on, b]
    corners = []
    for sa in (-1.0, 1.0):
        for sb in (-1.0, 1.0):
            x = st.x[on].copy()
            x[:, axis] += sgn * st.l[on, axis]
            x[:, a] += sa * st.l[on, a]
            x[:, b] += sb * st.l[on, b]
            corners.append(x)
    points = np.concatenate(corners)
    factor = model.path.traction_factor(t_end)
    forces = np.tile(factor * area0[:, None] / 4.0 * t[None, :], (4, 1))
    return np.tile(on, 4), points, forces


def setup_step(model: Model, t_end: float, dt: float, log: RunLog) -> StepSetup:
    if model.octree is not None:  # refinement, splitting and the system on the leaves (issue 14)
        from mpmx.octree_model import setup_octree_step

        return setup_octree_step(model, t_end, dt, log)
    bg, timer = model.background, model.timer
    with timer("locate"):
        basis, active, cut, fill, n_isolated = locate_points(model)
    log.isolated(n_isolated)
    with timer("contact"):
        corners = contact_search(model, t_end, dt)
    log.contact_search()
    ghost = None
    with timer("ghost"):
        if model.ghost_value > 0.0:
            ghost = bg.ghost_stencils(active, cut, model.ghost_value)
    log.ghost(model.ghost_value)
    body_force = None
    if np.any(model.gravity != 0.0):  # dead load m_p g, times the gravity factor
        mass = model.density[model.state.material] * model.state.v0
        body_force = model.path.gravity_factor(t_end) * mass[:, None] * model.gravity[None, :]
    system = StepSystem(model.state, model.materials, basis, bg, ghost, corners, model.bodies,
                        timer=timer, body_force=body_force,
                        point_forces=traction_forces(model, t_end),
                        fbar=model.config["Solver"].get("F-bar", "no") == "yes",
                        eig_hint=model.eig_hint)
    if model.free_steps:  # the free bodies' dofs join the Newton system
        system = free_body.CoupledSystem(system, model.bodies, model.free_steps, bg.comm)
    log.contact_sparse()
    with timer("bcs"):  # nodes that no GIMP supports are fixed for the step
        grid = model.grid
        supported = np.zeros(grid.num_nodes, dtype=bool)
        supported[grid.cell_nodes(grid.cell_ijk(np.flatnonzero(active))).ravel()] = True
        unsupported = bg.owned_node_dofs(np.flatnonzero(~supported))
        fixed = np.unique(np.concatenate([model.bc_dofs, unsupported]
                                         + ([system.fixed_dofs()] if model.free_steps else [])))
        inner = getattr(system, "inner", system)  # (a CoupledSystem wraps the StepSystem)
        inner.held_components = held_components(bg, np.flatnonzero(supported), fixed)
    system = step_system(model, system, fixed, t_end, dt)  # + the inertia in a dynamic stage
    return StepSetup(system=system, fixed=fixed, active_cells=active, fill=fill, n_isolated=n_isolated)


def update_points(model: Model, system: StepSystem, du: np.ndarray, trial: TrialState) -> None:
    """Stage 4: commit the converged increment (local dofs ``du``) to this rank's GIMPs; the
    mesh is reset by not moving it."""
    from mpmx import compiled

    st = model.state
    st.corners = system.moved_corners(st, du)  # the contact corners, material points (at the step's start)
    x = st.x.copy()
    for i, g in enumerate(system.basis.groups):
        if compiled.AVAILABLE:
            compiled.move_points(x, g.gimps, g.S, g.anchor_node, g.node_shift, system.local_block, du)
        else:
            x[g.gimps] += np.einsum("ps,psi->pi", g.S, du[system.group_dofs[i]])
    st.x = x
    st.F, st.be, st.sigma = trial.F, trial.be, trial.sigma
    model.eig_hint = trial.Q  # eigenvectors of the committed b_e: the next step starts there
    st.eps_p = st.eps_p + trial.deps_p
    st.v = trial.J * st.v0
    # domain half-widths follow the stretch: l = l0 diag(U), U = sqrt(F^T F)
    if compiled.AVAILABLE:
        U_diag = np.empty((st.size, 3))
        compiled.stretch_diagonal(np.ascontiguousarray(trial.F), U_diag)
    else:
        w, Q = np.linalg.eigh(np.einsum("pki,pkj->pij", trial.F, trial.F))
        U_diag = np.einsum("pia,pa,pia->pi", Q, np.sqrt(w), Q)
    st.l = st.l0 * U_diag


def update_friction(model: Model, corners, contact) -> None:
    """Stage 4 for friction: keep the tangential force of every corner in contact with a
    frictional body for the next step (replicated on all ranks; collective)."""
    comm = model.background.comm
    for j, history in enumerate(model.friction):
        if history is None:
            continue
        if contact is None or corners is None:
            keys, f_T, slip = np.zeros(0, dtype=np.int64), np.zeros((0, 3)), np.zeros(0, dtype=bool)
        else:
            s = (contact.body == j) & contact.active
            keys, f_T, slip = corners.key[s], contact.f_T[s], contact.slip[s]
        model.friction[j] = FrictionHistory.gather(comm, keys, f_T, slip)


def migrate(model: Model) -> None:
    """Send the GIMPs whose centre moved into a cell owned by another rank to that rank (all of
    their state, one Alltoallv); each rank keeps its GIMPs sorted by global id."""
    comm = model.background.comm
    if comm.size == 1:
        return
    st, grid = model.state, model.grid
    if model.octree is not None:  # slabs of the GIMP box (mpmx.octree_parallel.GimpSlabs)
        dest = model.background.gimp_owner(st.x)
    else:
        dest = model.background.cell_owner[grid.cell_id(grid.locate(st.x)[0])]
    order = np.argsort(dest, kind="stable")
    send = pack(st)[order]
    counts = np.bincount(dest, minlength=comm.size)
    recv_counts = np.array(comm.alltoall(counts.tolist()))
    recv = np.empty((recv_counts.sum(), send.shape[1]))
    comm.Alltoallv([send, counts * send.shape[1]], [recv, recv_counts * send.shape[1]])
    new = unpack(recv)
    model.state = take(new, np.argsort(new.gid, kind="stable"))
    model.eig_hint = None  # GIMPs reordered


def gather_state(model: Model) -> GimpState | None:
    """All GIMPs on rank 0, sorted by global id (None on the other ranks)."""
    return records.gather_state(model.background.comm, model.state)


# ---------------------------------------------------------------------------------------- run
def tangent_is_symmetric(model: Model) -> bool:
    """Whether the Newton matrix of ``model`` is symmetric, so that CG may solve it (else GMRES;
    see :class:`mpmx.fem.LinearSolver`). Not with F-bar (a GIMP's stress follows the mean
    dilation of its cell, and not the other way round: |K - K^T| / |K| ~ 1e-4), Coulomb friction
    (the slip term t n^T) or a material whose consistent tangent is not symmetric
    (Drucker-Prager with psi != phi). Hyperelasticity with its geometric term, associated
    plasticity, frictionless penalty contact and the ghost penalty give symmetric matrices."""
    if model.config["Solver"].get("F-bar", "no") == "yes":
        return False
    if any(body.friction > 0.0 for body in model.bodies):
        return False
    return all(getattr(m, "symmetric_tangent", True) for m in model.materials)


def increment_record(model: Model, inc, increment: int, previous: IncrementRecord | None) -> IncrementRecord:
    """The record of the converged increment ``inc`` (:class:`mpmx.stepper.Increment`): Newton
    errors, cuts, the force of each body on the deformable body [N] (summed over the ranks),
    the bodies' translations, and for turning and free bodies their pose, rates and torque
    (rigid_body*.csv; ``previous``: the last increment's record, for the rates)."""
    from mpmx.dynamics.stepping import is_dynamic

    comm = model.background.comm
    res, nb, t = inc.result, len(model.bodies), inc.t_end
    force = (np.array([res.contact.body_force(j) for j in range(nb)]).reshape(nb, 3)
             if res.contact is not None else np.zeros((nb, 3)))
    force = comm.allreduce(force)
    record = IncrementRecord(increment, t, inc.dt, res.errors, inc.cuts, force.sum(axis=0),
                             force, free_body.translations(model.bodies, model.path, t))
    record.newton_trace = res.trace
    record.gimps = int(comm.allreduce(model.state.size))
    if model.bodies:  # pose, rates and torque (rigid_body*.csv of turning and free bodies)
        from mpmx.output.body_table import body_states

        states = body_states(model.bodies, res.contact, comm, previous, inc.dt, is_dynamic(model, t, inc.dt))
        for key, value in states.items():
            setattr(record, key, value)
    return record


def simulate(config: dict, output_dir=None, quiet: bool = False, comm=None, restart=None,
             verbose: bool = False) -> RunResult:
    """Run the problem in ``config`` (from :func:`mpmx.config.load_config`) on ``comm``;
    ``restart``: a ``checkpoint_<n>`` folder of the same problem to continue from. Each step
    reuses the last step's freed arrays (:func:`mpmx.resources.keep_freed_memory`); the
    process's malloc settings are restored on return, also when the run raises."""
    from mpmx.progress import progress_line
    from mpmx.resources import keep_freed_memory

    comm = comm or MPI.COMM_WORLD
    with keep_freed_memory(), progress_line(comm.rank, quiet) as progress:
        return _simulate(config, output_dir, quiet, comm, restart, progress, verbose)


def _simulate(config: dict, output_dir, quiet: bool, comm, restart, progress=None,
              verbose: bool = False) -> RunResult:
    from mpmx.checkpoint import read_checkpoint, write_checkpoint
    from mpmx.config import deprecation_notes
    from mpmx.fem import LinearSolver
    from mpmx.fem.multigrid import hierarchy_of
    from mpmx.output.writer import OutputWriter

    comm = comm or MPI.COMM_WORLD
    wall0 = time.perf_counter()
    log = RunLog(comm, quiet=quiet, verbose=verbose)
    solver_cfg = config["Solver"]
    model = build_model(config, comm)
    for note in deprecation_notes(config):
        log.note(note)
    # on the octree, its base cells: its finest lattice has 8^levels times as many cells
    grid = model.grid if model.octree is None else model.octree.base_grid
    fill = records.global_fill(model.background.comm, grid, model.state)
    for warning in check_planes(config.get("Boundary conditions", {}), grid, fill):
        log.warning(warning)
    for body in model.bodies:
        log.rigid_body(body.name, len(body.surface.vertices), len(body.faces))
    out_dir = Path(output_dir) if output_dir is not None else Path(config["Output Data"]["output directory"])
    writer = OutputWriter(out_dir, config["Output Data"], model)
    solver = LinearSolver(comm, solver_cfg["linear solver"], model.background.num_dofs,
                          tangent_is_symmetric(model),
                          modes=free_body.pad_modes(owned_modes(model.background), model.bodies, comm),
                          max_step=float(np.linalg.norm(model.grid.n * model.grid.h)),
                          contacts=bool(model.bodies),
                          hierarchy=hierarchy_of(model.background) if model.octree is None else None)
    log_solver_notes(solver, log)
    if model.octree is not None:
        model.octree.solver = solver  # its rigid-body modes follow the octree's dofs

    path = model.path
    free_body.init_body_states(model.bodies)
    dt_nominal = 1.0 / path.increments[0]
    checkpoint_every = config["Output Data"].get("checkpoint every", 0)
    table = DynamicsTable(model, out_dir)
    if restart is not None:
        meta = read_checkpoint(restart, model)
        history = meta["history"]
        stepper = Stepper(model, solver, log, setup_step, meta["time"], meta["dt"], meta["increment"])
        writer.restore(meta["writer"])
        solver.restore(meta.get("solver"))
        log_solver_notes(solver, log)
        table.restore(stepper.increment)
        log.line(f"restarting from {restart}: increment {stepper.increment}, time {stepper.t:.5e}")
    else:  # the initial state, as the tutorial's first block
        log.increment_header(0.0)
        *_, fill, n_isolated = locate_points(model)
        log.isolated(n_isolated)
        log.iteration(0, 0.0, shown_time(model, dt_nominal, dt_nominal)[1])
        writer.write_increment(0, 0.0, None, log)
        history = []
        stepper = Stepper(model, solver, log, setup_step)
    if progress is not None:
        progress.start(sum(path.increments), stepper.t_final, stepper.t)
    while not stepper.done:
        inc = stepper.solve_next(out_dir)
        res = inc.result
        with model.timer("update"):
            end_step(model, inc.setup.system, res.du_local, res.contact)  # GIMP velocities, accelerations
            update_points(model, inc.setup.system, res.du_local, res.trial)
            update_friction(model, inc.setup.system.corners, res.contact)
            remember_contact_set(model, inc.setup.system.corners, res.contact)
            migrate(model)
        stepper.commit(inc)
        increment, t = stepper.increment, stepper.t
        history.append(increment_record(model, inc, increment, history[-1] if history else None))
        writer.rigid_body_row(history[-1])
        table.add(increment, t, inc.t_end - inc.t_start)
        if progress is not None:
            progress.update(increment, t)
        with model.timer("output"):
            writer.write_increment(increment, t, res.dist.gather(res.du), log, last=stepper.done,
                                   contact=res.contact)
        res.du.destroy()
        if checkpoint_every and increment % checkpoint_every == 0 and not stepper.done:
            write_checkpoint(out_dir, model, increment, t, stepper.dt, history, writer, solver)
            solver.forget()  # a restart from here starts without a kept factorisation

    solver.release()  # the factorisation: the largest memory of the run
    st = model.state
    top = comm.allreduce(float(np.max(st.x[:, 2] + st.l[:, 2], initial=-np.inf)), op=MPI.MAX)
    vs = comm.allreduce(float(np.sum(st.v * st.sigma[:, 2, 2])))
    v = comm.allreduce(float(np.sum(st.v)))
    result = RunResult(
        pen_factor=model.penalty_factor, final_height=top, avg_stress_zz=vs / v,
        min_rb_pos=model.body.lowest_point if model.body is not None else float("nan"),
        increments=history, output_dir=out_dir, state=gather_state(model),
        body_names=[body.name for body in model.bodies],
    )
    if table.enabled:
        result.dynamics = table.columns()
        writer.files["dynamics"] = [table.path]
    writer.finish(result)
    with model.timer("output"):
        writer.plot_rigid_body()
    result.files = writer.files
    result.wall_time = time.perf_counter() - wall0
    result.timings = dict(model.timer.totals, setup=model.background.setup_time)
    result.solver = dict(solver.stats.as_dict(), kind=solver.kind, trace=list(solver.stats.trace))
    log.solver_summary(result.solver, len(history), sum(h.iterations for h in history))
    log.complete(result.wall_time)
    return result
