"""The increments of a run: who owns the pseudo-time, the step size and the attempts.

The load path (:class:`mpmx.loading.LoadPath`) runs over a pseudo-time of one unit per stage;
a dynamic stage maps it onto seconds (:mod:`mpmx.dynamics.timeline`). :class:`Stepper` walks
it: each increment is attempted from the current state (:func:`mpmx.simulation.setup_step`
then :func:`mpmx.newton.newton`); a failed attempt (:class:`~mpmx.errors.StepFailure`) is
retried, in this order, from zero instead of a prediction, with the line search on, then with
half the step, down to ``max increment cuts`` halvings (then a :class:`~mpmx.errors.
SolverError`). After a cut the step doubles back after every converged increment, and every
stage starts at its nominal step.
"""
from __future__ import annotations

from dataclasses import dataclass

from mpmx.contact import free_body
from mpmx.contact.motion import place_bodies
from mpmx.dynamics.stepping import is_dynamic, shown_time, stage_span
from mpmx.errors import SolverError, StepFailure
from mpmx.newton import NewtonResult, newton
from mpmx.predictor import LastIncrement, predict

#: the input's "line search" -> the first attempt's mode of :func:`mpmx.newton.newton`
FIRST_LINE_SEARCH = {"on retry": "off", "always": "on", "auto": "auto"}


@dataclass
class Increment:
    """One converged increment: from ``t_start`` to ``t_end`` (pseudo-time) in ``dt``."""

    t_start: float
    t_end: float
    dt: float
    cuts: int  # halvings before it converged
    setup: object  # mpmx.simulation.StepSetup
    result: NewtonResult


class Stepper:
    """The increments of ``model.path`` from pseudo-time ``t`` with step ``dt`` (None: the first
    stage's nominal one) after ``increment`` increments; ``setup_step`` builds an attempt's
    system (:func:`mpmx.simulation.setup_step`), ``solver`` solves its linear systems."""

    def __init__(self, model, solver, log, setup_step, t: float = 0.0, dt: float | None = None,
                 increment: int = 0):
        cfg = model.config["Solver"]
        self.model, self.solver, self.log, self.setup_step = model, solver, log, setup_step
        self.tol, self.max_iter = cfg["tolerance"], cfg["max iterations"]
        self.max_cuts = cfg["max increment cuts"]
        self.predictor = cfg["predictor"] == "extrapolate"
        self.first_search = FIRST_LINE_SEARCH[cfg["line search"]]
        path = model.path
        self.t, self.increment = t, increment
        self.dt = 1.0 / path.increments[0] if dt is None else dt
        self.t_final = path.end_time

    @property
    def done(self) -> bool:
        return self.t >= self.t_final - 1e-12

    def nominal(self, k: int) -> float:
        """The nominal pseudo-time step of stage ``k``."""
        return 1.0 / self.model.path.increments[k]

    def solve_next(self, out_dir) -> Increment:
        """Attempt the next increment until it converges (retries and cuts as the module doc);
        raises :class:`SolverError` at the minimum step, the bodies back where they were."""
        model, log, path = self.model, self.log, self.model.path
        t, k = self.t, path.stage_of(self.t)
        stage_end = k + 1.0
        if abs(t - k) < 1e-12:  # a stage starts
            self.dt = self.nominal(k)
            if path.num_stages > 1:
                name = f" ({path.names[k]})" if path.names[k] else ""
                log.line(f"\nstage {k + 1} of {path.num_stages}{name}: {stage_span(model, k)}")
        dt = min(self.dt, stage_end - t)
        dt_min = self.nominal(k) / 2 ** self.max_cuts
        cuts, line_search = 0, self.first_search
        # a static increment may start from the last one extrapolated (until an attempt from a
        # prediction fails); a dynamic step starts from Newmark's own prediction
        predicted = self.predictor and not is_dynamic(model, t + dt, dt)
        while True:
            t_end = t + dt if t + dt < stage_end - 1e-12 else stage_end
            shown_t, shown_dt = shown_time(model, t_end, dt)  # physical in a dynamic stage
            log.increment_header(shown_t)
            du0 = None
            try:
                setup = self.setup_step(model, t_end, dt, log)
                if predicted:
                    du0 = predict(model.last_increment, k, t_end - t,
                                  setup.fixed - 3 * model.background.block_range[0])
                res = newton(setup, self.solver, self.tol, self.max_iter, shown_dt, log,
                             model.timer, line_search, du0)
                if model.free_steps:  # the free bodies take the pose of the solve
                    free_body.commit(setup.system, res.du_local, res.contact)
                self._notes()
                self.dt = dt
                return Increment(t, t_end, dt, cuts, setup, res)
            except StepFailure as exc:
                self._notes()
                if du0 is not None:
                    # a prediction can lead Newton astray (a sliding contact whose slip tangent
                    # is singular, a plastic zone that unloads): the same increment from zero
                    predicted = False
                    log.line(f"increment not converged ({exc}): retrying from zero, without "
                             "the predictor")
                    continue
                if line_search != "on":
                    # Newton wandered or overshot (contact, slip or plastic state changing back
                    # and forth): retry the same increment with a line search before cutting it
                    line_search = "on"
                    log.line(f"increment not converged ({exc}): retrying with a line search")
                    continue
                line_search = self.first_search
                if dt / 2 < dt_min * (1 - 1e-9):
                    place_bodies(model.bodies, path, t)
                    raise SolverError(
                        f"increment from t = {t:.5e} did not converge at the minimum increment "
                        f"size dt = {dt:.3e} ({exc}); results up to t = {t:.5e} are in {out_dir}"
                    ) from None
                dt /= 2
                cuts += 1
                log.cut(str(exc), shown_time(model, t + dt, dt)[1])

    def commit(self, inc: Increment) -> None:
        """Move on past the converged increment ``inc`` (after the GIMPs are updated): the time,
        the count, what the predictor extrapolates, and the step grown back after a cut
        (doubled after every converged increment, up to the stage's nominal step)."""
        k = self.model.path.stage_of(inc.t_start)
        if self.predictor:
            self.model.last_increment = LastIncrement(inc.result.du.array.copy(), inc.t_end - inc.t_start, k)
        self.increment += 1
        self.t = inc.t_end
        nominal = self.nominal(k)
        if self.dt < nominal:
            self.dt = min(2 * self.dt, nominal)

    def _notes(self) -> None:
        log_solver_notes(self.solver, self.log)


def log_solver_notes(solver, log) -> None:
    """Write the linear solver's notes (its choices and fallbacks) to the log, once each."""
    for note in solver.notes:
        log.note(note)
    solver.notes.clear()
