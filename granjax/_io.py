"""Files every job writes: JSON documents (atomically) and the check that an output
location can be written before a job starts."""

from __future__ import annotations

import json
import os
from pathlib import Path


def write_json(obj, path) -> Path:
    """Write ``obj`` as JSON, atomically (a kill mid-write leaves the old file whole)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(obj, indent=2, default=float) + "\n")
    os.replace(tmp, path)
    return path


def check_writable(path, folder: bool) -> Path:
    """Make sure a job can write its output before it starts.

    Args:
        path: the output folder (``folder=True``) or file.
        folder: whether ``path`` is a folder (created) or a file (its folder is created).

    Returns:
        ``path`` as a :class:`~pathlib.Path`.

    Raises:
        ConfigError: the location cannot be written; the message names the path.
    """
    from ._status import ConfigError

    path = Path(path)
    where = path if folder else path.parent
    try:
        if folder and path.exists() and not path.is_dir():
            raise NotADirectoryError(20, "not a folder", str(path))
        if not folder and path.is_dir():
            raise IsADirectoryError(21, "is a folder", str(path))
        where.mkdir(parents=True, exist_ok=True)
        probe = where / f".granjax-write-check-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        reason = exc.strerror or str(exc)
        raise ConfigError(f"cannot write {'the output folder' if folder else 'the output file'} '{path}': "
                          f"{reason}" + (f" ({exc.filename})" if exc.filename and str(exc.filename) != str(path)
                                         else "")) from exc
    return path
