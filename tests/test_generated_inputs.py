"""Generated inputs (hypothesis): random programs and random corruptions of lab files.

Every case either works (finite results, its rows honoured) or fails with a
:class:`granjax.ConfigError` whose message is one line naming the field or the file
position: never another exception, a NaN, or a silent pass."""

import math
import re

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

import granjax as gj
from granjax._status import ConfigError

CASES = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])

# --- programs -------------------------------------------------------------------------------
PRESETS = ["isotropic", "drained_triaxial", "drained_extension", "constant_p", "undrained", "oedometric",
           "proportional", "true_triaxial", "rows", "triaxial"]
UNTILS = ["eps1 >= 0.01", "q >= 50", "p <= 10", "p >= 300", "eps1 <= -0.002", "sig1 >= 500", "t >= 5",
          "foo >= 1", "eps1 => 1", "eps1 >= abc", "", "epsv >= 0.001"]
#: a message that names its field begins with it (``stages[1].rate = ...``, ``law 'evesque': ...``)
FIELD = re.compile(r"^(<dict>: )?'?(law\b|initial\b|stages\b|solver\b|until\b)")

junk = st.one_of(st.just(0.0), st.floats(allow_nan=True), st.text(max_size=3), st.booleans(), st.floats(-1e6, -1e-3))


def maybe(draw, valid, bad_share=6):
    """``valid`` mostly; one draw in ``bad_share`` a junk value (so most programs are valid)."""
    return draw(junk) if draw(st.integers(0, bad_share - 1)) == 0 else draw(valid)


GOOD_UNTIL = {"isotropic": "p >= 300", "drained_triaxial": "eps1 >= 0.01", "drained_extension": "eps1 <= -0.002",
              "constant_p": "eps1 >= 0.01", "undrained": "eps1 >= 0.01", "oedometric": "sig1 >= 500",
              "proportional": "p >= 300", "true_triaxial": "eps1 >= 0.01", "rows": "t >= 5", "triaxial": "q >= 50"}


@st.composite
def stage_specs(draw):
    preset = PRESETS[draw(st.integers(0, len(PRESETS) - 1))]
    good = draw(st.integers(0, 3)) > 0
    spec = {"preset": preset, "until": GOOD_UNTIL[preset] if good else draw(st.sampled_from(UNTILS))}
    if preset != "rows" or draw(st.booleans()):
        spec["rate"] = maybe(draw, st.floats(-1e-2, 1e-2, allow_nan=False))
    if preset == "proportional":
        spec["k"] = maybe(draw, st.floats(-1.0, 3.0))
    if preset == "true_triaxial":
        spec["b"] = maybe(draw, st.floats(0.0, 1.0))
    if preset == "undrained" and draw(st.booleans()):
        spec["branch"] = draw(st.sampled_from(["characteristic", "through", "sideways"]))
    if preset == "rows":
        spec["S"] = draw(st.sampled_from([[[0, 1, 0], [0, 0, 1], [0, 0, 0]], [[1, 0, 0]], "abc"]))
        spec["E"] = draw(st.sampled_from([[[0, 0, 0], [0, 0, 0], [1, 0, 0]], [[0, 0, 0]] * 3]))
        spec["rates"] = draw(st.sampled_from([[0, 0, 1e-3], [0, 0], None]))
    if draw(st.integers(0, 9)) == 0:
        spec["colour"] = "blue"
    return spec


@st.composite
def programs(draw):
    params = {}
    valid = {"M": st.floats(0.3, 5.0), "E_ref": st.floats(1e3, 1e5), "k_u": st.floats(1.0, 5.0),
             "nu_u": st.floats(-0.5, 0.45), "n": st.floats(0.0, 1.0), "lam": st.floats(0.0, 0.1),
             }
    for name in draw(st.lists(st.sampled_from(sorted(valid)), max_size=3)):
        params[name] = maybe(draw, valid[name])
    if draw(st.integers(0, 9)) == 0:
        params["bogus"] = 1.0
    init = {}
    if draw(st.integers(0, 9)):
        init["p"] = maybe(draw, st.floats(5.0, 500.0))
    if draw(st.integers(0, 9)):
        init["e"] = maybe(draw, st.floats(0.4, 1.2))
    law = "evesque" if draw(st.integers(0, 5)) else draw(st.sampled_from(["mcc", "nope", "evesque_induced"]))
    doc = {"law": {"name": law, "params": params}, "initial": init,
           "stages": draw(st.lists(stage_specs(), min_size=0 if draw(st.integers(0, 9)) == 0 else 1, max_size=3))}
    if draw(st.integers(0, 9)) == 0:
        doc["solver"] = {"rtol": maybe(draw, st.floats(1e-10, 1e-3), 2)}
    return doc


def _one_line_naming(exc, pattern):
    msg = str(exc)
    assert "\n" not in msg and msg.strip(), msg
    assert pattern.search(msg), msg


@CASES
@given(doc=programs())
def test_random_programs_parse_or_name_the_field(doc):
    try:
        cfg = gj.parse_program(doc)
        gj.driver._simulate.validate(cfg.law, cfg.params, cfg.program, cfg.state0)
    except ConfigError as exc:
        event("ConfigError")
        _one_line_naming(exc, FIELD)
        return
    except ValueError as exc:  # value checks of simulate(): must name the field too
        event("ValueError from validate")
        _one_line_naming(exc, re.compile(r"^(law\b|initial\b|stages\[\d+\]|program\b)"))
        return
    event("valid")
    _holds_what_the_document_says(doc, cfg)


def _number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _holds_what_the_document_says(doc, cfg):
    """A program that parsed and validated holds the document's values, each where it was
    written: junk that passed would show here (a key dropped, a value changed)."""
    params = doc["law"]["params"]
    assert "bogus" not in params, "an unknown parameter was accepted"
    for k, v in params.items():
        assert _number(v) and float(cfg.params[k]) == float(v), (k, v)
    init = doc["initial"]
    if "p" in init:
        assert _number(init["p"]) and float(np.mean(np.asarray(cfg.state0.sigma))) == pytest.approx(init["p"])
    if "e" in init:
        assert _number(init["e"]) and float(cfg.state0.v) == pytest.approx(1.0 + init["e"])
    assert len(cfg.program) == len(doc["stages"])
    for spec, stage in zip(doc["stages"], cfg.program.stages):
        assert "colour" not in spec, "an unknown stage key was accepted"
        quantity, op, value = spec["until"].split()
        assert (stage.until.quantity, stage.until.op, float(stage.until.value)) == (quantity, op, float(value))
        if "rate" in spec:
            assert _number(spec["rate"]) and spec["rate"] != 0.0, spec


@settings(max_examples=20, deadline=None)
@given(p=st.floats(20.0, 400.0), e=st.floats(0.55, 1.0), M=st.floats(0.8, 3.0),
       preset=st.sampled_from(["drained_triaxial", "isotropic", "oedometric", "constant_p", "undrained"]),
       rate=st.floats(1e-4, 5e-3), sign=st.sampled_from([1.0, -1.0]))
def test_random_valid_programs_run_finite_and_honour_their_rows(p, e, M, preset, rate, sign):
    """Valid one-stage programs (two structures: drained-like and undrained) run with finite
    results and their rows honoured at every saved point, or fail with a status code."""
    until = {"drained_triaxial": "eps1 >= 0.02", "isotropic": "p >= 800", "oedometric": "sig1 >= 800",
             "constant_p": "eps1 >= 0.02", "undrained": "eps1 >= 0.02"}[preset]
    if preset in ("isotropic", "oedometric"):
        rate *= 1000.0
    doc = {"law": {"name": "evesque", "params": {"M": M}}, "initial": {"p": p, "e": e},
           "stages": [{"preset": preset, "rate": sign * rate, "until": until}]}
    cfg = gj.parse_program(doc)
    tr = gj.simulate(cfg.law, cfg.params, cfg.program, cfg.state0, cfg.options)
    c = tr.columns()
    for name in ("sig1", "sig3", "eps1", "epsv", "p", "q", "e"):
        assert np.all(np.isfinite(c[name])), name
    status = int(tr.status[0])
    event(gj.Status(status).name)
    assert status in {s.value for s in gj.Status}
    if sign > 0:  # loading in the direction of each preset's stop condition: it must be reached
        assert status == gj.Status.OK, gj.Status.describe(status)
    if status == gj.Status.OK:
        stage = cfg.program.stages[0]
        dsig = np.diff(np.asarray(tr.sigma)[np.asarray(tr.valid)], axis=0)
        deps = np.diff(np.asarray(tr.eps)[np.asarray(tr.valid)], axis=0)
        lhs = dsig @ np.asarray(stage.S).T + deps @ np.asarray(stage.E).T
        # imposed rows: constant rates integrate exactly; a zero row stays zero
        zero_rows = [i for i in range(3) if float(np.asarray(stage.b)[i]) == 0.0]
        scale = 1.0 + np.max(np.abs(dsig))
        assert np.max(np.abs(lhs[:, zero_rows]), initial=0.0) < 1e-8 * scale
    else:
        with pytest.raises(gj.SimulationError):
            gj.check(tr, cfg.program)


# --- lab files --------------------------------------------------------------------------------
def _valid_csv_rows():
    eps1 = np.linspace(0.0, 0.1, 25)
    q = 300 * (1 - np.exp(-eps1 / 0.01))
    epsv = 0.01 * np.sin(20 * eps1)
    p = 100 + q / 3
    e = 0.7 - 0.5 * epsv
    return ["eps1,epsv,q,p,e"] + [",".join(repr(float(x)) for x in row) for row in zip(eps1, epsv, q, p, e)]


CELL_JUNK = ["", "abc", "nan", "inf", "1e999", "-5", "7.5", "1,5", " 0.1 ", "--", "0x10"]


@st.composite
def corrupted_files(draw):
    rows = _valid_csv_rows()
    kind = draw(st.sampled_from(["cell", "drop_row", "drop_column", "short_row", "separator", "bom",
                                 "latin1", "header_units", "duplicate_header", "empty", "reverse",
                                 "constant_eps1", "e_out_of_range", "none"]))
    event(kind)
    enc = "utf-8"
    if kind == "cell":
        i = draw(st.integers(1, len(rows) - 1))
        cells = rows[i].split(",")
        j = draw(st.integers(0, len(cells) - 1))
        cells[j] = draw(st.sampled_from(CELL_JUNK))
        rows[i] = ",".join(cells)
    elif kind == "drop_row":
        del rows[draw(st.integers(1, len(rows) - 1))]
    elif kind == "drop_column":
        j = draw(st.integers(0, 4))
        rows = [",".join(c for k, c in enumerate(r.split(",")) if k != j) for r in rows]
    elif kind == "short_row":
        i = draw(st.integers(1, len(rows) - 1))
        rows[i] = ",".join(rows[i].split(",")[:3])
    elif kind == "separator":
        sep = draw(st.sampled_from([";", "\t", " "]))
        rows = [r.replace(",", sep) for r in rows]
    elif kind == "bom":
        rows[0] = "\ufeff" + rows[0]
    elif kind == "latin1":
        rows[0] = rows[0].replace("q", "q°")
        enc = "latin-1"
    elif kind == "header_units":
        rows[0] = "eps1 [-],epsv [-],q [kPa],p [kPa],e [-]"
    elif kind == "duplicate_header":
        rows.insert(draw(st.integers(1, len(rows))), rows[0])
    elif kind == "empty":
        rows = rows[: draw(st.integers(0, 2))]
    elif kind == "reverse":
        rows = [rows[0]] + rows[1:][::-1]
    elif kind == "constant_eps1":
        rows = [rows[0]] + [",".join(["0.0"] + r.split(",")[1:]) for r in rows[1:]]
    elif kind == "e_out_of_range":
        i = draw(st.integers(1, len(rows) - 1))
        cells = rows[i].split(",")
        cells[4] = draw(st.sampled_from(["7.5", "0.05", "-0.3"]))
        rows[i] = ",".join(cells)
    newline = draw(st.sampled_from(["\n", "\r\n"]))
    return kind, (newline.join(rows) + newline).encode(enc)


@CASES
@given(case=corrupted_files())
def test_corrupted_lab_files_read_or_name_the_position(tmp_path_factory, case):
    kind, raw = case
    path = tmp_path_factory.mktemp("lab") / "test.csv"
    path.write_bytes(raw)
    try:
        tests = gj.read_csv_tests(path, "drained")
    except ConfigError as exc:
        if kind in ("none", "bom", "drop_row"):  # still valid files
            pytest.fail(f"{kind}: refused: {exc}")
        _one_line_naming(exc, re.compile(re.escape(str(path))))
        return
    if kind in ("e_out_of_range", "constant_eps1", "latin1", "empty"):
        pytest.fail(f"{kind}: read without an error")
    for t in tests:
        assert t.n >= 3 and t.e0 is not None and math.isfinite(t.e0)
        for name, col in t.data.items():
            assert np.all(np.isfinite(col)), name
        assert np.ptp(t.data["eps1"]) > 0
