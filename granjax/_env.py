"""The on/off settings granjax reads from the process's environment."""

from __future__ import annotations


def switched_off(value: str | None) -> bool:
    """Whether an on/off environment setting (``GRANJAX_COMPILATION_CACHE``,
    ``GRANJAX_XLA_DEFAULTS``) says off: ``0``, ``off``, ``false`` or ``no``."""
    return value is not None and value.strip().lower() in ("0", "off", "false", "no")
