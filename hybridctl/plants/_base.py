"""What every plant does the same way: its options, the torque clamp and its count, the state checks and what it
reports (:class:`PlantBase`); a simulator's own class adds only how it steps Eq. (5).

    M(q) q̈ + C(q, q̇) q̇ + G(q) = sat(τ) + τ_d(t),    sat(τ)_j = clip(τ_j, −τ_max,j, τ_max,j),

with τ_max the arm's effort limits (:func:`torque_limits_of`); every clamped period counts per joint.
"""

from __future__ import annotations

import numpy as np

from .._validate import count, positive, state_shapes
from ..errors import ParameterError, ShapeError, SourceError
from ..models import RobotModel, as_robot_model


def torque_limits_of(robot: RobotModel, torque_limits=None) -> np.ndarray:
    """The (nv,) torque limits [N·m] (inf: none) that ``torque_limits`` asks for on ``robot``.

    None: the URDF effort limits where it gives any (none for the two-link arm); False: no
    limits; True or "urdf": the URDF's; a scalar or (nv,) array of positive limits.
    """
    nv = robot.nv
    if torque_limits is False or torque_limits is None and not np.any(np.isfinite(robot.effort_limit)):
        return np.full(nv, np.inf)
    if torque_limits is None or torque_limits is True or (isinstance(torque_limits, str) and torque_limits == "urdf"):
        return robot.effort_limit
    lim = np.asarray(torque_limits, dtype=float)
    if lim.ndim == 0:
        lim = np.full(nv, float(lim))
    if lim.shape != (nv,):
        raise ShapeError(f"torque_limits has shape {lim.shape}, expected ({nv},) or a scalar")
    if np.any(~(lim > 0)):
        raise ParameterError(f"torque_limits must be > 0 (inf for none), got {lim.tolist()}")
    return lim


class PlantBase:
    """The shared part of every plant (:class:`hybridctl.protocol.Plant`).

    A subclass calls :meth:`_setup` with the actual arm and its options, and implements ``step`` (and
    ``reset`` where it keeps a simulator's own state: it calls :meth:`_start` first).
    """

    robot: RobotModel

    def _setup(self, actual, *, substeps: int, torque_limits, max_velocity: float) -> None:
        """The options every plant has: the actual arm, integration steps per period, limits, divergence."""
        self.robot = as_robot_model(actual)
        self.substeps = count(substeps, "substeps")
        self.max_velocity = positive(max_velocity, "max_velocity")
        self.limits = torque_limits_of(self.robot, torque_limits)
        self._clamp = bool(np.any(np.isfinite(self.limits)))
        self._neg_limits = -self.limits
        self._shape = (self.robot.nv,)
        self._last_disturbance = ()

    @property
    def nq(self) -> int:
        return self.robot.nq

    @property
    def nv(self) -> int:
        return self.robot.nv

    def _reset_counts(self) -> None:
        self.saturation_count = np.zeros(self.nv, dtype=int)
        self.saturation_excess = np.zeros(self.nv)

    def _start(self, q0, v0) -> tuple[np.ndarray, np.ndarray]:
        """(q0, v0) checked (shapes, finite), set as the state; the saturation counts cleared."""
        q, v = state_shapes(q0, v0, self.nq, self.nv)
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
            raise ParameterError(f"q0 and v0 must be finite, got q0={q}, v0={v}")
        self.q, self.v = q.copy(), v.copy()
        self._reset_counts()
        return q, v

    def reset(self, q0, v0) -> None:
        """Put the plant at (q0, v0), shapes (nq,), (nv,), and clear the saturation counts."""
        self._start(q0, v0)

    def prepare(self, dt: float) -> None:
        """Called by ``simulate`` after :meth:`reset`, with the control period ``dt`` [s], before the first step
        (a plant that fits its integration to ``dt`` does it here); nothing by default."""

    def limit(self, tau_cmd: np.ndarray) -> np.ndarray:
        """The torque that reaches the arm: ``tau_cmd`` clamped to the limits, counted per joint."""
        if not self._clamp:
            return tau_cmd
        tau = np.minimum(np.maximum(tau_cmd, self._neg_limits), self.limits)
        over = np.abs(tau_cmd) - self.limits
        hit = over > 0
        if hit.any():
            self.saturation_count += hit
            np.maximum(self.saturation_excess, np.where(hit, over, 0.0), out=self.saturation_excess)
        return tau

    def _disturbance(self, disturbance, t: float) -> np.ndarray:
        """τ_d(t), checked to be (nv,) (a SourceError blames the disturbance otherwise)."""
        d = disturbance(t)
        if type(d) is np.ndarray and d.shape == self._shape:  # the common case, without np.shape's cost
            return d
        if np.shape(d) != self._shape:
            raise SourceError(f"disturbance returned shape {np.shape(d)} at t={t:.6g} s, expected ({self.nv},)",
                              source="disturbance", time=float(t))
        return np.asarray(d, dtype=float)

    def divergence(self) -> dict:
        """Where the state has gone: the joint that is furthest gone and its velocity."""
        v = self.v
        mag = np.abs(np.nan_to_num(v, nan=np.inf))
        j = int(np.argmax(mag))
        return {"joint": self.robot.dof_names[j], "index": j,
                "velocity": float(v[j]) if np.isfinite(v[j]) else str(v[j])}

    def disturbance_finite(self) -> bool:
        """Whether the disturbance values of the last step were all finite (for blaming the right source)."""
        return all(np.all(np.isfinite(d)) for d in self._last_disturbance)

    def saturation(self, periods: int) -> dict:
        """``count`` (nv,) clamped periods per joint, ``max_excess`` (nv,) [N·m], ``limits``, ``fraction``."""
        return {"count": self.saturation_count.copy(), "max_excess": self.saturation_excess.copy(),
                "limits": self.limits, "fraction": self.saturation_count / max(periods, 1)}


__all__ = ["PlantBase", "torque_limits_of"]
