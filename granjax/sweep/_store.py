"""Finished chunks of a sweep on disk (atomic writes), so that an interrupted sweep keeps
what it finished and a second call with the same design and model resumes."""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path

import jax
import numpy as np

from ._designs import Design
from ._model import Sweep


@dataclass
class ChunkStore:
    """Finished chunks in ``folder/chunks/NNNNN.npz``, tagged with the sweep's key; a
    chunk written by another sweep (a different key or row range) is never reused."""

    folder: Path
    key: str

    def __post_init__(self):
        self.folder = Path(self.folder)
        (self.folder / "chunks").mkdir(parents=True, exist_ok=True)

    def _path(self, c):
        return self.folder / "chunks" / f"{c:05d}.npz"

    def load(self, c, lo, hi):
        path = self._path(c)
        if not path.exists():
            return None
        with np.load(path) as z:
            if str(z["key"]) != self.key or int(z["lo"]) != lo or int(z["hi"]) != hi:
                return None
            return z["quantities"], z["status"]

    def save(self, c, lo, hi, q, s):
        tmp = self._path(c).with_suffix(".tmp.npz")
        np.savez(tmp, key=self.key, lo=lo, hi=hi, quantities=q, status=s)
        os.replace(tmp, self._path(c))


def sweep_key(design: Design, sweep: Sweep, chunk) -> str:
    """A digest of everything the results depend on (design values, law, program, options)."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(design.x).tobytes())
    h.update(repr((design.names, sweep.labels, chunk)).encode())
    for leaf in jax.tree_util.tree_leaves((sweep.params, sweep.program, sweep.initial)):
        h.update(np.asarray(leaf).tobytes())
    h.update(repr(jax.tree_util.tree_structure((sweep.law, sweep.program, sweep.options))).encode())
    return h.hexdigest()[:16]
