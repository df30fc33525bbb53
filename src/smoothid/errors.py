"""Errors that reach the user as one line and a non-zero exit code, never as a traceback."""


class InputError(ValueError):
    """Bad input: the message names the file, column or key and what was expected (exit 2).

    A ``ValueError``, so that code catching bad values catches it too."""

    exit_code = 2


class NotConvergedWarning(UserWarning):
    """The identification stopped before its convergence tests were met (exit 3)."""
