"""Deprecated: the network compensator, Eqs. (1)–(4), (18), (19), moved to :mod:`hybridctl.controllers.network`."""

from __future__ import annotations

from ._deprecated import moved
from .controllers.network import Network, ProjectionLaw, bipolar_sigmoid, projection, projection_columns

moved("hybridctl.network", "hybridctl.controllers.network")

__all__ = ["bipolar_sigmoid", "projection", "projection_columns", "Network", "ProjectionLaw"]
