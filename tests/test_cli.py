"""The command line: every example program runs (the default job: tests/test_calibration.py)."""

from pathlib import Path

import numpy as np
import pytest

import granjax as gj
from granjax._cli import main
from _images import assert_is_a_figure

ALL_TOML = sorted((Path(__file__).resolve().parents[1] / "examples").glob("*.toml"))
SWEEPS = [p for p in ALL_TOML if "\n[sweep]" in p.read_text()]
EXAMPLES = [p for p in ALL_TOML if p not in SWEEPS]


@pytest.mark.slow
@pytest.mark.parametrize("path", EXAMPLES, ids=[p.stem for p in EXAMPLES])
def test_every_example_program_runs(path, tmp_path):
    out, png = tmp_path / "out.csv", tmp_path / "out.png"
    assert main(["simulate", str(path), "-o", str(out), "--plot", str(png)]) == 0
    data = gj.read_csv(out)
    assert set(gj.COLUMNS) <= set(data)
    assert len(data["t"]) >= 2 and all(np.all(np.isfinite(v)) for v in data.values())
    assert_is_a_figure(png)
    cfg = gj.load_program(path)
    last = cfg.program.stages[-1].until
    assert data[last.quantity][-1] == pytest.approx(float(last.value), abs=1e-9 * max(1, abs(float(last.value))))


def test_example_sweep_configs_parse():
    from granjax.sweep._job import load_sweep

    assert SWEEPS
    for path in SWEEPS:
        sweep, design, settings = load_sweep(path)
        assert len(design) > 0 and sweep.labels


def test_simulate_on_a_sweep_config_says_so(tmp_path, capsys):
    assert main(["simulate", str(SWEEPS[0]), "-o", str(tmp_path / "x.csv")]) == 2
    assert "granjax sweep" in capsys.readouterr().err


def test_example_undrained_shape(tmp_path):
    path = [p for p in EXAMPLES if p.stem == "undrained"][0]
    out = tmp_path / "u.csv"
    assert main(["simulate", str(path), "-o", str(out)]) == 0
    d = gj.read_csv(out)
    pre, post = d["branch"] == 0, d["branch"] == 1
    np.testing.assert_allclose(d["p"][pre], 100.0, atol=1e-9)
    np.testing.assert_allclose(d["eta"][post], 1.2, atol=1e-9)


def test_user_file_nu_law_through_the_cli(tmp_path):
    """A nu-law in the user's own file (module:attribute) gives the built-in Rowe result."""
    (tmp_path / "my_nu.py").write_text(
        "def rowe_again(params, sigma):\n    return sigma[0] / (2.0 * (1.0 + params['M']) * sigma[2])\n"
    )
    body = ('[initial]\np = 100.0\ne = 0.75\n[[stages]]\npreset = "drained_triaxial"\n'
            'rate = 1e-3\nuntil = "eps1 >= 0.02"\n')
    user = tmp_path / "user.toml"
    user.write_text(f'[law]\nname = "evesque"\nnu = "{tmp_path / "my_nu.py"}:rowe_again"\n' + body)
    ref = tmp_path / "ref.toml"
    ref.write_text('[law]\nname = "evesque"\nnu = "rowe"\n' + body)
    assert main(["simulate", str(user), "-o", str(tmp_path / "u.csv")]) == 0
    assert main(["simulate", str(ref), "-o", str(tmp_path / "r.csv")]) == 0
    a, b = gj.read_csv(tmp_path / "u.csv"), gj.read_csv(tmp_path / "r.csv")
    np.testing.assert_allclose(a["q"], b["q"], rtol=1e-12)
    np.testing.assert_allclose(a["epsv"], b["epsv"], rtol=1e-10, atol=1e-15)


def test_a_constant_p_path_plots_without_a_singular_axis_warning(tmp_path):
    """The e-p panel of a constant-p path had identical x limits (matplotlib warned and
    picked its own); it now spans a decade around p."""
    import warnings

    from granjax._plot import plot_trajectory

    law = gj.EvesqueIsotropic()
    tr = gj.simulate(law, law.default_params(), gj.program(gj.true_triaxial(0.3, 1e-3, "eps1 >= 0.01")),
                     gj.initial_state(p=100.0, e=0.7))
    p = tr.columns()["p"]
    assert np.ptp(p) <= 1e-9 * p[0]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert_is_a_figure(plot_trajectory(tr, tmp_path / "p.png"))


def test_one_run_commands_compile_without_llvm_passes_and_restore_the_setting(monkeypatch):
    """``simulate`` and ``paper`` compile programs they run once without LLVM's passes
    (granjax/_cli.py); the setting is restored after the command, and a
    ``JAX_DISABLE_MOST_OPTIMIZATIONS`` the user set wins."""
    import jax

    from granjax._cli import compiled_for_one_run

    monkeypatch.delenv("JAX_DISABLE_MOST_OPTIMIZATIONS", raising=False)
    before = jax.config.values["jax_disable_most_optimizations"]
    try:
        jax.config.update("jax_disable_most_optimizations", False)
        with compiled_for_one_run():
            assert jax.config.values["jax_disable_most_optimizations"]
        assert not jax.config.values["jax_disable_most_optimizations"]
        with compiled_for_one_run({"JAX_DISABLE_MOST_OPTIMIZATIONS": "0"}):
            assert not jax.config.values["jax_disable_most_optimizations"]
    finally:
        jax.config.update("jax_disable_most_optimizations", before)


WRONG_SIGN = """[law]
name = "evesque"
[initial]
p = 100.0
e = 0.7
[solver]
max_steps = 64
[[stages]]
preset = "drained_triaxial"
rate = -1.0e-3
until = "eps1 >= 0.05"
"""


def test_a_rate_of_the_wrong_sign_gets_a_hint_about_the_direction(tmp_path, capsys):
    program = tmp_path / "wrong.toml"
    program.write_text(WRONG_SIGN)
    assert main(["simulate", str(program), "-o", str(tmp_path / "w.csv")]) == 1
    err = capsys.readouterr().err
    assert "eps1 moved away from the stop value 0.05" in err and "reverse it" in err
    assert (tmp_path / "w.csv").is_file()  # the partial trajectory


def test_o_before_the_command_is_honoured_and_the_default_output_is_the_working_directory(tmp_path, monkeypatch):
    src = tmp_path / "examples"
    src.mkdir()
    program = src / "short.toml"
    program.write_text(WRONG_SIGN.replace("rate = -1.0e-3", "rate = 1.0e-3").replace("0.05", "0.002"))
    given = tmp_path / "given.csv"
    assert main(["-o", str(given), "simulate", str(program)]) == 0
    assert given.is_file()
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    assert main(["simulate", str(program)]) == 0
    assert (work / "short.csv").is_file()
    assert sorted(p.name for p in src.iterdir()) == ["short.toml"]  # nothing beside the program


def test_version(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"granjax {gj.__version__}"


def test_a_calibration_refused_on_its_inputs_creates_nothing(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("eps1,q\n0,0\n0.01,10\n0.02,20\n")
    out = tmp_path / "report"
    assert main(["calibrate", str(bad), "--kind", "drained", "-o", str(out)]) == 2
    assert "missing column" in capsys.readouterr().err
    assert not out.exists()


def test_the_calibration_exit_code_says_when_the_fit_did_not_converge_or_a_comparison_failed(capsys):
    from granjax._cli import EXIT_CODES, calibration_exit_code

    ok = {"convergence": {"converged": True, "stop_reason": "ftol"}, "comparisons": [{"law": "mcc"}]}
    assert calibration_exit_code(ok, "out") == 0
    stalled = {"convergence": {"converged": False, "stop_reason": "max_iter"}}
    assert calibration_exit_code(stalled, "out") == 3
    assert "did not converge (stopped on max_iter)" in capsys.readouterr().err
    failed = dict(ok, comparisons=[{"law": "mcc", "error": "SimulationError: boom"}])
    assert calibration_exit_code(failed, "out") == 3
    assert "comparison fit with mcc failed" in capsys.readouterr().err
    assert 3 in EXIT_CODES and 2 in EXIT_CODES


def test_warnings_print_as_one_line_and_the_hook_is_restored(tmp_path, capsys):
    import warnings

    rows = "".join(f"{a}\t{0.1 * a}\t{-0.45 * a}\t{0.6 * a}\t{0.8 - 0.001 * a}\t{20 * a}\t{100 + 20 * a / 3}\t0.1\n"
                   for a in np.linspace(0, 10, 10))
    f = tmp_path / "TMD98.dat"
    f.write_text("eps1\tepsv\teps3\tepsq\tVoid ratio\tq\tp\teta = q/p\n" + rows)  # no units line
    before = warnings.showwarning
    assert main(["inspect", str(f), "-o", str(tmp_path / "raw.png")]) == 0
    err = capsys.readouterr().err.splitlines()
    assert err == [f"warning: {f}: no units line; assuming the KFS units ['%', '%', '%', '%', '-', 'kPa', 'kPa', '-']"]
    assert warnings.showwarning is before
