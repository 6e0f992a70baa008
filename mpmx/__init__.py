"""mpmx: implicit, large-deformation GIMP material point method on FEniCSx.

Python entry points::

    import mpmx
    result = mpmx.run("input_data.json")   # a RunResult: summary values, history, output paths
    result = mpmx.run({"Mesh": {...}, ...}, base_dir="runs")  # the same blocks as a dict
    cmp = mpmx.compare("input_data.json")  # a CompareResult: MPM vs its FEM twin, report folder
    config = mpmx.load_config("input_data.json")              # validated, defaults filled
    stiffer = mpmx.config.replace(config, "Rigid body.normal penalty factor", 1e4)
    mpmx.write_config(stiffer, "stiffer/input_data.json")     # the file that reproduces it
    out = mpmx.read_output("output")       # an Output: the series a run wrote, read back
"""
from __future__ import annotations

import os
from typing import TYPE_CHECKING, Any, Mapping

if TYPE_CHECKING:
    from mpmx.compare import CompareResult
    from mpmx.output.reader import Output
    from mpmx.simulation import RunResult

__version__ = "0.1.0"

__all__ = ["run", "compare", "load_config", "write_config", "read_output", "__version__"]



def load_config(config: str | os.PathLike | Mapping[str, Any], *,
                base_dir: str | os.PathLike | None = None) -> dict[str, Any]:
    """Validate an input (a path, or a dict with the JSON file's blocks and keys) and fill its
    defaults; relative file names resolve against ``base_dir`` (default: the file's folder, or
    the current folder for a dict). See :func:`mpmx.config.loader.load_config`."""
    from mpmx.config import load_config as _load

    return _load(config, base_dir=base_dir)


def write_config(config: Mapping[str, Any], path: str | os.PathLike) -> os.PathLike:
    """Write ``config`` as the ``input_data.json`` at ``path`` that reproduces its run.
    See :func:`mpmx.config.edit.write_config`."""
    from mpmx.config import write_config as _write

    return _write(config, path)


def read_output(folder: str | os.PathLike) -> "Output":
    """Read back what a run wrote in ``folder`` (also a killed or an mpirun run): increments,
    times, GIMP arrays, rigid body tables, summary. See :mod:`mpmx.output.reader`."""
    from mpmx.output.reader import read_output as _read

    return _read(folder)


def run(config: str | os.PathLike | Mapping[str, Any], *, base_dir: str | os.PathLike | None = None,
        output_dir: str | os.PathLike | None = None, quiet: bool = False, comm=None,
        restart: str | os.PathLike | None = None, verbose: bool = False) -> "RunResult":
    """Run the problem ``config``: the path of an AMPSSIE-style ``input_data.json``, or a dict
    with the same blocks and keys (checked against the same schema, with the same messages).

    ``base_dir``: the folder relative file names (STL geometry, output directory) resolve
    against (default: the file's folder; the current folder for a dict). ``output_dir``:
    overrides ``"Output Data"."output directory"``. ``quiet``: print nothing (log and progress
    line). ``comm``: the MPI communicator (default ``COMM_WORLD``). ``restart``: a
    ``checkpoint_<n>`` folder written by an earlier run of the same input (see
    ``"checkpoint every"``) to continue from. ``verbose``: also log, after each Newton
    iteration, the contact set's changes and the line search factor (always kept in
    ``IncrementRecord.newton_trace``).

    Returns a :class:`mpmx.simulation.RunResult` (``result.table``: the per-increment history
    as a table). Raises :class:`mpmx.errors.InputError` on bad input (before any output is
    written) and :class:`mpmx.errors.SolverError` when an increment cannot be solved even at
    the minimum size.
    """
    from mpmx.config import load_config as _load

    loaded = _load(config, base_dir=base_dir)  # bad input is reported before the solver is imported
    from mpmx.kernel_runs import kernel_threads

    kernel_threads()  # a bad MPMX_THREADS is bad input too, reported before anything runs
    from mpi4py import MPI

    from mpmx.errors import collective_errors
    from mpmx.simulation import simulate

    comm = comm or MPI.COMM_WORLD
    with collective_errors(comm):
        return simulate(loaded, output_dir=output_dir, quiet=quiet, comm=comm, restart=restart,
                        verbose=verbose)


def compare(config: str | os.PathLike | Mapping[str, Any], output_dir: str | os.PathLike | None = None,
            quiet: bool = False, n_cells=None, *, probe_depth: float | None = None, comm=None,
            base_dir: str | os.PathLike | None = None) -> "CompareResult":
    """Run the problem ``config`` (a path or a dict, as for :func:`run`) with mpmx and with its
    FEM twin (:func:`mpmx.fem.reference.solve_reference`) and write a report to ``output_dir``
    (default ``compare/`` beside the input, or in ``base_dir`` for a dict): a CSV and printed
    table of both solutions' reaction force, probe displacement, sigma_zz mean and extremes
    and the L2 norm of the displacement difference per increment, with PNG plots.
    ``n_cells``: the FEM mesh (default the MPM cell size). Returns a
    :class:`mpmx.compare.CompareResult`; raises :class:`mpmx.errors.InputError` on bad input
    and :class:`mpmx.errors.SolverError` when a solver fails. See :mod:`mpmx.compare`.
    """
    import sys

    return sys.modules["mpmx.compare"].compare(config, output_dir=output_dir, quiet=quiet,
                                               n_cells=n_cells, probe_depth=probe_depth, comm=comm,
                                               base_dir=base_dir)


# ``mpmx.compare`` is both this function and the submodule mpmx/compare.py: load the submodule
# now (light: numpy only), which binds the name to the module, then bind it back to the function.
# Later imports of the submodule find it loaded and leave the name alone.
_compare_function = compare
import importlib as _importlib  # noqa: E402

_importlib.import_module("mpmx.compare")
compare = _compare_function
del _compare_function, _importlib
