"""``anyview calib ...`` and ``anyview rig export`` commands."""

from __future__ import annotations


def register(cli) -> None:
    """Entry point of the ``anyview.commands`` group for the calib package."""
    from . import export
    export.register(cli)
