"""mpmx: implicit, large-deformation GIMP material point method on FEniCSx.

Python entry points::

    import mpmx
    result = mpmx.run("input_data.json")   # a RunResult: summary values and output paths
"""
from __future__ import annotations

__version__ = "0.1.0"

__all__ = ["run", "__version__"]


def run(input_path, *, output_dir=None, quiet: bool = False, comm=None, restart=None):
    """Run the problem described by ``input_path`` (an AMPSSIE-style ``input_data.json``).

    ``restart``: a ``checkpoint_<n>`` folder written by an earlier run of the same input (see
    ``"checkpoint every"``) to continue from. Returns a :class:`mpmx.simulation.RunResult`. Raises :class:`mpmx.errors.InputError` on bad
    input (before any output is written) and :class:`mpmx.errors.SolverError` when an increment
    cannot be solved even at the minimum size.
    """
    from mpmx.config import load_config

    config = load_config(input_path)  # bad input is reported before the solver is imported
    from mpi4py import MPI

    from mpmx.errors import InputError, SolverError
    from mpmx.simulation import simulate

    comm = comm or MPI.COMM_WORLD
    try:
        return simulate(config, output_dir=output_dir, quiet=quiet, comm=comm, restart=restart)
    except (InputError, SolverError, KeyboardInterrupt):
        raise  # reached by every rank together
    except BaseException:
        if comm.size > 1:  # an error on one rank would leave the others waiting forever
            import sys
            import traceback

            traceback.print_exc()
            sys.stderr.flush()
            comm.Abort(1)
        raise
