"""Errors shared by the data tools."""


class CommandError(RuntimeError):
    """A user-facing failure: the CLI prints it as one line and exits with code 2 (no traceback)."""
