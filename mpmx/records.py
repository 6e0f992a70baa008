"""What a run records, below both the load-step loop and the writers: the summary header, one
record per increment, the run's result, and the two collective views of the GIMPs that the
writers need (all of them on rank 0, the fill fraction of every cell).

:mod:`mpmx.simulation` fills these; :mod:`mpmx.output` and :mod:`mpmx.checkpoint` read them.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mpmx.gimp import cell_fill_fraction, split_gimps
from mpmx.points import GimpState, pack, take, unpack

#: the columns of ``cube_summary.csv`` (the tutorial's ``"text data": "contact cube"``)
SUMMARY_HEADER = ["pen_factor", "final_height", "avg_stress_zz", "min_rb_pos"]

@dataclass
class IncrementRecord:
    increment: int
    time: float  # pseudo-time at the end of the increment
    dt: float
    errors: list  # Newton error per iteration (iteration 0 first)
    cuts: int  # how many times this increment was halved before it converged
    contact_force: np.ndarray  # (3,) resultant force of the rigid bodies on the deformable body [N]
    body_forces: np.ndarray | None = None  # (n_bodies, 3) force of each body on it [N]
    translation: np.ndarray | None = None  # (n_bodies, 3) the bodies' translations [m]
    # the bodies' pose, rates and contact torque (mpmx.output.body_table.body_states)
    rotation: np.ndarray | None = None  # (n_bodies, 4) unit quaternions
    centre: np.ndarray | None = None  # (n_bodies, 3) centres of rotation [m]
    torque: np.ndarray | None = None  # (n_bodies, 3) contact torque on each body about it [N m]
    velocity: np.ndarray | None = None  # (n_bodies, 3) [m per unit time]
    angular_velocity: np.ndarray | None = None  # (n_bodies, 3) [rad per unit time]
    # the contact force's parts on each body (mpmx.output.body_table.normal_and_friction)
    normal_force: np.ndarray | None = None  # (n_bodies,) sum of the corners' normal forces [N]
    friction: np.ndarray | None = None  # (n_bodies, 3) sum of their tangential forces [N]
    slip_fraction: np.ndarray | None = None  # (n_bodies,) share of normal_force on the Coulomb cone
    #: per Newton iteration: error, contact set changes, line search factor (mpmx.newton.contact_changes)
    newton_trace: list | None = None
    gimps: int = 0  # GIMPs in the increment, over all ranks (more after splits)

    @property
    def iterations(self) -> int:
        return len(self.errors) - 1


@dataclass
class RunResult:
    """What a run produced: the summary values, the per-increment history and the files.

    ``history``: the per-increment table (:attr:`history`, also :attr:`table`); ``increments``:
    the same as one :class:`IncrementRecord` per converged increment (with each Newton error);
    ``state``: the final GIMP arrays (:class:`~mpmx.points.GimpState`, gathered on
    every rank); ``files``: series name -> paths written; ``body_names``: the rigid bodies.
    """

    pen_factor: float
    final_height: float
    avg_stress_zz: float
    min_rb_pos: float
    increments: list
    output_dir: Path
    files: dict = field(default_factory=dict)
    state: GimpState | None = None
    wall_time: float = 0.0
    timings: dict = field(default_factory=dict)  # seconds per phase (locate, material, solve, ...)
    solver: dict = field(default_factory=dict)  # the linear solver's kind and counts (SolverStats)
    body_names: list = field(default_factory=list)
    dynamics: dict = field(default_factory=dict)  # runs with a dynamic stage: dynamics.csv columns

    @property
    def summary(self) -> dict:
        return {k: getattr(self, k) for k in SUMMARY_HEADER}

    @property
    def history(self):
        """:attr:`table`: the per-increment history as columns."""
        return self.table

    @property
    def table(self):
        """The history as a table, one row per increment (a pandas DataFrame when pandas is
        installed, else a dict of numpy arrays): increment, time, dt, iterations, cuts and each
        body's displacement [m] and force on it [N]; see :func:`mpmx.output.table.history_columns`."""
        from mpmx.output.table import history_columns, make_table

        return make_table(history_columns(self.increments, self.body_names))


def gather_state(comm, state: GimpState) -> GimpState | None:
    """All GIMPs of ``state`` (this rank's) on rank 0, sorted by global id; None on the other
    ranks (collective)."""
    if comm.size == 1:
        return state
    parts = comm.gather(pack(state), root=0)
    if comm.rank != 0:
        return None
    st = unpack(np.concatenate(parts))
    return take(st, np.argsort(st.gid, kind="stable"))


def global_fill(comm, grid, state: GimpState) -> np.ndarray:
    """(num_cells,) fill fraction of every cell of ``grid`` by the GIMPs of all ranks
    (collective)."""
    return comm.allreduce(cell_fill_fraction(grid, split_gimps(grid, state.x, state.l, state.v)))
