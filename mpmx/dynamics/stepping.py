"""The hooks of the load-step loop (:mod:`mpmx.simulation`) into the time stepping: which
system a step solves, the time the log shows, and the ``dynamics.csv`` table."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from mpmx.dynamics import energy
from mpmx.dynamics.newmark import Newmark, dynamic_system
from mpmx.output.tables import append_csv_row


def is_dynamic(model, t_end: float, dt: float) -> bool:
    """Whether the increment of pseudo-time ``dt`` ending at ``t_end`` is a dynamic step."""
    return model.timeline is not None and model.timeline.stage(t_end - dt).dynamic


def step_newmark(model, t_end: float, dt: float) -> Newmark | None:
    """The Newmark scheme (beta, gamma, time step [s]) of the increment of pseudo-time ``dt``
    ending at ``t_end``, or None in a static stage (for every inertial term of the step: the
    GIMPs', and the free rigid bodies' of issue 16 part B)."""
    if not is_dynamic(model, t_end, dt):
        return None
    stage = model.timeline.stage(t_end - dt)
    return Newmark(stage.beta, stage.gamma, model.timeline.step(t_end - dt, dt), stage.contact)


def step_system(model, system, fixed: np.ndarray, t_end: float, dt: float):
    """The system the Newton iterations of the increment solve: ``system`` itself in a static
    stage, with the Newmark inertia (:class:`~mpmx.dynamics.newmark.DynamicSystem`) in a
    dynamic one (collective). A system that wraps the step's StepSystem as ``inner`` and
    appends dofs after the MPM ones (the free rigid bodies, :class:`mpmx.contact.free_body.
    CoupledSystem` of part B) gets the inertia on its inner system, with the MPM dofs of
    ``fixed``; the wrapper's own inertia is its business (:func:`step_newmark`)."""
    newmark = step_newmark(model, t_end, dt)
    if newmark is None:
        return system
    with model.timer("mass"):
        inner = getattr(system, "inner", None)
        if inner is not None:
            system.inner = dynamic_system(model, inner, fixed[fixed < 3 * system.bg.num_blocks],
                                          newmark, t_end - dt, t_end)
            return system
        return dynamic_system(model, system, fixed, newmark, t_end - dt, t_end)


def shown_time(model, t_end: float, dt: float) -> tuple[float, float]:
    """What the log shows for the increment: (time, dt), physical [s] in a dynamic stage,
    pseudo-time otherwise."""
    if not is_dynamic(model, t_end, dt):
        return t_end, dt
    return model.timeline.time(t_end), model.timeline.step(t_end - dt, dt)


def stage_span(model, k: int) -> str:
    """The stage banner's account of stage ``k`` (0-based): its increments and pseudo-time
    span, or for a dynamic stage its time steps and time span [s]."""
    n = int(model.path.increments[k])
    s = model.timeline.stages[k] if model.timeline is not None else None
    if s is None or not s.dynamic:
        return f"{n} increments, time {k} to {k + 1}"
    return (f"dynamic, {n} time steps of {s.duration / n:.4g} s, time {s.t_start:.6g} s to "
            f"{s.t_end:.6g} s")


class DynamicsTable:
    """``dynamics.csv`` of a run with a dynamic stage: one row per increment (rank 0 writes);
    :attr:`rows` the same in memory (:data:`mpmx.dynamics.energy.COLUMNS`)."""

    def __init__(self, model, out_dir: Path):
        self.model = model
        self.enabled = model.timeline is not None and model.timeline.any_dynamic
        self.path = Path(out_dir) / "dynamics.csv"
        self.rows: list = []
        self.rank0 = model.background.comm.rank == 0

    def add(self, increment: int, tau: float, d_tau: float) -> None:
        """Append the row of the converged ``increment`` (collective)."""
        if not self.enabled:
            return
        tl = self.model.timeline
        row = energy.row(increment, tau, tl.time(tau), tl.step(tau - d_tau, d_tau),
                         energy.energies(self.model))
        self.rows.append(row)
        if self.rank0:
            if increment <= 1 and self.path.exists():
                self.path.unlink()  # a new run starts a new table
            self.path.parent.mkdir(parents=True, exist_ok=True)
            append_csv_row(self.path, energy.COLUMNS, row)

    def restore(self, increment: int) -> None:
        """On restart from ``increment``: keep the rows up to it (those of the killed run after
        it are dropped and will be written again)."""
        comm = self.model.background.comm
        if not self.enabled:
            return
        rows = None
        if self.rank0 and self.path.exists():
            data = np.atleast_2d(np.loadtxt(self.path, delimiter=",", skiprows=1))
            rows = [list(r) for r in data if r[0] <= increment]
            self.path.unlink()
            for r in rows:
                append_csv_row(self.path, energy.COLUMNS, r)
        self.rows = comm.bcast(rows, root=0) or []

    def columns(self) -> dict:
        """The rows as {column: (n,) array}."""
        data = np.array(self.rows, dtype=float).reshape(-1, len(energy.COLUMNS))
        return {c: data[:, i] for i, c in enumerate(energy.COLUMNS)}
