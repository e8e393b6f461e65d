"""The one exception type that the command line turns into a one-line message and exit 2, and
:func:`write_json`, the commands' JSON output that fails with one."""

from __future__ import annotations

import json
from pathlib import Path

__all__ = ["InputError", "write_json"]


class InputError(Exception):
    """Bad input: a file, a line in it, an option or a field.

    ``str(err)`` is the whole message the user sees, e.g.
    ``events.txt:17: expected 4 numbers (t x y p), got 3``. Build it with :meth:`at`.
    """

    @classmethod
    def at(cls, where: object, line: int | None, message: str) -> "InputError":
        loc = f"{where}:{line}" if line is not None else f"{where}"
        return cls(f"{loc}: {message}")

    @classmethod
    def option(cls, name: str, message: str) -> "InputError":
        return cls(f"option {name}: {message}")


def write_json(path, doc) -> Path:
    """Write ``doc`` as indented JSON to ``path`` (its folder created); a file that cannot be
    written is an :class:`InputError` naming it."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(doc, indent=1))
    except OSError as e:
        raise InputError(f"{path}: cannot write ({e.strerror})") from None
    return path
