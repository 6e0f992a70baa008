"""Stage 3 of a load step: Newton-Raphson on the free dofs of the background mesh.

Each iteration evaluates the stress update, the internal, external and contact forces and the
tangent at the current increment du (:meth:`mpmx.assembly.StepSystem.evaluate`, or the dynamic
step's wrapper), measures the error |r_free| / max(|f_int|, |f_ext|), and solves the linear
system for the correction (:class:`mpmx.fem.LinearSolver`, inexact with a kept factorisation:
Eisenstat-Walker forcing). Where it starts (:mod:`mpmx.predictor`) and its line search are
chosen by the caller (:class:`mpmx.stepper.Stepper`).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from mpmx.assembly import StepSystem
from mpmx.contact.penalty import RETURNS_BEFORE_HOLD
from mpmx.gimp_element import TrialState
from mpmx.errors import StepFailure, collective
from mpmx.log import RunLog
from mpmx.timing import Timer


@dataclass
class NewtonResult:
    du: object  # PETSc Vec, global nodal increment
    du_local: np.ndarray  # at this rank's touched dofs
    trial: TrialState
    contact: object  # ContactState or None (this rank's corners)
    errors: list
    dist: object  # the step's DistributedSystem (global <-> local maps)
    #: per iteration: the contact set and the line search (:func:`contact_changes`)
    trace: list | None = None


#: with ``"line search": "auto"`` the line search starts after this many corrections that
#: increased the error within an increment
GROWTHS_BEFORE_LINE_SEARCH = 2


def newton(setup, solver, tol: float, max_iter: int, dt: float, log: RunLog,
           timer: Timer | None = None, line_search: str = "off",
           du0: np.ndarray | None = None) -> NewtonResult:
    """Stage 3: Newton-Raphson on the free dofs, error = |r_free| / max(|f_int|, |f_ext|).

    ``line_search``: ``"on"``: when a full correction increases the error (or fails: inverted
    GIMPs, a diverged contact point), the best of 1/2, 1/4, 1/8 of it is taken instead (three
    residual evaluations); a decreasing error costs nothing. ``"auto"``: plain Newton steps
    until the error has grown :data:`GROWTHS_BEFORE_LINE_SEARCH` times within the increment or
    a correction fails, then as ``"on"`` (a contact, slip or plastic state switching back and
    forth makes plain Newton cycle; one growth is common on the way to a new contact set and
    is left alone, so that the answer is the one of plain Newton wherever that converges).
    ``"off"``: plain Newton.

    With an inexact linear solver (a kept factorisation or AMG preconditioning a Krylov
    solve: ``solver.inexact``) each correction is solved to the relative residual of the
    Eisenstat-Walker forcing term of this error (:class:`mpmx.fem.Forcing`), tight at the end.

    ``du0`` (owned global dofs, :func:`mpmx.predictor.predict`): a predicted start. The residual
    is evaluated at zero too (without tangent), and the iterations start from whichever of the
    two has the smaller error (a prediction whose evaluation fails is dropped)."""
    from mpmx.fem import DistributedSystem, Forcing

    system, bg = setup.system, setup.system.bg
    forcing = Forcing(tol, solver.eta_max) if getattr(solver, "inexact", False) else None
    comm = bg.comm
    dist = DistributedSystem(comm, system.touched_blocks,  # (free rigid bodies add blocks)
                             *getattr(system, "global_blocks", (bg.num_blocks, bg.block_range)))
    b0 = 3 * bg.block_range[0]
    free_owned = np.ones(dist.sizes[0], dtype=bool)
    free_owned[setup.fixed - b0] = False
    du = dist.vector()
    errors = []
    solve_time = None

    def error_at(r, f_int, f_ext):
        r_g, fi_g, fe_g = dist.to_global(r), dist.to_global(f_int), dist.to_global(f_ext)
        ref = max(fi_g.norm(), fe_g.norm())
        res = np.sqrt(comm.allreduce(float(np.sum(r_g.array[free_owned] ** 2))))
        fi_g.destroy(); fe_g.destroy()
        err = res / ref if ref > 0.0 else res
        if not np.isfinite(err):
            raise StepFailure("residual is not finite")
        return r_g, ref, res, err

    step = None  # the last Newton correction (PETSc Vec), for the line search

    def evaluate(tangent=True):
        """r, f_int, f_ext, K, trial, contact and the error at ``du``; with the line search a
        failing evaluation (an inverted GIMP, a diverged contact point) is an infinite error."""
        try:
            out = collective(comm, system.evaluate, dist.to_local(du), tangent)
        except StepFailure:
            if not (search[0] != "off" and step is not None):
                raise
            if search[0] == "auto":
                log.line("line search on: a correction failed")
            search[0] = "on"
            return None, np.inf
        r_g, ref, res, err = error_at(*out[:3])
        return (out, r_g, ref, res), err

    search = [line_search]  # "auto" turns into "on" (within evaluate too)
    growths = 0  # corrections that increased the error
    trace, last_contact, factor = [], None, None  # factor: the line search's (1: a full step)
    if comm.allreduce(int(du0 is not None and du0.size != du.getLocalSize())):
        du0 = None  # the dofs changed (free bodies, an octree refined anew) on some rank
    corners = getattr(system, "corners", None)  # "first contact set": "last converged"
    hold = corners is not None and corners.start_set is not None
    if hold:  # the first iterate (at zero or the prediction) with the last converged set
        corners.holding = True
    initial = None if du0 is None else start_from_prediction(du, du0, evaluate, log)
    for it in range(max_iter + 1):
        state, err = evaluate() if it > 0 or initial is None else initial
        if hold and it == 0:
            corners.holding = False
        if step is not None and err > errors[-1]:
            growths += 1
            if search[0] == "auto" and growths >= GROWTHS_BEFORE_LINE_SEARCH:
                search[0] = "on"
                log.line("line search on: the error grew twice" if np.isfinite(err) else
                         "line search on: a correction failed")
        if search[0] == "on" and step is not None and err > errors[-1]:
            state, err, factor = _backtrack(du, step, state, err, evaluate)
        if state is None:
            raise StepFailure("the Newton correction and every fraction of it tried fail "
                              "(inverted GIMPs or diverged contact points)")
        (r, f_int, f_ext, K, trial, contact), r_g, ref, res = state
        du_local = dist.to_local(du)
        if step is not None:
            step.destroy()
            step = None
        errors.append(err)
        log.iteration(it, err, dt, solve_time)
        trace.append(contact_changes(comm, last_contact, contact, err, factor))
        last_contact, factor = contact, None
        if corners is not None and contact is not None:
            corners.note_iterate(contact)
        if trace[-1]["active"] is not None and log.verbose:
            log.line(contact_line(trace[-1]))
        floor = contact_roundoff(comm, system, contact)
        held = comm.allreduce(contact.held_out if contact is not None else 0)
        if not held and (err < tol or (ref == 0.0 and res == 0.0) or (it > 0 and res <= floor)):
            if err >= tol and res > 0.0:
                log.line(f"converged to the round-off of the {getattr(system, 'roundoff_of', 'contact forces')} "
                         f"({floor:.3e} N)")
            held_against_planes(comm, corners, log)
            K.destroy()
            return NewtonResult(du, du_local, trial, contact, errors, dist, trace)
        if initial is not None and _wandering(errors):
            K.destroy()
            raise StepFailure(f"Newton wandered from the predicted start (error "
                              f"{errors[-1]:.3e}, {WANDER_FACTOR:g} times its best "
                              f"{min(errors):.3e} for {WANDER_ITERATIONS} iterations)")
        if it == max_iter:
            worst = _largest_residual(r_g, free_owned, bg)
            break
        t0 = time.perf_counter()
        step = _correction(dist, K, r_g, solver, forcing, err, setup.fixed, timer)
        du.axpy(1.0, step)
        solve_time = time.perf_counter() - t0
    raise StepFailure(f"no convergence in {max_iter} iterations (error {errors[-1]:.3e}; "
                      f"{worst})")


def held_against_planes(comm, corners, log: RunLog) -> None:
    """At convergence: say how many corners were held against a face's plane because their
    closest face kept switching (:meth:`mpmx.contact.penalty.ContactCorners.note_iterate`)
    (collective)."""
    held = corners.held_triangle if corners is not None and corners.held_triangle is not None else None
    count = comm.allreduce(int(np.sum(held >= 0)) if held is not None else 0)
    if count:
        log.line(f"contact: {count} corner(s) held against the plane of a face (their closest face "
                 f"switched back and forth {RETURNS_BEFORE_HOLD} times)")


def _backtrack(du, step, state, err: float, evaluate):
    """The line search of :func:`newton`: the full correction ``step`` (PETSc Vec, already in
    ``du``) made the error ``err`` worse (contact or slip changing state, plastic flow), so
    backtrack along it and keep the best of du_prev + a step, a = 1, 1/2, 1/4, 1/8 (residual
    evaluations without tangent; ``state`` is the full step's evaluation). Returns the state
    and error at the kept point (re-evaluated with the tangent when it is not the full step)
    and the factor a."""
    best_a, best_err = 1.0, err
    for a in (0.5, 0.25, 0.125):
        du.axpy(-(1.0 - a), step)
        trial_state, e = evaluate(tangent=False)
        if trial_state is not None:
            trial_state[1].destroy()
        if e < best_err:
            best_a, best_err = a, e
        du.axpy(1.0 - a, step)
    if best_a < 1.0:
        du.axpy(-(1.0 - best_a), step)
        if state is not None:
            state[0][3].destroy(); state[1].destroy()
        state, err = evaluate()
    return state, err, best_a


def _correction(dist, K, r_g, solver, forcing, err: float, fixed: np.ndarray, timer: Timer | None):
    """The Newton correction of :func:`newton`: K x = -r on the global system (``r_g``, the
    global residual, is consumed), to the forcing term's tolerance of the error ``err`` with
    an inexact solver (``forcing`` not None), else exactly; ``fixed``: the held dofs."""
    with (timer or Timer())("assembly"):
        A = dist.matrix(K)
    r_g.scale(-1.0)
    if forcing is not None:
        first = forcing.previous is None
        eta = forcing(err)
        x = solver.solve(A, r_g, fixed, rtol=eta, true_residual=forcing.end, first=first)
    else:
        x = solver.solve(A, r_g, fixed)
    r_g.destroy()
    if dist.comm.size == 1:
        A.destroy()
    if timer is not None:
        timer.totals["solve"] += solver.last_time
        timer.counts["solve"] += 1
    return x


#: a Newton start from the predictor (:func:`start_from_prediction`) is abandoned, and the
#: increment retried from zero, once the error has been this many times its best so far ...
WANDER_FACTOR = 3.0
#: ... for this many iterations in a row (the strip footing's last increment wandered between
#: 0.05 and 0.37 for 18 iterations after reaching 0.027, then converged from zero in 10)
WANDER_ITERATIONS = 3


def _wandering(errors: list) -> bool:
    """Whether the last :data:`WANDER_ITERATIONS` errors are all above :data:`WANDER_FACTOR`
    times the best error before them."""
    k = WANDER_ITERATIONS
    if len(errors) <= k:
        return False
    best = min(errors[:-k])
    return all(e > WANDER_FACTOR * best for e in errors[-k:])


def start_from_prediction(du, du0: np.ndarray, evaluate, log: RunLog):
    """Set ``du`` (PETSc Vec, zero) to the prediction ``du0`` when its residual is smaller than
    at zero (the norms of the free residual [N], not the errors: their reference force grows
    with the prediction's internal force), and return its evaluation; else leave ``du`` at zero
    and return None (the caller evaluates there). ``evaluate(tangent)`` as in :func:`newton`."""
    zero_state, _ = evaluate(tangent=False)
    zero_res = zero_state[3] if zero_state is not None else np.inf
    if zero_state is not None:
        zero_state[1].destroy()
    du.array[:] = du0
    try:
        state, err = evaluate()
    except StepFailure:  # the prediction inverts GIMPs or diverges a contact point
        state, err = None, np.inf
    res = state[3] if state is not None else np.inf
    if res < zero_res:
        return state, err
    if state is not None:
        state[0][3].destroy(); state[1].destroy()
    du.set(0.0)
    log.line(f"predictor not taken: residual {res:.3e} N against {zero_res:.3e} N from zero")
    return None


def contact_changes(comm, before, after, err: float, factor: float | None) -> dict:
    """What changed in the contact set from the iterate ``before`` to ``after`` (ContactState
    of the same corners, or None), collective: the penetrating corners (``active``), those
    that entered and left contact, the penetrating ones whose closest triangle or feature of
    the body changed (``switched``); with the Newton error and the line search's factor of
    the step (None: no line search, 1: it kept the full step). ``active`` is None when no rank
    has contact corners."""
    counts = np.zeros(5, dtype=np.int64)  # ranks with corners, active, entered, left, switched
    if after is not None:
        counts[:2] = 1, int(after.active.sum())
        if before is not None and before.active.shape == after.active.shape:
            both = before.active & after.active
            moved = before.triangle != after.triangle
            if after.feature is not None and before.feature is not None:
                moved |= before.feature != after.feature
            counts[2:] = [int((after.active & ~before.active).sum()),
                          int((before.active & ~after.active).sum()), int((both & moved).sum())]
    counts = comm.allreduce(counts).tolist()  # every rank, corners or not
    row = dict(zip(("active", "entered", "left", "switched"), counts[1:]), error=err, factor=factor)
    if counts[0] == 0:  # no contact corners on any rank
        row["active"] = None
    return row


def contact_line(row: dict) -> str:
    """The log line of :func:`contact_changes`' ``row``."""
    text = (f"    contact: {row['active']} corners in contact (+{row['entered']} "
            f"-{row['left']}), {row['switched']} switched triangle or feature")
    if row["factor"] is not None:
        text += f"; line search factor {row['factor']:g}"
    return text


def contact_roundoff(comm, system: StepSystem, contact) -> float:
    """The residual [N] below which the penalty forces cannot be resolved: 8 machine epsilons
    times sqrt(sum over the penetrating corners of (eps_N |x_c|)^2), collective (in a dynamic
    step also the inertial forces' share, :meth:`mpmx.dynamics.newmark.DynamicSystem.
    roundoff_squares`). A stiff penalty
    at coordinates far from the origin (the tutorial at 400 increments, or in mm) puts it above
    the relative tolerance at small loads."""
    local = contact.roundoff_squares(system.corners.eps_N) if contact is not None else 0.0
    local += getattr(system, "roundoff_squares", lambda: 0.0)()  # inertia (a dynamic step)
    return 8.0 * np.finfo(float).eps * np.sqrt(comm.allreduce(local))


def _largest_residual(r_g, free_owned: np.ndarray, bg) -> str:
    """Where the residual is largest, for the failure message (collective)."""
    r = np.where(free_owned, np.abs(r_g.array), 0.0)
    i = int(np.argmax(r)) if r.size else 0
    local = (float(r[i]) if r.size else -1.0, 3 * bg.block_range[0] + i)
    value, dof = max(bg.comm.allgather(local))
    if dof >= 3 * bg.num_blocks:  # a free rigid body's dof (contact.free_body)
        return f"largest residual {value:.3e} on the free rigid body dof {dof - 3 * bg.num_blocks}"
    node = bg.block_node[dof // 3]
    x = bg.grid.origin + bg.grid.node_ijk(node) * bg.grid.h
    return (f"largest residual {value:.3e} N in {'xyz'[dof % 3]} at the node "
            f"({x[0]:.4g}, {x[1]:.4g}, {x[2]:.4g})")
