"""The command line of the viewer: ``hybridctl replay RESULT.npz`` and ``hybridctl run --viz``'s options.

``hybridctl replay`` shows a saved run — the plant of Eq. (5) at q(t), the nominal of Eq. (7)
as a ghost at q_d(t) — in meshcat, or writes it as one self-contained HTML file
(:func:`hybridctl.viz.replay`). This module only parses arguments; the viewer is
:mod:`hybridctl.viz`, which needs the ``viz`` extra only when something is shown.
"""

from __future__ import annotations

import argparse
import sys

from .errors import HybridCtlError
from .viz._common import STDOUT, _out
from .viz.playback import replay
from .viz.server_process import DEFAULT_PORT


def add_replay_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the arguments of ``hybridctl replay`` to ``parser`` (a subparser); returns it."""
    parser.add_argument("result", help="a result saved by `hybridctl run --save` / SimResult.save (.npz)")
    parser.add_argument("--robot", help="nominal robot name or URDF (default: the one recorded in the result)")
    parser.add_argument("--urdf", help="URDF of the actual arm (default: the one recorded in the result)")
    parser.add_argument("--speed", type=float, default=1.0, help="playback speed, <1 for slow motion (default 1)")
    parser.add_argument("--fps", type=float, default=30.0, help="animation frames per second (default 30)")
    parser.add_argument("--html", metavar="OUT.html", help="write a self-contained HTML file (no server) and exit")
    parser.add_argument("--serve", action="store_true", help="with --html: also serve the scene live")
    parser.add_argument("--port", type=int, help=f"web port of the meshcat server (default: {DEFAULT_PORT} or the "
                        "next free one); an explicit port that is taken is an error")
    parser.add_argument("--open", action="store_true", help="open the page in the web browser")
    parser.add_argument("--no-wait", action="store_true", help="exit right after loading (stops the server)")
    return parser


def run_replay(args: argparse.Namespace, out=STDOUT, err=None) -> int:
    """Run ``hybridctl replay`` from parsed arguments: 0 on success, 2 on a hybridctl error (message on ``err``).

    Parameters
    ----------
    args:
        The namespace of a parser set up by :func:`add_replay_arguments`.
    out, err:
        Where messages and errors are printed (default stdout and stderr; ``out=None``: nowhere).
    """
    out, err = _out(out), sys.stderr if err is None else err
    try:
        replay(
            args.result,
            robot=args.robot,
            urdf=args.urdf,
            speed=args.speed,
            fps=args.fps,
            html=args.html,
            serve=True if args.serve else None,
            port=args.port,
            open=args.open,
            block=not args.no_wait,
            out=out,
        )
    except HybridCtlError as exc:
        print(f"hybridctl replay: error: {exc}", file=err, flush=True)
        return 2
    return 0


def add_viz_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add ``--viz`` and its options to ``hybridctl run``'s parser; returns it."""
    group = parser.add_argument_group("meshcat viewer")
    group.add_argument("--viz", action="store_true", help="show the run live in meshcat (prints the URL)")
    group.add_argument("--viz-speed", type=float, default=1.0, help="simulated s per wall s when shown (default 1)")
    group.add_argument("--port", type=int, help=f"web port of the meshcat server (default {DEFAULT_PORT} or the next "
                       "free one)")
    group.add_argument("--open", action="store_true", help="open the page in the web browser")
    group.add_argument("--no-wait", action="store_true", help="with --viz: exit at the end instead of serving on")
    return parser


__all__ = ["add_replay_arguments", "run_replay", "add_viz_arguments"]
