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
