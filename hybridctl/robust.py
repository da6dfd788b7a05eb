"""Deprecated: the robust compensator, Eqs. (20)–(23), moved to :mod:`hybridctl.controllers.robust`."""

from __future__ import annotations

from ._deprecated import moved
from .controllers.robust import SWITCHES, AffineKappa, kappa_paper, make_switch, u_h, u_s, u_w

moved("hybridctl.robust", "hybridctl.controllers.robust")

__all__ = ["SWITCHES", "make_switch", "u_h", "u_s", "u_w", "kappa_paper", "AffineKappa"]
