"""Deprecated: the replay command line lives in :mod:`hybridctl.cli` with every other parser."""

import warnings

from .cli import add_replay_arguments, add_viz_arguments, run_replay

warnings.warn("hybridctl.cli_replay is deprecated; use hybridctl.cli", DeprecationWarning, stacklevel=2)

__all__ = ["add_replay_arguments", "run_replay", "add_viz_arguments"]
