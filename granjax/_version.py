"""granjax's version: the installed distribution's, or ``0+unknown`` for a source tree."""

from __future__ import annotations


def version() -> str:
    """The version of the installed ``granjax`` distribution (``0+unknown`` when granjax
    runs from a source tree that is not installed)."""
    from importlib.metadata import PackageNotFoundError, version as installed

    try:
        return installed("granjax")
    except PackageNotFoundError:
        return "0+unknown"
