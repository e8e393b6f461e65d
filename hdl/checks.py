"""Argument checks for component constructors (``TypeError`` / ``ValueError`` with the message
form "<Class> <name> must be ..., not <value!r>").

A component whose constructor raises has already been created by ``Elaboratable.__new__``,
which would then warn that it was never elaborated; :func:`reject` silences that warning for the
half-built object (the same flag Amaranth sets on its own objects that are not meant to be used),
so a test of an error path stays free of spurious ``UnusedElaboratable`` warnings.
"""

from __future__ import annotations

__all__ = ["reject", "check_int"]


def reject(obj, exc: Exception) -> Exception:
    """Mark ``obj`` as not-to-be-used and return ``exc`` for the caller to raise."""
    try:
        obj._MustUse__silence = True
    except AttributeError:  # not an Elaboratable
        pass
    return exc


def check_int(obj, name: str, value, minimum: int | None = None,
              maximum: int | None = None) -> int:
    """``value`` as an int within ``[minimum, maximum]`` (bounds optional), else raise."""
    owner = type(obj).__name__
    if not isinstance(value, int) or isinstance(value, bool):
        raise reject(obj, TypeError(f"{owner} {name} must be an int, not {value!r}"))
    if minimum is not None and value < minimum:
        raise reject(obj, ValueError(f"{owner} {name} must be >= {minimum}, not {value!r}"))
    if maximum is not None and value > maximum:
        raise reject(obj, ValueError(f"{owner} {name} must be <= {maximum}, not {value!r}"))
    return value
