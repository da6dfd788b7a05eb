"""The ``hybridctl`` command line.

Subcommands
-----------
``hybridctl reproduce --out DIR``
    The paper's two-link study: Table 1, Figs. 3–4, the H∞ bound (see :mod:`hybridctl.reproduce`).
``hybridctl run --robot NAME | --urdf NOMINAL [--actual ACTUAL | --perturb ...]``
    Simulate one preset or URDF with a controller and write run.npz, plot.png and summary.json.
``hybridctl replay run.npz``
    Replay a saved result in meshcat (needs the ``viz`` extra).
"""

from __future__ import annotations

import argparse
import sys

from .errors import HybridCtlError


def _cmd_reproduce(args) -> int:
    from .reproduce import CASES, reproduce

    cases = CASES if not args.cases else tuple(c.strip() for c in args.cases.split(",") if c.strip())
    reproduce(args.out, T=args.duration, seeds=args.seeds, cases=cases, workers=args.workers)
    return 0


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    parser = argparse.ArgumentParser(prog="hybridctl", description=__doc__.split("\n\n")[0])
    parser.add_argument("--version", action="version", version=f"hybridctl {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("reproduce", help="reproduce the paper's two-link study (Table 1, Figs. 3-4, H-inf bound)")
    p.add_argument("--out", default="results/paper", help="output folder (default: results/paper)")
    p.add_argument("--duration", type=float, default=10.0, help="horizon T of Table 1 [s] (default 10)")
    p.add_argument("--seeds", type=int, default=10, help="seeds of the network weights for the spread (default 10)")
    p.add_argument("--cases", default="", help="comma-separated subset of cases (default: all)")
    p.add_argument("--workers", type=int, default=None, help="processes (default: up to 2)")
    p.set_defaults(func=_cmd_reproduce)

    try:
        from .runner import add_run_arguments, run_command

        p = sub.add_parser("run", help="simulate a preset or URDF with a controller")
        add_run_arguments(p)
        p.set_defaults(func=run_command)
    except ImportError:  # pragma: no cover - during development only
        pass
    from .campaign import add_sweep_arguments, run_sweep

    p = sub.add_parser("sweep", help="Monte Carlo campaign: controllers on sampled plants (local or Ray)")
    add_sweep_arguments(p)
    p.set_defaults(func=run_sweep)
    from .cli_check import add_check_arguments, run_check

    p = sub.add_parser("check", help="cross-check Pinocchio against MuJoCo on an arm (needs hybridctl[mujoco])")
    add_check_arguments(p)
    p.set_defaults(func=run_check)
    try:
        from .viz import add_replay_arguments, run_replay

        p = sub.add_parser("replay", help="replay a saved run.npz in meshcat (needs hybridctl[viz])")
        add_replay_arguments(p)
        p.set_defaults(func=run_replay)
    except ImportError:  # pragma: no cover
        pass
    return parser


def main(argv=None) -> int:
    """Entry point of the ``hybridctl`` console script; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except HybridCtlError as exc:
        print(f"hybridctl {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
