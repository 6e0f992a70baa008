"""The ``mpmx`` command line.

::

    mpmx run input_data.json [--output-dir DIR] [--quiet] [--verbose] [--restart output/checkpoint_<n>]
    mpmx compare input_data.json [--report-dir DIR] [--fem-cells N|NX,NY,NZ] [--probe-depth D] [--quiet]
    mpmx --version

Exit statuses: 0 done, 1 unexpected error (with a traceback), 2 bad input or bad command line,
3 solver failure, 130 interrupted (Ctrl-C), 143 terminated (SIGTERM).
"""
from __future__ import annotations

import argparse
import logging
import sys
import traceback
from typing import Sequence

import mpmx
from mpmx.errors import InputError, SolverError

EXIT_OK, EXIT_UNEXPECTED, EXIT_INPUT, EXIT_SOLVER, EXIT_INTERRUPTED = 0, 1, 2, 3, 130


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with its ``run`` subcommand."""
    parser = argparse.ArgumentParser(
        prog="mpmx", description="Implicit GIMP material point method on FEniCSx.")
    parser.add_argument("--version", action="version", version=f"mpmx {mpmx.__version__}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    run = commands.add_parser("run", help="run the problem described by an input_data.json",
                              description="Run the problem described by INPUT.")
    run.add_argument("input", metavar="INPUT", help="the input file (input_data.json)")
    run.add_argument("--output-dir", metavar="DIR", default=None,
                     help="write the results here instead of the input's 'output directory'")
    run.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
    run.add_argument("-v", "--verbose", action="store_true",
                     help="also log, after each Newton iteration, the corners in contact, entering, "
                          "leaving and switching their closest triangle, and the line search factor")
    run.add_argument("--restart", metavar="CHECKPOINT", default=None,
                     help="continue from a checkpoint folder (output/checkpoint_<n>) of this input")
    cmp_ = commands.add_parser(
        "compare", help="run the problem and its FEM twin, write a comparison report",
        description="Run the MPM problem of INPUT and its FEM twin (dolfinx, conforming "
                    "hexahedra), then write a report folder: comparison.csv, comparison.txt, "
                    "force_displacement.png, sigma_zz_vs_height.png and the MPM files in mpm/.")
    cmp_.add_argument("input", metavar="INPUT", help="the input file (input_data.json)")
    cmp_.add_argument("--report-dir", metavar="DIR", default=None,
                      help="the report folder (default: compare/ beside the input)")
    cmp_.add_argument("--fem-cells", metavar="N|NX,NY,NZ", type=_cells, default=None,
                      help="FEM mesh: cells along the body's longest edge, or per axis "
                           "(default: the MPM cell size)")
    cmp_.add_argument("--probe-depth", metavar="D", type=float, default=None,
                      help="thickness [m] of the GIMP layer at the probe face (default: one cell)")
    cmp_.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
    return parser


def _cells(text: str):
    """``--fem-cells``: one positive int or three, comma-separated."""
    try:
        n = [int(v) for v in text.split(",")]
    except ValueError:
        n = []
    if len(n) not in (1, 3) or min(n) < 1:
        raise argparse.ArgumentTypeError(f"expected N or NX,NY,NZ (positive integers), got {text!r}")
    return n[0] if len(n) == 1 else tuple(n)


def quiet_logging() -> None:
    """Keep library INFO chatter (dolfinx JIT, FFCx, UFL) off the terminal."""
    logging.getLogger().setLevel(logging.WARNING)
    for name in ("ffcx", "UFL", "ufl", "dolfinx"):
        logging.getLogger(name).setLevel(logging.WARNING)


def _run(args: argparse.Namespace) -> int:
    if args.command == "compare":
        mpmx.compare(args.input, output_dir=args.report_dir, quiet=args.quiet,
                     n_cells=args.fem_cells, probe_depth=args.probe_depth)
        return EXIT_OK
    # mpmx.run validates the whole input before it imports the solver (and dolfinx)
    mpmx.run(args.input, output_dir=args.output_dir, quiet=args.quiet, restart=args.restart,
             verbose=args.verbose)
    return EXIT_OK


def _rank() -> int:
    try:
        from mpi4py import MPI
    except ImportError:
        return 0
    return MPI.COMM_WORLD.rank


def _report(prefix: str, exc: BaseException) -> None:
    """``mpmx: <prefix>: <message>`` on stderr; further lines of the message indented. Bad input
    and solver failures are reached by every rank together: only rank 0 prints them."""
    if _rank() != 0:
        return
    message = str(exc).replace("\n", "\n  ")
    print(f"mpmx: {prefix}: {message}", file=sys.stderr)


def _abort_if_parallel() -> None:
    """Abort every rank of a parallel run so that none waits forever in a collective."""
    try:
        from mpi4py import MPI
    except ImportError:
        return
    if MPI.COMM_WORLD.size > 1:
        sys.stderr.flush()
        MPI.COMM_WORLD.Abort(EXIT_UNEXPECTED)


class Terminated(KeyboardInterrupt):
    """SIGTERM (e.g. a batch system ending the job), handled like Ctrl-C."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def _on_sigterm(signum, frame):
    raise Terminated(signum)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``mpmx`` console script; returns the exit status."""
    import signal

    signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:  # usage error (2), --help or --version (0)
        return exc.code if isinstance(exc.code, int) else EXIT_INPUT
    quiet_logging()
    try:
        return _run(args)
    except InputError as exc:
        _report("error", exc)
        return EXIT_INPUT
    except SolverError as exc:
        _report("solver failure", exc)
        return EXIT_SOLVER
    except KeyboardInterrupt as exc:
        signum = getattr(exc, "signum", 2)
        if _rank() == 0:
            print(f"mpmx: interrupted (signal {signum}); the files of every converged increment "
                  "are complete (each is written whole, then renamed)", file=sys.stderr)
        return 128 + signum
    except Exception:
        traceback.print_exc()
        _abort_if_parallel()
        return EXIT_UNEXPECTED


if __name__ == "__main__":
    sys.exit(main())
