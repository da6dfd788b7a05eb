"""The ``hybridctl`` command line: every parser and its thin wrapper over the library.

Subcommands
-----------
``hybridctl reproduce --out DIR``
    The paper's two-link study: Table 1, Figs. 3–4, the H∞ bound (see :mod:`hybridctl.studies.reproduce`).
``hybridctl run --robot NAME | --urdf NOMINAL [--actual ACTUAL | --perturb ...]``
    Simulate one preset or URDF with a controller and write run.npz, plot.png and summary.json.
``hybridctl sweep --robot NAME --controllers A,B --samples N --out DIR``
    A Monte Carlo campaign: every controller on the same sampled plants (local pool or Ray).
``hybridctl check --robot NAME | --urdf PATH``
    Cross-check Pinocchio against MuJoCo on an arm: M, nle, forward dynamics, a closed loop (needs ``mujoco``).
``hybridctl certify --robot NAME [--spread mass=0.2,com=0.005,payload=1.2@frame]``
    What Theorem 1 guarantees for a parameter spread: the covering structure, a verified P, ρ, or the largest
    certifiable fraction (see :mod:`hybridctl.certificate`).
``hybridctl tune --robot NAME --controllers smc,slotine_li,hybrid --trials N --out DIR``
    An equal tuning budget per controller (Optuna TPE, needs ``hybridctl[tune]``), scored tuned against default
    on held-out plants (see :mod:`hybridctl.studies.tune`).
``hybridctl replay run.npz``
    Replay a saved result in meshcat (needs the ``viz`` extra).

Each wrapper turns the parsed arguments into one library call (:func:`hybridctl.studies.run.run`,
:func:`hybridctl.studies.campaign.sweep`, :func:`hybridctl.studies.tune.tune`,
:func:`hybridctl.studies.reproduce.reproduce`, :func:`hybridctl.viz.replay`);
the library functions take plain arguments and print through a ``log=`` callable.
"""

from __future__ import annotations

import argparse
import gc
import signal
import sys
import warnings

from . import controllers
from ._version import __version__
from .errors import HybridCtlError, LiveError, ModelWarning, ParameterError, command_line_terms, interrupt_of
from .experiment import preset_reference

DEFAULT_VIEWER_PORT = 7000


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line (exit 2), naming the subcommand and pointing at --help."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}") from None
    if not (x > 0 and x != float("inf")):
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text!r}")
    return x


def _int_at_least(minimum: int):
    def parse(text: str) -> int:
        try:
            n = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {text!r}") from None
        if n < minimum:
            raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {text!r}")
        return n

    parse.__name__ = f"integer >= {minimum}"
    return parse


_seed, _count = _int_at_least(0), _int_at_least(1)


# -- reproduce --------------------------------------------------------------------------------------------
def _add_reproduce(sub) -> None:
    p = sub.add_parser("reproduce", help="reproduce the paper's two-link study (Table 1, Figs. 3-4, H-inf bound)")
    p.add_argument("--out", default="results/paper", help="output folder (default: results/paper)")
    p.add_argument("--duration", type=_positive_float, default=10.0, help="horizon T of Table 1 [s] (default 10)")
    p.add_argument("--seeds", type=_count, default=10, help="seeds of the network weights for the spread (default 10)")
    p.add_argument("--cases", default="", help="comma-separated subset of cases (default: all)")
    p.add_argument("--workers", type=_count, default=None, help="processes (default: up to 2)")
    p.set_defaults(func=_cmd_reproduce)


def _cmd_reproduce(args) -> int:
    from .studies.reproduce import CASES, reproduce

    cases = CASES if not args.cases else tuple(c.strip() for c in args.cases.split(",") if c.strip())
    reproduce(args.out, T=args.duration, seeds=args.seeds, cases=cases, workers=args.workers)
    return 0


# -- run --------------------------------------------------------------------------------------------------
def add_viz_arguments(parser) -> None:
    """``--viz`` and its options (``hybridctl run``)."""
    group = parser.add_argument_group("meshcat viewer")
    group.add_argument("--viz", action="store_true", help="show the run live in meshcat (prints the URL)")
    group.add_argument("--viz-speed", type=float, default=1.0, help="simulated s per wall s when shown (default 1)")
    group.add_argument("--port", type=int, help=f"web port of the meshcat server (default {DEFAULT_VIEWER_PORT} or "
                       "the next free one)")
    group.add_argument("--open", action="store_true", help="open the page in the web browser")
    group.add_argument("--no-wait", action="store_true", help="with --viz: exit at the end instead of serving on")


def _add_plant_arguments(p, *, unmodelled: bool) -> None:
    from .plants import REGISTRY as PLANTS

    p.add_argument("--plant", default=None if not unmodelled else "pinocchio", choices=sorted(PLANTS),
                   help="the simulator of the actual arm (default: pinocchio" + ("" if unmodelled else
                                                                                 ", or the scenario's") + ")")
    if unmodelled:
        p.add_argument("--unmodelled", default=None, metavar="SPEC",
                       help="joint dynamics only the plant has: damping=N·m·s/rad,armature=kg·m²,friction=N·m, "
                            "a scalar or one value per joint separated by ':'; 'urdf' takes the URDF's own "
                            "<dynamics damping friction>, under any value given ('urdf,armature=0.01') "
                            "(default: none)")
        p.add_argument("--substeps", type=int, default=None, help="plant integration steps per control period "
                       "(default: pinocchio takes the fewest that integrate the unmodelled friction and damping "
                       "stably, 1 without them; mujoco 10)")


RUN_EPILOG = """\
defaults:
  robot        a preset (hc.presets) by name, else any example-robot-data name: a generic preset is derived
               from the model (SRDF home posture; reference inside the position and velocity limits)
  perturbation the actual arm has each link mass scaled by U(0.8, 1.2), each CoM shifted by U(-5, 5) mm per
               axis, seeded by --seed, and (presets only) a payload of 20 % of the rated payload at the end
               effector; two_link: the paper's masses x2, lengths x1.2
  disturbance  tau_d,j = +/-0.05 T_j exp(-t), T_j the torque the reference needs on the nominal model (signs
               alternating by joint); two_link: the paper's [5 e^-t, -5 e^-t]; --disturbance none turns it off
  controllers  their own default rules, sized from the nominal model and the control period (nothing per robot)
"""


def add_model_arguments(p, *, actual: bool = False) -> None:
    """The model options every command that takes a robot has, with the same names and defaults: ``--robot`` or
    ``--urdf`` (one of them), ``--actual`` (where the plant can be a file of its own), ``--srdf``, ``--lock``,
    ``--lock-grippers``, ``--gravity``, ``--floating-base``, ``--mimic``, ``--fix-inertia``."""
    g = p.add_argument_group("model")
    src = g.add_mutually_exclusive_group(required=True)
    src.add_argument("--robot", help="preset name (see hc.presets) or any example-robot-data name, e.g. ur5, panda")
    src.add_argument("--urdf", help="nominal URDF path (your own arm)")
    if actual:
        g.add_argument("--actual", help="actual (plant) URDF path, same joints as the nominal")
    g.add_argument("--srdf", help="with --urdf: SRDF for the home posture (and armature)")
    g.add_argument("--lock", default="", metavar="JOINT,...", help="joints to lock at the home posture")
    g.add_argument("--lock-grippers", action="store_true", help="lock gripper and finger joints: mimic joints, "
                   "names like finger/gripper/hand/thumb, and the SRDF's hand/gripper groups")
    g.add_argument("--gravity", type=float, default=None, help="gravity magnitude [m/s²] along -z "
                   "(default 9.81; two_link 9.8)")
    g.add_argument("--floating-base", choices=("error", "fix"), default=None,
                   help="fix: bolt a floating-base robot to the world (default: refuse it)")
    g.add_argument("--mimic", choices=("lock", "error"), default=None, help="lock: lock mimic-coupled joints (a "
                   "gripper's fingers) at the home posture, saying so (the default); error: refuse them")
    g.add_argument("--fix-inertia", action="store_true", help="replace each link inertia that misses the triangle "
                   "inequality by the nearest consistent one, saying each change (default: refuse it)")


def _add_run(sub) -> None:
    import argparse

    p = sub.add_parser("run", help="simulate a preset, any example-robot-data robot or a URDF with a controller",
                       epilog=RUN_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_model_arguments(p, actual=True)
    p.add_argument("--perturb", help="perturbation of the nominal: mass=1.2,length=1.0,payload=2.0@frame,"
                                     "spread=0.2,com=0.01,seed=0 (default: see below)")
    p.add_argument("--disturbance", choices=("default", "none"), default="default",
                   help="the external torque disturbance (default: see below)")
    p.add_argument("--controller", default="hybrid", choices=controllers.names(), help="controller (default hybrid)")
    p.add_argument("--duration", type=_positive_float, default=None, help="horizon [s] (default: the preset's)")
    p.add_argument("--seed", type=_seed, default=0, help="seed of the perturbation and the network")
    p.add_argument("--dt", type=_positive_float, default=1e-3, help="control period [s]")
    p.add_argument("--no-limits", action="store_true", help="do not clamp torques to the effort limits")
    _add_plant_arguments(p, unmodelled=True)
    p.add_argument("--params", default=None, metavar="FILE", help="JSON file of controller keywords on top of the "
                   "preset's (e.g. params/<controller>.json written by hybridctl tune)")
    _add_trajectory_argument(p, "track")
    p.add_argument("--connect", default=None, metavar="udp://HOST:PORT", help="drive a live robot (hybridctl "
                   "serve-robot, or anything that speaks its protocol) instead of simulating; writes timing.json too")
    p.add_argument("--torque-fraction", type=_positive_float, default=None, metavar="F", help="with --connect: the "
                   "safety layer lets through at most F times each joint's effort limit (default 1; try a low value "
                   "first on a real arm)")
    p.add_argument("--cpu", type=int, default=None, metavar="N", help="with --connect: pin the loop to core N")
    p.add_argument("--approach", action="store_true", default=None, help="with --connect: when the arm is not at the "
                   "reference's start, move it there first (a quintic at a quarter of the velocity limits)")
    p.add_argument("--q0", default=None, metavar="Q,...", help="start at rest at these joint values (model order) "
                   "instead of on the reference's first point")
    p.add_argument("--out", default=None, help="folder for run.npz, plot.png and summary.json")
    add_viz_arguments(p)
    p.set_defaults(func=_cmd_run)


def _model(args) -> dict:
    """The model options of ``args`` (:func:`add_model_arguments`) as :func:`hybridctl.studies.run.run` takes them."""
    return {"robot": args.robot, "urdf": args.urdf, "srdf": args.srdf, "lock": args.lock,
            "lock_grippers": args.lock_grippers, "gravity": args.gravity, "floating_base": args.floating_base,
            "fix_inertia": args.fix_inertia, "mimic": args.mimic}


def _preset(args):
    """The Preset the model options of ``args`` name (checked: one of --robot/--urdf, --srdf with --urdf)."""
    from .studies.run import model_preset

    return model_preset(**_model(args))


def _cmd_run(args) -> int:
    from .studies.run import run

    viz = {"port": args.port, "open": args.open, "speed": args.viz_speed} if args.viz else False
    live = {k: v for k, v in (("torque_fraction", args.torque_fraction), ("cpu", args.cpu),
                              ("approach", args.approach)) if v is not None}
    if live and not args.connect:
        raise ParameterError(f"{', '.join('--' + k.replace('_', '-') for k in live)}: only with --connect (a live "
                             "robot)")
    r, _ = run(**_model(args), actual_urdf=args.actual, perturb_spec=args.perturb,
               controller=args.controller, duration=args.duration, seed=args.seed, out=args.out, dt=args.dt,
               torque_limits=False if args.no_limits else None, viz=viz, plant=args.plant,
               unmodelled=args.unmodelled, substeps=args.substeps, disturbance=args.disturbance, params=args.params,
               trajectory=args.trajectory, q0=args.q0, connect=args.connect, live_options=live,
               log=lambda *a: print(*a, flush=True))
    if viz and viz.get("live") is not None:
        if args.no_wait:
            viz["live"].viewer.close()
        else:
            from .viz import wait

            wait(viz["live"].viewer)
    return 1 if r.diverged else 0


def _add_trajectory_argument(p, what: str) -> None:
    p.add_argument("--trajectory", default=None, metavar="FILE", help=f"{what} this motion instead of the preset's "
                   "reference: a recorded .csv/.npz, or .json/.yaml joint waypoints or Cartesian poses (see "
                   "hybridctl trajectory --help)")


# -- the live robot ---------------------------------------------------------------------------------------
def _add_serve_robot(sub) -> None:
    p = sub.add_parser("serve-robot", help="a virtual robot on 127.0.0.1 that behaves like hardware: the preset's "
                                           "perturbed arm in wall-clock time, over UDP (hybridctl run --connect)")
    add_model_arguments(p)
    p.add_argument("--plant", default="pinocchio", help="the simulator behind it (pinocchio or mujoco)")
    p.add_argument("--port", type=int, default=7100, help="UDP port on 127.0.0.1 (default 7100; 0: any free one)")
    p.add_argument("--dt", type=_positive_float, default=1e-3, help="control period [s] (default 0.001)")
    p.add_argument("--duration", type=_positive_float, default=None, help="serve this long [s] (default: until "
                                                                          "Ctrl-C)")
    p.add_argument("--seed", type=_seed, default=0, help="seed of the perturbed arm and the sensor noise")
    p.add_argument("--watchdog", type=int, default=10, help="brake after this many periods without a timely "
                                                            "command (default 10)")
    p.add_argument("--delay", type=int, default=0, help="measurement delay [periods] (default 0)")
    p.add_argument("--noise-q", type=float, default=0.0, help="position noise, standard deviation [rad]")
    p.add_argument("--noise-v", type=float, default=0.0, help="velocity noise, standard deviation [rad/s]")
    p.add_argument("--unmodelled", default=None, help="joint dynamics only the virtual arm has: "
                                                      "damping=..,armature=..,friction=..")
    p.set_defaults(func=_cmd_serve_robot)


def _cmd_serve_robot(args) -> int:
    from .live import serve_robot

    def ready(address):
        print(f"virtual robot listening on udp://{address[0]}:{address[1]}", flush=True)

    out = serve_robot(_preset(args), plant=args.plant, port=args.port, dt=args.dt,
                      duration=args.duration, seed=args.seed, unmodelled=args.unmodelled, delay=args.delay,
                      noise_q=args.noise_q, noise_v=args.noise_v, watchdog=args.watchdog, ready=ready)
    print(f"virtual robot: {out['periods']} periods, {out['late']} late commands, {out['dropped']} packets dropped, "
          f"{out['overruns']} periods stepped after a stall of its own"
          + (f", braked ({out['reason']})" if out["status"] else ""))
    return 0


# -- trajectory -------------------------------------------------------------------------------------------
def _add_trajectory(sub) -> None:
    p = sub.add_parser("trajectory", help="check a motion file (recorded .csv/.npz, or .json/.yaml waypoints or "
                                          "Cartesian poses) against an arm's limits, without a controller")
    p.add_argument("file", help="the motion file (the --trajectory of run, sweep, tune and certify)")
    add_model_arguments(p)
    p.add_argument("--plot", default=None, metavar="PNG", help="write velocity, acceleration, jerk and torque over "
                                                              "their limits per joint")
    p.add_argument("--json", default=None, metavar="FILE", help="write the report as JSON")
    p.set_defaults(func=_cmd_trajectory)


def _cmd_trajectory(args) -> int:
    from .studies.motion import check

    report = check(args.file, _preset(args), plot=args.plot, out=args.json)
    return 1 if report["worst_ratio"] > 1.0 + 1e-9 else 0


# -- sweep ------------------------------------------------------------------------------------------------
def _add_sweep(sub) -> None:
    p = sub.add_parser("sweep", help="Monte Carlo campaign: controllers on sampled plants (local or Ray)")
    add_model_arguments(p)
    p.add_argument("--scenario", default="default", help="scenario name (default: <robot>/default)")
    p.add_argument("--controllers", default="ctc,hybrid", help="comma-separated controller names")
    p.add_argument("--samples", type=_count, default=20, help="sampled plants (default 20)")
    p.add_argument("--duration", type=_positive_float, default=5.0, help="horizon [s] (default 5)")
    p.add_argument("--seed", type=_seed, default=0, help="seed of the sampled plants (default 0)")
    p.add_argument("--dt", type=_positive_float, default=1e-3, help="control period [s] (default 0.001)")
    p.add_argument("--backend", choices=("local", "ray"), default="local")
    p.add_argument("--workers", type=_count, default=None, help="processes / Ray CPUs (default: up to 2)")
    p.add_argument("--address", default=None, help="Ray cluster address (default: start a local Ray)")
    _add_plant_arguments(p, unmodelled=False)
    p.add_argument("--out", required=True)
    g = p.add_mutually_exclusive_group()
    g.add_argument("--force", action="store_true", help="overwrite an existing output folder")
    g.add_argument("--resume", action="store_true", help="continue an incomplete campaign in --out (repairs a cut "
                   "last line, runs again the runs that failed with an error)")
    c = p.add_argument_group("certificate (Theorem 1, inequality (24) checked on every sample)")
    c.add_argument("--certificate", nargs="?", const="auto", default=None, metavar="FILE|auto",
                   help="certify once (auto, the default of a bare --certificate) or load a file of `hybridctl "
                        "certify --out`; the hybrid runs with its P, every run starts on the reference, and each "
                        "sample records lhs, rhs, lhs/rhs, holds, in_box, premises, covered, in_certified_set")
    c.add_argument("--spread", default=None, help="with --certificate auto: mass=0.2,com=0.005,payload=1.2@frame "
                                                  "(default: the preset's)")
    c.add_argument("--sample-from", choices=("certified", "spread", "scenario"), default="certified",
                   help="plants drawn inside the certified set (default), from the whole asked spread, or the "
                        "scenario's own (samples outside the certified set are marked)")
    _add_trajectory_argument(p, "every run tracks")
    p.set_defaults(func=_cmd_sweep)


def _cmd_sweep(args) -> int:
    """Exit 0 when every run ended (diverged or not), 1 when some failed with an error."""
    from .studies.campaign import sweep

    controllers = [c.strip() for c in args.controllers.split(",") if c.strip()]
    summary = sweep(args.out, robot=_preset(args), controllers=controllers, samples=args.samples,
                    duration=args.duration, seed=args.seed, scenario=args.scenario, backend=args.backend,
                    workers=args.workers, address=args.address, dt=args.dt, force=args.force, resume=args.resume,
                    plant=args.plant, certificate=args.certificate, spread=args.spread,
                    sample_from=args.sample_from, trajectory=args.trajectory)
    return _exit_status("sweep", summary["errors"], summary["runs"],
                        f"the first: {summary['first_error']}); --resume runs them again")


def _exit_status(command: str, errors: int, runs: int, detail: str) -> int:
    """1 (and one line on stderr) when some of a study's runs failed with an error, else 0."""
    if errors:
        print(f"hybridctl {command}: {errors} of {runs} runs failed with an error ({detail}", file=sys.stderr)
        return 1
    return 0


# -- tune -------------------------------------------------------------------------------------------------
def _add_tune(sub) -> None:
    p = sub.add_parser("tune", help="an equal tuning budget per controller, scored on held-out plants "
                                    "(needs hybridctl[tune])")
    add_model_arguments(p)
    p.add_argument("--controllers", default="smc,slotine_li,hybrid", help="comma-separated controllers to tune "
                   "(default smc,slotine_li,hybrid; the default CTC always runs, for the chattering cap)")
    p.add_argument("--scenario", default="default", help="scenario of the plants (default: <robot>/default)")
    p.add_argument("--trials", type=_count, default=20, help="TPE trials per study (default 20)")
    p.add_argument("--train-plants", type=_count, default=4, help="training plants per trial (default 4)")
    p.add_argument("--test-plants", type=_count, default=12, help="held-out plants (default 12)")
    p.add_argument("--sampler-seeds", type=_count, default=3, help="independent studies per controller (default 3)")
    p.add_argument("--tune-gains", action="store_true", help="also tune the feedback gains Kp, Kv (all alike)")
    p.add_argument("--cap", type=_positive_float, default=10.0,
                   help="chattering cap relative to the default CTC's on the same plant (default 10)")
    p.add_argument("--duration", type=_positive_float, default=1.0, help="horizon of each run [s] (default 1)")
    p.add_argument("--dt", type=_positive_float, default=1e-3, help="control period [s] (default 0.001)")
    p.add_argument("--seed", type=_seed, default=0, help="seed of the plants and the samplers (default 0)")
    p.add_argument("--backend", choices=("local", "ray"), default="local")
    p.add_argument("--workers", type=_count, default=None, help="processes / Ray CPUs (default: up to 2)")
    p.add_argument("--address", default=None, help="Ray cluster address (default: start a local Ray)")
    p.add_argument("--out", required=True)
    g = p.add_mutually_exclusive_group()
    g.add_argument("--force", action="store_true", help="overwrite an existing output folder")
    g.add_argument("--resume", action="store_true", help="continue an interrupted study in --out")
    _add_trajectory_argument(p, "tune and score on")
    p.set_defaults(func=_cmd_tune)


def _cmd_tune(args) -> int:
    """Exit 0 when every run ended (diverged or not), 1 when some failed with an error."""
    from .studies.tune import tune

    controllers = [c.strip() for c in args.controllers.split(",") if c.strip()]
    results = tune(args.out, robot=_preset(args), controllers=controllers, trials=args.trials,
                   train_plants=args.train_plants, test_plants=args.test_plants, scenario=args.scenario,
                   seed=args.seed, sampler_seeds=args.sampler_seeds, tune_gains=args.tune_gains,
                   duration=args.duration, dt=args.dt, cap=args.cap, backend=args.backend, workers=args.workers,
                   address=args.address, force=args.force, resume=args.resume, trajectory=args.trajectory)
    return _exit_status("tune", results["errors"], results["runs"],
                        f"scored {results['penalty']:g} rad each); see evaluations.jsonl")


# -- check ------------------------------------------------------------------------------------------------
def _add_check(sub) -> None:
    p = sub.add_parser("check", help="cross-check Pinocchio against MuJoCo on an arm (needs hybridctl[mujoco])")
    add_model_arguments(p)
    p.add_argument("--samples", type=int, default=20, help="random states compared (default 20)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random states (default 0)")
    p.add_argument("--tol", type=float, default=None,
                   help="one tolerance for every quantity (default 1e-6: relative for M, nle, aba; rad for the loop)")
    p.add_argument("--duration", type=float, default=0.5, help="closed-loop horizon [s] (default 0.5)")
    p.add_argument("--substeps", type=int, default=10, help="integration steps per 1 ms period (default 10)")
    p.add_argument("--json", default=None, help="also write the report as JSON to this file")
    p.set_defaults(func=_cmd_check)


def _cmd_check(args) -> int:
    """Run ``hybridctl check``; returns 0 when every gap is within tolerance, 1 otherwise."""
    from ._io import check_output_file, write_json
    from .studies.check import TOLERANCES, cross_check

    tol = None
    if args.tol is not None:
        if not args.tol > 0:
            raise ParameterError(f"--tol must be > 0, got {args.tol}")
        tol = {k: args.tol for k in TOLERANCES}
    if args.json:
        check_output_file(args.json, "--json")  # before the simulations: nothing is lost to a bad path
    report = cross_check(_preset(args).nominal(), samples=args.samples, seed=args.seed, T=args.duration,
                         substeps=args.substeps, tolerances=tol)
    print(report.table())
    if args.json:
        write_json(args.json, report.as_dict(), what="the check report")
    return 0 if report.ok else 1


# -- replay -----------------------------------------------------------------------------------------------
def add_replay_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the arguments of ``hybridctl replay`` to ``parser`` (a subparser); returns it."""
    parser.add_argument("result", help="a result saved by `hybridctl run --out` / SimResult.save (.npz)")
    parser.add_argument("--robot", help="nominal robot name or URDF (default: the one recorded in the result)")
    parser.add_argument("--urdf", help="URDF of the actual arm (default: the one recorded in the result)")
    parser.add_argument("--speed", type=float, default=1.0, help="playback speed, <1 for slow motion (default 1)")
    parser.add_argument("--fps", type=float, default=30.0, help="animation frames per second (default 30)")
    parser.add_argument("--html", metavar="OUT.html", help="write a self-contained HTML file (no server) and exit")
    parser.add_argument("--serve", action="store_true", help="with --html: also serve the scene live")
    parser.add_argument("--port", type=int, help=f"web port of the meshcat server (default: {DEFAULT_VIEWER_PORT} or "
                        "the next free one); an explicit port that is taken is an error")
    parser.add_argument("--open", action="store_true", help="open the page in the web browser")
    parser.add_argument("--no-wait", action="store_true", help="exit right after loading (stops the server)")
    return parser


def run_replay(args: argparse.Namespace, out="stdout", err=None) -> int:
    """Run ``hybridctl replay`` from parsed arguments: 0 on success, 2 on a hybridctl error (message on ``err``).

    ``out``, ``err``: where messages and errors are printed (default stdout and stderr; ``out=None``: nowhere).
    """
    from .viz.playback import replay

    out = sys.stdout if isinstance(out, str) and out == "stdout" else out
    err = sys.stderr if err is None else err
    try:
        replay(args.result, robot=args.robot, urdf=args.urdf, speed=args.speed, fps=args.fps, html=args.html,
               serve=True if args.serve else None, port=args.port, open=args.open, block=not args.no_wait, out=out)
    except HybridCtlError as exc:
        print(f"hybridctl replay: error: {exc}", file=err, flush=True)
        return 2
    return 0


def _add_replay(sub) -> None:
    p = sub.add_parser("replay", help="replay a saved run.npz in meshcat (needs hybridctl[viz])")
    add_replay_arguments(p)
    p.set_defaults(func=run_replay)

# -- certify ----------------------------------------------------------------------------------------------
def _add_certify(sub) -> None:
    p = sub.add_parser("certify", help="what Theorem 1 guarantees for an arm's parameter spread (H-inf bound (24))")
    add_model_arguments(p)
    p.add_argument("--spread", default=None, help="mass=0.2,com=0.005,payload=1.2@frame (default: the preset's "
                                                  "mass_spread, com_spread and payload)")
    p.add_argument("--kp", type=float, default=None, help="CTC Kp [1/s^2] (default: the preset's)")
    p.add_argument("--kv", type=float, default=None, help="CTC Kv [1/s] (default: the preset's)")
    p.add_argument("--box", default="0.05,0.5", help="error box |e| [rad], |edot| [rad/s] (default 0.05,0.5)")
    p.add_argument("--cover", choices=("bound", "sampled"), default="bound",
                   help="bound: exact over the parameter box (default); sampled: sampled plants")
    p.add_argument("--states", type=int, default=25, help="sampled states (default 25)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--horizon", type=_positive_float, default=None, help="horizon of the covered reference [s] "
                   "(default: the preset's T)")
    p.add_argument("--out", default=None, metavar="FILE.json", help="also write the certificate as JSON (P exact), "
                   "for `hybridctl sweep --certificate FILE`")
    _add_trajectory_argument(p, "certify along")
    p.set_defaults(func=_cmd_certify)


def _cmd_certify(args) -> int:
    from .certificate import Box, Spread, certify
    from .errors import ParameterError

    preset = _preset(args)
    nominal = preset.nominal()
    spread = (Spread.from_preset(preset) if args.spread is None
              else Spread.parse(args.spread, payload_frame=preset.ee_frame or None))
    try:
        e, edot = (float(x) for x in args.box.split(","))
    except ValueError:
        raise ParameterError(f"--box {args.box!r}: expected two numbers E,EDOT, e.g. 0.05,0.5") from None
    gains = (preset.Kp if args.kp is None else args.kp, preset.Kv if args.kv is None else args.kv)
    if args.trajectory is not None:  # the certificate covers the whole of the user's motion
        from .trajectories import load

        reference = load(args.trajectory, nominal)
        horizon = float(getattr(reference, "end_time", preset.T)) if args.horizon is None else args.horizon
    else:
        reference, horizon = preset_reference(preset, nominal), preset.T if args.horizon is None else args.horizon
    cert = certify(nominal, spread, reference, gains, box=Box(e, edot), horizon=horizon, cover=args.cover,
                   states=args.states, seed=args.seed)
    print(cert.report())
    if args.out:
        print(f"wrote {cert.save(args.out)}")
    return 0 if cert.certified else 1


def build_parser() -> argparse.ArgumentParser:
    """The ``hybridctl`` parser with every subcommand."""
    parser = _Parser(prog="hybridctl", description=__doc__.split("\n\n")[0])
    parser.add_argument("--version", action="version", version=f"hybridctl {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    for add in (_add_reproduce, _add_run, _add_trajectory, _add_serve_robot, _add_sweep, _add_check, _add_replay,
                _add_certify, _add_tune):
        add(sub)
    return parser


def main(argv=None) -> int:
    """Entry point of the ``hybridctl`` console script; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        with command_line_terms(), warnings.catch_warnings():
            warnings.showwarning = _warning_printer(args.command, warnings.showwarning)
            return int(args.func(args) or 0)
    except LiveError as exc:  # a live run that stopped on a fault: its record is written; not a usage error
        print(f"hybridctl {args.command}: stopped: {_one_line(exc)}", file=sys.stderr)
        return 1
    except HybridCtlError as exc:
        print(f"hybridctl {args.command}: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:  # a campaign's message says how to resume it
        print(f"interrupted: {exc}" if str(exc) else "interrupted", file=sys.stderr)
        return 130
    except SystemError as exc:  # a Ctrl-C inside a compiled (numba) call comes out as a SystemError
        if interrupt_of(exc) is None:
            raise
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `hybridctl ... | head`: the reader left; nothing to report
        _quiet_stdout()
        return 0
    finally:
        if argv is None:  # the program (not a call from Python): its work is done, a Ctrl-C during the
            signal.signal(signal.SIGINT, signal.SIG_IGN)  # interpreter's teardown would only print a traceback
            # and the objects alive now need no cyclic collection at exit: after a campaign (numba, cvxpy,
            # matplotlib loaded) the interpreter's teardown takes 0.08 instead of 0.8 s
            gc.freeze()


def _warning_printer(command: str, fallback):
    """``warnings.showwarning`` for the CLI: each ModelWarning once (a model is loaded at more than one place),
    as one line ``hybridctl COMMAND: warning: ...``; other warnings as Python shows them."""
    seen = set()

    def show(message, category, filename, lineno, file=None, line=None):
        if not issubclass(category, ModelWarning):
            return fallback(message, category, filename, lineno, file, line)
        text = _one_line(message) if isinstance(message, BaseException) else " ".join(str(message).split())
        if text not in seen:
            seen.add(text)
            print(f"hybridctl {command}: warning: {text}", file=sys.stderr if file is None else file)
        return None

    return show


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def _quiet_stdout() -> None:
    """After a broken pipe: point stdout at /dev/null so that the interpreter's final flush cannot fail."""
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):
        pass


__all__ = ["build_parser", "main", "add_viz_arguments", "add_replay_arguments", "add_model_arguments", "run_replay"]

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
