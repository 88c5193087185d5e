"""The error raised for every problem with a dataset on disk."""


class DatasetError(ValueError):
    """A dataset on disk is missing, incomplete or malformed; the message names the path."""
