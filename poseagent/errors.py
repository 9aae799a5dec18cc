"""Errors the command line reports as one line (exit code 2) instead of a traceback."""


class CommandError(Exception):
    """A user-facing failure of a sub-command: bad arguments, missing files, unknown names."""
