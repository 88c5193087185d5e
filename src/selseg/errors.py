"""The error a selseg API function raises for an invalid argument, in a module of its own so
that the command line can name it without importing torch (``selseg --help``)."""


class ArgumentError(ValueError):
    """An argument of a selseg API function is invalid; the message names it."""


class InputFileError(ValueError):
    """A file a command reads is not what it must be (binary where JSON is expected, invalid
    JSON or YAML); the message names the file."""
