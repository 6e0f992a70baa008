"""From a validated config to results: build the model, run the load steps, write the outputs.

One load step (updated Lagrangian, mesh reset), as in AMPLE, one function per stage:

1. :func:`locate_points`   split the GIMP domains at cell faces, tabulate the GIMP basis
2. :func:`contact_search`  move the rigid body, keep the GIMP corners near it (broad phase)
3. :func:`newton`          iterate du: stress update -> assemble r, K -> solve (narrow phase inside)
4. :func:`update_points`   move the GIMPs, commit F, b_e, sigma, volumes and domain sizes

The background mesh never moves, so "reset" is simply starting the next step from du = 0.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mpi4py import MPI

from mpmx.assembly import StepSystem, TrialState
from mpmx.contact.penalty import broad_phase
from mpmx.contact.rigid import RigidBody
from mpmx.errors import InputError, SolverError
from mpmx.gimp import cell_fill_fraction, gimp_basis, isolated_gimps, split_gimps
from mpmx.grid import StructuredGrid
from mpmx.log import RunLog
from mpmx.materials.hencky import Hencky
from mpmx.points import GimpState, fill_block
from mpmx.timing import Timer

SUMMARY_HEADER = ["pen_factor", "final_height", "avg_stress_zz", "min_rb_pos"]


# ---------------------------------------------------------------------------------------- model
@dataclass
class Model:
    """Everything the load-step loop needs, built from the input."""

    config: dict
    grid: StructuredGrid
    background: object  # mpmx.fem.Background
    state: GimpState
    materials: list
    body: RigidBody | None
    bc_dofs: np.ndarray  # Dirichlet dofs from the input (rollers, fixed components)
    penalty_factor: float
    eps_N: np.ndarray  # (N,) penalty stiffness per GIMP corner [N/m]
    ghost_value: float  # [Pa]
    timer: Timer = field(default_factory=Timer)  # seconds per phase, for the log and bench/


def build_model(config: dict, comm: MPI.Comm) -> Model:
    from mpmx.fem import Background  # dolfinx import deferred: config errors come first

    mesh = config["Mesh"]
    origin = [mesh[f"domain origin {a}"] for a in "xyz"]
    size = [mesh[f"domain size {a}"] for a in "xyz"]
    grid = StructuredGrid.from_extent(origin, size, mesh["dx refined"])

    dist = config["Initial GIMP distribution"]
    g_origin = [dist[f"Initial GIMP distribution origin {a}"] for a in "xyz"]
    g_extent = [dist[f"Initial GIMP distribution {a}"] for a in "xyz"]
    state = fill_block(g_origin, g_extent, grid.h, per_cell=dist["GIMPs per element"])

    layers = config["Material"]["layers"]
    if len(layers) != 1:
        raise InputError("Material.layers: only one layer is supported so far")
    materials = [Hencky(E=float(lay["assigned material properties"]["E"]),
                        nu=float(lay["assigned material properties"]["nu"])) for lay in layers]
    E_gimp = np.array([materials[m].E for m in state.material])

    background = Background(grid, comm)
    bc_dofs = boundary_dofs(config.get("Boundary conditions", {}), background)

    body, pf = None, 0.0
    rb = config.get("Rigid body")
    if rb is not None:
        disp = [rb[f"prescribed displacement {a}"] for a in "xyz"]
        body = RigidBody.from_stl(rb["geometry"], disp)
        body.place_on_top(float(np.max(state.x[:, 2] + state.l[:, 2])))
        pf = rb["normal penalty factor"]
    eps_N = float(pf) * E_gimp * state.v0 ** (2.0 / 3.0)
    ghost_value = config["Solver"]["ghost factor"] * min(m.E for m in materials)
    return Model(config=config, grid=grid, background=background, state=state,
                 materials=materials, body=body, bc_dofs=bc_dofs, penalty_factor=pf,
                 eps_N=eps_N, ghost_value=ghost_value)


def boundary_dofs(bcs: dict, background) -> np.ndarray:
    """Dofs fixed by the input: rollers fix the normal component on a plane, ``"x dof": "fixed"``
    fixes that component everywhere."""
    from mpmx.fem.background import PLANES

    dofs = [np.zeros(0, dtype=np.int64)]
    for plane, (axis, _) in PLANES.items():
        if bcs.get(plane, "free") == "roller":
            dofs.append(background.plane_dofs(plane, axis))
    for c, a in enumerate("xyz"):
        if bcs.get(f"{a} dof", "free") == "fixed":
            dofs.append(background.component_dofs(c))
    return np.unique(np.concatenate(dofs))


# ---------------------------------------------------------------------------------------- results
@dataclass
class IncrementRecord:
    increment: int
    time: float  # pseudo-time at the end of the increment
    dt: float
    errors: list  # Newton error per iteration (iteration 0 first)
    cuts: int  # how many times this increment was halved before it converged
    contact_force: np.ndarray  # (3,) resultant force of the rigid body on the body [N]

    @property
    def iterations(self) -> int:
        return len(self.errors) - 1


@dataclass
class RunResult:
    """What a run produced: the summary values, the per-increment history and the files."""

    pen_factor: float
    final_height: float
    avg_stress_zz: float
    min_rb_pos: float
    history: list
    output_dir: Path
    files: dict = field(default_factory=dict)
    state: GimpState | None = None
    wall_time: float = 0.0
    timings: dict = field(default_factory=dict)  # seconds per phase (locate, material, solve, ...)

    @property
    def summary(self) -> dict:
        return {k: getattr(self, k) for k in SUMMARY_HEADER}


# ---------------------------------------------------------------------------------------- load step
@dataclass
class StepSetup:
    system: StepSystem
    fixed: np.ndarray
    active_cells: np.ndarray
    n_isolated: int


def locate_points(model: Model):
    """Stage 1: pieces, GIMP basis, active and partially filled cells at the start of the step."""
    st, grid = model.state, model.grid
    pieces = split_gimps(grid, st.x, st.l, st.v)
    if pieces.clipped.any():
        raise FloatingPointError(f"{int(pieces.clipped.sum())} GIMP domain(s) left the background mesh")
    basis = gimp_basis(grid, pieces, st.v)
    fill = cell_fill_fraction(grid, pieces)
    active = fill > 0.0
    partial = active & (fill < 1.0 - 1e-9)
    return pieces, basis, active, partial, int(isolated_gimps(grid, pieces).sum())


def contact_search(model: Model, t_end: float, dt: float):
    """Stage 2: place the rigid body at ``t_end``; broad phase over the GIMP corners."""
    if model.body is None:
        return None
    body = model.body
    body.move_to(t_end)
    step_move = float(np.linalg.norm(body.total_displacement)) * dt
    margin = 0.25 * model.grid.h + 2.0 * step_move  # corners further away cannot touch this step
    return broad_phase(model.grid, model.state.x, model.state.l, model.eps_N, body, margin)


def setup_step(model: Model, t_end: float, dt: float, log: RunLog) -> StepSetup:
    bg, timer = model.background, model.timer
    with timer("locate"):
        pieces, basis, active, partial, n_isolated = locate_points(model)
    log.isolated(n_isolated)
    with timer("contact"):
        corners = contact_search(model, t_end, dt)
    log.contact_search()
    ghost = None
    with timer("ghost"):
        if model.ghost_value > 0.0:
            ghost = bg.ghost_matrix(active, partial, model.ghost_value)
    log.ghost(model.ghost_value)
    system = StepSystem(model.state, model.materials, basis, bg, ghost, corners, model.body,
                        timer=timer)
    log.contact_sparse()
    with timer("bcs"):  # nodes that no GIMP supports are fixed for the step
        grid = model.grid
        supported = np.zeros(grid.num_nodes, dtype=bool)
        supported[grid.cell_nodes(grid.cell_ijk(np.flatnonzero(active))).ravel()] = True
        unsupported = bg.node_dofs(np.flatnonzero(~supported)).ravel()
        fixed = np.unique(np.concatenate([model.bc_dofs, unsupported]))
    return StepSetup(system=system, fixed=fixed, active_cells=active, n_isolated=n_isolated)


def newton(setup: StepSetup, solver, tol: float, max_iter: int, dt: float, log: RunLog,
           timer: Timer | None = None):
    """Stage 3: Newton-Raphson on the free dofs. Returns du, trial state, contact, errors."""
    system = setup.system
    free = np.ones(system.num_dofs, dtype=bool)
    free[setup.fixed] = False
    du = np.zeros(system.num_dofs)
    errors = []
    solve_time = None
    for it in range(max_iter + 1):
        r, f_int, f_ext, K, trial, contact = system.evaluate(du)
        ref = max(np.linalg.norm(f_int), np.linalg.norm(f_ext))
        res = np.linalg.norm(r[free])
        err = res / ref if ref > 0.0 else res
        if not np.isfinite(err):
            raise FloatingPointError("residual is not finite")
        errors.append(err)
        log.iteration(it, err, dt, solve_time)
        if err < tol or (ref == 0.0 and res == 0.0):
            return du, trial, contact, errors
        if it == max_iter:
            break
        t0 = time.perf_counter()
        du = du + solver.solve(K, -r, setup.fixed)
        K.destroy()
        solve_time = time.perf_counter() - t0
        if timer is not None:
            timer.totals["solve"] += solve_time
            timer.counts["solve"] += 1
    raise FloatingPointError(f"no convergence in {max_iter} iterations (error {errors[-1]:.3e})")


def update_points(model: Model, system: StepSystem, du: np.ndarray, trial: TrialState) -> None:
    """Stage 4: commit the converged increment to the GIMPs (the mesh is reset by not moving it)."""
    st = model.state
    x = st.x.copy()
    for g, dofs in zip(system.basis.groups, system.group_dofs):
        x[g.gimps] += np.einsum("ps,psi->pi", g.S, du[dofs])
    st.x = x
    st.F, st.be, st.sigma = trial.F, trial.be, trial.sigma
    st.v = trial.J * st.v0
    # domain half-widths follow the stretch: l = l0 diag(U), U = sqrt(F^T F)
    w, Q = np.linalg.eigh(np.einsum("pki,pkj->pij", trial.F, trial.F))
    U_diag = np.einsum("pia,pa,pia->pi", Q, np.sqrt(w), Q)
    st.l = st.l0 * U_diag


# ---------------------------------------------------------------------------------------- run
def simulate(config: dict, output_dir=None, quiet: bool = False, comm=None) -> RunResult:
    """Run the problem in ``config`` (from :func:`mpmx.config.load_config`)."""
    from mpmx.fem import LinearSolver
    from mpmx.output.writer import OutputWriter

    comm = comm or MPI.COMM_WORLD
    if comm.size > 1:
        raise InputError("mpirun with more than one rank is not supported yet; run in serial")
    wall0 = time.perf_counter()
    log = RunLog(comm, quiet=quiet)
    solver_cfg = config["Solver"]
    model = build_model(config, comm)
    if model.body is not None:
        log.rigid_body(model.body.name, len(model.body.surface.vertices), len(model.body.faces))
    out_dir = Path(output_dir) if output_dir is not None else Path(config["Output Data"]["output directory"])
    writer = OutputWriter(out_dir, config["Output Data"], model)
    solver = LinearSolver(comm, solver_cfg["linear solver"])

    n_inc = solver_cfg["number of increments"]
    dt_nominal = 1.0 / n_inc
    dt_min = dt_nominal / 2 ** solver_cfg["max increment cuts"]
    tol, max_iter = solver_cfg["tolerance"], solver_cfg["max iterations"]

    # the initial state, as the tutorial's first block
    log.increment_header(0.0)
    log.isolated(int(isolated_gimps(model.grid, split_gimps(model.grid, model.state.x, model.state.l,
                                                            model.state.v)).sum()))
    log.iteration(0, 0.0, dt_nominal)
    writer.write_increment(0, 0.0, np.zeros(model.background.num_dofs), log)

    history = []
    t, dt, increment = 0.0, dt_nominal, 0
    while t < 1.0 - 1e-12:
        dt = min(dt, 1.0 - t)
        cuts = 0
        while True:
            t_end = t + dt if t + dt < 1.0 - 1e-12 else 1.0
            log.increment_header(t_end)
            try:
                setup = setup_step(model, t_end, dt, log)
                du, trial, contact, errors = newton(setup, solver, tol, max_iter, dt, log, model.timer)
                break
            except (FloatingPointError, np.linalg.LinAlgError) as exc:
                if dt / 2 < dt_min * (1 - 1e-9):
                    if model.body is not None:
                        model.body.move_to(t)
                    raise SolverError(
                        f"increment from t = {t:.5e} did not converge at the minimum increment "
                        f"size dt = {dt:.3e} ({exc}); results up to t = {t:.5e} are in {out_dir}"
                    ) from None
                dt /= 2
                cuts += 1
                log.cut(str(exc), dt)
        with model.timer("update"):
            update_points(model, setup.system, du, trial)
        increment += 1
        t = t_end
        force = contact.total_force if contact is not None else np.zeros(3)
        history.append(IncrementRecord(increment, t, dt, errors, cuts, force))
        last = t >= 1.0 - 1e-12
        with model.timer("output"):
            writer.write_increment(increment, t, du, log, last=last)
        if cuts:
            dt = min(2 * dt, dt_nominal)  # grow back after a cut

    st = model.state
    result = RunResult(
        pen_factor=model.penalty_factor,
        final_height=float(np.max(st.x[:, 2] + st.l[:, 2])),
        avg_stress_zz=float(np.sum(st.v * st.sigma[:, 2, 2]) / np.sum(st.v)),
        min_rb_pos=model.body.lowest_point if model.body is not None else float("nan"),
        history=history, output_dir=out_dir, state=st,
    )
    writer.finish(result)
    result.files = writer.files
    result.wall_time = time.perf_counter() - wall0
    result.timings = dict(model.timer.totals, setup=model.background.setup_time)
    log.complete(result.wall_time)
    return result
