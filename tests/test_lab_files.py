"""Lab files as labs write them: each misread-prone form is read right, or refused with a
message that names the column; none is read wrong silently."""

import re

import numpy as np
import pytest

import granjax as gj
from granjax._status import ConfigError
from granjax.calibration._lab_csv import split_header
from granjax.calibration._labdata import read_csv_tests

LAW = gj.EvesqueIsotropic()
PARAMS = dict(LAW.default_params(), M=2.3, E_ref=25_000.0, n=0.8, Gamma=1.97, lam=0.032, k_p=3.3)


@pytest.fixture(scope="module")
def run():
    """A drained and an undrained test in granjax's convention (log strains, kPa)."""
    opts = gj.Options(n_save=41)
    state = gj.initial_state(p=150.0, e=0.75)
    drained = gj.check(gj.simulate(LAW, PARAMS, gj.program(gj.drained_triaxial(1e-3, "eps1 >= 0.2")), state, opts))
    undrained = gj.check(gj.simulate(LAW, PARAMS, gj.program(gj.undrained(1e-3, "eps1 >= 0.05")), state, opts))
    return drained.columns(), undrained.columns()


def _write(path, columns):
    """A CSV file from ``{header: values}``."""
    names = list(columns)
    n = len(next(iter(columns.values())))
    rows = [",".join(repr(float(columns[h][j])) for h in names) for j in range(n)]
    path.write_text(",".join(names) + "\n" + "\n".join(rows) + "\n", encoding="utf-8")
    return path


def _same(test, c, names=("eps1", "epsv", "q", "p")):
    for name in names:
        np.testing.assert_allclose(test.data[name], c[name], rtol=1e-12, atol=1e-12, err_msg=name)


def test_headers_that_state_their_unit_are_read_in_it(tmp_path, run):
    c, _ = run
    f = _write(tmp_path / "lab.csv", {"Axial strain (%)": 100 * c["eps1"], "Volumetric strain [%]": 100 * c["epsv"],
                                     "Deviator stress q (kPa)": c["q"], "p' [MPa]": c["p"] / 1000,
                                     "Void ratio": c["e"], "Temperature (C)": 20 + 0 * c["e"]})
    (t,) = read_csv_tests(f, "drained")
    _same(t, c)
    assert t.reading["columns"] == {"eps1": "Axial strain (%)", "epsv": "Volumetric strain [%]",
                                    "q": "Deviator stress q (kPa)", "p": "p' [MPa]", "e": "Void ratio"}
    assert t.reading["units"]["p"] == {"unit": "MPa", "from": "header"}
    assert t.reading["unread"] == ["Temperature (C)"]
    assert split_header("q [kPa]") == ("q", "kPa") and split_header("eps1") == ("eps1", None)


def test_strains_in_percent_without_a_unit_are_refused_naming_the_column(tmp_path, run):
    c, _ = run
    f = _write(tmp_path / "pct.csv", {"eps1": 100 * c["eps1"], "epsv": 100 * c["epsv"], "q": c["q"], "p": c["p"],
                                      "e": c["e"]})
    with pytest.raises(ConfigError, match=r"column 'eps1' reaches a strain of .* %.*is it in %\? \(units.eps1 = \"%\""):
        read_csv_tests(f, "drained")
    (t,) = read_csv_tests(f, "drained", units={"eps1": "%", "epsv": "%"})
    _same(t, c)


@pytest.mark.parametrize("factor, unit, likely", [(1e-3, "MPa", "MPa"), (1e3, "Pa", "Pa")])
def test_stresses_in_mpa_or_pa_without_a_unit_are_refused_naming_the_likely_unit(tmp_path, run, factor, unit,
                                                                                  likely):
    c, _ = run
    f = _write(tmp_path / "s.csv", {"eps1": c["eps1"], "epsv": c["epsv"], "q": factor * c["q"], "p": factor * c["p"],
                                    "e": c["e"]})
    with pytest.raises(ConfigError, match=rf"column 'p'.*is it in {likely}\?"):
        read_csv_tests(f, "drained")
    (t,) = read_csv_tests(f, "drained", units={"q": unit, "p": unit})
    _same(t, c)


def test_a_tension_positive_file_is_refused_then_read_with_its_sign(tmp_path, run):
    c, _ = run
    f = _write(tmp_path / "neg.csv", {k: -c[k] for k in ("eps1", "epsv", "q", "p")} | {"e": c["e"]})
    with pytest.raises(ConfigError, match=r"column 'p' is negative.*tension-positive.*sign = -1"):
        read_csv_tests(f, "drained")
    (t,) = read_csv_tests(f, "drained", sign=-1)
    _same(t, c)


def test_total_stresses_with_pore_pressure_give_the_effective_stresses(tmp_path, run):
    """Total cell pressure and axial stress with the pore pressure (a drained test at a
    back pressure of 200 kPa)."""
    c, _ = run
    u = 200.0 + 0 * c["q"]
    f = _write(tmp_path / "tot.csv", {"Axial strain (%)": 100 * c["eps1"], "Volumetric strain (%)": 100 * c["epsv"],
                                      "Cell pressure (kPa)": c["sig3"] + u, "Axial stress (kPa)": c["sig1"] + u,
                                      "Pore pressure (kPa)": u, "e": c["e"]})
    (t,) = read_csv_tests(f, "drained")
    _same(t, c)
    assert t.reading["derived"] == {"sig3": "cell - u", "sig1": "sig1_total - u", "q": "sig1 - sig3",
                                    "p": "(sig1 + 2 sig3) / 3"}


def test_an_undrained_file_with_back_pressure_and_excess_pore_pressure(tmp_path, run):
    """An undrained test at constant total cell pressure: the effective stresses from the
    back pressure and the excess pore pressure, q from the axial load on the area."""
    _, c = run
    back, cell = 300.0, 450.0
    du = cell - back - c["sig3"]
    area_cm2 = 19.6
    f = _write(tmp_path / "und.csv", {"eps1 (%)": 100 * c["eps1"], "Cell pressure [kPa]": cell + 0 * du,
                                      "Back pressure [kPa]": back + 0 * du, "Excess pore pressure [kPa]": du,
                                      "Axial load [kN]": c["q"] * area_cm2 * 1e-4, "Area [cm2]": area_cm2 + 0 * du,
                                      "e": c["e"]})
    (t,) = read_csv_tests(f, "undrained")
    _same(t, c, names=("eps1", "q", "p"))
    assert t.reading["derived"]["sig3"] == "cell - (back + du)" and t.reading["derived"]["q"] == "load / area"


def test_total_stresses_without_a_pore_pressure_are_refused(tmp_path, run):
    c, _ = run
    f = _write(tmp_path / "t.csv", {"eps1": c["eps1"], "epsv": c["epsv"], "sigma3": c["sig3"] + 100,
                                    "sigma1": c["sig1"] + 100, "e": c["e"]})
    with pytest.raises(ConfigError, match=r"total stresses \(cell, sig1_total\) but no pore pressure"):
        read_csv_tests(f, "drained")
    (t,) = read_csv_tests(f, "drained", columns={"sig3": "sigma3", "sig1": "sigma1"})  # they were effective after all
    np.testing.assert_allclose(t.data["p"], c["p"] + 100, rtol=1e-12)


def test_headers_granjax_does_not_know_are_refused_then_mapped(tmp_path, run):
    c, _ = run
    f = _write(tmp_path / "odd.csv", {"Strain A": c["eps1"], "Vol": c["epsv"], "Dev": c["q"], "Mean": c["p"],
                                      "e": c["e"]})
    with pytest.raises(ConfigError, match=r"missing column for 'eps1'.*header has Strain A, Vol, Dev, Mean, e"):
        read_csv_tests(f, "drained")
    (t,) = read_csv_tests(f, "drained", columns={"eps1": "Strain A", "epsv": "Vol", "q": "Dev", "p": "Mean"})
    _same(t, c)


def test_two_headers_for_one_quantity_are_refused(tmp_path, run):
    c, _ = run
    f = _write(tmp_path / "two.csv", {"eps1": c["eps1"], "epsv": c["epsv"], "q": c["q"], "p": c["p"],
                                      "p'": c["p"], "e": c["e"]})
    with pytest.raises(ConfigError, match=r"columns 'p', \"p'\" all read as 'p'"):
        read_csv_tests(f, "drained")


def test_a_file_is_filtered_before_its_tests_are_checked(tmp_path, run):
    c, _ = run
    rows = ["test,eps1,epsv,q,p,e"]
    rows += ["A," + ",".join(repr(float(c[k][j])) for k in ("eps1", "epsv", "q", "p", "e")) for j in range(5)]
    rows += ["B,0,0,0,100,0.7", "B,0.01,x,10,103,0.7", "B,0.02,0,20,107,0.7"]
    f = tmp_path / "ab.csv"
    f.write_text("\n".join(rows) + "\n")
    with pytest.raises(ConfigError, match=r"ab\.csv:8: non-numeric cell 'x'"):
        read_csv_tests(f, "drained", test_id="test")
    (a,) = read_csv_tests(f, "drained", test_id="test", only=["A"])
    assert a.id == "A"
    with pytest.raises(ConfigError, match="tests C not found"):
        read_csv_tests(f, "drained", test_id="test", only=["A", "C"])


def test_inspect_prints_how_each_test_was_read_and_draws_the_raw_curves(tmp_path, run, capsys):
    from granjax._cli import main
    from _images import assert_is_a_figure

    c, u = run
    f = _write(tmp_path / "odd.csv", {"Strain A": 100 * c["eps1"], "Volumetric strain (%)": 100 * c["epsv"], "Dev": c["q"],
                                      "p' (kPa)": c["p"], "Void ratio": c["e"]})
    png = tmp_path / "raw.png"
    assert main(["inspect", str(f), "--kind", "drained", "--columns", "eps1=Strain A", "--columns", "q=Dev",
                 "--units", "eps1=%", "-o", str(png)]) == 0
    out = capsys.readouterr().out
    assert "odd (" in out and "drained compression, constant cell pressure" in out and "p0 = 150 kPa" in out
    assert "eps1 <- 'Strain A' [%, given]" in out and "epsv <- 'Volumetric strain (%)' [%, header]" in out
    assert_is_a_figure(png)
    assert main(["inspect", str(f), "--kind", "drained", "-o", str(tmp_path / "no.png")]) == 2
    assert "missing column for 'eps1'" in capsys.readouterr().err and not (tmp_path / "no.png").exists()
    assert main(["inspect", str(f), "--kind", "drained", "--columns", "eps1"]) == 2
    assert "expected NAME=VALUE" in capsys.readouterr().err


def test_the_kind_is_read_from_the_columns_where_they_leave_no_doubt(tmp_path, run):
    c, u = run
    drained = _write(tmp_path / "d.csv", {k: c[k] for k in ("eps1", "epsv", "q", "p", "e")})
    (t,) = read_csv_tests(drained, "auto")
    assert t.kind == "drained" and "volumetric strain changes" in t.reading["kind"]
    und = _write(tmp_path / "u.csv", {"eps1": u["eps1"], "Cell pressure": 300 + u["sig3"][0] + 0 * u["q"],
                                      "Pore pressure": 300 + u["sig3"][0] - u["sig3"],
                                      "Axial stress": 300 + u["sig3"][0] - u["sig3"] + u["sig1"], "e": u["e"]})
    (t,) = read_csv_tests(und, "auto")
    assert t.kind == "undrained"
    _same(t, u, names=("eps1", "q", "p"))
    which = _write(tmp_path / "w.csv", {k: u[k] for k in ("eps1", "q", "p", "e")})
    with pytest.raises(ConfigError, match="cannot tell the kind of test from its columns"):
        read_csv_tests(which, "auto")


def test_init_writes_the_recommended_recipe_for_the_users_files(tmp_path, run, capsys):
    """``granjax init``: the user's drained and undrained files, each test's kind read from
    its columns; the recipe fits the drained tests from the data's own starts, predicts
    the undrained one, reads back, and is never written over."""
    import tomllib

    from granjax._cli import main
    from granjax.calibration._recipe import load_recipe as load_config

    c, u = run
    (tmp_path / "lab").mkdir()
    d = _write(tmp_path / "lab" / "drained.csv", {k: c[k] for k in ("eps1", "epsv", "q", "p", "e")})
    und = _write(tmp_path / "lab" / "undrained.csv", {"eps1 (%)": 100 * u["eps1"], "q (kPa)": u["q"],
                                                       "p' (kPa)": u["p"], "u (kPa)": 200 + u["p"][0] - u["p"],
                                                       "Void ratio": u["e"]})
    recipe = tmp_path / "my_sand.toml"
    assert main(["init", str(d), str(und), "-o", str(recipe)]) == 0
    assert "fitted on 1 test(s) (drained), 1 predicted (undrained)" in capsys.readouterr().out
    doc = tomllib.loads(recipe.read_text())
    assert doc["law"]["name"] == "evesque_compression" and doc["compare"]["law"] == ["mcc", "hypoplastic"]
    assert [t["path"] for t in doc["data"]] == ["lab/drained.csv"] and doc["validate"][0]["tests"] == ["undrained"]
    cfg = load_config(recipe)
    assert cfg.start_from["M"].startswith("recipe") and "M = " in recipe.read_text() and "# data: " in recipe.read_text()
    assert [t.kind for t in cfg.validate] == ["undrained"]
    assert "No oedometer" in recipe.read_text()
    assert main(["init", str(d), "-o", str(recipe)]) == 2
    assert "exists" in capsys.readouterr().err


def test_a_spreadsheet_export_with_semicolons_decimal_commas_and_a_units_row(tmp_path, run):
    """What a spreadsheet writes in many locales: ';' between cells, ',' as the decimal
    mark, the units on the line below the names."""
    c, _ = run
    lines = ["Axial strain;Volumetric strain;Deviator stress;p';Void ratio", "[%];[%];[kPa];[kPa];[-]"]
    lines += [";".join(f"{v:.10f}".replace(".", ",") for v in (100 * c["eps1"][j], 100 * c["epsv"][j], c["q"][j],
                                                               c["p"][j], c["e"][j])) for j in range(len(c["t"]))]
    f = tmp_path / "export.csv"
    f.write_text("\n".join(lines) + "\n")
    (t,) = read_csv_tests(f, "drained")
    for name in ("eps1", "epsv", "q", "p"):
        np.testing.assert_allclose(t.data[name], c[name], rtol=1e-8, atol=1e-9, err_msg=name)
    assert t.reading["file"] == {"delimiter": ";", "decimal": ",", "units_row": True}
    assert t.reading["units"]["eps1"] == {"unit": "%", "from": "header"}


def _percent_rows(c, delimiter=",", decimal="."):
    """A drained test's rows as a lab writes them: strains in %, stresses in kPa."""
    def cell(v):
        return f"{v:.12g}".replace(".", decimal)
    return [delimiter.join(cell(v) for v in (100 * c["eps1"][j], 100 * c["epsv"][j], c["q"][j], c["p"][j], c["e"][j]))
            for j in range(len(c["t"]))]


@pytest.mark.parametrize("delimiter, decimal", [(",", "."), (";", ","), ("\t", ".")])
def test_lines_above_the_header_are_passed_over_and_the_header_is_the_line_above_the_data(tmp_path, run, delimiter,
                                                                                             decimal):
    """Lab software writes what it knows of a test above the header (the lab, the sample,
    settings as ``key: value`` or ``key<delimiter>value``, numbers among them, a padded
    spreadsheet row): the header is the line above the data, or above its units line,
    wherever it is. The file is read as the same file without those lines, its line
    numbers are the file's own, and the reading says where the header was found."""
    c, _ = run
    d = delimiter
    preamble = ["Triaxial test report: sand X, drained, test 3", f"Date{d}2024{d}03{d}12", f"Cell pressure{d}150{d}kPa",
                "", f"Operator: A. N. Other{d}{d}{d}{d}", f"Sample{d}pluviated{d}dry"]
    header = d.join(["Axial strain", "Volumetric strain", "Deviator stress", "p'", "Void ratio"])
    units = d.join(["[%]", "[%]", "[kPa]", "[kPa]", "[-]"])
    rows = _percent_rows(c, d, decimal)
    plain = tmp_path / "plain.csv"
    plain.write_text("\n".join([header, units] + rows) + "\n")
    f = tmp_path / "report.csv"
    f.write_text("\n".join(preamble + [header, units] + rows) + "\n")
    (t,) = read_csv_tests(f, "auto")
    (ref,) = read_csv_tests(plain, "auto")
    assert t.kind == ref.kind == "drained"
    for name in ("eps1", "epsv", "q", "p"):
        np.testing.assert_array_equal(t.data[name], ref.data[name], err_msg=name)
        np.testing.assert_allclose(t.data[name], c[name], rtol=1e-9, atol=1e-10, err_msg=name)
    assert t.reading["units"] == ref.reading["units"] and t.reading["columns"] == ref.reading["columns"]
    assert t.reading["file"]["header_line"] == len(preamble) + 1 and "header_line" not in ref.reading["file"]
    assert t.reading["file"]["delimiter"] == {"\t": "tab"}.get(d, d) and t.reading["file"]["decimal"] == decimal
    np.testing.assert_array_equal(t.lines, ref.lines + len(preamble))
    from granjax.calibration._labtest import column_lines

    assert any(f"header on line {len(preamble) + 1}" in line for line in column_lines(t))
    # a bad cell is named by the file's own line
    bad = rows[:3] + [rows[3].replace(rows[3].split(d)[2], "x", 1)] + rows[4:]
    f.write_text("\n".join(preamble + [header, units] + bad) + "\n")
    with pytest.raises(ConfigError, match=rf"report\.csv:{len(preamble) + 6}: non-numeric cell 'x'"):
        read_csv_tests(f, "auto")


def test_a_header_with_no_name_granjax_knows_is_refused_naming_its_line_and_cells(tmp_path, run):
    """Where no header names a quantity granjax reads, the message says which line was
    taken as the header and what it holds (not an empty list of columns)."""
    c, _ = run
    f = _write(tmp_path / "odd.csv", {"Strain A": c["eps1"], "Vol": c["epsv"], "Dev": c["q"], "Mean": c["p"]})
    with pytest.raises(ConfigError, match=r"odd\.csv: no column of the header \(line 1: 'Strain A', 'Vol', 'Dev', "
                                          r"'Mean'\) is a quantity granjax reads.*columns\.eps1"):
        read_csv_tests(f, "auto")


def test_the_initial_void_ratio_is_read_from_a_line_above_the_header(tmp_path, run):
    """A file without a void-ratio column that states it above the header (``Initial void
    ratio: 0.75``, ``e0 = 0.75``, ``Void ratio after consolidation;0,75``) starts there;
    a void ratio after consolidation wins over an initial one; a column wins over both;
    the reading says which line it came from."""
    c, _ = run
    header = "Axial strain (%),Volumetric strain (%),Deviator stress (kPa),p' (kPa)"
    rows = [",".join(f"{v:.12g}" for v in (100 * c["eps1"][j], 100 * c["epsv"][j], c["q"][j], c["p"][j]))
            for j in range(len(c["t"]))]
    f = tmp_path / "t.csv"
    for lines, e0, at in ((["Sand X, test 3", "Initial void ratio: 0.75"], 0.75, 2), (["e0 = 0.7512"], 0.7512, 1),
                          (["Initial void ratio,0.80", "Void ratio after consolidation,0.7499,-"], 0.7499, 2),
                          (['"Test Name:","T3"', '"Anfangsporenzahl e0:","0.7498"'], 0.7498, 2)):
        f.write_text("\n".join(lines + [header] + rows) + "\n")
        (t,) = read_csv_tests(f, "drained")
        assert t.e0 == e0 and f"line {at}" in t.reading["e0"], (lines, t.e0, t.reading)
        assert "e" not in t.data
    with pytest.raises(ConfigError, match="no initial void ratio"):
        f.write_text("\n".join(["Sand X, test 3"] + [header] + rows) + "\n")
        read_csv_tests(f, "drained")
    with_e = header + ",Void ratio"
    rows_e = [r + f",{c['e'][j]:.12g}" for j, r in enumerate(rows)]
    f.write_text("\n".join(["Initial void ratio: 0.80", with_e] + rows_e) + "\n")
    (t,) = read_csv_tests(f, "drained")
    assert t.e0 == pytest.approx(c["e"][0], abs=1e-12) and "e0" not in t.reading


def test_a_files_format_is_read_from_its_name_whatever_its_case(tmp_path, run, capsys):
    """``TEST1.CSV`` (as Windows writes it), a tab-delimited ``.txt`` (a spreadsheet's "text"
    export) and a recipe's ``[[data]]`` naming a CSV file without ``format`` are read as
    CSV; a spreadsheet workbook is refused, saying how to export it; a ``.dat`` file and a
    folder stay KFS."""
    from granjax._cli import main
    from granjax.calibration._recipe import parse_block

    c, _ = run
    names = {"eps1": c["eps1"], "epsv": c["epsv"], "q": c["q"], "p": c["p"], "e": c["e"]}
    upper = _write(tmp_path / "TEST1.CSV", names)
    txt = tmp_path / "test2.txt"
    txt.write_text(upper.read_text().replace(",", "\t"))
    assert main(["inspect", str(upper), str(txt), "-o", str(tmp_path / "raw.png")]) == 0
    out = capsys.readouterr().out
    assert "TEST1 (" in out and "test2 (" in out and "delimiter 'tab'" in out
    (tmp_path / "book.xlsx").write_bytes(b"PK\x03\x04" + bytes(40))
    assert main(["inspect", str(tmp_path / "book.xlsx")]) == 2
    err = capsys.readouterr().err
    assert "book.xlsx" in err and "spreadsheet workbook" in err and "CSV" in err
    assert parse_block({"path": "lab.csv", "kind": "drained"}, tmp_path).format == "csv"
    assert parse_block({"path": "LAB.TXT"}, tmp_path).format == "csv"
    assert parse_block({"path": "TMD"}, tmp_path).format == "kfs"
    assert parse_block({"path": "TMD1.dat"}, tmp_path).format == "kfs"
    with pytest.raises(ConfigError, match=r"data\[0\].path: 'book.xls' is a spreadsheet workbook"):
        parse_block({"path": "book.xls"}, tmp_path)


def test_a_volumetric_strain_that_falls_from_the_start_of_compression_is_named(tmp_path, run):
    """Every drained compression at constant cell pressure or mean stress contracts at
    first (p rises, or the stress ratio starts at zero, below the characteristic state):
    a file whose volumetric strain falls from the start is most likely written dilation
    positive. It is read (a warning names the column and what it shows), not silently;
    the same file written contraction positive reads without a warning."""
    import warnings

    from granjax.calibration import DataWarning

    coarse, _ = run
    eps1 = np.linspace(0.0, 0.02, 41)  # a logger's rows: the start of the fixture's path, finely
    c = {k: np.interp(eps1, coarse["eps1"], coarse[k]) for k in ("epsv", "q", "p", "e")}
    c["eps1"] = eps1
    good = _write(tmp_path / "good.csv", {"eps1": c["eps1"], "epsv": c["epsv"], "q": c["q"], "p": c["p"], "e": c["e"]})
    with warnings.catch_warnings():
        warnings.simplefilter("error", DataWarning)
        read_csv_tests(good, "drained")
    flipped = _write(tmp_path / "flipped.csv", {"eps1": c["eps1"], "Volume change (%)": -100 * c["epsv"], "q": c["q"],
                                                "p": c["p"], "e": c["e"]})
    with pytest.warns(DataWarning, match=r"flipped\.csv.*'Volume change \(%\)'.*falls from the start of compression.*"
                                         r"dilation positive"):
        read_csv_tests(flipped, "drained", columns={"epsv": "Volume change (%)"})
    # a coarse logger (a row every 0.25 % of axial strain): its first three rows
    coarse_rows = {"eps1": eps1[::5], "epsv": -c["epsv"][::5], "q": c["q"][::5], "p": c["p"][::5], "e": c["e"][::5]}
    with pytest.warns(DataWarning, match="falls from the start of compression"):
        read_csv_tests(_write(tmp_path / "coarse.csv", coarse_rows), "drained")


def test_a_quantitys_own_sign_flips_that_column_alone(tmp_path, run):
    """``sign = {epsv = -1}`` reads a dilation-positive volumetric strain (and nothing
    else flipped); a sign of another size or of a quantity granjax does not sign is
    refused, naming it."""
    import warnings

    from granjax.calibration import DataWarning

    c, _ = run
    f = _write(tmp_path / "vol.csv", {"eps1": c["eps1"], "epsv": -c["epsv"], "q": c["q"], "p": c["p"], "e": c["e"]})
    with warnings.catch_warnings():
        warnings.simplefilter("error", DataWarning)
        (t,) = read_csv_tests(f, "drained", sign={"epsv": -1})
    _same(t, c)
    for bad, msg in (({"epsv": 2}, r"sign\.epsv = 2"), ({"e": -1}, r"sign\.e: .*not a quantity")):
        with pytest.raises(ConfigError, match=msg):
            read_csv_tests(f, "drained", sign=bad)


def test_the_command_lines_sign_flips_one_quantity_or_every_one(tmp_path, run, capsys):
    """``--sign epsv=-1`` is the recipe's ``sign = {epsv = -1}`` on the command line
    (``inspect``, a file-only ``calibrate``, and ``init``, which writes it into the
    recipe); ``--sign -1`` flips every signed column, as before; a sign other than ±1 or
    of a quantity granjax does not sign is refused, naming the option."""
    import tomllib
    import warnings

    from granjax._cli import main
    from granjax.calibration import DataWarning

    c, _ = run
    f = _write(tmp_path / "vol.csv", {"eps1": c["eps1"], "epsv": -c["epsv"], "q": c["q"], "p": c["p"], "e": c["e"]})
    with warnings.catch_warnings():
        warnings.simplefilter("error", DataWarning)
        assert main(["inspect", str(f), "--kind", "drained", "--sign", "epsv=-1", "-o", str(tmp_path / "a.png")]) == 0
        assert main(["init", str(f), "--kind", "drained", "--sign", "epsv=-1", "-o", str(tmp_path / "r.toml")]) == 0
    (data,) = tomllib.loads((tmp_path / "r.toml").read_text())["data"]
    assert data["sign"] == {"epsv": -1.0}
    capsys.readouterr()
    assert main(["inspect", str(f), "--kind", "drained", "-o", str(tmp_path / "b.png")]) == 0
    assert "(or --sign epsv=-1)" in capsys.readouterr().err  # the warning names the option too
    tension = _write(tmp_path / "tension.csv", {"eps1": -c["eps1"], "epsv": -c["epsv"], "q": -c["q"], "p": -c["p"],
                                                "e": c["e"]})
    assert main(["inspect", str(tension), "--kind", "drained", "--sign", "-1", "-o", str(tmp_path / "c.png")]) == 0
    capsys.readouterr()
    for bad, msg in (("epsv=2", r"--sign epsv=2: .*1 or -1"), ("e=-1", r"--sign e=-1: .*not a quantity"),
                     ("0.5", r"--sign 0\.5: .*1 or -1")):
        assert main(["inspect", str(f), "--sign", bad]) == 2
        assert re.search(msg, capsys.readouterr().err), bad


def _raw_triaxial(c, h0=0.1, d0=0.05):
    """What a triaxial cell's transducers give for the path ``c`` (log strains, kPa): the
    ram's displacement (mm, from 0.4 mm), the volume change (cm3), the load (kN) over the
    corrected area, the effective confining pressure."""
    eng1, engv = -np.expm1(-c["eps1"]), -np.expm1(-c["epsv"])
    area = np.pi / 4 * d0**2 * (1 - engv) / (1 - eng1)
    return {"Axial displacement (mm)": 0.4 + 1e3 * h0 * eng1,
            "Volume change (cm3)": 1e6 * np.pi / 4 * d0**2 * h0 * engv,
            "Axial load (kN)": c["q"] * area, "Effective confining pressure (kPa)": c["p"] - c["q"] / 3}


def _with_lines_above(path, lines):
    path.write_text("\n".join(lines) + "\n" + path.read_text(), encoding="utf-8")
    return path


def test_raw_displacement_volume_change_and_load_are_read_over_the_stated_specimen(tmp_path, run):
    """A file of what the transducers measured (displacement, volume change, load) is
    read over the specimen's height and diameter stated above its header: eps1 = ΔH/H0,
    epsv = ΔV/V0 (engineering, from the first row), q = load over the corrected area
    A0 (1 − εv)/(1 − ε1). It gives the test the strain and stress columns give; the
    dimensions a recipe gives win over the file's; an oedometer's load acts on its ring."""
    from granjax.calibration._kinds import OEDOMETER_SEATING_STRESS

    c, _ = run
    f = _with_lines_above(_write(tmp_path / "raw.csv", _raw_triaxial(c)),
                          ["Sample: sand X, CD 150", "Initial height (mm):,100", "Initial diameter,50,mm",
                           "Initial void ratio: 0.75"])
    (t,) = read_csv_tests(f, "auto")
    assert t.kind == "drained" and t.e0 == 0.75
    _same(t, c, ("eps1", "epsv"))
    np.testing.assert_allclose(t.data["q"], c["q"], rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(t.data["p"], c["p"], rtol=1e-12, atol=1e-9)
    assert t.reading["derived"]["eps1"] == "disp / H0 (H0 = 100 mm from line 2)"
    assert "A0 (1 - epsv) / (1 - eps1)" in t.reading["derived"]["area"]
    # an undrained test: its volume change stays put, its pore pressure rises
    _, u = run
    eng1 = -np.expm1(-u["eps1"])
    und = _write(tmp_path / "cu.csv", {"Axial displacement (mm)": 100 * eng1, "Volume change (cm3)": 0 * eng1 + 1.5,
                                       "Axial load (kN)": u["q"] * np.pi / 4 * 0.05**2 / (1 - eng1),
                                       "Cell pressure (kPa)": 0 * eng1 + 450.0,
                                       "Pore pressure (kPa)": 450.0 - (u["p"] - u["q"] / 3), "e": u["e"]})
    (cu,) = read_csv_tests(und, "auto", specimen={"height": 100, "diameter": 50})
    assert cu.kind == "undrained"
    np.testing.assert_allclose(cu.data["q"], u["q"], rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(cu.data["p"], u["p"], rtol=1e-12, atol=1e-9)
    # the dimensions given win: a specimen 10 % taller reads strains 10 % smaller
    (g,) = read_csv_tests(f, "auto", specimen={"height": "11 cm", "diameter": 50})
    np.testing.assert_allclose(-np.expm1(-g.data["eps1"]), -np.expm1(-c["eps1"]) / 1.1, rtol=1e-12, atol=1e-15)
    # an oedometer: settlement over the height, the load over the ring's area
    sig1 = np.linspace(5.0, 800.0, 30)
    eng = 0.02 * np.log(sig1 / 5.0)
    oed = _with_lines_above(_write(tmp_path / "oed.csv", {"Settlement (mm)": 20 * eng,
                                                          "Load (kN)": sig1 * np.pi / 4 * 0.07**2}),
                            ["Height = 20 mm", "Diameter = 70 mm", "e0 = 0.8"])
    (o,) = read_csv_tests(oed, "auto")
    assert o.kind == "oedometric" and o.reading["derived"]["area"].startswith("A0 (D0 = 70 mm")
    np.testing.assert_allclose(o.data["sig1"], sig1, rtol=1e-12)
    np.testing.assert_allclose(o.data["eps1"], -np.log1p(-eng), rtol=1e-12)
    # its void ratio (compared by a fit) follows from its strain: no lateral strain
    np.testing.assert_allclose(o.data["e"], 0.8 - 1.8 * eng, rtol=1e-12)
    assert o.e0 == pytest.approx(float(np.interp(OEDOMETER_SEATING_STRESS, sig1, 0.8 - 1.8 * eng)), rel=1e-12)
    (s,) = read_csv_tests(_write(tmp_path / "strains.csv", {"sig1": sig1, "eps1": -np.log1p(-eng)}), "oedometric",
                          e0=0.8)
    np.testing.assert_allclose(s.data["e"], o.data["e"], rtol=1e-12)
    gj.calibration.prepare_tests([s], 30)  # (a fit compares its e)


def test_raw_measurements_without_the_specimens_dimensions_are_refused_naming_what_is_missing(tmp_path, run):
    c, _ = run
    raw = _raw_triaxial(c)
    f = _write(tmp_path / "raw.csv", dict(raw, e=c["e"]))
    with pytest.raises(ConfigError, match=r"column 'Axial displacement \(mm\)' needs the specimen's height: state "
                                          r"it above the header .*specimen = \{height = \.\.\.\}"):
        read_csv_tests(f, "drained")
    with pytest.raises(ConfigError, match=r"column 'Volume change \(cm3\)' needs the specimen's diameter"):
        read_csv_tests(f, "drained", specimen={"height": 100})
    with pytest.raises(ConfigError, match=r"the specimen's height \(line 1: 'Height \(m\) \| 100'\) = 100 m: a "
                                          r"specimen is 5 mm to 1 m; give its unit"):
        read_csv_tests(_with_lines_above(_write(tmp_path / "m.csv", dict(raw, e=c["e"])), ["Height (m),100"]),
                       "drained", specimen={"diameter": 50})
    with pytest.raises(ConfigError, match=r"specimen.width: not a specimen dimension"):
        read_csv_tests(f, "drained", specimen={"width": 50})
    bare = _write(tmp_path / "bare.csv", {"Axial displacement": raw["Axial displacement (mm)"], "epsv": c["epsv"],
                                          "q": c["q"], "p": c["p"], "e": c["e"]})
    with pytest.raises(ConfigError, match=r"column 'Axial displacement' \(length\) states no unit: give it "
                                          r"\(units.disp = \"mm\", say\)"):
        read_csv_tests(bare, "drained", specimen={"height": 100})


def test_the_command_lines_specimen_reads_a_raw_file_and_init_writes_it(tmp_path, run, capsys):
    import tomllib

    from granjax._cli import main

    c, _ = run
    f = _write(tmp_path / "raw.csv", dict(_raw_triaxial(c), e=c["e"]))
    assert main(["inspect", str(f), "--specimen", "height=100", "--specimen", "diameter=5cm",
                 "-o", str(tmp_path / "a.png")]) == 0
    out = capsys.readouterr().out
    assert "drained" in out and "disp / H0 (H0 = 100 mm)" in out
    assert main(["init", str(f), "--specimen", "height=100", "--specimen", "diameter=5cm",
                 "-o", str(tmp_path / "r.toml")]) == 0
    (data,) = tomllib.loads((tmp_path / "r.toml").read_text())["data"]
    assert data["specimen"] == {"height": "100", "diameter": "5cm"}
    assert main(["inspect", str(f), "-o", str(tmp_path / "b.png")]) == 2
    assert "needs the specimen's height" in capsys.readouterr().err


def test_a_files_own_strains_win_over_its_raw_measurements(tmp_path, run):
    """A file with strain columns and the displacement and volume change they came from
    (without units, and no specimen stated) reads its strains, as before; the raw
    columns are listed as not read."""
    c, _ = run
    raw = _raw_triaxial(c)
    f = _write(tmp_path / "both.csv", {"eps1": c["eps1"], "epsv": c["epsv"], "q": c["q"], "p": c["p"], "e": c["e"],
                                       "Axial displacement": raw["Axial displacement (mm)"],
                                       "Volume change": raw["Volume change (cm3)"]})
    (t,) = read_csv_tests(f, "drained")
    _same(t, c)
    assert t.reading["unread"] == ["Axial displacement", "Volume change"] and not t.reading["derived"]


def test_a_file_of_a_tests_stages_reads_its_last_from_the_state_the_stages_before_left(tmp_path, run):
    """A whole test exported in one file (a ``Stage Number`` column: saturation,
    consolidation, shearing) reads its last stage by default, or the one asked for. The
    specimen's initial height, diameter and void ratio stated above the header are
    carried to the stage's start by the displacement and volume change of the stages
    before it: the reading equals the shearing's own strains, stresses and void ratio."""
    from granjax.calibration import DataWarning

    c, _ = run
    h_init, d_init, e_init = 0.1, 0.05, 0.8
    v_init = np.pi / 4 * d_init**2 * h_init
    dh, dv = 0.5e-3, 1.0e-6  # the consolidation's settlement and the water it gave off
    h, v = h_init - dh, v_init - dv
    d = np.sqrt(4 * v / (np.pi * h))
    raw = _raw_triaxial(c, h0=h, d0=d)
    shear = {"Axial displacement (mm)": 1e3 * dh + raw["Axial displacement (mm)"] - 0.4,
             "Volume change (cm3)": 1e6 * dv + raw["Volume change (cm3)"], "Axial load (kN)": raw["Axial load (kN)"],
             "Effective confining pressure (kPa)": raw["Effective confining pressure (kPa)"]}
    n = 8
    earlier = {"Axial displacement (mm)": np.r_[np.zeros(n), np.linspace(0, 1e3 * dh, n)],
               "Volume change (cm3)": np.r_[np.zeros(n), np.linspace(0, 1e6 * dv, n)],
               "Axial load (kN)": np.zeros(2 * n),
               "Effective confining pressure (kPa)": np.r_[np.full(n, 10.0), np.linspace(10, 150, n)]}
    cols = {"Stage Number": np.r_[np.full(n, 1.0), np.full(n, 2.0), np.full(len(c["eps1"]), 3.0)]}
    cols.update({k: np.r_[earlier[k], shear[k]] for k in shear})
    f = _with_lines_above(_write(tmp_path / "stages.csv", cols),
                          ["Initial height (mm),100", "Initial diameter (mm),50", f"Initial void ratio,{e_init}"])
    (t,) = read_csv_tests(f, "auto")
    assert t.kind == "drained" and t.reading["stage"] == "stage 3 of 1, 2, 3 (the last; stage = N reads another)"
    assert "Stage Number" not in t.reading["unread"]
    _same(t, c, ("eps1", "epsv"))
    np.testing.assert_allclose(t.data["q"], c["q"], rtol=1e-10, atol=1e-8)
    assert t.e0 == pytest.approx(e_init - (1 + e_init) * dv / v_init, rel=1e-12)
    assert int(t.lines[0]) == 3 + 1 + 2 * n + 1  # the stage's first row, by its own line
    (same,) = read_csv_tests(f, "auto", stage=3)
    _same(same, c, ("eps1", "epsv"))
    with pytest.raises(ConfigError, match=r"stage = 7: column 'Stage Number' holds stages 1, 2, 3"):
        read_csv_tests(f, "auto", stage=7)
    with pytest.raises(ConfigError, match=r"stage = 2, but no column of the header numbers stages"):
        read_csv_tests(_write(tmp_path / "one.csv", {k: c[k] for k in ("eps1", "epsv", "q", "p", "e")}), "drained",
                       stage=2)
    # the initial void ratio of a file without a volume change cannot be carried: named
    strains = {"Stage Number": np.r_[np.full(n, 2.0), np.full(len(c["eps1"]), 3.0)]}
    strains.update({k: np.r_[np.zeros(n) if k != "p" else np.full(n, 150.0), c[k]] for k in ("eps1", "epsv", "q", "p")})
    g = _with_lines_above(_write(tmp_path / "strains.csv", strains), ["Initial void ratio: 0.8"])
    with pytest.warns(DataWarning, match=r"e0 from line 1: .* is the void ratio before .* give e0"):
        (s,) = read_csv_tests(g, "drained")
    _same(s, c)
