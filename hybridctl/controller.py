"""Deprecated: the hybrid controller of Theorem 1 moved to :mod:`hybridctl.controllers.hybrid`."""

from __future__ import annotations

import dataclasses

from ._deprecated import moved
from .controllers.hybrid import (
    PAPER,
    PAPER_P,
    TERMS,
    HybridConfig,
    HybridController,
    PaperPWarning,
    designed_config,
    network_input,
    paper_config,
)

moved("hybridctl.controller", "hybridctl.controllers.hybrid")


def designed_defaults(robot, Kp, Kv, torque_scale=None) -> dict:
    """Deprecated: the fields of ``designed_config(robot, Kp, Kv, torque_scale)``, resolved (no lambdas)."""
    cfg = designed_config(robot, Kp, Kv, torque_scale=torque_scale)
    return {f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg)}


__all__ = ["HybridController", "HybridConfig", "designed_config", "paper_config", "PAPER", "PAPER_P", "TERMS",
           "PaperPWarning", "designed_defaults", "network_input"]
