"""The run log, in the words of the AMPSSIE tutorial's terminal output.

One block per load increment::

    time 5.00000e-02 ----------------------------------
    number of isolated material points: 0
    Pre NR contact search start ... complete
    minimum ghost value 1.0e6
    Contact sparse start ... complete
    Iteration   0 | Error: 1.000000e+00 | dt: 5.000e-02
    solve time 0.002 s | Iteration   1 | Error: 3.1e-04 | dt: 5.000e-02
    vtk storage start  ... complete

Only rank 0 prints; ``quiet`` silences everything but errors.
"""
from __future__ import annotations

import sys

from mpi4py import MPI


class RunLog:
    def __init__(self, comm: MPI.Comm = MPI.COMM_WORLD, quiet: bool = False, stream=None,
                 verbose: bool = False):
        self.enabled = (comm.rank == 0) and not quiet
        self.verbose = verbose  # also the per-iteration contact trace (Newton diagnostics)
        self.stream = stream or sys.stdout

    def line(self, text: str = "", end: str = "\n") -> None:
        if self.enabled:
            self.stream.write(text + end)
            self.stream.flush()

    def note(self, text: str) -> None:
        self.line(f"note: {text}")

    def warning(self, text: str) -> None:
        self.line(f"warning: {text}")

    def rigid_body(self, name: str, n_vertices: int, n_faces: int) -> None:
        self.line("Making rbdata")
        self.line(f"    Output data for the construction of the {name}")
        self.line(f"Info    : {n_vertices} nodes {n_faces} elements")

    def increment_header(self, time: float) -> None:
        self.line()
        self.line(f"time {time:.5e} ----------------------------------")

    def isolated(self, count: int) -> None:
        self.line(f"number of isolated material points: {count}")

    def contact_search(self) -> None:
        self.line("Pre NR contact search start ... complete")

    def ghost(self, value: float) -> None:
        mantissa, exponent = f"{value:.1e}".split("e")
        self.line(f"minimum ghost value {mantissa}e{int(exponent)}")

    def contact_sparse(self) -> None:
        self.line("Contact sparse start ... complete")

    def iteration(self, it: int, error: float, dt: float, solve_time: float | None = None) -> None:
        prefix = "" if solve_time is None else f"solve time {solve_time:.3f} s | "
        self.line(f"{prefix}Iteration {it:3d} | Error: {error:.6e} | dt: {dt:.3e}")

    def cut(self, reason: str, new_dt: float) -> None:
        self.line(f"increment not converged ({reason}): cutting dt to {new_dt:.3e} and retrying")

    def storage_start(self) -> None:
        self.line("vtk storage start ", end="")

    def storage_done(self) -> None:
        self.line(" ... complete")

    def solver_summary(self, solver: dict, increments: int, iterations: int) -> None:
        """One line on the run's Newton iterations and linear solves (``solver``: the
        :class:`mpmx.fem.SolverStats` as a dict, with its ``kind``)."""
        from mpmx.solver_model import GEOMETRIC, ITERATIVE

        kind = solver["kind"]
        made = ("multigrid set-ups" if kind in GEOMETRIC else "AMG set-ups" if kind in ITERATIVE
                else "factorisations")
        parts = [f"{solver['factorizations']} {made} {solver['factor_time']:.2f} s"]
        if solver.get("numeric_only"):
            parts[0] += f" ({solver['numeric_only']} numeric only)"
        if solver.get("krylov_iterations"):
            parts.append(f"{solver['krylov_iterations']} Krylov iterations")
        retried = " (retried increments included)" if solver["solves"] > iterations else ""
        self.line(f"Newton: {iterations} iterations in {increments} increments; linear solver "
                  f"{kind}: {solver['solves']} solves{retried} {solver['time']:.2f} s, " + ", ".join(parts))

    def complete(self, wall_time: float) -> None:
        self.line()
        self.line(f"Simulation complete! ({wall_time:.2f} s)")
