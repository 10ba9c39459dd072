"""Hypoplasticity (von Wolffersdorff, with Bauer's compression law) and the intergranular
strain (Niemunis & Herle), checked against what the equations must do: the published
tensor form written independently here, Bauer's isotropic compression, homogeneity,
the limit states, and the intergranular strain's reversal stiffnesses. The driver's
Newton solve of the mixed rows is checked on every preset."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import granjax as gj

LAW, IGS = gj.Hypoplastic(), gj.HypoplasticIGS()
P = LAW.default_params()
PI = IGS.default_params()
KFS = dict(phi_c=33.1, hs=4.0e6, n=0.27, ed0=0.677, ec0=1.054, ei0=1.212, alpha=0.14, beta=2.5)
M_C = 6 * np.sin(np.deg2rad(33.1)) / (3 - np.sin(np.deg2rad(33.1)))  # triaxial compression


def von_wolffersdorff(T, D, e, p):
    """The published law, tension positive, full tensors: T' = f_b f_e / tr(T^2) [F^2 D
    + a^2 T tr(T D) + f_d a F (T + T*) |D|] with T the stress ratio T/tr T."""
    phi = np.deg2rad(p["phi_c"])
    tr = np.trace(T)
    Th = T / tr
    Ts = Th - np.eye(3) / 3
    tpsi = np.sqrt(3) * np.linalg.norm(Ts)
    c3 = -np.sqrt(6) * np.trace(Ts @ Ts @ Ts) / np.trace(Ts @ Ts) ** 1.5 if tpsi > 0 else 0.0
    F = np.sqrt(tpsi ** 2 / 8 + (2 - tpsi ** 2) / (2 + np.sqrt(2) * tpsi * c3)) - tpsi / (2 * np.sqrt(2))
    a = np.sqrt(3) * (3 - np.sin(phi)) / (2 * np.sqrt(2) * np.sin(phi))
    s = np.exp(-(-tr / p["hs"]) ** p["n"])
    ei, ec, ed = p["ei0"] * s, p["ec0"] * s, p["ed0"] * s
    fd = ((e - ed) / (ec - ed)) ** p["alpha"]
    fe = (ec / e) ** p["beta"]
    fb = (p["hs"] / p["n"] * (p["ei0"] / p["ec0"]) ** p["beta"] * (1 + ei) / ei * (-tr / p["hs"]) ** (1 - p["n"])
          / (3 + a * a - a * np.sqrt(3) * ((p["ei0"] - p["ed0"]) / (p["ec0"] - p["ed0"])) ** p["alpha"]))
    return fb * fe / np.trace(Th @ Th) * (F * F * D + a * a * Th * np.trace(Th @ D) + fd * a * F * (Th + Ts)
                                          * np.linalg.norm(D))


def _rate(law, params, sig, e, d, x=None):
    return np.asarray(law.stress_rate(params, jnp.asarray(sig, float), 1.0 + e, x, jnp.asarray(d, float)))


STATES = [((100, 100, 100), 0.95), ((100, 100, 100), 0.80), ((100, 100, 100), 0.66),  # loose, medium, dense
          ((250, 100, 100), 0.75), ((80, 120, 120), 0.90), ((300, 200, 100), 0.72)]  # compression, extension, true


def test_defaults_are_the_published_karlsruhe_fine_sand_set():
    assert {k: float(v) for k, v in P.items()} == KFS
    assert {k: float(PI[k]) for k in ("R", "m_R", "m_T", "beta_R", "chi")} == dict(R=1e-4, m_R=2.2, m_T=1.1,
                                                                                   beta_R=0.1, chi=5.5)


@pytest.mark.parametrize("sig,e", STATES)
def test_the_rate_is_the_published_tensor_law_in_granjax_convention(sig, e):
    """sigma = -T, deps = -D: the principal components of the published law."""
    rng = np.random.default_rng(1)
    for d in [np.ones(3), np.array([1.0, -0.5, -0.5]), -np.array([1.0, -0.5, -0.5])] + list(rng.normal(size=(4, 3))):
        ref = -np.diag(von_wolffersdorff(-np.diag(np.asarray(sig, float)), -np.diag(d), e, KFS))
        np.testing.assert_allclose(_rate(LAW, P, sig, e, d), ref, rtol=1e-12, atol=1e-9 * np.abs(ref).max())


def test_isotropic_compression_of_the_loosest_state_is_bauers_law():
    """At e = e_i(p), dp/depsv = (1 + e_i) / (e_i n) (hs / 3) (3 p / hs)^(1 - n): the
    compression curve is e_i(p) itself."""
    for p in (10.0, 100.0, 1000.0):
        ei, _, _ = (float(a) for a in gj.limit_void_ratios(P, p))
        ds = _rate(LAW, P, [p] * 3, ei, np.ones(3) / 3)
        K = (1 + ei) / (ei * KFS["n"]) * (KFS["hs"] / 3) * (3 * p / KFS["hs"]) ** (1 - KFS["n"])
        np.testing.assert_allclose(ds, K, rtol=1e-12)


def test_the_rate_is_positively_homogeneous_of_degree_one():
    rng = np.random.default_rng(2)
    for sig, e in STATES:
        for d in rng.normal(size=(3, 3)):
            for lam in (1e-6, 0.3, 7.0):
                np.testing.assert_allclose(_rate(LAW, P, sig, e, lam * d), lam * _rate(LAW, P, sig, e, d),
                                           rtol=1e-12, atol=1e-12)
                h = PI["R"] * np.array([0.8, -0.3, 0.1])
                np.testing.assert_allclose(_rate(IGS, PI, sig, e, lam * d, h), lam * _rate(IGS, PI, sig, e, d, h),
                                           rtol=1e-12, atol=1e-12)


def test_a_state_outside_the_limit_void_ratios_is_refused():
    ei, _, ed = (float(a) for a in gj.limit_void_ratios(P, 100.0))
    prog = gj.program(gj.drained_triaxial(1e-3, "eps1 >= 0.01"))
    for e in (ei + 0.01, ed - 0.01):
        with pytest.raises(ValueError, match=r"outside the hypoplastic limits"):
            gj.simulate(LAW, P, prog, gj.initial_state(p=100.0, e=e))
    with pytest.raises(ValueError, match="ed0 < ec0 < ei0"):
        LAW.check_param_values(dict(P, ec0=1.3))


def test_intergranular_strain_reversal_and_turn_stiffnesses():
    """Fully mobilised (rho = 1): loading along h is the hypoplastic law, a 180 degree
    reversal m_R times its linear part, a 90 degree turn m_T times; h = 0: m_R."""
    sig, e = np.array([200.0, 100.0, 100.0]), 0.75
    L, N = (np.asarray(a) for a in LAW.linear_and_nonlinear(P, jnp.asarray(sig), 1 + e))
    h_hat = np.array([1.0, -0.5, -0.5]) / np.linalg.norm([1.0, -0.5, -0.5])
    h = PI["R"] * h_hat
    np.testing.assert_allclose(_rate(IGS, PI, sig, e, h_hat, h), L @ h_hat + N, rtol=1e-12)
    np.testing.assert_allclose(_rate(IGS, PI, sig, e, -h_hat, h), PI["m_R"] * L @ -h_hat, rtol=1e-12)
    turn = np.array([1.0, 1.0, 1.0]) / np.sqrt(3)  # orthogonal to h_hat
    np.testing.assert_allclose(_rate(IGS, PI, sig, e, turn, h), PI["m_T"] * L @ turn, rtol=1e-12)
    np.testing.assert_allclose(_rate(IGS, PI, sig, e, turn, np.zeros(3)), PI["m_R"] * L @ turn, rtol=1e-12)


def _run(law, params, prog, p=100.0, e=0.80, x=None, options=None):
    s0 = gj.initial_state(p=p, e=e)
    if x is not None:
        s0 = gj.MaterialState(sigma=s0.sigma, eps=s0.eps, v=s0.v, x=jnp.asarray(x))
    return gj.check(gj.simulate(law, params, prog, s0, options or gj.Options()), prog)


PRESETS = {
    "drained_triaxial": gj.drained_triaxial(1e-3, "eps1 >= 0.05"),
    "drained_extension": gj.drained_extension(1e-3, "eps1 <= -0.02"),
    "constant_p": gj.constant_p(1e-3, "eps1 >= 0.05"),
    "true_triaxial": gj.true_triaxial(0.5, 1e-3, "eps1 >= 0.03"),
    "proportional": gj.proportional(0.5, 1.0, "sig1 >= 400"),
    "oedometric": gj.oedometric(1.0, "sig1 >= 800"),
    "isotropic": gj.isotropic(1.0, "p >= 400"),
    "undrained": gj.undrained(1e-3, "eps1 >= 0.05"),
}


@pytest.mark.parametrize("name", list(PRESETS))
def test_every_presets_rows_hold_at_every_saved_point(name):
    stage = PRESETS[name]
    tr = _run(LAW, P, gj.program(stage))
    valid = np.asarray(tr.valid)
    sig, eps, t = np.asarray(tr.sigma)[valid], np.asarray(tr.eps)[valid], np.asarray(tr.t)[valid]
    lhs = (sig - sig[0]) @ np.asarray(stage.S).T + (eps - eps[0]) @ np.asarray(stage.E).T
    np.testing.assert_allclose(lhs, np.outer(t - t[0], np.asarray(stage.b)), atol=1e-9 * np.abs(sig).max())
    assert bool(tr.ok())


def test_limit_states_critical_ratio_density_and_rate_independence():
    """Drained shearing of a loose and a dense sample ends at the critical ratio of
    phi_c with e -> e_c(p); the dense one peaks higher and dilates; doubling the rate
    changes nothing (rate independence); undrained shearing reaches the ratio too."""
    prog = gj.program(gj.drained_triaxial(1e-3, "eps1 >= 2.0"))  # logarithmic strain: the limit is slow
    loose, dense = _run(LAW, P, prog, e=1.05).columns(), _run(LAW, P, prog, e=0.70).columns()
    for c in (loose, dense):
        assert abs(c["eta"][-1] / M_C - 1) < 0.005
        ec = float(gj.limit_void_ratios(P, c["p"][-1])[1])
        assert abs(c["e"][-1] / ec - 1) < 0.01
    assert dense["eta"].max() > loose["eta"].max() + 0.2
    assert dense["epsv"][-1] < -0.02 < 0.0 < loose["epsv"][-1]
    fast = _run(LAW, P, gj.program(gj.drained_triaxial(2e-3, "eps1 >= 2.0")), e=0.70).columns()
    np.testing.assert_allclose(np.interp(dense["eps1"], fast["eps1"], fast["q"]), dense["q"], rtol=1e-5, atol=1e-3)
    und = _run(LAW, P, gj.program(gj.undrained(1e-3, "eps1 >= 0.6")), e=0.85).columns()
    gap = np.abs(und["eta"] / M_C - 1)
    assert gap[-1] < 0.01 and gap[-1] < 0.5 * gap[np.searchsorted(und["eps1"], 0.2)]
    assert np.all(np.abs(und["epsv"]) < 1e-10)


def test_isotropic_and_proportional_compression_approach_their_limit_lines():
    """A loose sample compressed isotropically approaches e_i(p) from below, the gap
    shrinking all the way (never crossing); compression at a fixed ratio s3/s1 = 0.5
    approaches a line of its own, denser than e_i(p)."""
    def ratio(prog):
        c = _run(LAW, P, prog, p=10.0, e=1.05).columns()
        return c["e"] / np.array([float(gj.limit_void_ratios(P, p)[0]) for p in c["p"]])

    iso = ratio(gj.program(gj.isotropic(10.0, "p >= 20000")))
    assert np.all(np.diff(iso) > -1e-12) and np.all(iso < 1.0)
    assert 1.0 - iso[-1] < 0.6 * (1.0 - iso[0])
    prop = ratio(gj.program(gj.proportional(0.5, 10.0, "sig1 >= 30000")))
    assert np.all(np.diff(prop) > -1e-12) and prop[-1] < iso[-1]


def test_small_cycles_accumulate_far_less_with_intergranular_strain():
    """The cycles of examples/hypoplastic_cycles_igs.toml (drained, +-0.05 % axial strain,
    the intergranular strain mobilised by the isotropic consolidation): the sample
    compacts far less than with the bare hypoplastic law (the stiffness factors
    themselves are checked on the rate, above)."""
    from pathlib import Path

    cfg = gj.load_program(Path(__file__).resolve().parents[1] / "examples" / "hypoplastic_cycles_igs.toml")
    assert cfg.law.name == "hypoplastic_igs" and np.allclose(cfg.state0.x, PI["R"] * np.ones(3) / np.sqrt(3))
    igs = gj.check(gj.simulate(cfg.law, cfg.params, cfg.program, cfg.state0, cfg.options), cfg.program).columns()
    s0 = gj.MaterialState(sigma=cfg.state0.sigma, eps=cfg.state0.eps, v=cfg.state0.v, x=None)
    bare = gj.check(gj.simulate(LAW, P, cfg.program, s0, cfg.options), cfg.program).columns()
    assert bare["epsv"][-1] > 0 and igs["epsv"][-1] < 0.3 * bare["epsv"][-1]


@pytest.mark.parametrize("stage", [gj.drained_triaxial(1e-3, "eps1 >= 0.03"), gj.undrained(1e-3, "eps1 >= 0.02"),
                                   gj.oedometric(1.0, "sig1 >= 400")], ids=["drained", "undrained", "oedometric"])
def test_jacfwd_in_every_parameter_matches_central_differences(stage):
    names = tuple(KFS)
    prog = gj.program(stage)
    tight = gj.Options(rtol=1e-11, atol=1e-11, adjoint="forward")

    def out(theta):
        tr = gj.simulate(LAW, dict(zip(names, theta)), prog, gj.initial_state(p=100.0, e=0.80), tight)
        return jnp.stack([tr.final("q"), tr.final("p"), tr.final("e"), tr.final("eps1")])

    theta = jnp.asarray([KFS[k] for k in names])
    assert bool(gj.simulate(LAW, dict(zip(names, theta)), prog, gj.initial_state(p=100.0, e=0.80), tight).ok())
    J = np.asarray(jax.jacfwd(out)(theta))
    for i in range(len(names)):
        h = 1e-5 * abs(float(theta[i]))
        fd = (np.asarray(out(theta.at[i].add(h))) - np.asarray(out(theta.at[i].add(-h)))) / (2 * h)
        scale = np.abs(fd) + 1e-6 * np.abs(np.asarray(out(theta))) / abs(float(theta[i]))
        assert np.all(np.abs(J[:, i] - fd) <= 1e-4 * scale + 1e-9), (names[i], J[:, i], fd)


def test_reverse_mode_equals_forward_mode_through_the_newton_solve():
    prog = gj.program(gj.undrained(1e-3, "eps1 >= 0.02"))

    def q_end(params, options):
        return gj.simulate(LAW, params, prog, gj.initial_state(p=100.0, e=0.85), options).final("q")

    g = jax.grad(lambda p: q_end(p, gj.Options(rtol=1e-10, atol=1e-10)))(P)
    f = jax.jacfwd(lambda p: q_end(p, gj.Options(rtol=1e-10, atol=1e-10, adjoint="forward")))(P)
    for k in P:
        assert abs(float(g[k]) - float(f[k])) <= 1e-6 * abs(float(f[k])) + 1e-9, (k, g[k], f[k])


def test_a_sweep_over_the_void_ratio_equals_single_runs():
    """The sweep's vmapped evaluation of a rate law (Newton per lane) equals one run per
    design row."""
    prog = gj.program(gj.drained_triaxial(1e-3, "eps1 >= 0.05"))
    sweep = gj.make_sweep(LAW, P, prog, {"p": 100.0, "e": 0.80}, ["initial.e", "phi_c"], ["peak_q", 'final(column="epsv")'])
    x = np.array([[0.72, 33.1], [0.85, 30.0], [0.95, 36.0]])
    q, status = gj.evaluate_sweep(sweep, x, chunk=3)
    assert np.all(status == 0)
    for row, got in zip(x, q):
        c = _run(LAW, dict(P, phi_c=row[1]), prog, e=row[0]).columns()
        np.testing.assert_allclose(got, [c["q"].max(), c["epsv"][-1]], rtol=1e-6, atol=1e-9)


def _newton_only(law):
    """``law`` solved by the driver's Newton iteration (its closed form withheld)."""
    cls = type(law)
    sub = type(f"{cls.__name__}Newton", (cls,), {"rate_form": lambda self, prepared: None,
                                                  "__module__": __name__})
    return sub()


def _mixed_cases(law, params, rng, n):
    """Random states (``x`` mobilised in a random direction for the intergranular law)
    under each preset's rows and random rates."""
    for _ in range(n):
        sig = jnp.asarray(rng.uniform(50.0, 400.0, 3))
        e = float(rng.uniform(0.70, 0.95))
        x = None
        if law.name == "hypoplastic_igs":
            x = jnp.asarray(rng.normal(size=3) * params["R"] * rng.uniform(0.0, 1.0) / np.sqrt(3))
        stage = list(PRESETS.values())[rng.integers(len(PRESETS))]
        yield sig, 1.0 + e, x, stage.S, stage.E, jnp.asarray(rng.normal(size=3))


@pytest.mark.parametrize("law,params", [(LAW, P), (IGS, PI)], ids=["hypoplastic", "igs"])
def test_the_closed_form_solve_of_the_rows_is_newtons_solution(law, params):
    """The rows solved in closed form (``rate_form``) hold with the law's own rate to
    round-off, equal Newton's solution, report its determinant, and run no loop."""
    from granjax.laws import newton_rate_response

    rng = np.random.default_rng(5)
    solved = 0
    for sig, v, x, S, E, b in _mixed_cases(law, params, rng, 60):
        red = law.row_reduction(params, S, E, sig, v, x)
        dsig, deps, _, ok, det = law.row_response(params, red, b, sig, v, x)
        prepared = law.prepare(params, sig, v, x)
        n_dsig, n_deps, _, n_ok, n_det = newton_rate_response(law, red, prepared, b)
        assert int(ok) == int(n_ok)  # both find the solution, or neither (no increment satisfies the rows)
        if not int(ok):
            continue
        solved += 1
        size = float(jnp.abs(S @ dsig).max() + jnp.abs(E @ deps).max())
        np.testing.assert_allclose(S @ dsig + E @ deps, b, atol=1e-11 * size)
        np.testing.assert_allclose(dsig, law.rate(prepared, deps), atol=1e-11 * float(jnp.abs(dsig).max()))
        np.testing.assert_allclose(law.rate_form(prepared)(deps), law.rate(prepared, deps), rtol=1e-12,
                                   atol=1e-12 * float(jnp.abs(dsig).max()))
        np.testing.assert_allclose(deps, n_deps, atol=1e-9 * float(jnp.abs(n_deps).max()))
        np.testing.assert_allclose(dsig, n_dsig, atol=1e-9 * float(jnp.abs(n_dsig).max()))
        np.testing.assert_allclose(det, n_det, rtol=1e-7, atol=1e-12)
    assert solved >= 50
    sig, v, x, S, E, b = next(_mixed_cases(law, params, rng, 1))
    red = law.row_reduction(params, S, E, sig, v, x)
    jaxpr = jax.make_jaxpr(lambda b: law.row_response(params, red, b, sig, v, x))(b)
    assert "while" not in str(jaxpr)


def test_the_closed_form_rate_at_rest_and_without_a_solution():
    """A zero rate gives zero increments with finite derivatives; rows with no
    nonnegative root of the quadratic (a strain increment no stress increment of the law
    reaches) report no solution."""
    from granjax.laws import NormRate, reduce_rows
    from granjax.laws._rate_solve import norm_rate_increments

    sig, v = jnp.array([150.0, 100.0, 100.0]), 1.8
    stage = PRESETS["drained_extension"]
    red = LAW.row_reduction(P, stage.S, stage.E, sig, v, None)
    out = lambda b: LAW.row_response(P, red, b, sig, v, None)[1]  # noqa: E731
    assert np.all(np.asarray(out(jnp.zeros(3))) == 0.0)
    assert np.all(np.isfinite(np.asarray(jax.jacfwd(out)(jnp.zeros(3)))))
    # dsig = deps + 2 (0, 1, 1) |deps| with deps1 imposed and dsig2 = dsig3 = 0: deps2 = deps3
    # = -2 s, so s = |deps| needs s^2 = deps1^2 + 8 s^2, which no s satisfies
    red = reduce_rows(jnp.diag(jnp.array([0.0, 1.0, 1.0])), jnp.diag(jnp.array([1.0, 0.0, 0.0])), 1.0)
    form = NormRate(L=jnp.eye(3), N=jnp.array([0.0, 2.0, 2.0]))
    _, ok, _ = norm_rate_increments(red, form, jnp.array([-1.0, 0.0, 0.0]))
    assert not bool(ok)


def test_jacfwd_through_an_intergranular_reversal_matches_central_differences():
    """Derivatives of the closed-form piecewise solve: a drained load and reversal from a
    half-mobilised intergranular strain (the loading side of the plane, the reversal's,
    then the loading side again as h turns), in the intergranular parameters and phi_c.
    (From a fully mobilised h, |h| stays at R to round-off, where rho's clip at 1 makes
    the outputs noisy at 1e-8: central differences would measure that noise. The path
    passes close to h = 0 on the reversal, where h's direction turns fast: the
    tolerances are tight so that central differences resolve it.)"""
    names = ("phi_c", "R", "m_R", "m_T", "beta_R", "chi")
    prog = gj.program(gj.drained_triaxial(1e-3, "eps1 >= 3e-4"), gj.drained_triaxial(-1e-3, "eps1 <= -3e-4"))
    tight = gj.Options(rtol=1e-13, atol=1e-14, adjoint="forward")
    s0 = gj.initial_state(p=100.0, e=0.80)
    s0 = gj.MaterialState(sigma=s0.sigma, eps=s0.eps, v=s0.v,
                          x=0.5 * jnp.asarray(IGS.mobilised(PI, [1.0, 1.0, 1.0])))

    def out(theta):
        tr = gj.simulate(IGS, dict(PI, **dict(zip(names, theta))), prog, s0, tight)
        return jnp.stack([tr.final("q"), tr.final("p"), tr.final("e")])

    theta = jnp.asarray([float(PI[k]) for k in names])
    assert bool(gj.simulate(IGS, PI, prog, s0, tight).ok())
    J = np.asarray(jax.jacfwd(out)(theta))
    for i in range(len(names)):
        h = 1e-4 * abs(float(theta[i]))
        fd = (np.asarray(out(theta.at[i].add(h))) - np.asarray(out(theta.at[i].add(-h)))) / (2 * h)
        # the differences' own error: the outputs' integration error (about 1e-10 of them
        # at these tolerances) over the step
        noise = 1e-10 * np.abs(np.asarray(out(theta))) / h
        assert np.all(np.abs(J[:, i] - fd) <= 2e-3 * np.abs(fd) + noise), (names[i], J[:, i], fd)


def test_a_user_rate_law_naming_its_form_runs_as_its_newton_solve():
    """docs/api.md's example rate law: with ``rate_form`` (closed form) and without it
    (Newton), the same paths."""
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "api.md").read_text()
    code = next(block for block in re.findall(r"```python\n(.*?)```", text, re.S) if "class Hypoelastic" in block)
    scope = {}
    exec(code, scope)
    closed = scope["Hypoelastic"]()
    newton = _newton_only(closed)
    params = closed.default_params()
    for stage in (PRESETS["drained_triaxial"], PRESETS["oedometric"], PRESETS["undrained"]):
        prog = gj.program(stage)
        a, b = (gj.simulate(law, params, prog, gj.initial_state(p=100.0, e=0.8), gj.Options(rtol=1e-9, atol=1e-10))
                for law in (closed, newton))
        assert np.array_equal(a.status, b.status)
        np.testing.assert_allclose(a.sigma, b.sigma, rtol=1e-7, atol=1e-7)
        np.testing.assert_allclose(a.eps, b.eps, rtol=1e-7, atol=1e-10)


def test_a_rate_form_of_another_kind_is_refused_by_name():
    law = type("OddForm", (gj.Hypoplastic,), {"rate_form": lambda self, prepared: prepared, "__module__": __name__})()
    with pytest.raises(TypeError, match=r"rate_form returned a tuple; expected a granjax.NormRate"):
        gj.simulate(law, P, gj.program(PRESETS["drained_triaxial"]), gj.initial_state(p=100.0, e=0.8))
