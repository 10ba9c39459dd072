"""NUTS on granjax's gradients against a gradient-free sampler on the same posterior.

``python -m benchmarks.samplers [--draws N] [--steps K]`` takes the demo fit's posterior
(granjax.calibration._nuts.log_posterior: the six fitted parameters and the two noise
levels) and samples it twice in one process: with NUTS (blackjax, exact gradients
through the trajectories, the Laplace covariance as mass matrix, four vmapped chains)
and with emcee's affine-invariant ensemble sampler (32 walkers, each step one vmapped
evaluation of every walker's log density, no gradient). It prints one JSON line and
writes it into ``benchmarks/results.json`` under ``samplers``: per sampler the seconds
(after compile), the model runs (NUTS: a gradient per integration step; emcee: a log
density per walker and step), the smallest effective sample size over the parameters,
effective samples per second and per model run, and the largest difference of the two
samplers' means and 5-95 % intervals, in the NUTS posterior's sd. emcee is a
benchmark-only dependency (``pip install emcee``).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--draws", type=int, default=1000, help="NUTS draws after warm-up, over 4 chains")
    ap.add_argument("--steps", type=int, default=1500, help="emcee steps (the first third discarded)")
    ap.add_argument("--output", default=str(Path(__file__).with_name("results.json")))
    args = ap.parse_args(argv)

    import emcee
    import jax
    import jax.numpy as jnp
    from blackjax.diagnostics import effective_sample_size

    import granjax as gj
    from granjax.calibration._demo import demo_recipe
    from granjax.calibration._nuts import _chains, log_posterior, mass_matrix_inverse
    from granjax.calibration._programs import FIT_OPTIONS
    from granjax.calibration._space import Space, fit_bounds
    from granjax.calibration._uncertainty import laplace_gaussian

    from .__main__ import machine

    gj.configure_runtime(compilation_cache=False, exports=False)
    recipe = demo_recipe()
    res = gj.fit(recipe.law, recipe.data, recipe.fit, start=recipe.params, log=None, evaluate_tests=False)
    space = Space(res.free, fit_bounds(recipe.law, recipe.fit.bounds))
    r = gj.residuals(recipe.law, res.params, res.groups)
    J = jax.jacfwd(lambda th: gj.residuals(recipe.law, dict(res.params, **space.to_phys(th)), res.groups))(res.theta)
    noise, cov, _ = laplace_gaussian(space, res.theta, r, J, res.groups)
    logdensity, keys, counts = log_posterior(recipe.law, res.params, space, res.groups, FIT_OPTIONS)
    k, dim = len(space.names), len(space.names) + len(keys)
    inv_mass = mass_matrix_inverse(cov, counts)
    z_opt = np.concatenate([np.asarray(res.theta), np.log([noise[b] for b in keys])])
    rng = np.random.default_rng(0)
    root = np.linalg.cholesky(inv_mass)
    out = {"machine": machine(), "posterior": "the demo fit: " + ", ".join(space.names) + " and "
           + ", ".join(f"sigma {a} {q}" for a, q in keys)}

    # --- NUTS: a first call compiles; the second is timed --------------------------------
    z0 = jnp.asarray(z_opt[None, :] + 0.3 * rng.standard_normal((4, dim)) @ root.T)
    per_chain = args.draws // 4
    jax.block_until_ready(_chains(logdensity, jnp.asarray(inv_mass), z0, 1, 10, 2)[0])
    t0 = time.perf_counter()
    pos, steps, divergent, _, warm_steps, _ = _chains(logdensity, jnp.asarray(inv_mass), z0, 0, 100, per_chain)
    jax.block_until_ready(pos)
    t_nuts = time.perf_counter() - t0
    pos = np.asarray(pos)
    ess_nuts = np.asarray(effective_sample_size(jnp.asarray(pos)))[:k]
    runs_nuts = int(np.sum(np.asarray(steps)) + np.sum(np.asarray(warm_steps)))  # a gradient each
    nuts_phys = np.asarray(jax.vmap(space.to_phys_vector)(jnp.asarray(pos.reshape(-1, dim)[:, :k])))
    out["nuts"] = {"seconds": t_nuts, "model_runs": runs_nuts, "min_ess": float(ess_nuts.min()),
                   "ess_per_second": float(ess_nuts.min() / t_nuts),
                   "ess_per_model_run": float(ess_nuts.min() / runs_nuts),
                   "divergences": int(np.sum(np.asarray(divergent)))}

    # --- emcee: the same log density, every walker in one vmapped call --------------------
    batch = jax.jit(jax.vmap(logdensity))
    n_walkers = 32
    p0 = z_opt[None, :] + 0.3 * rng.standard_normal((n_walkers, dim)) @ root.T
    np.asarray(batch(jnp.asarray(p0)))  # compile

    def logp(z):
        v = np.asarray(batch(jnp.asarray(z)))
        return np.where(np.isfinite(v), v, -np.inf)

    sampler = emcee.EnsembleSampler(n_walkers, dim, logp, vectorize=True)
    t0 = time.perf_counter()
    sampler.run_mcmc(p0, args.steps, progress=False)
    t_emcee = time.perf_counter() - t0
    burn = args.steps // 3
    chain = sampler.get_chain(discard=burn)  # steps x walkers x dim
    tau = emcee.autocorr.integrated_time(chain, quiet=True)
    ess_emcee = chain.shape[0] * chain.shape[1] / tau[:k]
    runs_emcee = n_walkers * args.steps
    emcee_phys = np.asarray(jax.vmap(space.to_phys_vector)(jnp.asarray(chain.reshape(-1, dim)[:, :k])))
    out["emcee"] = {"seconds": t_emcee, "model_runs": runs_emcee, "walkers": n_walkers, "steps": args.steps,
                    "min_ess": float(ess_emcee.min()), "ess_per_second": float(ess_emcee.min() / t_emcee),
                    "ess_per_model_run": float(ess_emcee.min() / runs_emcee),
                    "acceptance": float(np.mean(sampler.acceptance_fraction))}

    sd = nuts_phys.std(axis=0)
    stats = {name: np.array([f(x[:, i]) for x in (nuts_phys, emcee_phys)
                             for f in (np.mean, lambda a: np.quantile(a, 0.05), lambda a: np.quantile(a, 0.95))])
             for i, name in enumerate(space.names)}
    out["agreement_in_sd"] = {name: float(np.max(np.abs(v[:3] - v[3:])) / sd[i])
                              for i, (name, v) in enumerate(stats.items())}
    out["nuts_over_emcee_ess_per_second"] = out["nuts"]["ess_per_second"] / out["emcee"]["ess_per_second"]
    print(json.dumps(out))
    path = Path(args.output)
    doc = json.loads(path.read_text()) if path.exists() else {}
    doc["samplers"] = out
    path.write_text(json.dumps(doc, indent=2))
    return out


if __name__ == "__main__":
    main()
