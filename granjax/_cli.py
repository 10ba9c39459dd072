"""``granjax`` command line (SPEC §7).

    granjax                         the main job on an embedded default
    granjax simulate PROGRAM.toml [-o out.csv] [--plot out.png]
    granjax paper [-o DIR]          the paper's claims (claims.json) and figures
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from ._errors import ConfigError, SimulationError


def _cmd_simulate(args) -> int:
    from ._config import load_program
    from ._driver import check, simulate
    from ._io import write_csv
    from ._plot import plot_trajectory

    cfg = load_program(args.program)
    out = Path(args.output) if args.output else Path(args.program).with_suffix(".csv")
    t0 = time.perf_counter()
    traj = simulate(cfg.law, cfg.params, cfg.program, cfg.state0, cfg.options)
    try:
        check(traj, cfg.program)
    except SimulationError as exc:
        write_csv(traj, out)
        if args.plot:
            plot_trajectory(traj, args.plot, title=f"{Path(args.program).name} (failed)")
        print(f"error: {exc}\npartial trajectory written to {out}", file=sys.stderr)
        return 1
    write_csv(traj, out)
    cols = traj.columns()
    print(f"{Path(args.program).name}: {len(cfg.program)} stage(s), {len(cols['t'])} points "
          f"in {time.perf_counter() - t0:.2f} s -> {out}")
    last = {c: cols[c][-1] for c in ("eps1", "epsv", "p", "q", "eta", "e")}
    print("final: " + ", ".join(f"{k}={float(v):.6g}" for k, v in last.items()))
    if args.plot:
        plot_trajectory(traj, args.plot, title=Path(args.program).name)
        print(f"plot -> {args.plot}")
    return 0


def _cmd_paper(args) -> int:
    from ._paper import paper

    rows = paper(args.output or "granjax-paper")
    return 0 if all(r["passed"] for r in rows) else 1


def _cmd_default(args) -> int:
    from ._demo import paper_tests

    paper_tests(args.output or "granjax-out")
    return 0


def build_parser():
    ap = argparse.ArgumentParser(
        prog="granjax",
        description="Differentiable material-point driver for granular media. "
        "With no command, runs the main job on an embedded default.",
    )
    ap.add_argument("-o", "--output", help="output folder of the default job (default: granjax-out)")
    sub = ap.add_subparsers(dest="command")
    s = sub.add_parser("simulate", help="run a TOML program, write CSV (and a plot)")
    s.add_argument("program", help="PROGRAM.toml (schema: docs/program.md)")
    s.add_argument("-o", "--output", help="CSV file (default: PROGRAM.csv)")
    s.add_argument("--plot", help="PNG file with q-eps1, epsv-eps1, q-p, e-ln p")
    s.set_defaults(func=_cmd_simulate)
    pp = sub.add_parser("paper", help="regenerate the paper's claims table and figures")
    pp.add_argument("-o", "--output", help="output folder (default: granjax-paper)")
    pp.set_defaults(func=_cmd_paper)
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    func = getattr(args, "func", _cmd_default)
    try:
        return func(args)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
