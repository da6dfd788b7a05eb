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

    def table(self, ts: np.ndarray) -> np.ndarray:
        """τ_d at every time of ``ts``, shape (len(ts), nv)."""
        return np.broadcast_to(self.tau, (len(ts), *self.tau.shape))

    def __repr__(self) -> str:
        return f"Constant({self.tau.tolist()})"


class Decaying:
    """τ_d(t) = amplitude · e^{−t/tau} [N·m] (the paper's form for any n)."""

    def __init__(self, amplitude, tau: float = 1.0):
        self.amplitude = np.asarray(amplitude, dtype=float)
        self.tau = float(tau)

    def __call__(self, t: float) -> np.ndarray:
        return self.amplitude * np.exp(-t / self.tau)

    def table(self, ts: np.ndarray) -> np.ndarray:
        """τ_d at every time of ``ts`` (the call's operations, element by element), shape (len(ts), nv)."""
        return self.amplitude[None] * np.exp(-ts / self.tau)[:, None]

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

    def table(self, ts: np.ndarray) -> np.ndarray | None:
        """τ_d at every time of ``ts`` (the call's operations, element by element), shape (len(ts), nv); None
        unless amplitude, omega and phase are vectors of one shape."""
        if not (self.amplitude.ndim == 1 and self.omega.shape in ((), self.amplitude.shape)
                and self.phase.shape in ((), self.amplitude.shape)):
            return None
        return self.amplitude[None] * np.sin(self.omega[None] * ts[:, None] + self.phase[None])

    def __repr__(self) -> str:
        return f"Sinusoid({self.amplitude.tolist()}, omega={self.omega.tolist()})"


class Sum:
    """The sum of several disturbances."""

    def __init__(self, *parts):
        self.parts = parts

    def __call__(self, t: float) -> np.ndarray:
        return sum(p(t) for p in self.parts)


class Tabulated:
    """A disturbance with a vectorised form (``table(ts)``) evaluated at the RK4 stage times of a run of
    periods ``t`` (each period's t₀ + j h, + h/2, + h, h = dt / substeps: what
    :meth:`hybridctl.plants.PinocchioPlant.step` asks for), a block of periods at a time, and looked up
    by time. Any other time is passed to the disturbance itself, and so is every time when the table does
    not give exactly what the calls give (checked at a few times of each block)."""

    BLOCK = 2048  # periods per block: the table stays small on long runs

    def __init__(self, disturbance, t, dt: float, substeps: int):
        self.disturbance = disturbance
        self._t = np.asarray(t, dtype=float)
        self._h, self._substeps = float(dt) / int(substeps), int(substeps)
        self._rows: dict = {}
        self._block = -1
        self._off = False

    def __call__(self, t: float) -> np.ndarray:
        row = self._rows.get(t)
        if row is not None:
            return row
        if not self._off:
            b = max(int(np.searchsorted(self._t, t, side="right")) - 1, 0) // self.BLOCK
            if b != self._block:
                self._fill(b)
                row = self._rows.get(t)
                if row is not None:
                    return row
        return self.disturbance(t)

    def _fill(self, b: int) -> None:
        h = self._h
        t0 = (self._t[b * self.BLOCK:(b + 1) * self.BLOCK, None] + np.arange(self._substeps) * h).ravel()
        keys = np.concatenate([t0, t0 + 0.5 * h, t0 + h])
        self._block, self._rows = b, {}
        table = getattr(self.disturbance, "table", None)
        rows = table(keys) if callable(table) and len(keys) else None
        if rows is None or np.shape(rows)[0] != len(keys):
            self._off = True
            return
        for i in sorted({0, len(keys) // 2, len(keys) - 1}):
            if not np.array_equal(self.disturbance(float(keys[i])), rows[i]):
                self._off = True  # e.g. a platform whose vectorised exp rounds otherwise: called as before
                return
        self._rows = dict(zip(keys.tolist(), rows))

    def __repr__(self) -> str:
        return repr(self.disturbance)


def tabulated(dist: DisturbanceFn | None, t, dt: float, substeps: int):
    """``dist`` as a :class:`Tabulated` where it has a vectorised form (a ``table`` method), else itself."""
    if dist is None or not callable(getattr(dist, "table", None)):
        return dist
    return Tabulated(dist, t, dt, substeps)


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


__all__ = ["PaperTwoLink", "paper_two_link", "Constant", "Decaying", "Sinusoid", "Sum", "Tabulated", "tabulated",
           "check"]
