"""Exceptions that the command line turns into exit statuses."""
import sys
import traceback
from contextlib import contextmanager


class InputError(Exception):
    """Bad input: a key, a value or a file. The command line exits with status 2."""


class SolverError(Exception):
    """The solver could not finish (no convergence at the minimum increment). Exit status 3."""


@contextmanager
def collective_errors(comm):
    """Around work that every rank of ``comm`` does together: bad input, solver failures and
    interrupts are reached by every rank at once and propagate; any other exception on one
    rank would leave the others waiting forever in a collective, so it aborts the communicator
    (after printing its traceback)."""
    try:
        yield
    except (InputError, SolverError, KeyboardInterrupt):
        raise
    except BaseException:
        if comm.size > 1:
            traceback.print_exc()
            sys.stderr.flush()
            comm.Abort(1)
        raise
