"""The package's shape: a library that changes no process-wide setting on import, layers
that import only downwards, a report that formats and runs no model, and a command line
that checks where it writes before it works."""

import ast
import re
import json
import subprocess
import sys
from pathlib import Path

import pytest

import granjax as gj

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "granjax"


def _fresh(code: str, env_drop=("XLA_FLAGS", "EQX_ON_ERROR")) -> dict:
    """Run ``code`` in a fresh interpreter (without the suite's settings); it prints JSON."""
    import os

    env = {k: v for k, v in os.environ.items() if k not in env_drop}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_import_granjax_leaves_xla_flags_equinox_and_jax_cache_classes_alone():
    got = _fresh(
        "import gc, os, json\n"
        "from equinox import _errors\n"
        "from jax._src import lru_cache\n"
        "before = (os.environ.get('XLA_FLAGS'), _errors.EQX_ON_ERROR, lru_cache.LRUCache._evict_if_needed)\n"
        "import granjax, jax\n"
        "after = (os.environ.get('XLA_FLAGS'), _errors.EQX_ON_ERROR, lru_cache.LRUCache._evict_if_needed)\n"
        "print(json.dumps({'flags': [before[0], after[0]], 'mode': [before[1], after[1]], 'gc': gc.get_threshold(),\n"
        "                  'evict_same': before[2] is after[2], 'cache_dir': jax.config.values['jax_compilation_cache_dir'],\n"
        "                  'x64': jax.config.values['jax_enable_x64']}))")
    assert got["flags"] == [None, None]
    assert got["mode"][0] == got["mode"][1] == "raise"
    assert got["evict_same"] and not got["cache_dir"]
    assert got["gc"][0] == 700  # Python's default collector
    assert got["x64"]  # the one documented exception


def test_a_users_float32_program_still_runs_in_float32_beside_granjax():
    got = _fresh(
        "import json, jax, jax.numpy as jnp\n"
        "import granjax as gj\n"
        "f = jax.jit(lambda x: jnp.sin(x) * 2.0)\n"
        "y = f(jnp.ones(4, dtype=jnp.float32))\n"
        "law = gj.EvesqueIsotropic()\n"
        "z = law.zones(law.default_params(), jnp.array([150.0, 100.0, 100.0]), 1.7, law.init_internal(None, 0, 0))\n"
        "print(json.dumps({'user': str(y.dtype), 'granjax': str(z.A.dtype), 'ok': bool(jnp.all(jnp.isfinite(z.A)))}))")
    assert got == {"user": "float32", "granjax": "float64", "ok": True}


def test_configure_runtime_is_the_one_opt_in(tmp_path):
    got = _fresh(
        "import json, os\n"
        f"os.environ['GRANJAX_CACHE_DIR'] = {str(tmp_path)!r}\n"
        "import gc, granjax, jax\n"
        "from equinox import _errors\n"
        "applied = granjax.configure_runtime()\n"
        "print(json.dumps({'flags': os.environ.get('XLA_FLAGS'), 'mode': _errors.EQX_ON_ERROR,\n"
        "                  'gc': gc.get_threshold(),\n"
        "                  'cache': jax.config.values['jax_compilation_cache_dir'],\n"
        "                  'max_size': jax.config.values['jax_compilation_cache_max_size'],\n"
        "                  'applied': {k: (str(v) if v is not None else None) for k, v in applied.items()}}))")
    assert got["mode"] == "nan" and got["cache"].startswith(str(tmp_path))
    assert got["max_size"] == -1  # no JAX limit: its eviction would scan the folder on every write
    assert got["applied"]["nan_checks"] == "True"
    assert got["applied"]["fewer_collections"] == "True" and got["gc"][0] == 100_000
    import jaxlib

    if jaxlib.__version__.startswith("0.10."):  # the versions the flags were measured on
        assert "xla_cpu_use_fusion_emitters=false" in got["flags"]
        assert "xla_cpu_experimental_ynn_fusion_type=-reduce" in got["flags"]


def test_the_collector_threshold_is_raised_only_from_pythons_default():
    import gc

    from granjax._runtime._gc import FIRST_GENERATION, prefer_fewer_collections

    saved = gc.get_threshold()
    try:
        gc.set_threshold(700, 10, 10)
        assert prefer_fewer_collections() and gc.get_threshold() == (FIRST_GENERATION, 10, 10)
        gc.set_threshold(5_000, 10, 10)  # the user's own choice
        assert not prefer_fewer_collections() and gc.get_threshold() == (5_000, 10, 10)
        gc.set_threshold(700, 10, 10)
        gc.disable()
        assert not prefer_fewer_collections() and gc.get_threshold()[0] == 700
    finally:
        gc.enable()
        gc.set_threshold(*saved)


def _imports(path: Path):
    """The granjax modules ``path`` imports (absolute dotted names), lazily or not."""
    tree = ast.parse(path.read_text())
    rel = path.relative_to(ROOT).with_suffix("")
    package = list(rel.parts[:-1]) if rel.name != "__init__" else list(rel.parts[:-1])
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level:
            base = package[: len(package) - node.level + 1]
            mod = ".".join(base + ([node.module] if node.module else []))
            if node.module:
                out.add(mod)
            else:  # ``from .. import driver``: the subpackage, not the package's surface
                out.update(f"{mod}.{a.name}" for a in node.names)
        elif isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] == "granjax":
            out.add(node.module)
            out.update(f"{node.module}.{a.name}" for a in node.names if node.module == "granjax")
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.split(".")[0] == "granjax")
    return out


def _module_graph():
    """``{module: the granjax modules it imports}`` over the package's files (a package by
    its ``__init__``), lazy imports included."""
    files = {".".join(p.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__"): p
             for p in PKG.rglob("*.py")}
    return {mod: {m for m in _imports(path) if m in files and m != mod} for mod, path in files.items()}


def test_no_two_modules_import_each_other_even_lazily():
    """The import graph has no circle (a lazy import inside a function counts: a circle is
    two modules that need each other, wherever the import is written). A package's
    ``__init__`` re-exporting its submodules is not an edge back."""
    graph = _module_graph()
    for mod in graph:  # an __init__'s own submodules, and the root's re-exports, are its surface
        if (PKG / Path(*mod.split(".")[1:]) / "__init__.py").exists():
            graph[mod] = {m for m in graph[mod] if not m.startswith(mod + ".")}
    graph["granjax"] = set()
    state, cycles = {}, []

    def visit(m, stack):
        state[m] = 1
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                cycles.append(stack[stack.index(n):] + [n])
            elif n not in state:
                visit(n, stack + [n])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
    assert not cycles, cycles


def test_the_import_reader_sees_absolute_imports_too(tmp_path):
    """An ``import granjax`` or ``from granjax.x import y`` inside the package is an import
    like a relative one: the layer test must see it."""
    path = ROOT / "granjax" / "calibration" / "_probe_for_the_test.py"
    try:
        path.write_text("import granjax\nfrom granjax.driver import _simulate\ndef f():\n    import granjax.sweep\n")
        assert _imports(path) >= {"granjax", "granjax.driver", "granjax.sweep"}
    finally:
        path.unlink()


def test_the_driver_never_asks_a_law_what_it_is():
    """Outside ``granjax/laws`` no module checks a law's class (``isinstance`` on a class
    of the laws package, or a helper like the former ``_is_rate_law``): the driver, the
    calibration and the sweeps ask every law the same questions (``row_reduction``,
    ``row_response``, ``no_response``, ``start_for``)."""
    law_classes = set()
    for path in (PKG / "laws").rglob("*.py"):
        law_classes |= {n.name for n in ast.walk(ast.parse(path.read_text())) if isinstance(n, ast.ClassDef)}
    bad = []
    for path in PKG.rglob("*.py"):
        if (PKG / "laws") in path.parents:
            continue
        text = path.read_text()
        if "_is_rate_law" in text:
            bad.append(f"{path.relative_to(ROOT)}: _is_rate_law")
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "isinstance" and len(node.args) == 2:
                names = {n.id if isinstance(n, ast.Name) else n.attr for n in ast.walk(node.args[1])
                         if isinstance(n, (ast.Name, ast.Attribute))}
                if names & law_classes:
                    bad.append(f"{path.relative_to(ROOT)}:{node.lineno}: isinstance(..., {sorted(names & law_classes)})")
    assert not bad, bad


#: Each room and the rooms it may import (below it). The command line sits on top.
LAYERS = {
    "granjax._runtime": {"granjax.driver", "granjax.laws"},
    "granjax.driver": {"granjax.laws"},
    "granjax.laws": set(),
    "granjax.sweep": {"granjax.driver", "granjax.laws", "granjax._runtime"},
    "granjax.calibration": {"granjax.driver", "granjax.laws", "granjax._runtime"},
    "granjax.paper": {"granjax.driver", "granjax.laws", "granjax._runtime"},
}
GROUND = {"granjax._env", "granjax._private", "granjax._xla", "granjax._conventions", "granjax._status", "granjax._state", "granjax._jit", "granjax._io", "granjax._plot", "granjax._rows",
          "granjax._version"}


def _room(mod: str):
    parts = mod.split(".")
    return ".".join(parts[:2]) if len(parts) > 1 else mod


def test_no_module_imports_back_up_a_layer():
    bad = []
    for path in PKG.rglob("*.py"):
        mine = _room(".".join(path.relative_to(ROOT).with_suffix("").parts))
        for mod in _imports(path):
            target = _room(mod)
            if target in (mine, "granjax") or target in GROUND and mine != "granjax" or not mod.startswith("granjax"):
                if target == "granjax" and mine != "granjax" and path.name != "__init__.py":
                    bad.append((str(path.relative_to(ROOT)), mod))  # the package's surface, from inside
                continue
            if mine in GROUND:
                if target not in GROUND:
                    bad.append((str(path.relative_to(ROOT)), mod))
                continue
            if mine in LAYERS and target not in LAYERS[mine]:
                bad.append((str(path.relative_to(ROOT)), mod))
    assert not bad, bad


def _calls(name):
    """``[(path, enclosing function, call node)]`` of every call of ``name`` in the package."""
    out = []
    for path in PKG.rglob("*.py"):
        tree = ast.parse(path.read_text())
        for fn in ast.walk(tree):
            if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                for node in ast.walk(fn):
                    if isinstance(node, ast.Call) and getattr(node.func, "id", getattr(node.func, "attr", None)) == name:
                        out.append((path.relative_to(PKG).as_posix(), fn.name, node))
    return out


def test_the_driver_has_one_entry():
    """Every caller of the driver (simulate, the sweeps, the exported programs) checks its
    inputs through ``prepare``, the one place that calls ``validate``; the phases take
    their settings as one object, never positional flags; the phase codes are named."""
    assert {(p, f) for p, f, _ in _calls("validate")} == {("driver/_simulate.py", "prepare")}
    callers = {p for p, _, _ in _calls("prepare")}
    assert {"driver/_simulate.py", "sweep/_model.py", "_runtime/_export.py"} <= callers, callers
    for path, fn, node in _calls("run_rows"):
        flags = [a for a in node.args if isinstance(a, ast.Constant)]
        assert not flags and len(node.args) <= 7, f"{path}:{node.lineno}: run_rows({len(node.args)} arguments)"
    text = (PKG / "driver" / "_phase.py").read_text()
    assert "class PhaseEnd(enum.IntEnum)" in text and not re.search(r"==\s*[79]\b", text)


def test_a_package_is_used_through_its_init():
    """A module uses another package's names through that package's ``__init__``
    (``from ..laws import reduce_rows``), never by reaching into its private modules
    (``from ..laws._response import ...``): what a package offers the others is listed
    in one place, and its modules can move without breaking them."""
    bad = []
    for path in PKG.rglob("*.py"):
        mine = _room(".".join(path.relative_to(ROOT).with_suffix("").parts))
        for mod in _imports(path):
            parts = mod.split(".")
            if len(parts) >= 3 and parts[2].startswith("_") and _room(mod) != mine:
                bad.append((str(path.relative_to(ROOT)), mod))
        package = list(path.relative_to(ROOT).with_suffix("").parts[:-1])
        for node in ast.walk(ast.parse(path.read_text())):  # from ..driver import _stage
            if isinstance(node, ast.ImportFrom) and node.level and node.module:
                mod = ".".join(package[: len(package) - node.level + 1] + [node.module])
                private = [a.name for a in node.names if a.name.startswith("_")
                           and (ROOT.joinpath(*mod.split(".")) / f"{a.name}.py").is_file()]
                if _room(mod) != mine and private:
                    bad.append((str(path.relative_to(ROOT)), f"{mod}: {private}"))
    assert not bad, bad


def test_no_module_is_a_grab_bag_and_no_docstring_points_outside_the_package():
    for path in PKG.rglob("*.py"):
        text = path.read_text()
        assert "SPEC" not in text, f"{path}: a user has no SPEC file"
        assert len(text.splitlines()) <= 420, f"{path}: {len(text.splitlines())} lines"
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.FunctionDef):
                n = node.end_lineno - node.lineno + 1
                assert n <= 120, f"{path}: {node.name} is {n} lines"


def test_the_papers_claims_are_data():
    """One :class:`Claim` per row of ``claims.json``, each with its own computation, its
    tests and its verdict (no function builds the rows one after another)."""
    from granjax.paper._table import CLAIMS, VERDICTS, Claim

    ids = [c.id for c in CLAIMS]
    assert len(ids) == len(set(ids)) >= 28 and all(isinstance(c, Claim) for c in CLAIMS)
    assert all(c.verdict in VERDICTS and c.backed_by and callable(c.compute) for c in CLAIMS)
    assert len({c.compute for c in CLAIMS}) == len(CLAIMS)
    assert sum(c.verdict == "corrected" for c in CLAIMS) == 5
    for path in (PKG / "paper").glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef):
                assert node.end_lineno - node.lineno < 90, f"{path.name}: {node.name}"


def test_every_public_name_is_exported_under_its_own_name():
    import importlib

    for sub in ("laws", "driver", "calibration", "sweep", "paper"):
        tree = ast.parse((PKG / sub / "__init__.py").read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                for a in node.names:
                    assert a.asname in (None, a.name), f"granjax.{sub}: {a.name} exported as {a.asname}"
    for name in ("simulate", "fit", "evaluate_fit", "write_report", "Status", "make_sweep", "hvorslev_roscoe"):
        assert getattr(gj, name) is not None
    assert not hasattr(gj, "results")
    importlib.import_module("granjax.laws")


def test_status_is_one_enumeration_with_its_messages():
    assert [s.name for s in gj.Status][:3] == ["OK", "T_MAX", "MAX_STEPS"]
    assert gj.Status(2).message.endswith("raise max_steps") and gj.Status.MAX_STEPS == 2
    assert gj.Status.describe(99) == "unknown status 99"
    from granjax import _status

    assert not hasattr(_status, "MESSAGES") and not hasattr(_status, "OK")


def test_the_renamed_factories_warn_and_still_build():
    with pytest.warns(DeprecationWarning, match="modified_cam_clay"):
        law = gj.ModifiedCamClay()
    assert isinstance(law, gj.CamClay) and law.variant == "modified"


def test_write_report_runs_no_model(tmp_path, monkeypatch):
    """The report formats what the fit computed: with every driver entry point made to
    fail, it still writes the whole folder, and the scores it writes are the fit's."""
    from granjax.calibration import _demo, _evaluate, _fit, _report, _residuals

    cfg = _demo.demo_recipe(out=tmp_path / "demo")
    law = cfg.law
    drained, undrained = cfg.data[:2], cfg.validate[:1]
    res = gj.prediction(law, cfg.params, drained, n_points=10, predict=undrained)

    def no_model(*args, **kwargs):
        raise AssertionError("the report ran a model")

    for mod, name in ((_residuals, "simulate_group_compiled"), (_residuals, "group_model_values_compiled"),
                      (_fit, "simulate_groups_compiled"), (_evaluate, "simulate_groups_compiled"),
                      (_evaluate, "group_model_values_compiled"), (_evaluate, "scores"), (_evaluate, "simulate"),
                      (gj.driver._simulate, "simulate"), (_residuals, "simulate")):
        monkeypatch.setattr(mod, name, no_model)
    assert not any(hasattr(_report, n) for n in ("scores", "simulate_group_compiled", "prepare_tests"))
    doc = gj.write_report(tmp_path / "r", res, drained, undrained, log=None)
    assert doc["fit"] == res.evaluation.scores_of("fitted")
    assert set(doc["validation"]) == {t.id for t in undrained}
    for name in ("fit.json", "summary.csv", "model_curves.csv", "report.html", "residuals.png", "tests_drained.png"):
        assert (tmp_path / "r" / name).is_file()
    with pytest.raises(ValueError, match="evaluate_fit"):
        gj.write_report(tmp_path / "r2", res, drained, [], log=None)  # not the tests it was evaluated on


@pytest.mark.parametrize("command", ["simulate", "calibrate", "sweep", "paper"])
def test_an_output_that_cannot_be_written_is_one_line_before_the_job(tmp_path, command, capsys):
    from granjax._cli import main

    blocker = tmp_path / "somefile"
    blocker.write_text("not a folder")
    target = str(blocker / "x.csv") if command == "simulate" else str(blocker / "out")
    args = {"simulate": ["simulate", str(ROOT / "examples" / "drained_triaxial.toml"), "-o", target],
            "calibrate": ["calibrate", "-o", target],
            "sweep": ["sweep", str(ROOT / "examples" / "sweep_drained.toml"), "-o", target],
            "paper": ["paper", "-o", target]}[command]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: cannot write") and "somefile" in err[0], err


def test_the_demo_accepts_resume(tmp_path):
    from granjax._cli import build_parser

    args = build_parser().parse_args(["-o", str(tmp_path), "--resume"])
    assert args.resume and args.output == str(tmp_path)


def _index_from_readme(text: str) -> str:
    """docs/index.md is the README with its links made relative to the docs folder."""
    return (text.replace("](docs/figures/", "](figures/").replace("](docs/", "](")
            .replace("[benchmarks/RESULTS.md](benchmarks/RESULTS.md)", "`benchmarks/RESULTS.md`"))


def test_the_docs_site_builds_strict_and_lists_every_public_name(tmp_path):
    import os
    import re

    assert (ROOT / "docs" / "index.md").read_text() == _index_from_readme((ROOT / "README.md").read_text()), \
        "docs/index.md is the README with site-relative links: regenerate it"
    r = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-d", str(tmp_path / "site")],
                       cwd=ROOT, capture_output=True, text=True, timeout=600,
                       env=dict(os.environ, NO_MKDOCS_2_WARNING="1"))
    assert r.returncode == 0, r.stderr[-3000:]
    listed = set()
    for page in (ROOT / "docs" / "reference").glob("*.md"):
        listed |= set(re.findall(r"^\s+- (\w+)$", page.read_text(), re.M))
        listed |= set(re.findall(r"^::: granjax\.(\w+)$", page.read_text(), re.M))
    public = {n for n in dir(gj) if not n.startswith("_") and n not in ("laws", "driver", "calibration", "sweep",
                                                                         "paper", "annotations")}
    assert public <= listed, sorted(public - listed)


def test_outcomes_are_one_vocabulary_of_enumerations():
    """A stage's Status, a phase's hand-over and a fit's stop reason are enumerations whose
    members carry their messages; the phase codes leave Status's free; a stop reason is
    its string in fit.json."""
    import json

    from granjax.driver._phase import PhaseEnd

    assert not {int(p) for p in PhaseEnd} & {s.code for s in gj.Status}
    assert all(r.message for r in gj.StopReason) and all(s.message for s in gj.Status)
    assert gj.StopReason("ftol").converged and not gj.StopReason.MAX_ITER.converged
    assert json.dumps({"stop_reason": gj.StopReason.FTOL}) == '{"stop_reason": "ftol"}'
    assert f"{gj.StopReason.NO_IMPROVEMENT}" == "no_improvement"


def test_every_dotted_reference_in_code_and_docs_names_something_that_exists():
    """``granjax.a.b`` in a docstring, a comment or a document points to a module (and an
    attribute of it) that exists: a renamed or removed module leaves no reference behind."""
    import importlib
    import re

    files = [*PKG.rglob("*.py"), *(ROOT / "benchmarks").rglob("*.py"), *(ROOT / "examples").rglob("*.py"),
             *(ROOT / "calibration").glob("*.py"), ROOT / "README.md", *(ROOT / "docs").glob("*.md"),
             *(ROOT / "calibration").glob("*.md"), *(ROOT / "benchmarks").glob("*.md")]
    pattern = re.compile(r"(?<![\w/.-])granjax(?:\.[A-Za-z_]\w*)+")

    def exists(ref):
        parts = ref.split(".")
        for i in range(len(parts), 0, -1):
            try:
                obj = importlib.import_module(".".join(parts[:i]))
            except ImportError:
                continue
            for name in parts[i:]:
                fields = getattr(obj, "__dataclass_fields__", {})
                if not hasattr(obj, name) and name not in fields:
                    return False
                obj = getattr(obj, name, None)
            return True
        return False

    bad = [f"{path.relative_to(ROOT)}:{n}: {m.group(0)}" for path in files
           for n, line in enumerate(path.read_text().splitlines(), 1) for m in pattern.finditer(line)
           if not exists(m.group(0))]
    assert not bad, bad


def test_no_code_or_document_narrates_the_projects_issues():
    """Code and documents say what the code does now; which issue changed it is git's."""
    import re

    files = [p for folder in ("granjax", "tests", "benchmarks", "examples", "calibration", "docs")
             for p in (ROOT / folder).rglob("*") if p.suffix in (".py", ".md", ".toml")] + [ROOT / "README.md"]
    pattern = re.compile(r"\bissues? #?\d+|\bissue \d+'s", re.I)
    bad = [f"{p.relative_to(ROOT)}:{n}" for p in files for n, line in enumerate(p.read_text().splitlines(), 1)
           if pattern.search(line)]
    assert not bad, bad
