"""Parameter tables (SPEC §3): each component declares a parameter once; defaults, value
checks, fit bounds and the default free set derive from the table."""

import math

import numpy as np
import pytest

import granjax as gj
from granjax.laws import _parameters as prm
from granjax.calibration._space import Space, fit_bounds
from granjax.calibration._job import comparison_start
from granjax.laws._registry import make_law

LAWS = [make_law(n) for n in ("evesque", "evesque_anisotropic", "evesque_induced", "evesque_compression", "mcc", "occ")]
LAWS += [make_law("evesque", nu=nu) for nu in ("power", "broken_rowe", "schofield_wroth")]
LAWS += [make_law("evesque", stiffness="power"), make_law("evesque", stiffness="hyperbolic")]


@pytest.mark.parametrize("law", LAWS, ids=lambda law: f"{law.name}-{type(law.nu_law).__name__ if hasattr(law, 'nu_law') else ''}")
def test_table_gives_names_defaults_bounds_and_free_set(law):
    table = law.parameter_table()
    assert tuple(table) == law.parameter_names() and len(set(table)) == len(table)
    defaults = law.default_params()
    assert set(defaults) == set(table)
    law.check_param_values(defaults)                       # the defaults are admissible
    bounds = fit_bounds(law)
    for k, p in table.items():
        assert defaults[k] == p.default and bounds[k] == p.bounds
        assert p.admits(p.default), k
        if p.bounds is not None:
            lo, hi = p.bounds
            assert lo < p.default < hi or (lo <= p.default <= hi and p.name in ("n", "k_p", "k_res", "k_delta")), k
            assert p.admits(lo + 1e-12 * (hi - lo)) and p.admits(hi - 1e-12 * (hi - lo)), k  # the box lies inside the domain
    free = law.default_free()
    assert free and set(free) <= set(table)
    assert all(table[k].bounds is not None for k in free)
    assert "p_ref" not in free
    Space(free, bounds)                                      # a fit can be set up from it


@pytest.mark.parametrize("law", LAWS[:5] + LAWS[-1:], ids=lambda law: f"{law.name}-{type(getattr(law, 'stiffness', None)).__name__}")
def test_every_domain_is_checked_with_the_name_and_the_value(law):
    """A value just outside each parameter's domain is refused, naming it and the value."""
    for k, p in law.parameter_table().items():
        lo, hi = p.domain
        bad = []
        if not math.isinf(lo):
            bad.append(lo if not p.closed[0] else lo - 0.5)
        if not math.isinf(hi):
            bad.append(hi if not p.closed[1] else hi + 0.5)
        bad.append(float("nan"))
        for value in bad:
            with pytest.raises(ValueError, match=rf"parameter {k} = {value} must be"):
                law.check_param_values(dict(law.default_params(), **{k: value}))


def test_constraints_between_parameters_stay_with_their_component():
    with pytest.raises(ValueError, match="kappa = 0.2 must be < lam = 0.1"):
        gj.modified_cam_clay().check_param_values(dict(gj.modified_cam_clay().default_params(), kappa=0.2))
    law = make_law("evesque", nu="broken_rowe")
    with pytest.raises(ValueError, match=r"x_break = 0.3 must be in \[1/\(1\+M\), 1\)"):
        law.check_param_values(dict(law.default_params(), x_break=0.3))


def test_meaning_decides_what_a_comparison_copies():
    """Rowe's M and Cam-clay's M are different quantities; the critical state line's
    Gamma and lam are the same in both."""
    evesque, mcc = gj.EvesqueIsotropic(), gj.modified_cam_clay()
    te, tm = evesque.parameter_table(), mcc.parameter_table()
    assert not prm.same_meaning(te["M"], tm["M"])
    assert prm.same_meaning(te["Gamma"], tm["Gamma"]) and prm.same_meaning(te["lam"], tm["lam"])
    params = dict(evesque.default_params(), M=2.4, Gamma=1.95, lam=0.04)
    start = comparison_start(evesque, params, mcc)
    assert start["M"] == mcc.default_params()["M"]           # not Rowe's 2.4
    assert start["Gamma"] == 1.95 and start["lam"] == 0.04 and start["kappa"] == mcc.default_params()["kappa"]
    iso_from_induced = comparison_start(gj.EvesqueInducedAnisotropy(), dict(params, delta_inf=0.3), evesque)
    assert iso_from_induced == {k: params[k] for k in evesque.parameter_names()}


def test_a_parameter_is_declared_once():
    """Two components naming one parameter must declare the same one (DensityStiffness
    reads the nu-law's M); a conflicting declaration is an error naming it."""
    assert gj.DensityStiffness().parameters()[6] is prm.ROWE_M
    with pytest.raises(TypeError, match="'M' is declared twice"):
        prm.table("x", [prm.ROWE_M, prm.CAMCLAY_M])


def test_user_components_get_the_shipped_records_of_their_names():
    nu = gj.CallableNu(fn=lambda p, s: s[0] / (2 * (1 + p["M"]) * s[2]), names=("M", "a"))
    law = gj.EvesqueIsotropic(nu_law=nu)
    table = law.parameter_table()
    assert table["M"] is prm.ROWE_M and table["a"].default is None
    assert "a" not in law.default_params()


def test_fit_json_carries_the_table():
    rows = prm.describe(gj.EvesqueIsotropic().parameter_table())
    m = next(r for r in rows if r["name"] == "M")
    assert m["default"] == 2.0 and m["bounds"] == [0.3, 6.0] and m["free"] and m["admissible"] == "> 0"
    assert np.isfinite([r["default"] for r in rows]).all()
