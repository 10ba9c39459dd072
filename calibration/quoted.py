"""The results the documentation quotes, regenerated from the recipes' own runs.

    python calibration/quoted.py                 # every recipe (and the demo), in order
    python calibration/quoted.py kfs_cross_kind  # some of them
    python calibration/quoted.py --from DIR NAME # take NAME's numbers from DIR/fit.json

Each recipe of :data:`RUNS` is run with ``granjax calibrate`` (in a scratch folder, never
in the source tree) and the numbers of its ``fit.json`` that documents may quote are
written to ``calibration/quoted.json`` under the recipe's name (:func:`extract`). A
document quotes one by writing it followed by a comment that names it::

    TMU1 R²(q) 0.622<!-- q: kfs_cross_kind validation.TMU1.q.R2 -->

and ``tests/test_docs_numbers.py`` fails where a quoted number is not ``quoted.json``'s
at the printed precision, and where ``quoted.json`` no longer matches the code (the demo's
and the cross-kind recipe's fits run in the suite).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
QUOTED = HERE / "quoted.json"

#: name -> (recipe file or None for the demo, extra arguments, output folder name); in
#: order (kfs_induced reads kfs's report from ../kfs-report/fit.json)
RUNS = {
    "demo": (None, [], "demo"),
    "demo_laplace": (None, ["--uncertainty", "laplace"], "demo-laplace"),
    "demo_nuts": (None, ["--uncertainty", "nuts"], "demo-nuts"),
    "kfs_cross_kind": ("kfs_cross_kind.toml", ["--cross-kind"], "kfs-cross"),
    "kfs": ("kfs.toml", [], "kfs-report"),
    "kfs_induced": ("kfs_induced.toml", [], "kfs-induced"),
    "kfs_hyperbolic": ("kfs_hyperbolic.toml", [], "kfs-hyperbolic"),
    "kfs_state": ("kfs_state.toml", [], "kfs-state"),
    "kfs_state_hyperbolic": ("kfs_state_hyperbolic.toml", [], "kfs-state-hyperbolic"),
    "kfs_joint": ("kfs_joint.toml", [], "kfs-joint"),
    "kfs_hypoplastic": ("kfs_hypoplastic.toml", [], "kfs-hypo"),
    "kfs_hypoplastic_joint": ("kfs_hypoplastic_joint.toml", [], "kfs-hypo-joint"),
    "kfs_cross_kind_laplace": ("kfs_cross_kind.toml", ["--uncertainty", "laplace", "--compare", "none"],
                               "kfs-cross-laplace"),
    "kfs_cross_kind_nuts": ("kfs_cross_kind.toml", ["--uncertainty", "nuts"], "kfs-cross-nuts"),
}


def _name(label: str) -> str:
    """A key without spaces: ``"hypoplastic (comparison)"`` -> ``"hypoplastic_comparison"``,
    ``"drained + oedometric"`` -> ``"drained+oedometric"``."""
    return label.replace(" + ", "+").replace(" (", "_").replace(")", "").replace(" ", "_")


def _law_part(doc) -> dict:
    return {
        "law": doc["law"],
        "loss": doc.get("loss"),
        "stop_reason": doc.get("convergence", {}).get("stop_reason"),
        "iterations": doc.get("convergence", {}).get("iterations"),
        "parameters": {k: {"value": v["value"], "se": v["se"]} for k, v in doc.get("parameters", {}).items()},
        "fit": doc.get("fit", {}),
        "validation": doc.get("validation", {}),
    }


def extract(doc) -> dict:
    """The quotable numbers of a ``fit.json``: the main law's loss, convergence,
    parameters and scores, each comparison's (under ``compare.<law>``), the cross-kind
    table (``cross_kind.<law>.<role>.<kind>.<quantity>.median|worst``) and the protocol's
    rows (``protocol.<fitted on>.<law>.<role>.<kind>.<quantity>``, and ``.loss``); labels
    with spaces are keyed without them (:func:`_name`)."""
    out = _law_part(doc)
    out["compare"] = {c["law"]: _law_part(c) for c in doc.get("comparisons", []) if "fit" in c}
    out["cross_kind"] = {_name(law): v for law, v in doc.get("cross_kind", {}).get("table", {}).items()}
    protocol = {}
    for r in doc.get("cross_kind", {}).get("protocol", []) or []:
        row = protocol.setdefault(_name(r["protocol"]), {}).setdefault(_name(r["law"]), {"loss": r["loss"]})
        row.setdefault(r["role"], {}).setdefault(r["kind"], {})[r["quantity"]] = {"median": r["median"],
                                                                                   "worst": r["worst"]}
    if protocol:
        out["protocol"] = protocol
    if "uncertainty" in doc:
        u = doc["uncertainty"]
        out["uncertainty"] = {"parameters": u["parameters"], "coverage": u["coverage"],
                              "coverage_predicted": u["coverage_predicted"], "seconds": u["seconds"],
                              "divergences": u.get("divergences"),
                              "noise": {kind: {q: d["sigma"] for q, d in qs.items()} for kind, qs in u["noise"].items()}}
        if u["method"] == "nuts":
            out["uncertainty"].update({k: u[k] for k in ("chains", "draws", "warmup", "budget_s", "stopped_by_budget",
                                                         "integration_steps") if k in u})
    return out


def run(name, work: Path) -> dict:
    """Run one entry of :data:`RUNS` in ``work`` and return its :func:`extract`."""
    recipe, extra, folder = RUNS[name]
    (work / "calibration").mkdir(parents=True, exist_ok=True)
    cmd = [sys.executable, "-m", "granjax._cli"]
    if recipe is None:
        cmd += ["-o", str(work / folder), *extra]
    else:
        shutil.copy(HERE / recipe, work / "calibration" / recipe)
        cmd += ["calibrate", str(work / "calibration" / recipe), "-o", str(work / folder), *extra]
    env = dict(os.environ)
    env.setdefault("GRANJAX_KFS_DIR", str((HERE.parent.parent / "shared" / "data" / "kfs").resolve()))
    done = subprocess.run(cmd, cwd=work, env=env)
    if done.returncode not in (0, 3):
        raise SystemExit(f"{name}: granjax exited {done.returncode}")
    return extract(json.loads((work / folder / "fit.json").read_text()))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("names", nargs="*", help=f"entries to run (default: all of {', '.join(RUNS)})")
    ap.add_argument("--from", dest="source", help="take the numbers from this report folder's fit.json instead")
    ap.add_argument("--work", help="scratch folder for the runs (default: a temporary one)")
    args = ap.parse_args(argv)
    names = args.names or list(RUNS)
    unknown = [n for n in names if n not in RUNS]
    if unknown:
        raise SystemExit(f"unknown entries {unknown}; known: {', '.join(RUNS)}")
    quoted = json.loads(QUOTED.read_text()) if QUOTED.exists() else {}
    work = Path(args.work or tempfile.mkdtemp(prefix="granjax-quoted-"))
    for name in names:
        if args.source:
            quoted[name] = extract(json.loads((Path(args.source) / "fit.json").read_text()))
        else:
            print(f"== {name} (in {work})", flush=True)
            quoted[name] = run(name, work)
        QUOTED.write_text(json.dumps(dict(sorted(quoted.items())), indent=1) + "\n")
    print(f"-> {QUOTED}")


if __name__ == "__main__":
    main()
