"""Domain errors of the numerical core.

Each carries a message written for a person; the CLI prints it as one line (exit code 2) and the API
passes it on as a 4xx body. They subclass ``ValueError`` so generic callers can still catch them.
"""

from __future__ import annotations

import math
from dataclasses import fields, replace
from typing import TYPE_CHECKING, Any, TypeVar

if TYPE_CHECKING:  # typeshed's protocol of a dataclass instance: what fields() and replace() accept
    from _typeshed import DataclassInstance

P = TypeVar("P", bound="DataclassInstance")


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


def check_numbers(
    params: DataclassInstance, what: str, *, may_be_zero: frozenset[str] = frozenset(), skip: tuple[str, ...] = ()
) -> None:
    """Every field of the dataclass ``params`` (but ``skip``) is a finite number, > 0, or >= 0 where it
    ``may_be_zero``; else :class:`InputError` naming it (``what`` says whose parameter, e.g. "flight")."""
    for f in fields(params):
        if f.name in skip:
            continue
        value = getattr(params, f.name)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise InputError(f"{what} parameter {f.name} must be a finite number, got {value!r}")
        zero_ok = f.name in may_be_zero
        if value < 0 or (value == 0 and not zero_ok):
            raise InputError(f"{what} parameter {f.name} must be {'>= 0' if zero_ok else '> 0'}, got {value!r}")


def overridden(params: P, data: Any, what: str) -> P:
    """A copy of the dataclass ``params`` with the values in ``data`` replaced (its checks run again);
    :class:`InputError` for a non-object or unknown keys, naming them (``what``: "flight", "energy"...)."""
    if not isinstance(data, dict):
        raise InputError(f"{what} parameters must be a JSON object, got {type(data).__name__}")
    unknown = sorted(set(data) - {f.name for f in fields(params)})
    if unknown:
        raise InputError(f"unknown {what} parameter(s): {', '.join(unknown)}")
    return replace(params, **data)
