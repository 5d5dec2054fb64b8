"""Errors for bad user input.

Every problem with something the user gave (a file, a flag, a value) is an ``InputError`` whose
message is one line naming the file (and camera and key where they apply) and what is wrong.
The CLI prints that line and exits with status 2; library callers can catch it.
"""

from __future__ import annotations

from pathlib import Path


class InputError(ValueError):
    """Bad user input: one line naming the source and the problem."""

    def __init__(self, message: str, *, source: str | Path | None = None,
                 camera: str | None = None, key: str | None = None):
        self.source = None if source is None else str(source)
        self.camera = camera
        self.key = key
        self.detail = message
        where = []
        if self.source is not None:
            where.append(self.source)
        if camera is not None:
            where.append(f"camera '{camera}'")
        if key is not None:
            where.append(f"key '{key}'")
        line = (": ".join([", ".join(where), message]) if where else message)
        super().__init__(" ".join(line.split()))  # always exactly one line


def first_repeated(items):
    """The first item that occurs a second time in ``items`` (hashable), or None: what a check of
    input given twice names."""
    seen = set()
    for item in items:
        if item in seen:
            return item
        seen.add(item)
    return None
