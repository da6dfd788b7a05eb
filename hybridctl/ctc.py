"""Deprecated: computed torque, Eq. (8), moved to :mod:`hybridctl.controllers.ctc`."""

from __future__ import annotations

from ._deprecated import moved
from ._validate import state_shapes
from .controllers.ctc import ComputedTorque, check_gains, ctc_roots, error_matrices

moved("hybridctl.ctc", "hybridctl.controllers.ctc")


def check_state_shapes(q0, v0, nq: int, nv: int):
    """Deprecated alias of :func:`hybridctl._validate.state_shapes` (kept for callers of the old name)."""
    return state_shapes(q0, v0, nq, nv)


__all__ = ["ComputedTorque", "error_matrices", "check_gains", "ctc_roots", "check_state_shapes"]
