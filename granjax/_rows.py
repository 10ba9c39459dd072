"""Rows (a sweep's design, an uncertainty's parameter samples) run in vmapped calls of one
shape: ``chunk`` rows a call, the last call padded with the last row, so that any number
of rows compiles one program."""

from __future__ import annotations

import numpy as np


def chunk_rows(chunk, n):
    """The rows of a call over ``n`` rows: ``chunk``, or ``n`` where it is fewer (fewer rows
    than a chunk run in one program of their own size)."""
    return max(1, min(int(chunk), max(n, 1)))


def padded(rows, chunk):
    """``rows`` padded to ``chunk`` with the last row (one compiled shape)."""
    n = len(rows)
    return rows if n == chunk else np.concatenate([rows, np.repeat(rows[-1:], chunk - n, axis=0)])
