"""The small sweep run by the multi-device and multi-host tests (and their subprocesses)."""

import granjax as gj
from granjax.sweep import _designs as ds


def case():
    """``(sweep, design rows)``: 14 drained runs over M and p0, two quantities."""
    law = gj.EvesqueIsotropic()
    v = [ds.Variable("M", "uniform", 1.6, 2.4), ds.Variable("initial.p", "uniform", 50, 200)]
    s = gj.make_sweep(law, law.default_params(), gj.program(gj.drained_triaxial(1e-3, "eps1 >= 0.1")),
                      {"p": 100.0, "e": 0.7}, [x.name for x in v], ["peak_eta", "epsv_at(eps1=0.05)"],
                      gj.Options(rtol=1e-6, atol=1e-8, max_steps=512))
    return s, ds.latin_hypercube(v, 14, seed=0).x
