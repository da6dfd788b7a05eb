"""Deprecation shims: the old flat controller modules re-export :mod:`hybridctl.controllers`."""

from __future__ import annotations

import warnings


def moved(old: str, new: str) -> None:
    """Warn (DeprecationWarning, at the importer) that module ``old`` moved to ``new``."""
    warnings.warn(f"{old} is deprecated; import from {new} instead", DeprecationWarning, stacklevel=3)


__all__ = ["moved"]
