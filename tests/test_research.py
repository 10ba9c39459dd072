"""Research API: a law in the user's own file through simulate, calibrate and sweep; the
calibration loss as a pure function; the neural nu-law example."""

import importlib.util
import sys
import warnings
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import granjax as gj
from granjax._cli import main
from _derivatives import central_differences, value_and_jacfwd

ROOT = Path(__file__).resolve().parents[1]

USER_LAW = '''
import equinox as eqx
import jax.numpy as jnp
import granjax as gj


class MyRowe(gj.AbstractNuLaw):
    """Rowe's nu written by a user: nu = s1 / (2 (1 + M) s3)."""

    def parameter_names(self):
        return ("M",)

    def nu(self, params, sigma):
        return sigma[0] / (2.0 * (1.0 + params["M"]) * sigma[2])

    def characteristic_ratio(self, params):
        return 1.0 + params["M"]


class MyLaw(gj.EvesqueIsotropic):
    """A whole law class in the user's file (here: Evesque's with the user's nu)."""

    nu_law: gj.AbstractNuLaw = MyRowe()


law = MyLaw()
'''


@pytest.fixture()
def user_file(tmp_path):
    f = tmp_path / "mylaw.py"
    f.write_text(USER_LAW)
    return f


def _load(path):
    """Import a file (a user's law file, an example) as a module."""
    spec = importlib.util.spec_from_file_location(path.stem, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[path.stem] = mod  # dataclasses (equinox Modules) look their module up there
    spec.loader.exec_module(mod)
    return mod


PROG_TOML = """
[law]
name = "{law}"
[law.params]
M = 2.2
[initial]
p = 100.0
e = 0.75
[[stages]]
preset = "drained_triaxial"
rate = 1.0e-3
until = "eps1 >= 0.05"
[[stages]]
preset = "undrained"
rate = 1.0e-3
until = "eps1 >= 0.1"
"""


def test_user_file_law_through_simulate_equals_builtin(user_file, tmp_path):
    outs = {}
    for name, law in (("builtin", "evesque"), ("user", f"{user_file}:law"), ("user_class", f"{user_file}:MyLaw")):
        cfg = tmp_path / f"{name}.toml"
        cfg.write_text(PROG_TOML.format(law=law))
        assert main(["simulate", str(cfg), "-o", str(tmp_path / f"{name}.csv")]) == 0
        outs[name] = gj.read_csv(tmp_path / f"{name}.csv")
    for name in ("user", "user_class"):
        for col in ("sig1", "sig3", "eps1", "epsv", "v", "branch"):
            np.testing.assert_allclose(outs[name][col], outs["builtin"][col], rtol=1e-12, atol=1e-12)


def test_user_law_gradients_match_finite_differences(user_file):
    law = _load(user_file).law
    P = law.default_params()
    prog = gj.program(gj.drained_triaxial(1e-3, "eps1 >= 0.05"))
    s0 = gj.initial_state(p=100.0, e=0.75)
    opts = gj.Options(rtol=1e-11, atol=1e-11, adjoint="forward")

    def f(theta):
        params = dict(P, M=theta[0], E_ref=theta[1])
        tr = gj.simulate(law, params, prog, s0, opts)
        return jnp.stack([tr.final("q"), tr.final("p"), tr.final("epsv")])

    th = jnp.array([2.2, 6.0e4])
    J = np.asarray(jax.jacfwd(f)(th))
    h = np.array([1e-5, 1e-1])
    fd = np.stack([(np.asarray(f(th.at[i].add(h[i]))) - np.asarray(f(th.at[i].add(-h[i])))) / (2 * h[i])
                   for i in range(2)], axis=1)
    np.testing.assert_allclose(J, fd, rtol=1e-5, atol=1e-9 * np.abs(fd).max())
    assert np.all(np.abs(J[:2]) > 1e-6)  # q and p do depend on M and E_ref


def test_user_law_in_calibration_and_sweep(user_file):
    from granjax.sweep._job import parse_sweep

    law = _load(user_file).law
    P = law.default_params()
    rng = np.random.default_rng(0)
    tests = []
    for i, (p0, e0) in enumerate(((80.0, 0.8), (200.0, 0.7))):
        c = gj.simulate(gj.EvesqueIsotropic(), dict(P, M=2.3), gj.program(gj.drained_triaxial(1e-3, "eps1 >= 0.1")),
                        gj.initial_state(p=p0, e=e0)).columns()
        tests.append(gj.LabTest(id=f"T{i}", kind="drained", p0=p0, e0=e0,
                                data={k: c[k] * (1 + 1e-3 * rng.standard_normal(len(c[k])) * (k == "q"))
                                      for k in ("eps1", "q", "epsv", "p", "e")}))
    groups = gj.prepare_tests(tests, 15)
    r_user = gj.residuals(law, dict(P, M=2.3), groups)
    r_builtin = gj.residuals(gj.EvesqueIsotropic(), dict(P, M=2.3), groups)
    np.testing.assert_allclose(r_user, r_builtin, rtol=1e-12, atol=1e-14)
    res = gj.fit(law, tests, free=["M"], n_points=15, log=None, evaluate_tests=False)  # the calibration entry point
    assert abs(res.params["M"] - 2.3) < 3 * res.se["M"] + 1e-3
    doc = {"law": {"name": f"{user_file}:law"}, "initial": {"p": 100.0, "e": 0.75},
           "stages": [{"preset": "drained_triaxial", "rate": 1e-3, "until": "eps1 >= 0.1"}],
           "sweep": {"design": "lhs", "n": 3, "quantities": ["peak_eta"], "local": False, "tornado": False,
                     "variables": {"M": {"dist": "uniform", "low": 1.8, "high": 2.6}}}}
    sweep, design, _ = parse_sweep(doc)
    q, _ = gj.evaluate_sweep(sweep, design.x, chunk=3)
    for x, val in zip(design.x[:, 0], q[:, 0]):
        tr = gj.simulate(gj.EvesqueIsotropic(), dict(P, M=x), gj.program(gj.drained_triaxial(1e-3, "eps1 >= 0.1")),
                         gj.initial_state(p=100.0, e=0.75), sweep.options)
        assert abs(float(jnp.max(jnp.where(tr.valid, tr.eta, -jnp.inf))) - val) < 1e-10


def test_residuals_are_differentiable_in_a_laws_own_arrays():
    """eqx.filter_grad through granjax.residuals with respect to arrays held by the law
    (here: a scaled Rowe nu-law), against central differences."""

    class ScaledRowe(gj.AbstractNuLaw):
        c: jax.Array

        def parameter_names(self):
            return ("M",)

        def nu(self, params, sigma):
            r = sigma[0] / sigma[2]
            return 0.5 * (r / (1 + params["M"])) ** self.c

    P = gj.EvesqueIsotropic().default_params()
    c = gj.simulate(gj.EvesqueIsotropic(), P, gj.program(gj.drained_triaxial(1e-3, "eps1 >= 0.05")),
                    gj.initial_state(p=100.0, e=0.75)).columns()
    tests = [gj.LabTest(id="A", kind="drained", p0=100.0, e0=0.75, data={k: c[k] for k in ("eps1", "q", "epsv", "p", "e")})]
    groups = gj.prepare_tests(tests, 10)
    opts = gj.Options(rtol=1e-11, atol=1e-11, adjoint="reverse")

    def loss(law):
        return jnp.sum(gj.residuals(law, P, groups, opts) ** 2)

    law = gj.EvesqueIsotropic(nu_law=ScaledRowe(c=jnp.asarray(1.2)))
    g = eqx.filter_grad(loss)(law).nu_law.c
    h = 1e-5
    fd = (loss(gj.EvesqueIsotropic(nu_law=ScaledRowe(c=jnp.asarray(1.2 + h))))
          - loss(gj.EvesqueIsotropic(nu_law=ScaledRowe(c=jnp.asarray(1.2 - h))))) / (2 * h)
    assert abs(float(g) - float(fd)) < 1e-5 * abs(float(fd))


@pytest.mark.slow
def test_neural_nu_example_beats_an_untrained_network(kfs):
    nn = _load(ROOT / "examples" / "neural_nu.py")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", gj.DataWarning)
        tests = [t for t in gj.read_kfs_dir(kfs / "TMD") if t.id in ("TMD1", "TMD5", "TMD9", "TMD12", "TMD3", "TMD8")]
    # fixed parameters: the Rowe fit of the 14 training tests (python examples/neural_nu.py)
    params = dict(gj.EvesqueIsotropic().default_params(), M=2.299314, E_ref=21973.64, n=0.877731, Gamma=1.971226,
                  lam=0.032700, k_p=3.303537)
    res, net = nn.run(tests, ("TMD3", "TMD8"), steps=20, n_points=12, params=params, log=None)
    print(res["train_loss"], res["held_back_loss"])
    assert res["train_loss"]["trained"] < res["train_loss"]["untrained"] - 1e-4
    assert res["held_back_loss"]["trained"] < res["held_back_loss"]["untrained"]
    # the constraints hold for any weights: nu = 1/2 at r* and nu increasing in r
    nl = nn.NeuralNu(net)
    r_star = 1 + params["M"]
    assert abs(float(nl.nu(params, jnp.array([r_star, 1.0, 1.0]))) - 0.5) < 1e-14
    nus = np.array([float(nl.nu(params, jnp.array([r, 1.0, 1.0]))) for r in np.linspace(1.0, 4.0, 60)])
    assert np.all(np.diff(nus) > 0)


# --- strain-induced anisotropy ------------------------------------------------------------

INDUCED = gj.EvesqueInducedAnisotropy()
LOOSE = dict(INDUCED.default_params(), delta_inf=0.7, xi0=0.001, k_delta=3.0)


def test_induced_anisotropy_leaves_drained_tests_unchanged():
    iso = gj.EvesqueIsotropic()
    prog = gj.program(gj.drained_triaxial(1e-3, "eps1 >= 0.1"))
    for e0 in (0.65, 0.85):
        s0 = gj.initial_state(p=100.0, e=e0)
        a = gj.check(gj.simulate(INDUCED, LOOSE, prog, s0))
        b = gj.check(gj.simulate(iso, iso.default_params(), prog, s0))
        # the same ODE; xi joins the step-size control's error norm, so steps differ at rtol
        for name in ("sigma", "eps", "v"):
            np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-7, atol=1e-10)
        # the tangent response is identical at any accumulated strain (round-off)
        stage = prog.stages[0]
        for k in (10, 50, 100):
            r_a = gj.response(INDUCED, LOOSE, stage, a.sigma[k], a.v[k], a.x[k])
            r_b = gj.response(iso, iso.default_params(), stage, a.sigma[k], a.v[k])
            assert float(a.x[k, 0]) > 0 and float(INDUCED.delta(LOOSE, a.x[k], a.sigma[k], a.v[k])) > 0.01
            np.testing.assert_allclose(np.concatenate(r_a[:2]), np.concatenate(r_b[:2]), rtol=1e-13, atol=1e-16)
        xi = np.asarray(a.x[:, 0])[np.asarray(a.valid)]
        epsq = np.asarray(a.epsq)[np.asarray(a.valid)]
        np.testing.assert_allclose(xi, np.abs(epsq), rtol=1e-9, atol=1e-12)  # monotone shearing: xi = |eps_q|


def test_induced_anisotropy_zero_is_isotropic_undrained_and_slope_matches_spec():
    iso = gj.EvesqueIsotropic()
    prog = gj.program(gj.undrained(1e-3, "eps1 >= 0.05"))
    s0 = gj.initial_state(p=100.0, e=0.8)
    a = gj.check(gj.simulate(INDUCED, dict(LOOSE, delta_inf=0.0), prog, s0))
    b = gj.check(gj.simulate(iso, iso.default_params(), prog, s0))
    np.testing.assert_allclose(a.sigma, b.sigma, rtol=1e-7, atol=1e-10)  # same ODE; xi joins the step control
    # the undrained slope at sheared states, against SPEC §2 (not the printed Eq. 7)
    stage = gj.undrained(1e-3, "eps1 >= 0.05")
    for sigma, v in ((jnp.array([160.0, 90.0, 90.0]), 1.8), (jnp.array([120.0, 50.0, 50.0]), 1.95)):
        for xi in (0.002, 0.01, 0.05):
            x = jnp.array([xi])
            dsig, deps, zone, _ = gj.response(INDUCED, LOOSE, stage, sigma, jnp.asarray(v), x)
            dq, dp = dsig[0] - dsig[2], jnp.mean(dsig)
            nu = float(INDUCED.nu(LOOSE, sigma))
            d = float(INDUCED.delta(LOOSE, x, sigma, jnp.asarray(v)))
            assert 0.01 < d <= 0.7
            nu_p = nu + 2 * d * (1 - 2 * nu)
            expect = gj.undrained_slope_anisotropic(nu, nu_p, nu, 1.0)
            assert abs(float(dq / dp) - expect) < 1e-9 * abs(expect)
            assert abs(expect - (-3 * (3 - 4 * d) / (4 * d))) < 1e-9 * abs(expect)  # 1 - 2 nu cancels
            assert abs(float(jnp.sum(deps))) < 1e-14 and int(zone) == 0
    ci = b.columns()
    assert np.max(np.abs(ci["p"][ci["branch"] == 0] - 100.0)) < 1e-6  # isotropic: vertical path


def test_induced_anisotropy_extension_zone_stays_isotropic():
    """Undrained extension at a sheared state: the isotropic law's response (the same
    delta there would fold for 1/2 < delta < 3/4, since 1 - 2 nu_ext < 0)."""
    iso = gj.EvesqueIsotropic()
    stage = gj.undrained(-1e-3, "eps1 <= -0.05")
    sigma, v = jnp.array([60.0, 100.0, 100.0]), jnp.asarray(1.8)
    dsig, deps, zone, _ = gj.response(INDUCED, LOOSE, stage, sigma, v, jnp.array([0.05]))
    dsig_i, deps_i, zone_i, _ = gj.response(iso, LOOSE, stage, sigma, v)
    assert int(zone) == int(zone_i) == 1  # the extension loading zone
    np.testing.assert_allclose(np.concatenate([dsig, deps]), np.concatenate([dsig_i, deps_i]), rtol=1e-13, atol=1e-16)


def test_induced_anisotropy_keeps_the_characteristic_state():
    """A slightly dense sample (e0 = 0.86 at p = 200: psi0 = -0.019) loses p, then switches
    exactly at nu = 1/2 (r* = 1 + M, transcritical) and follows the characteristic line; the
    'through' branch crosses the singular point. (Truly loose samples, psi0 > 0, reach the
    line with E = 0 there, a steady state: tests/test_responses.py.)"""
    M = float(LOOSE["M"])
    s0 = gj.initial_state(p=200.0, e=0.86)
    tr = gj.check(gj.simulate(INDUCED, LOOSE, gj.program(gj.undrained(1e-3, "eps1 >= 0.08")), s0))
    c = tr.columns()
    before, on = c["branch"] == 0, c["branch"] == 1
    assert before.sum() > 5 and on.sum() > 5
    assert c["p"][before][-1] < 0.7 * c["p"][0]  # the induced anisotropy: p falls
    assert np.all(np.diff(c["q"][before]) > 0)  # no fold: q keeps rising under strain control
    r = c["sig1"] / c["sig3"]
    assert abs(r[before][-1] - (1 + M)) < 1e-6 * (1 + M)  # the switch is at the characteristic state
    np.testing.assert_allclose(r[on], 1 + M, rtol=1e-9)
    assert c["p"][-1] > 1.5 * c["p"][before][-1]  # and climbs the line
    # without the rule the path crosses the singular point (bounded increments)
    th = gj.check(gj.simulate(INDUCED, LOOSE, gj.program(gj.undrained(1e-3, "eps1 >= 0.08", branch="through")), s0))
    ct = th.columns()
    assert np.any(ct["branch"] == 2) and np.all(np.isfinite(ct["sig1"]))
    assert np.max(ct["sig1"] / ct["sig3"]) > 1.01 * (1 + M)


def test_induced_anisotropy_singular_point_is_the_characteristic_state_below_three_quarters():
    """The undrained mixed-system determinant (the driver's bifurcation watch) keeps its sign
    from the origin up to r* = 1 + M and changes it there, for any delta < 3/4; for
    3/4 < delta <= 1 it changes sign before r* (the fold the bound excludes)."""
    from granjax.driver._simulate import increments

    P = {k: jnp.asarray(v) for k, v in dict(LOOSE, k_delta=0.0).items()}
    stage = gj.undrained(1e-3, "eps1 >= 0.05")
    r_star = 1.0 + float(P["M"])

    def det(d, r):  # xi large: delta = delta_inf
        sigma = jnp.array([r * 100.0, 100.0, 100.0])
        return increments(INDUCED, dict(P, delta_inf=d), stage.S, stage.E, stage.rate(0.0), sigma,
                          jnp.asarray(1.9), jnp.array([1.0]))[4]

    f = jax.jit(jax.vmap(jax.vmap(det, (None, 0)), (0, None)))
    below = np.asarray(f(jnp.array([-0.9, -0.3, 0.0, 0.3, 0.5, 0.7, 0.749]), jnp.linspace(1.001, r_star - 1e-6, 2001)))
    # (past r*, the second zero nu = 1/(4 delta - 1) comes close for delta -> 3/4: 3.006 at 0.749)
    above = np.asarray(f(jnp.array([-0.9, -0.3, 0.0, 0.3, 0.5, 0.7, 0.749]), jnp.linspace(r_star + 1e-6, r_star + 0.002, 50)))
    assert np.all(below < 0) and np.all(above > 0)
    folds = np.asarray(f(jnp.array([0.76, 0.8]), jnp.linspace(1.001, r_star - 1e-6, 2001)))
    assert np.all(folds[:, 0] < 0) and np.all(folds[:, -1] > 0)


def test_induced_anisotropy_undrained_gradients_match_finite_differences():
    """Forward-mode derivatives through the characteristic switch (time and stresses)."""
    P = {k: jnp.asarray(v) for k, v in LOOSE.items()}
    prog = gj.program(gj.undrained(1e-3, "eps1 >= 0.05"))
    s0 = gj.initial_state(p=200.0, e=0.86)
    o = gj.Options(rtol=1e-10, atol=1e-10, adjoint="forward")
    names = ("delta_inf", "xi0", "k_delta", "M")

    def f(th):
        tr = gj.simulate(INDUCED, dict(P, **dict(zip(names, th))), prog, s0, o)
        c = {k: tr.column(k) for k in ("p", "q", "branch", "t")}
        k_switch = jnp.argmax((c["branch"] == 1) & tr.valid)  # the first point on the line: the switch
        out = jnp.stack([tr.final("p"), tr.final("q"), c["p"][k_switch], c["t"][k_switch]])
        return jnp.where(tr.ok(), out, jnp.nan)

    th = jnp.array([0.7, 0.001, 3.0, float(P["M"])])
    f_and_J = value_and_jacfwd(f)
    J = np.asarray(f_and_J(th)[1])
    h = 1e-6 * np.maximum(np.abs(np.asarray(th)), 1.0) * np.array([1.0, 1e-2, 1.0, 1.0])
    fd = central_differences(lambda x: f_and_J(x)[0], th, h)
    assert np.all(np.isfinite(J)) and np.all(np.abs(fd).max(axis=0) > 0)
    np.testing.assert_allclose(J, fd, rtol=1e-5, atol=1e-6 * np.abs(fd).max())


def test_induced_anisotropy_rejects_the_fold():
    s0 = gj.initial_state(p=100.0, e=0.8)
    prog = gj.program(gj.undrained(1e-3, "eps1 >= 0.05"))
    for bad, field in ((dict(delta_inf=0.75), "delta_inf = 0.75"), (dict(xi0=0.0), "xi0 = 0.0"),
                       (dict(k_delta=-1.0), "k_delta = -1.0")):
        with pytest.raises(ValueError, match=field):
            gj.simulate(INDUCED, dict(LOOSE, **bad), prog, s0)


@pytest.mark.slow
def test_induced_anisotropy_improves_the_kfs_undrained_fit(kfs):
    """The recipe of examples/induced_anisotropy.py on a reduced budget: with the drained
    parameters held, two Levenberg-Marquardt steps on the anisotropy (forward-mode
    Jacobians through the characteristic switch) take the undrained loss below half the
    isotropic law's (delta_inf = 0, the same residual function)."""
    from granjax.calibration._optimise import levenberg_marquardt
    from granjax.calibration._space import Space, fit_bounds

    ex = _load(ROOT / "examples" / "induced_anisotropy.py")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", gj.DataWarning)
        groups = gj.prepare_tests(gj.read_kfs_dir(kfs / "TMU", only=["TMU1", "TMU5"]), 15)  # the compression tests
    # the drained fit of calibration/kfs.toml (the example refits it; tests/test_calibration_fits.py covers it)
    drained = dict(M=2.32143, E_ref=21320.4, n=0.852766, p_ref=100.0, Gamma=1.97019, lam=0.0322456, k_p=3.24909,
                   k_u=3.0, nu_u=0.2)
    law = gj.EvesqueInducedAnisotropy()
    base = {k: jnp.asarray(v) for k, v in dict(law.default_params(), **drained).items()}
    names = ("delta_inf", "xi0", "k_delta")
    o = gj.Options(adjoint="forward")

    space = Space(names, fit_bounds(law))  # gj.fit's bounded parameters: delta_inf stays below 3/4

    def r(th):
        return gj.residuals(law, dict(base, **space.to_phys(th)), groups, o)

    r_and_J = value_and_jacfwd(r)  # one program: the residuals ride along with their Jacobian
    r_iso, _ = r_and_J(space.to_theta(dict(delta_inf=0.0, xi0=0.01, k_delta=1.0)))
    th, loss, hist, _, _ = levenberg_marquardt(r_and_J, space.to_theta(ex.START), max_iter=2)
    assert len(hist) == 3 and hist[-1] < hist[0]
    assert loss < 0.5 * float(r_iso @ r_iso) and float(space.to_phys(th)["delta_inf"]) < 0.75


def test_the_api_pages_loss_example_runs_and_is_the_calibrations_residual():
    """docs/api.md's "freezing parameters" example, run as printed, on a lab test: its loss
    is the calibration's own q residuals (unweighted) for the same data, and its gradient
    matches finite differences."""
    import re
    from pathlib import Path

    import jax
    import jax.numpy as jnp

    from granjax.calibration._programs import FIT_OPTIONS, initial_sigma, program_for
    from granjax.calibration._residuals import residual_order

    law = gj.EvesqueIsotropic()
    true = dict(law.default_params(), M=2.2)
    c = gj.check(gj.simulate(law, true, gj.program(gj.drained_triaxial(1e-3, "eps1 >= 0.1")),
                             gj.initial_state(p=150.0, e=0.75))).columns()
    rng = np.random.default_rng(3)
    test = gj.LabTest(id="T", kind="drained", p0=150.0, e0=0.75,
                      data={"eps1": c["eps1"], "q": c["q"] * (1 + 0.01 * rng.standard_normal(c["q"].size)),
                            "epsv": c["epsv"], "p": c["p"]})
    (g,) = gj.prepare_tests([test], n_points=25, quantity_weights={"epsv": 0.0})
    prog, _ = program_for(test)
    s0 = gj.MaterialState(sigma=initial_sigma(test), eps=jnp.zeros(3), v=jnp.asarray(1.0 + test.e0), x=None)
    text = (Path(__file__).resolve().parents[1] / "docs" / "api.md").read_text()
    block = re.search(r"```python\n(def loss\(free, fixed\):.*?)```", text, re.S).group(1)
    fixed = {k: v for k, v in law.default_params().items() if k not in ("M", "E_ref")}
    env = {"granjax": gj, "jnp": jnp, "jax": jax, "law": law, "prog": prog, "s0": s0, "fixed": fixed,
           "eps1_data": g.x[0], "q_data": g.data["q"][0]}
    exec(compile(block, "docs/api.md", "exec"), env)  # noqa: S102 - the documented example, as printed
    free = {"M": 2.0, "E_ref": 6e4}
    params = dict(fixed, **free)
    r = gj.residuals(law, params, [g], FIT_OPTIONS)
    w = float(g.weight["q"][0])
    n = g.x.shape[1]
    j = residual_order(g).index("q")  # the q block of the residual vector
    # (the example runs with simulate's default Options, the residuals with the fit's: the
    # same to the solvers' tolerances)
    q_part = r[j * n:(j + 1) * n]
    assert float(env["loss"](free, fixed)) == pytest.approx(float(jnp.sum(q_part ** 2)) / w ** 2, rel=1e-4)
    grad = jax.grad(env["loss"])(free, fixed)
    h = 1e-6 * free["M"]
    fd = (env["loss"](dict(free, M=free["M"] + h), fixed) - env["loss"](dict(free, M=free["M"] - h), fixed)) / (2 * h)
    assert float(grad["M"]) == pytest.approx(float(fd), rel=1e-5)
