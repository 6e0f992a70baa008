"""Physical time over the stages of a run.

The load path (:mod:`mpmx.loading`) runs on a pseudo-time: stage k (0-based) spans [k, k + 1],
split into the stage's increments, and every load ramps linearly over it. A ``dynamic`` stage
maps its pseudo-time linearly onto its physical time span [t_start, final time]: its
increments are ``ceil((final time - t_start) / dt)`` equal time steps, and an increment of
pseudo-time d_tau (a cut one too) is a time step of d_tau (final time - t_start) seconds. A
``static`` stage takes no time: the physical time stays where it is.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class StageTime:
    """The time stepping of one stage."""

    dynamic: bool
    t_start: float  # [s] physical time at the stage start
    t_end: float  # [s] physical time at the stage end (= t_start for a static stage)
    steps: int | None  # time steps of a dynamic stage (None: static)
    beta: float
    gamma: float
    contact: str = "end of step"  # "contact integration" (config.schema NEWMARK_KEYS)

    @property
    def duration(self) -> float:
        """[s] physical duration of the stage (0 for a static one)."""
        return self.t_end - self.t_start


def _setting(stage: dict, solver: dict, key: str):
    value = stage.get(key)
    return solver.get(key) if value is None else value


def stage_times(config: dict) -> tuple[list[StageTime], list[str]]:
    """The :class:`StageTime` of every stage of a (checked) config and the problems found, each
    starting with its key path (for :mod:`mpmx.config.timestepping`)."""
    solver = config.get("Solver")
    solver = solver if isinstance(solver, dict) else {}  # (a block that failed its check)
    stages = config.get("Stages")
    entries = [(f"Stages[{k}]", s if isinstance(s, dict) else {}) for k, s in enumerate(stages)] \
        if isinstance(stages, list) else [("Solver", {})]
    out, errors, t, missing = [], [], 0.0, False
    for where, stage in entries:
        kind = _setting(stage, solver, "solve type")
        beta, gamma = _setting(stage, solver, "beta"), _setting(stage, solver, "gamma")
        contact = _setting(stage, solver, "contact integration") or "end of step"
        if kind != "dynamic":
            own = stage.get("number of increments") if where != "Solver" else None
            if own is None and solver.get("number of increments", 0) is None and \
                    isinstance(config.get("Solver"), dict) and not missing:
                errors.append("Solver.number of increments: required key is missing")
                missing = True  # (once, for every static stage without its own)
            out.append(StageTime(False, t, t, None, beta, gamma))
            continue
        dt, t_end = _setting(stage, solver, "dt"), _setting(stage, solver, "final time")
        own = where if where == "Solver" else f"{where} (or Solver)"
        bad = False
        for name, value in (("dt", dt), ("final time", t_end)):
            if value is None:
                errors.append(f"{where}.{name}: a dynamic stage needs its {name} [s]; give it in "
                              f"{own}")
                bad = True
        if stage.get("number of increments") is not None:
            errors.append(f"{where}.number of increments: not in a dynamic stage, whose steps "
                          "are (final time - start time) / dt; leave it out")
        if isinstance(beta, float) and isinstance(gamma, float) and 2.0 * beta < gamma * (1 - 1e-12):
            errors.append(f"{where}.beta: {beta:g} with gamma = {gamma:g} is only conditionally "
                          f"stable; expected beta >= gamma / 2 = {gamma / 2:g} (beta = (gamma + "
                          f"1/2)^2 / 4 = {(gamma + 0.5) ** 2 / 4:g} damps high frequencies most)")
        if bad or not all(isinstance(x, float) for x in (dt, t_end)):
            out.append(StageTime(True, t, t, None, beta, gamma, contact))
            continue
        if not t_end > t:
            errors.append(f"{where}.final time: {t_end:g} s is not after the start of the stage "
                          f"({t:g} s, the end of the previous dynamic stage); the final time "
                          "counts from the start of the run")
            out.append(StageTime(True, t, t, None, beta, gamma, contact))
            continue
        steps = max(1, math.ceil((t_end - t) / dt * (1.0 - 1e-12)))
        if steps > 1_000_000:
            errors.append(f"{where}.dt: {dt:g} s makes {steps} time steps from {t:g} s to "
                          f"{t_end:g} s; expected at most 1000000")
        out.append(StageTime(True, t, t_end, steps, beta, gamma, contact))
        t = t_end
    return out, errors


@dataclass
class TimeLine:
    """Physical time of the pseudo-time of a run (see the module docstring)."""

    stages: list  # StageTime per stage

    @property
    def any_dynamic(self) -> bool:
        return any(s.dynamic for s in self.stages)

    def stage(self, tau: float) -> StageTime:
        """The stage that the increment starting at pseudo-time ``tau`` belongs to."""
        return self.stages[min(int(np.floor(tau + 1e-9)), len(self.stages) - 1)]

    def time(self, tau: float) -> float:
        """[s] physical time at pseudo-time ``tau``."""
        k = min(int(np.floor(tau)), len(self.stages) - 1)
        s = self.stages[k]
        return s.t_start + (tau - k) * s.duration

    def step(self, tau: float, d_tau: float) -> float:
        """[s] time step of the increment of pseudo-time ``d_tau`` starting at ``tau`` (0 in a
        static stage)."""
        return d_tau * self.stage(tau).duration


def time_line(config: dict, path) -> TimeLine:
    """The run's :class:`TimeLine`; sets the increments of its dynamic stages in the load path
    ``path`` (:class:`mpmx.loading.LoadPath`) to their time steps."""
    stages, errors = stage_times(config)
    if errors:  # the config checks report these first
        raise ValueError("; ".join(errors))
    for k, s in enumerate(stages):
        if s.dynamic:
            path.increments[k] = s.steps
    return TimeLine(stages)
