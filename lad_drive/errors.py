"""Errors shared by the LAD-Drive package."""


class ConfigError(ValueError):
    """A configuration problem the user can fix (missing weights, wrong path, incompatible checkpoint).

    The message must name the config key or environment variable to change.
    """


class CommandError(RuntimeError):
    """A user-facing CLI failure: printed as one line, exit code 2, no traceback."""


class DamagedShardError(CommandError):
    """A clip shard that cannot be read mid-epoch (truncated tar, missing or malformed member).

    One line naming the shard and the check to run (`lad-data verify`), instead of the reader's traceback.
    """
