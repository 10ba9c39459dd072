"""The uncertainty of a fit sampled by NUTS (blackjax) on granjax's exact gradients.

The log posterior is the Laplace level's (:mod:`granjax.calibration._uncertainty`): the
relative errors of every fitted point, Gaussian with a noise level per kind and quantity,
and the prior from the fit bounds, in the fit's unbounded coordinates ``theta``. The noise
levels are sampled with the parameters (as ``log sigma``, with the scale-free prior
``p(sigma) ~ 1/sigma``), not held at their estimates. Its gradient is exact, through the
trajectories, in forward mode (one tangent per coordinate, as the fit's Jacobian).

Several chains run as one vmapped program, each started near the optimum (the Laplace
Gaussian's draws, shrunk), with the Laplace covariance (and ``1 / (2 n)`` for each
``log sigma``) as the inverse mass matrix; a warm-up adapts each chain's step size by
dual averaging to an acceptance rate of 0.8. R-hat and the effective sample sizes come
from blackjax's diagnostics; divergences are counted.
"""

from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np

from .._state import as_leaves
from ._residuals import jit_key, residuals
from ._uncertainty import laplace_gaussian, posterior, residual_blocks, summary

#: The acceptance rate the warm-up's dual averaging aims at.
TARGET_ACCEPTANCE = 0.8


def log_posterior(law, base, space, groups, options):
    """``(logdensity(z), blocks, z0 pieces)``: the log posterior of ``z = (theta, log
    sigma)``, ``sigma`` one noise level per block ``(kind, quantity)`` of ``groups``."""
    blocks, factor = residual_blocks(groups)
    keys = sorted(set(blocks))
    index = np.array([keys.index(b) for b in blocks], dtype=int)
    ok = np.isfinite(factor)
    counts = np.array([np.sum(ok & (index == j)) for j in range(len(keys))], dtype=float)
    factor_j, index_j, ok_j = jnp.asarray(np.where(ok, factor, 0.0)), jnp.asarray(index), jnp.asarray(ok)
    counts_j, bounded = jnp.asarray(counts), jnp.asarray(space.bounded)
    base = as_leaves({k: jnp.asarray(v, dtype=float) for k, v in base.items()})
    options = as_leaves(dataclasses.replace(options, adjoint="forward"))
    key_groups = jit_key(groups)
    k = len(space.names)

    def residual_vector(theta):
        return residuals(law, dict(base, **space.to_phys(theta)), key_groups, options)

    def parts(theta, log_sigma, r):
        e = jnp.where(ok_j, r * factor_j, 0.0)  # the relative errors
        ssq = jax.ops.segment_sum(e ** 2, index_j, num_segments=len(keys))
        loglik = jnp.sum(-counts_j * log_sigma - 0.5 * ssq * jnp.exp(-2.0 * log_sigma))
        s = jax.nn.sigmoid(theta)
        logprior = jnp.sum(jnp.where(bounded, jnp.log(s) + jnp.log1p(-s), 0.0))
        total = loglik + logprior
        return jnp.where(jnp.isfinite(total), total, -jnp.inf), e, ssq, s

    def value(z):
        return parts(z[:k], z[k:], residual_vector(z[:k]))[0]

    # its gradient from the residuals' Jacobian in forward mode (one tangent per fitted
    # parameter, as the fit's own Jacobian), the likelihood's and the prior's derivatives
    # written out: the sampler asks for a reverse-mode gradient, which this rule answers
    # without diffrax's reverse mode through the paths
    def value_and_gradient(z):
        theta, log_sigma = z[:k], z[k:]
        J, r = jax.jacfwd(lambda th: (lambda r_: (r_, r_))(residual_vector(th)), has_aux=True)(theta)
        v, e, ssq, s = parts(theta, log_sigma, r)
        w = jnp.exp(-2.0 * log_sigma)[index_j]
        Je = jnp.where(ok_j[:, None], J * factor_j[:, None], 0.0)
        d_theta = -(w * e) @ Je + jnp.where(bounded, 1.0 - 2.0 * s, 0.0)
        d_log_sigma = -counts_j + ssq * jnp.exp(-2.0 * log_sigma)
        return v, jnp.concatenate([d_theta, d_log_sigma])

    @jax.custom_vjp
    def logdensity(z):
        return value(z)

    def fwd(z):
        v, g = value_and_gradient(z)
        return v, g

    def bwd(g, ct):
        return (ct * g,)

    logdensity.defvjp(fwd, bwd)
    return logdensity, keys, counts


def mass_matrix_inverse(cov, counts):
    """The sampler's inverse mass matrix in ``z = (theta, log sigma)``: the Laplace
    covariance ``cov`` in ``theta``, and ``1 / (2 n)`` for each ``log sigma`` (its variance
    given ``n`` points of its block)."""
    k, m = cov.shape[0], len(counts)
    out = np.zeros((k + m, k + m))
    out[:k, :k] = cov
    out[k:, k:] = np.diag(1.0 / (2.0 * np.maximum(np.asarray(counts, dtype=float), 1.0)))
    return out


#: NUTS steps per compiled call: the chains run in chunks, so that a run reports its
#: progress and stops where its time budget is spent (one program for the warm-up and
#: the draws, whatever their lengths: a chunk's steps past the end are skipped).
CHUNK = 10


def _chains(logdensity, inverse_mass, z_init, seed, warmup, draws, seconds=None, log=None):
    """``(positions (chains, draws done, dim), integration steps, divergent, step sizes,
    the warm-up's integration steps, warm-up steps done)``: a gradient each integration
    step. The chains run in chunks of :data:`CHUNK` steps, with the keys the whole run
    would use (the same draws as one uninterrupted scan). ``seconds``: a time budget; the
    warm-up stops where it has used half of it (the step size then adapted so far), the
    draws where all of it is used, after two chunks at least."""
    import blackjax
    from blackjax.adaptation.step_size import dual_averaging_adaptation

    da_init, da_update, da_final = dual_averaging_adaptation(TARGET_ACCEPTANCE)

    def kernel(step_size):
        return blackjax.nuts(logdensity, step_size, inverse_mass, max_num_doublings=8)

    def chunk_step(carry, xs, warming):
        """One NUTS step of a chain: the warm-up's (``warming``: the step size adapted by
        dual averaging, which the step updates) or a draw's (the adapted size, held). One
        body for both, so that the warm-up and the draws are one compiled program."""
        key, active = xs
        state, da, held = carry

        def step(carry):
            state, da, held = carry
            state, info = kernel(jnp.where(warming, jnp.exp(da.log_step_size), held)).step(key, state)
            da = jax.tree_util.tree_map(lambda new, old: jnp.where(warming, new, old),
                                        da_update(da, info.acceptance_rate), da)
            return (state, da, held), (state.position, info.num_integration_steps.astype(jnp.int32),
                                       jnp.asarray(info.is_divergent, dtype=bool))

        def skip(carry):
            return carry, (carry[0].position, jnp.zeros((), dtype=jnp.int32), jnp.asarray(False))

        # ``active`` is the same for every chain (the step's index): a branch under vmap
        return jax.lax.cond(active, step, skip, carry)

    def init(z0):
        return kernel(0.5).init(z0), da_init(0.5), jnp.asarray(0.5, dtype=float)  # the held step size

    # ``warming`` is a leaf: the warm-up's chunks and the draws' run the same program
    run_chunk = jax.jit(jax.vmap(
        lambda carry, keys, active, warming: jax.lax.scan(lambda c, xs: chunk_step(c, xs, warming),
                                                          carry, (keys, active)),
        in_axes=(0, 0, None, None)))

    chain_keys = jax.random.split(jax.random.PRNGKey(seed), z_init.shape[0])
    halves = jax.vmap(jax.random.split)(chain_keys)
    warm_keys = np.asarray(jax.vmap(lambda k: jax.random.split(k, warmup))(halves[:, 0]))
    draw_keys = np.asarray(jax.vmap(lambda k: jax.random.split(k, draws))(halves[:, 1]))
    t0 = time.perf_counter()

    def run(warming, carry, keys, n, limit, what, at_least):
        """The warm-up's or the draws' ``n`` steps in chunks: the final carry, the chunks'
        outputs, the steps done."""
        outs, done, warming = [], 0, jnp.asarray(warming)
        while done < n:
            if limit is not None and done >= at_least and time.perf_counter() - t0 >= limit:
                break
            idx = np.arange(done, done + CHUNK)
            active = jnp.asarray(idx < n)
            k = jnp.asarray(keys[:, np.minimum(idx, n - 1)])
            carry, out = run_chunk(carry, k, active, warming)
            outs.append(jax.tree_util.tree_map(lambda a: np.asarray(a)[:, : max(0, min(CHUNK, n - done))], out))
            done = min(done + CHUNK, n)
            if log:
                log(f"  NUTS {what} {done}/{n} ({time.perf_counter() - t0:.0f} s)")
        return carry, outs, done

    carry = jax.jit(jax.vmap(init))(jnp.asarray(z_init))
    (state, da, _), warm_outs, warm_done = run(True, carry, warm_keys, warmup,
                                               None if seconds is None else 0.5 * seconds, "warm-up", CHUNK)
    step_size = jnp.asarray(jax.vmap(da_final)(da), dtype=float)  # as the carry holds it (not weak)
    _, outs, _ = run(False, (state, da, step_size), draw_keys, draws, seconds, "draws", 2 * CHUNK)
    pos, steps, divergent = (np.concatenate([o[i] for o in outs], axis=1) for i in range(3))
    warm_steps = (np.concatenate([o[1] for o in warm_outs], axis=1) if warm_outs
                  else np.zeros((z_init.shape[0], 0), dtype=int))
    return pos, steps, divergent, np.asarray(step_size), warm_steps, warm_done


def nuts(law, base, space, theta, r, J_theta, groups, fitted, predicted, options, samples=200, seed=0,
         chains=4, warmup=100, draws=1000, seconds=None, log=None):
    """The posterior of a fit at its optimum ``theta`` sampled by NUTS: ``chains`` chains
    of ``warmup`` adaptation steps and ``draws // chains`` draws each (fewer where the
    time budget ``seconds`` runs out: :func:`_chains`); ``samples`` of the
    draws (evenly spaced over the pooled chains) run over the ``fitted`` and ``predicted``
    tests for the bands and coverage, with the noise levels' posterior means.

    Returns:
        What :func:`~granjax.calibration._uncertainty.laplace` returns, with per parameter
        ``rhat`` and ``ess``, the sampled noise levels (``noise_posterior``), ``chains``,
        ``draws``, ``divergences``, ``step_sizes``, ``integration_steps`` (mean per draw)
        and ``laplace`` (the Gaussian's mean and sd per parameter, against which the
        report says where the two disagree).
    """
    from blackjax.diagnostics import effective_sample_size, potential_scale_reduction

    t0 = time.perf_counter()
    noise, cov, root = laplace_gaussian(space, theta, r, J_theta, groups)
    logdensity, keys, counts = log_posterior(law, base, space, groups, options)
    k = len(space.names)
    dim = k + len(keys)
    inverse_mass = mass_matrix_inverse(cov, counts)
    z_opt = np.concatenate([np.asarray(theta, dtype=float), np.log([noise[b] for b in keys])])
    rng = np.random.default_rng(seed)
    spread = np.linalg.cholesky(inverse_mass + 1e-300 * np.eye(dim))
    z_init = z_opt[None, :] + 0.3 * rng.standard_normal((chains, dim)) @ spread.T
    per_chain = max(draws // chains, 2)
    pos, steps, divergent, step_sizes, warm_steps, warm_done = _chains(
        logdensity, jnp.asarray(inverse_mass), jnp.asarray(z_init), seed, warmup, per_chain, seconds, log)
    pos = np.asarray(pos)
    ess = np.asarray(effective_sample_size(jnp.asarray(pos)))
    rhat = np.asarray(potential_scale_reduction(jnp.asarray(pos)))
    pooled = pos.reshape(-1, dim)
    phys_all = np.asarray(jax.vmap(space.to_phys_vector)(jnp.asarray(pooled[:, :k])))
    sigma = np.exp(pooled[:, k:])
    pick = np.unique(np.linspace(0, len(pooled) - 1, min(samples, len(pooled))).round().astype(int))
    noise_mean = {b: float(np.mean(sigma[:, j])) for j, b in enumerate(keys)}
    laplace_phys = np.asarray(jax.vmap(space.to_phys_vector)(jnp.asarray(
        np.asarray(theta)[None, :] + rng.standard_normal((4000, k)) @ root.T)))
    out = {"method": "nuts", "chains": chains, "draws": int(len(pooled)), "warmup": warm_done,
           "budget_s": seconds, "stopped_by_budget": bool(warm_done < warmup or pos.shape[1] < per_chain),
           "divergences": int(np.sum(np.asarray(divergent))), "step_sizes": np.asarray(step_sizes).tolist(),
           "integration_steps": float(np.mean(np.asarray(steps))),
           "gradients": int(np.sum(np.asarray(steps)) + np.sum(np.asarray(warm_steps))), "covariance_theta": cov.tolist(),
           "parameters": {name: {"rhat": float(rhat[i]), "ess": float(ess[i])} for i, name in enumerate(space.names)},
           "noise_posterior": {f"{kind} {q}": dict(summary(sigma[:, j]), rhat=float(rhat[k + j]), ess=float(ess[k + j]))
                               for j, (kind, q) in enumerate(keys)},
           "laplace": {name: {"mean": float(np.mean(laplace_phys[:, i])), "sd": float(np.std(laplace_phys[:, i]))}
                       for i, name in enumerate(space.names)}}
    done = posterior(out, law, base, space, phys_all[pick], noise_mean, fitted, predicted, options, rng, t0)
    # the summaries from every draw, not only those run for the bands
    for i, name in enumerate(space.names):
        done["parameters"][name].update(summary(phys_all[:, i]))
    done["samples"] = int(len(pick))
    return done
