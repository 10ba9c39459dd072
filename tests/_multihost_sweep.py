"""Run by tests/test_sweep.py: one process of a two-process (jax.distributed) sweep on localhost."""
import sys

import jax
import numpy as np

rank, port, folder = int(sys.argv[1]), sys.argv[2], sys.argv[3]
jax.distributed.initialize(coordinator_address=f"localhost:{port}", num_processes=2, process_id=rank)

import granjax as gj  # noqa: E402
from granjax.sweep import _sweep as sw  # noqa: E402
from _sweep_case import case  # noqa: E402

assert jax.process_count() == 2
s, x = case()
q, st = sw.evaluate_sweep(s, x, chunk=3, store=gj.ChunkStore(folder, "mh"), timeout=300)
np.save(f"{folder}/q{rank}.npy", q)
print("rank", rank, "done", np.isfinite(q).all())
