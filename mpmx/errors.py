"""Exceptions that the command line turns into exit statuses."""


class InputError(Exception):
    """Bad input: a key, a value or a file. The command line exits with status 2."""


class SolverError(Exception):
    """The solver could not finish (no convergence at the minimum increment). Exit status 3."""
