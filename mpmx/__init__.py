"""mpmx: implicit, large-deformation GIMP material point method on FEniCSx.

Python entry points::

    import mpmx
    result = mpmx.run("input_data.json")   # a RunResult: summary values and output paths
    cmp = mpmx.compare("input_data.json")  # a CompareResult: MPM vs its FEM twin, report folder
"""
from __future__ import annotations

__version__ = "0.1.0"

__all__ = ["run", "compare", "__version__"]


def run(input_path, *, output_dir=None, quiet: bool = False, comm=None, restart=None):
    """Run the problem described by ``input_path`` (an AMPSSIE-style ``input_data.json``).

    ``restart``: a ``checkpoint_<n>`` folder written by an earlier run of the same input (see
    ``"checkpoint every"``) to continue from. Returns a :class:`mpmx.simulation.RunResult`.
    Raises :class:`mpmx.errors.InputError` on bad input (before any output is written) and
    :class:`mpmx.errors.SolverError` when an increment cannot be solved even at the minimum size.
    """
    from mpmx.config import load_config

    config = load_config(input_path)  # bad input is reported before the solver is imported
    from mpi4py import MPI

    from mpmx.errors import collective_errors
    from mpmx.simulation import simulate

    comm = comm or MPI.COMM_WORLD
    with collective_errors(comm):
        return simulate(config, output_dir=output_dir, quiet=quiet, comm=comm, restart=restart)


def compare(input_path, output_dir=None, quiet: bool = False, n_cells=None, *,
            probe_depth=None, comm=None):
    """Run the problem of ``input_path`` with mpmx and with its FEM twin
    (:func:`mpmx.fem.reference.solve_reference`) and write a report to ``output_dir`` (default
    ``compare/`` beside the input): a CSV and printed table of both solutions' reaction force,
    probe displacement, sigma_zz mean and extremes and the L2 norm of the displacement
    difference per increment, with PNG plots. ``n_cells``: the FEM mesh (default the MPM cell
    size). Returns a :class:`mpmx.compare.CompareResult`; raises
    :class:`mpmx.errors.InputError` on bad input and :class:`mpmx.errors.SolverError` when a
    solver fails. See :mod:`mpmx.compare`.
    """
    import sys

    return sys.modules["mpmx.compare"].compare(input_path, output_dir=output_dir, quiet=quiet,
                                               n_cells=n_cells, probe_depth=probe_depth, comm=comm)


# ``mpmx.compare`` is both this function and the submodule mpmx/compare.py: load the submodule
# now (light: numpy only), which binds the name to the module, then bind it back to the function.
# Later imports of the submodule find it loaded and leave the name alone.
_compare_function = compare
import importlib as _importlib  # noqa: E402

_importlib.import_module("mpmx.compare")
compare = _compare_function
del _compare_function, _importlib
