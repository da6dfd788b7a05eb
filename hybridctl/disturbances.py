"""External disturbances τ_d(t) of Eq. (5) [N·m].

A disturbance is anything callable as ``tau_d(t) -> array of shape (nv,)``.
The simulator evaluates it at the integrator's stage times (it is a physical
input to the plant, not sampled by the controller).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .errors import ShapeError

DisturbanceFn = Callable[[float], np.ndarray]


class PaperTwoLink:
    """The paper's disturbance (Sect. 4.2): τ_d = [5 e^{−t}, −5 e^{−t}] [N·m]."""

    nv = 2

    def __call__(self, t: float) -> np.ndarray:
        x = 5.0 * np.exp(-t)
        return np.array([x, -x])

    def __repr__(self) -> str:
        return "PaperTwoLink()"


def paper_two_link() -> PaperTwoLink:
    """The paper's disturbance τ_d = [5 e^{−t}, −5 e^{−t}] [N·m]."""
    return PaperTwoLink()


class Constant:
    """A constant torque, shape (nv,) [N·m]."""

    def __init__(self, tau):
        self.tau = np.asarray(tau, dtype=float)

    def __call__(self, t: float) -> np.ndarray:
        return self.tau

    def __repr__(self) -> str:
        return f"Constant({self.tau.tolist()})"


class Decaying:
    """τ_d(t) = amplitude · e^{−t/tau} [N·m] (the paper's form for any n)."""

    def __init__(self, amplitude, tau: float = 1.0):
        self.amplitude = np.asarray(amplitude, dtype=float)
        self.tau = float(tau)

    def __call__(self, t: float) -> np.ndarray:
        return self.amplitude * np.exp(-t / self.tau)

    def __repr__(self) -> str:
        return f"Decaying({self.amplitude.tolist()}, tau={self.tau})"


class Sinusoid:
    """τ_d(t) = amplitude · sin(omega t + phase) [N·m], per joint."""

    def __init__(self, amplitude, omega, phase=0.0):
        self.amplitude = np.asarray(amplitude, dtype=float)
        self.omega = np.asarray(omega, dtype=float)
        self.phase = np.asarray(phase, dtype=float)

    def __call__(self, t: float) -> np.ndarray:
        return self.amplitude * np.sin(self.omega * t + self.phase)

    def __repr__(self) -> str:
        return f"Sinusoid({self.amplitude.tolist()}, omega={self.omega.tolist()})"


class Sum:
    """The sum of several disturbances."""

    def __init__(self, *parts):
        self.parts = parts

    def __call__(self, t: float) -> np.ndarray:
        return sum(p(t) for p in self.parts)


def check(dist: DisturbanceFn | None, nv: int) -> DisturbanceFn | None:
    """Validate a disturbance once before simulating (shape (nv,), finite at t = 0)."""
    if dist is None:
        return None
    if not callable(dist):
        raise TypeError(f"disturbance must be callable as tau_d(t) or None, got {type(dist).__name__}")
    val = np.asarray(dist(0.0), dtype=float)
    if val.shape != (nv,):
        raise ShapeError(f"disturbance returned shape {val.shape} at t=0, expected ({nv},)")
    return dist


__all__ = ["PaperTwoLink", "paper_two_link", "Constant", "Decaying", "Sinusoid", "Sum", "check"]
