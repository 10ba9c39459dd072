"""``granjax init DATA... -o my_sand.toml``: the recommended prediction recipe for a
user's own lab files.

The recipe fits the law granjax recommends for prediction across kinds
(``evesque_compression``: the state-dependent zero-dilatancy ratio, the hyperbolic
stiffness and a compression zone, docs/physics.md) on the drained tests and the
oedometers (the undrained tests where there is nothing else), predicts every other test,
and fits modified Cam-clay and hypoplasticity beside it. Its start values are the data's
own (:mod:`._start`), each with a comment saying where it came from."""

from __future__ import annotations

import os
from pathlib import Path

from .._status import ConfigError
from ._recipe import start_values

#: the law of the recommended recipe: the one that predicts across kinds on KFS
#: (calibration/README.md; the law in docs/physics.md)
LAW = {"name": "evesque_compression", "nu": "state_rowe", "stiffness": "hyperbolic"}
#: the kinds fitted, in order of preference; the rest are predicted
FITTED_KINDS = ("drained", "oedometric")


def _toml(value) -> str:
    """A TOML value: a string, a number, a boolean, a list or an inline table."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(float(value)) if isinstance(value, float) else str(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{_key(k)} = {_toml(v)}" for k, v in value.items()) + "}"
    raise TypeError(f"no TOML form for {value!r}")


def _key(k: str) -> str:
    return k if k.replace("_", "").isalnum() else _toml(k)


def _table(name, spec, base: Path, tests):
    """A ``[[data]]`` or ``[[validate]]`` table for one file's spec (its path relative to
    the recipe's folder), with the ids of ``tests`` it is to read."""
    lines = [f"[[{name}]]"]
    spec = dict(spec, path=os.path.relpath(spec["path"], base))
    for k, v in spec.items():
        if v is None or v == {} or (k == "sign" and v == 1.0):
            continue
        lines.append(f"{k} = {_toml(v)}")
    lines.append(f"tests = {_toml([t.id for t in tests])}")
    return lines


def write_recipe(path, specs, tests_by_spec, title=None) -> dict:
    """Write the recommended recipe for the files ``specs`` (``[[data]]`` tables) whose
    tests were read into ``tests_by_spec`` (one list per spec) to ``path``.

    Returns:
        ``{"fitted": [ids], "predicted": [ids], "law": name}``.

    Raises:
        ConfigError: ``path`` exists, or the files hold no test to fit.
    """
    from ..driver import parse_law

    path = Path(path)
    if path.exists():
        raise ConfigError(f"init: {path} exists; choose another -o (nothing was written)")
    everything = [t for tests in tests_by_spec for t in tests]
    kinds = {t.kind for t in everything}
    fitted_kinds = [k for k in FITTED_KINDS if k in kinds] or sorted(kinds)
    if not everything:
        raise ConfigError("init: the files hold no test")
    fitted = [t for t in everything if t.kind in fitted_kinds]
    law, params = parse_law(dict(LAW))
    free = list(law.default_free())
    start = start_values(law, params, free, {}, fitted, {})
    base = path.parent.resolve()
    title = title or f"{path.stem}: {LAW['name']} fitted on {' and '.join(fitted_kinds)} tests, the rest predicted"
    out = [f"title = {_toml(title)}",
           "",
           "# Written by granjax init from the files below: the recommended recipe for prediction",
           "# across kinds (docs/calibration.md). The start values are the data's own; edit any.",
           "", "[law]"]
    out += [f"{k} = {_toml(v)}" for k, v in LAW.items()]
    out += ["[law.params]                  # start values (the others: the law's defaults)"]
    for k in free:
        value = float(f"{float(start['params'][k]):.5g}")
        out.append(f"{k} = {_toml(value)}  # {start['from'][k]}")
    out += ["", "[fit]", f"free = {_toml(free)}", 'method = "lm"', "n_points = 30", "",
            "[compare]", "# the critical state law and the engineers' law, each fitted beside it from its own start",
            'law = ["mcc", "hypoplastic"]', ""]
    for spec, tests in zip(specs, tests_by_spec):
        mine = [t for t in tests if t.kind in fitted_kinds]
        rest = [t for t in tests if t.kind not in fitted_kinds]
        if mine:
            out += _table("data", spec, base, mine) + [""]
        if rest:
            out += _table("validate", spec, base, rest) + [""]
    if "oedometric" not in kinds:
        out.insert(5, "# No oedometer: the compression zone (lam_c, n_c, k_c) is not fixed by drained tests alone;")
        out.insert(6, "# an oedometer or an isotropic compression test is what carries it into undrained predictions.")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(out).rstrip() + "\n", encoding="utf-8")
    return {"fitted": [t.id for t in fitted], "predicted": [t.id for t in everything if t not in fitted],
            "law": LAW["name"]}
