"""Every error path names the field and the value; failed runs keep what they computed."""

import subprocess
import sys

import jax.numpy as jnp
import numpy as np
import pytest

import granjax as gj
from granjax._cli import main
from granjax.driver._program_toml import parse_program

LAW = gj.EvesqueIsotropic()
P = LAW.default_params()

GOOD = {
    "law": {"name": "evesque", "params": {"M": 2.0}},
    "initial": {"p": 100.0, "e": 0.8},
    "stages": [{"preset": "drained_triaxial", "rate": 1e-3, "until": "eps1 >= 0.01"}],
}


def _doc(**changes):
    import copy

    d = copy.deepcopy(GOOD)
    for path, value in changes.items():
        keys = path.split("__")
        node = d
        for k in keys[:-1]:
            node = node[int(k)] if k.isdigit() else node[k]
        if value is None:
            node.pop(keys[-1])
        else:
            node[keys[-1]] = value
    return d


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"law__name": "no_such_law"}, "law.name = 'no_such_law': unknown law"),
        ({"law__params": {"Mx": 1.0}}, "law.params.Mx: unknown parameter"),
        ({"law__params": {"M": -1.0}}, "parameter M = -1.0 must be > 0"),
        ({"law__params": {"M": "two"}}, "law.params.M = 'two': expected a number"),
        ({"law__nu": "rowan"}, "law.nu = 'rowan': unknown nu-law"),
        ({"law__stiffness": "nope"}, "law.stiffness = 'nope': unknown stiffness"),
        ({"initial__p": -5.0}, "initial.p = -5.0: must be > 0"),
        ({"initial__p": None}, "initial: give exactly one of p or sigma"),
        ({"initial__e": 0.0}, "initial.e = 0.0"),
        ({"stages__0__preset": "triaxial"}, "stages[0].preset = 'triaxial': unknown preset"),
        ({"stages__0__rate": 0.0}, "stages[0].rate = 0"),
        ({"stages__0__until": "eps9 >= 1"}, "unknown quantity 'eps9'"),
        ({"stages__0__until": "eps1 > 1"}, "cannot parse 'eps1 > 1'"),
        ({"stages__0__until": None}, "stages[0]: missing key 'until'"),
        ({"stages__0__branch": "up"}, "unknown key(s) branch"),
        ({"stages__0__control": "both"}, "control = 'both'"),
        ({"stages": []}, "'stages' must be a non-empty array"),
        ({"solver": {"rtol": -1.0}}, "rtol = -1.0"),
        ({"extra": 1}, "unknown top-level key(s) extra"),
    ],
)
def test_config_errors_name_field_and_value(changes, message):
    with pytest.raises(gj.ConfigError) as exc:
        parse_program(_doc(**changes))
    assert message in str(exc.value)


def test_undrained_branch_must_be_known():
    d = _doc()
    d["stages"][0] = {"preset": "undrained", "rate": 1e-3, "until": "eps1 >= 0.01", "branch": "up"}
    with pytest.raises(gj.ConfigError, match="branch = 'up'"):
        parse_program(d)


def test_missing_parameter_in_api():
    prog = gj.program(gj.drained_triaxial(1e-3, "eps1 >= 0.01"))
    params = dict(P)
    del params["E_ref"]
    with pytest.raises(ValueError, match="missing parameter\\(s\\) 'E_ref'"):
        gj.simulate(LAW, params, prog, gj.initial_state(p=100.0, e=0.8))


def test_non_positive_initial_stress_in_api():
    prog = gj.program(gj.drained_triaxial(1e-3, "eps1 >= 0.01"))
    with pytest.raises(ValueError, match=r"initial: sigma = \[100.0, 100.0, -1.0\]"):
        gj.simulate(LAW, P, prog, gj.initial_state(sigma=[100.0, 100.0, -1.0], e=0.8))
    with pytest.raises(ValueError, match="v = 0.9"):
        gj.simulate(LAW, P, prog, gj.initial_state(p=100.0, v=0.9))


def test_inconsistent_control_rows():
    st = gj.rows(S=[[1, 0, 0], [1, 0, 0], [0, 0, 0]], E=np.zeros((3, 3)), b=[1, 0, 0], until="t >= 1")
    with pytest.raises(ValueError, match="linearly dependent"):
        gj.simulate(LAW, P, gj.program(st), gj.initial_state(p=100.0, e=0.8))
    with pytest.raises(ValueError, match="S and E must be 3x3"):
        gj.rows(S=[[1, 0], [0, 1]], E=np.zeros((3, 3)), b=[1, 0, 0], until="t >= 1")


def test_stress_control_past_the_peak_fails_with_state_and_partial_trajectory():
    """Zero stiffness under stress control: the mixed system is singular at the peak."""
    prog = gj.program(gj.drained_triaxial(1.0, "q >= 2000", control="stress"))
    tr = gj.simulate(LAW, P, prog, gj.initial_state(p=100.0, e=0.7), gj.Options(max_steps=512))
    with pytest.raises(gj.SimulationError) as exc:
        gj.check(tr, prog)
    msg = str(exc.value)
    assert "stage 0 (drained_triaxial) (until q >= 2000) failed: NO_ZONE: no zone of the law admits" in msg
    assert "state reached" in msg and "q=" in msg
    cols = exc.value.trajectory.columns()
    assert len(cols["t"]) > 10 and np.all(np.isfinite(cols["q"]))
    assert cols["q"][-1] > 300  # it got up to the peak (about 380 kPa)


def test_a_stage_that_starts_without_an_admissible_zone_stops_where_it_starts():
    """The loss of every zone is read from a marker integrated beside the state; a stage
    whose first state already has no zone must stop there, not take a step on the
    least-inadmissible zone's increments."""
    stage = gj.drained_triaxial(1.0, "q >= 2000", control="stress")
    sigma = jnp.array([550.0, 100.0, 100.0])  # beyond the characteristic ratio
    assert int(gj.response(LAW, P, stage, sigma, 1.7)[3]) == 0
    tr = gj.simulate(LAW, P, gj.program(stage), gj.initial_state(sigma=sigma, v=1.7))
    assert int(tr.status[0]) == gj.Status.NO_ZONE
    cols = tr.columns()
    np.testing.assert_array_equal(cols["t"], 0.0)
    np.testing.assert_allclose(cols["q"], 450.0, rtol=0, atol=1e-12)


def test_condition_already_met_and_skipped_stages():
    prog = gj.program(gj.drained_triaxial(1e-3, "eps1 >= 0.01"), gj.isotropic(1.0, "p >= 50"),
                      gj.drained_triaxial(1e-3, "eps1 >= 0.02"))
    tr = gj.simulate(LAW, P, prog, gj.initial_state(p=100.0, e=0.8))
    assert list(np.asarray(tr.status)) == [gj.Status.OK, gj.Status.ALREADY_MET, gj.Status.SKIPPED]
    with pytest.raises(gj.SimulationError, match="stage 1 .*already holds"):
        gj.check(tr, prog)


def test_leaving_the_domain_is_reported():
    prog = gj.program(gj.isotropic(-2.0, "p <= -10"))
    tr = gj.simulate(LAW, P, prog, gj.initial_state(p=100.0, e=0.8))
    with pytest.raises(gj.SimulationError, match="left the law's domain"):
        gj.check(tr, prog)
    c = tr.columns()
    assert np.all(np.isfinite(c["p"])) and c["p"].min() >= -1e-6


def test_wrong_direction_reaches_t_max():
    prog = gj.program(gj.drained_triaxial(1e-3, "eps1 <= -0.01", t_max=50.0))
    tr = gj.simulate(LAW, P, prog, gj.initial_state(p=100.0, e=0.8))
    with pytest.raises(gj.SimulationError, match="not met before t_max"):
        gj.check(tr, prog)


def test_cli_failure_writes_partial_csv(tmp_path):
    prog = tmp_path / "bad.toml"
    prog.write_text(
        '[law]\nname = "evesque"\n[initial]\np = 100.0\ne = 0.7\n'
        '[[stages]]\npreset = "drained_triaxial"\ncontrol = "stress"\nrate = 1.0\nuntil = "q >= 2000"\n'
        '[solver]\nmax_steps = 512\n'
    )
    out = tmp_path / "bad.csv"
    assert main(["simulate", str(prog), "-o", str(out)]) == 1
    data = gj.read_csv(out)
    assert len(data["t"]) > 10 and np.all(np.isfinite(data["q"]))


def test_cli_config_error_exit_code(tmp_path, capsys):
    prog = tmp_path / "bad.toml"
    prog.write_text('[law]\nname = "evesque"\n[initial]\np = -1.0\ne = 0.7\n[[stages]]\npreset = "isotropic"\nrate = 1.0\nuntil = "p >= 200"\n')
    assert main(["simulate", str(prog)]) == 2
    assert "initial.p = -1.0" in capsys.readouterr().err
    assert main(["simulate", str(tmp_path / "missing.toml")]) == 2


def test_toml_syntax_error(tmp_path):
    prog = tmp_path / "bad.toml"
    prog.write_text("[law\nname=")
    with pytest.raises(gj.ConfigError, match="not valid TOML"):
        gj.load_program(prog)


def test_python_m_granjax_help():
    r = subprocess.run([sys.executable, "-m", "granjax", "--help"], capture_output=True, text=True)
    assert r.returncode == 0 and "simulate" in r.stdout
    _ = jnp
