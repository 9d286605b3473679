"""Domain errors of the numerical core.

Each carries a message written for a person; the CLI prints it as one line (exit code 2) and the API
passes it on as a 4xx body. They subclass ``ValueError`` so generic callers can still catch them.
"""

from __future__ import annotations


class InputError(ValueError):
    """Bad input from a user: a file, a parameter, a coordinate."""


class CloudReadError(InputError):
    """A point-cloud file that cannot be read (missing, empty, corrupt, unknown format)."""


class CloudTooLargeError(InputError):
    """A cloud with more points than the configured limit."""


class GridTooLargeError(InputError):
    """A raster that would exceed the configured cell limit."""


class MapFormatError(InputError):
    """A terrain-map ``.npz`` that is not one this project wrote."""
