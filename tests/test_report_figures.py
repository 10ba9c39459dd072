"""The report's figures, checked by what they draw (axes, labels, lines), not by file
size: the undrained panels, the critical state lines and the grid."""

import numpy as np
import pytest

import granjax as gj
from granjax._plot import pyplot
from granjax.calibration._figures import PANELS_PER_ROW, critical_state_figure
from granjax.calibration._figures import tests_figure as kind_figure
from granjax.calibration._labdata import LabTest
from granjax.calibration._critical import critical_state, critical_void_ratio

LAW = gj.EvesqueIsotropic()
PARAMS = dict(LAW.default_params(), M=2.3)


@pytest.fixture(scope="module")
def undrained():
    """Three undrained tests, two compression and one extension, as data and as curves."""
    tests, curves = [], {}
    for tid, rate, stop, p0 in (("U1", 1e-3, "eps1 >= 0.05", 100.0), ("U2", 1e-3, "eps1 >= 0.05", 200.0),
                                ("X1", -1e-3, "eps1 <= -0.05", 100.0)):
        c = gj.check(gj.simulate(LAW, PARAMS, gj.program(gj.undrained(rate, stop)), gj.initial_state(p=p0, e=0.75),
                                 gj.Options(n_save=81))).columns()
        tests.append(LabTest(id=tid, kind="undrained", data={k: c[k] for k in ("eps1", "q", "p")}, p0=p0, e0=0.75))
        curves[tid] = c
    doc = {"law": LAW.name, "friction": critical_state(LAW, PARAMS)}
    ps = np.geomspace(20.0, 2000.0, 20)
    doc["friction"]["csl"] = {"p": ps.tolist(), "e": critical_void_ratio(LAW, PARAMS, ps).tolist()}
    return doc, tests, {"main": curves}


def _dotted(ax):
    return [line for line in ax.get_lines() if line.get_linestyle() == ":"]


def test_undrained_tests_show_their_stress_path_and_excess_pore_pressure(undrained):
    doc, tests, curves = undrained
    fig = kind_figure(doc, "undrained", tests, {t.id: "predicted" for t in tests}, curves)
    axes = [ax for ax in fig.axes if ax.get_visible()]
    assert len(axes) == 4 * len(tests)
    grid = {ax.get_subplotspec().get_geometry()[:2] for ax in axes}
    assert all(cols <= PANELS_PER_ROW for _, cols in grid)
    labels = [(ax.get_xlabel(), ax.get_ylabel()) for ax in axes[:4]]
    assert labels == [("ε1 [%]", "q [kPa]"), ("ε1 [%]", "p′ [kPa]"), ("p′ [kPa]", "q [kPa]"), ("ε1 [%]", "Δu [kPa]")]
    M_c, M_e = doc["friction"]["M_compression"], doc["friction"]["M_extension"]
    assert M_c == pytest.approx(3 * 2.3 / (3 + 2.3)) and M_e == pytest.approx(3 * 2.3 / (3 + 2 * 2.3))
    for k, t in enumerate(tests):
        qp, du = axes[4 * k + 2], axes[4 * k + 3]
        (line,) = _dotted(qp)  # compression tests: q = M_c p; the extension test: q = -M_e p
        x, y = line.get_data()
        slope = M_c if t.direction > 0 else -M_e
        np.testing.assert_allclose(np.asarray(y)[1:] / np.asarray(x)[1:], slope, rtol=1e-12)
        model = [line for line in du.get_lines() if line.get_linestyle() == "-"][0]
        c = curves["main"][t.id]
        np.testing.assert_allclose(model.get_ydata(), c["sig3"][0] - c["sig3"], rtol=1e-12, atol=1e-9)
    pyplot().close(fig)


def test_the_critical_state_figure_draws_the_fitted_line_in_e_log_p(undrained):
    doc, tests, curves = undrained
    fig = critical_state_figure(doc, tests, {t.id: "predicted" for t in tests}, curves)
    qp, ep = fig.axes
    assert ep.get_xscale() == "log" and ep.get_ylabel() == "void ratio e"
    (csl,) = _dotted(ep)
    np.testing.assert_allclose(csl.get_ydata(), PARAMS["Gamma"] - 1 - PARAMS["lam"] * np.log(
        np.asarray(csl.get_xdata()) / PARAMS["p_ref"]), rtol=1e-12)
    assert len(_dotted(qp)) == 2  # compression and extension tests: both lines
    pyplot().close(fig)
