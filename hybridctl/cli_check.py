"""``hybridctl check``: the dynamics cross-check of :mod:`hybridctl.check` from the command line.

``hybridctl check --robot NAME | --urdf PATH [--lock-joints A,B] [--gravity G] [--samples N] [--seed S]
[--tol X] [--duration T] [--json FILE]`` loads the arm (a preset by name, as ``hc.presets[NAME].nominal()``;
any other name or a URDF path with :func:`hybridctl.load_model`), compares Pinocchio's M, nle and forward
dynamics of Eq. (5) with MuJoCo's on random states plus a short closed loop, prints the largest gaps with
the joint names, and exits 1 when a gap exceeds the tolerance (0 when all are within it; 2 on an error).
"""

from __future__ import annotations

import json
from pathlib import Path

from .errors import ParameterError


def add_check_arguments(p) -> None:
    """Add the ``check`` subcommand's arguments to the argparse parser ``p``."""
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--robot", help="a preset (hc.presets) or example-robot-data name, e.g. ur5, panda")
    src.add_argument("--urdf", help="path of a URDF file (your own arm)")
    p.add_argument("--lock-joints", default="", help="comma-separated joints to lock (e.g. gripper fingers)")
    p.add_argument("--gravity", type=float, default=None, help="gravity magnitude [m/s^2] (default: the model's)")
    p.add_argument("--samples", type=int, default=20, help="random states compared (default 20)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random states (default 0)")
    p.add_argument("--tol", type=float, default=None,
                   help="one tolerance for every quantity (default 1e-6: relative for M, nle, aba; rad for the loop)")
    p.add_argument("--duration", type=float, default=0.5, help="closed-loop horizon [s] (default 0.5)")
    p.add_argument("--substeps", type=int, default=10, help="integration steps per 1 ms period (default 10)")
    p.add_argument("--json", default=None, help="also write the report as JSON to this file")


def load_robot(args):
    """The RobotModel that ``--robot`` / ``--urdf`` (with ``--lock-joints``, ``--gravity``) names."""
    from .models import load_model
    from .presets import presets

    lock = tuple(j.strip() for j in (args.lock_joints or "").split(",") if j.strip())
    if args.robot and args.robot in presets and not lock and args.gravity is None:
        return presets[args.robot].nominal()
    return load_model(args.robot or args.urdf, lock_joints=lock, gravity=args.gravity, load_geometry=False)


def run_check(args) -> int:
    """Run ``hybridctl check``; returns 0 when every gap is within tolerance, 1 otherwise."""
    from .check import TOLERANCES, cross_check

    tol = None
    if args.tol is not None:
        if not args.tol > 0:
            raise ParameterError(f"--tol must be > 0, got {args.tol}")
        tol = {k: args.tol for k in TOLERANCES}
    report = cross_check(load_robot(args), samples=args.samples, seed=args.seed, T=args.duration,
                         substeps=args.substeps, tolerances=tol)
    print(report.table())
    if args.json:
        Path(args.json).write_text(json.dumps(report.as_dict(), indent=2))
    return 0 if report.ok else 1


__all__ = ["add_check_arguments", "run_check", "load_robot"]
