"""Run by tests/test_sweep.py: one process of a two-process (jax.distributed) sweep on localhost."""
import sys, numpy as np, jax
rank, port, folder = int(sys.argv[1]), sys.argv[2], sys.argv[3]
jax.distributed.initialize(coordinator_address=f"localhost:{port}", num_processes=2, process_id=rank)
import granjax as gj
from granjax import _designs as ds, _sweep as sw
assert jax.process_count() == 2
law = gj.EvesqueIsotropic()
prog = gj.program(gj.drained_triaxial(1e-3, "eps1 >= 0.1"))
v = [ds.Variable("M", "uniform", 1.6, 2.4), ds.Variable("initial.p", "uniform", 50, 200)]
s = sw.make_sweep(law, law.default_params(), prog, {"p": 100.0, "e": 0.7}, [x.name for x in v],
                  ["peak_eta", "epsv_at(eps1=0.05)"], gj.Options(rtol=1e-6, atol=1e-8, max_steps=512))
x = ds.latin_hypercube(v, 14, seed=0).x
q, st = sw.evaluate(s, x, chunk=3, store=sw.ChunkStore(folder, "mh"), timeout=300)
np.save(f"{folder}/q{rank}.npy", q)
print("rank", rank, "done", np.isfinite(q).all())
