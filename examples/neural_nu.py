"""A neural nu-law, trained with optax in your own loop against KFS drained tests.

    python examples/neural_nu.py [--steps 150] [-o neural-nu]     (reads GRANJAX_KFS_DIR)

The pseudo-Poisson ratio is a small equinox MLP of the stress ratio ``r = s1/s3``,
constrained by construction (not by a penalty):

    nu(r) = 1/2 * (r / r*) * exp(h(ln r) - h(ln r*)),   r* = 1 + M,

with ``h`` a monotone (non-decreasing) network: positive weights (softplus) and tanh
units. So ``nu`` increases with ``r`` and is exactly ``1/2`` at the characteristic state
``r*`` whatever the weights; ``h = const`` is Rowe's law ``nu = r / (2 (1 + M))``.

The workflow is the research-API one: the law is an ordinary equinox Module whose
network weights are arrays, ``granjax.residuals`` is the calibration loss as a pure
JAX function of the law, and ``eqx.filter_value_and_grad`` differentiates it through
every simulation (reverse mode, diffrax's checkpointed adjoint) with respect to the
weights only. The other parameters (stiffness, M) come from a Rowe calibration of the
training tests; the network then learns what Rowe misses, and both are compared on
tests held back from training.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

import granjax as gj


class MonotoneMLP(eqx.Module):
    """``h(x) = sum_j softplus(a_j) tanh(softplus(w_j) x + b_j)``: non-decreasing in ``x``."""

    w: jax.Array
    b: jax.Array
    a: jax.Array

    def __init__(self, width=8, *, key, scale=1.0):
        k1, k2, k3 = jax.random.split(key, 3)
        self.w = scale * jax.random.normal(k1, (width,))
        self.b = scale * jax.random.normal(k2, (width,))
        self.a = scale * jax.random.normal(k3, (width,)) - 1.0

    def __call__(self, x):
        return jnp.sum(jax.nn.softplus(self.a) * jnp.tanh(jax.nn.softplus(self.w) * x + self.b))


class NeuralNu(gj.AbstractNuLaw):
    """``nu = 1/2 (r/r*) exp(h(ln r) - h(ln r*))`` with a monotone network ``h``."""

    net: MonotoneMLP

    def parameter_names(self):
        return ("M",)

    def nu(self, params, sigma):
        r = sigma[0] / sigma[2]
        r_star = 1.0 + params["M"]
        return 0.5 * (r / r_star) * jnp.exp(self.net(jnp.log(r)) - self.net(jnp.log(r_star)))

    def characteristic_ratio(self, params):
        return 1.0 + params["M"]


def law_with(net):
    return gj.EvesqueIsotropic(nu_law=NeuralNu(net))


OPTIONS = gj.Options(rtol=1e-6, atol=1e-8, n_save=101, adjoint="reverse")


def loss(net, params, groups):
    r = gj.residuals(law_with(net), params, groups, OPTIONS)
    return jnp.sum(r**2)


def train(net, params, groups, steps=150, lr=0.1, log=print):
    """Adam on the network weights only (``params`` stay fixed); returns the trained
    network and the loss history."""
    opt = optax.adam(lr)
    state = opt.init(eqx.filter(net, eqx.is_array))
    value_and_grad = eqx.filter_jit(eqx.filter_value_and_grad(loss))

    @eqx.filter_jit
    def update(net, state, grads):
        updates, state = opt.update(grads, state, eqx.filter(net, eqx.is_array))
        return eqx.apply_updates(net, updates), state

    history = []
    best = (np.inf, net)
    for k in range(steps):
        value, grads = value_and_grad(net, params, groups)
        value = float(value)
        history.append(value)
        if value < best[0]:
            best = (value, net)
        if log and (k % 10 == 0 or k == steps - 1):
            log(f"step {k:4d}  loss {value:.6g}")
        net, state = update(net, state, grads)
    return best[1], history


def held_back(law, params, groups, options=OPTIONS):
    return float(jnp.sum(gj.residuals(law, params, groups, options) ** 2))


def split(tests, held=("TMD3", "TMD8")):
    train_ = [t for t in tests if t.id not in held]
    test_ = [t for t in tests if t.id in held]
    return train_, test_


def run(tests, held, steps=150, n_points=30, seed=0, out=None, params=None, log=print):
    """Fit Rowe on the training tests (unless ``params`` are given), train the network
    from a random start with those parameters, and score Rowe, the untrained and the
    trained network on the held-back tests."""
    train_tests, test_tests = split(tests, held)
    if not train_tests or not test_tests:
        raise ValueError(f"need training and held-back tests; got {[t.id for t in tests]} with held = {held}")
    qw = {"epsv": 0.3}
    rowe = gj.EvesqueIsotropic()
    if params is None:
        params = gj.fit(rowe, train_tests, n_points=n_points, quantity_weights=qw, log=None,
                        evaluate_tests=False).params
    params = {k: jnp.asarray(v, dtype=float) for k, v in params.items()}
    g_train = gj.prepare_tests(train_tests, n_points, quantity_weights=qw)
    g_test = gj.prepare_tests(test_tests, n_points, quantity_weights=qw)
    untrained = MonotoneMLP(key=jax.random.PRNGKey(seed))
    net, history = train(untrained, params, g_train, steps=steps, log=log)
    result = {
        "train": [t.id for t in train_tests], "held_back": [t.id for t in test_tests], "steps": steps,
        "rowe_params": {k: float(v) for k, v in params.items()},
        "train_loss": {"rowe": held_back(rowe, params, g_train), "untrained": history[0], "trained": min(history)},
        "held_back_loss": {"rowe": held_back(rowe, params, g_test),
                           "untrained": held_back(law_with(untrained), params, g_test),
                           "trained": held_back(law_with(net), params, g_test)},
        "history": history,
    }
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "neural_nu.json").write_text(json.dumps(result, indent=2))
        _plot(out / "neural_nu.png", net, untrained, params)
    return result, net


def _plot(path, net, untrained, params):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    r_star = 1.0 + float(params["M"])
    r = np.linspace(1.0, r_star * 1.15, 200)
    sig = lambda x: jnp.array([x, 1.0, 1.0])  # noqa: E731
    fig, ax = plt.subplots(figsize=(5, 4))
    for name, nl in (("Rowe", gj.Rowe()), ("untrained", NeuralNu(untrained)), ("trained", NeuralNu(net))):
        ax.plot(r, [float(nl.nu(params, sig(x))) for x in r], label=name)
    ax.axhline(0.5, color="k", lw=0.6)
    ax.axvline(r_star, color="k", lw=0.6, ls=":")
    ax.set_xlabel("r = s1/s3")
    ax.set_ylabel("nu")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=150)
    ap.add_argument("--held", default="TMD3,TMD8", help="comma-separated test ids held back from training")
    ap.add_argument("-o", "--output", default="neural-nu")
    args = ap.parse_args(argv)
    tests = gj.load_kfs("TMD")
    result, _ = run(tests, tuple(args.held.split(",")), steps=args.steps, out=args.output)
    for key in ("train_loss", "held_back_loss"):
        print(key, {k: round(v, 6) for k, v in result[key].items()})
    print(f"-> {args.output}/neural_nu.json, neural_nu.png")


if __name__ == "__main__":
    main()
