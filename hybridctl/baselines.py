"""Deprecated: the baselines moved to :mod:`hybridctl.controllers` (one module each)."""

from __future__ import annotations

from ._deprecated import moved
from .controllers._common import CTC_KP, CTC_KV, home_inertia_diagonal
from .controllers.pd_gravity import PDGravity
from .controllers.sliding_mode import SlidingMode, factor_ctc_gains
from .controllers.slotine_li import SlotineLi, dynamic_parameters, slotine_li_regressor

moved("hybridctl.baselines", "hybridctl.controllers.pd_gravity / .sliding_mode / .slotine_li")

__all__ = ["PDGravity", "SlidingMode", "SlotineLi", "slotine_li_regressor", "dynamic_parameters",
           "factor_ctc_gains", "home_inertia_diagonal", "CTC_KP", "CTC_KV"]
