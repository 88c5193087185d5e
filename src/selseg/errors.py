"""The errors a selseg function raises for what the user gives it, in a module of their own so
that the command line can name them without importing torch (``selseg --help``)."""


class ArgumentError(ValueError):
    """An argument of a selseg API function is invalid; the message names it."""


class InputFileError(ValueError):
    """A file a command reads is not what it must be (binary where JSON is expected, invalid
    JSON or YAML); the message names the file."""


class CheckpointError(ValueError):
    """A file that is not a readable selseg checkpoint (or weights file); the message names the
    file and why."""


class ConfigError(ValueError):
    """A configuration file or override is invalid; the message (one line) names the key and
    the file or override. ``keys``: the config keys concerned, where known."""

    def __init__(self, message: str, keys: tuple[str, ...] = ()) -> None:
        super().__init__(message)
        self.keys = tuple(keys)
