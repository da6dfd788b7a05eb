"""A safety layer in front of any controller on a live robot: what reaches the arm is checked every period.

Per period, on the measured state and the controller's torque:

* the state is fresh (its time stamp at most ``max_age`` old, its sequence number new) and finite;
* each joint stays inside its position limits by ``position_margin`` of the range, and below
  ``velocity_fraction`` of its velocity limit;
* the torque is finite, clamped to ``torque_fraction`` of the effort limit, and its change per period to
  ``torque_rate`` [N·m/s] × dt (a step of the command is spread over periods, not passed on).

Any violation is a fault: the layer records why and switches to its stop sequence, a controlled stop (as a
category-1 stop of IEC 60204-1: decelerate under power, then hand the arm to its brakes). Its torque is computed
torque on the nominal model towards the point where the arm would come to rest::

    τ = M0(q) a + h0(q, v) = RNEA0(q, v, a),   a = ω² (q_stop − q) − 2 ω v,   ω = 1 / stop_tau,

with ``q_stop = q_f + stop_tau · v_f`` (q_f, v_f: the first state after the fault; inside the joint limits): on the
nominal model every joint is critically damped, apart from the others, and its speed decays as
``v_f · exp(−t / stop_tau)`` without reversing; the position term holds the arm where the model is off (damping
alone lets it drift, gravity left out lets it fall). The discrete step is stable while ``dt < stop_tau``. The
torque is clamped like any; the stop lasts until the arm is at rest (every joint below ``rest_velocity``) or for
``stop_time`` seconds, then the torque is zero and :func:`~hybridctl.live.run_live` asks the robot to brake. It
never returns the controller's torque again after a fault. Tested on its own (tests/test_live.py) and on by default
in :func:`hybridctl.live.run_live`.
"""

from __future__ import annotations

import math

import numpy as np

from .._validate import positive
from ..errors import ParameterError
from ..models import as_robot_model


class ControlledStop:
    """Computed torque on ``model`` bringing the arm from (q_f, v_f) to rest at ``q_f + tau · v_f`` (inside the
    joint limits), each joint critically damped on its own with the time constant ``tau`` (module docstring):
    ``torque(q, v) = RNEA(q, v, ω² (q_stop − q) − 2 ω v)``, ω = 1/tau."""

    def __init__(self, model, q_f, v_f, tau: float):
        import pinocchio as pin

        self.model, self.data, self.w = model, model.createData(), 1.0 / float(tau)
        q_f, v_f = np.asarray(q_f, dtype=float), np.asarray(v_f, dtype=float)
        self.vector = model.nq == model.nv
        if self.vector:
            self.q_stop = np.clip(q_f + tau * v_f, model.lowerPositionLimit, model.upperPositionLimit)
        else:  # a joint whose configuration is not a vector (continuous, free-flyer): on its manifold
            self.q_stop = pin.integrate(model, q_f, tau * v_f)

    def torque(self, q, v) -> np.ndarray:
        import pinocchio as pin

        diff = self.q_stop - q if self.vector else pin.difference(self.model, q, self.q_stop)
        return pin.rnea(self.model, self.data, q, v, self.w * self.w * diff - 2.0 * self.w * v).copy()


class SafetyLayer:
    """Limits, guards and the stop sequence (module docstring) for the nominal arm ``model``."""

    def __init__(self, model, dt: float, *, torque_fraction: float = 1.0, torque_rate: float | None = None,
                 position_margin: float = 0.02, velocity_fraction: float = 0.95, max_age: float | None = None,
                 stop_tau: float = 0.05, stop_time: float = 0.5, rest_velocity: float = 0.01):
        robot = as_robot_model(model)
        self.robot, self.dt = robot, positive(dt, "dt")
        m = robot.model
        eff = np.asarray(robot.effort_limit, dtype=float)
        self.torque_limit = positive(torque_fraction, "torque_fraction") * np.where(np.isfinite(eff), eff, np.inf)
        rate = 1e3 * np.where(np.isfinite(eff), eff, 1e3) if torque_rate is None else torque_rate
        self.torque_rate = np.broadcast_to(np.asarray(rate, dtype=float), (robot.nv,)).copy()
        if not np.all(self.torque_rate > 0):
            raise ParameterError(f"torque_rate must be > 0 [N·m/s], got {self.torque_rate.tolist()}")
        if not 0 <= position_margin < 0.5:
            raise ParameterError(f"position_margin must be in [0, 0.5), a fraction of each range, got "
                                 f"{position_margin!r}")
        vmax = np.asarray(robot.velocity_limit, dtype=float)
        self.velocity_limit = positive(velocity_fraction, "velocity_fraction") * np.where(
            np.isfinite(vmax) & (vmax > 0), vmax, np.inf)
        self._step, self._neg_limit = self.torque_rate * self.dt, -self.torque_limit
        self.max_age = 3 * self.dt if max_age is None else positive(max_age, "max_age")
        self.stop_tau = positive(stop_tau, "stop_tau")
        if self.stop_tau <= self.dt:
            raise ParameterError(f"stop_tau must exceed the period dt = {self.dt:g} s (the damped stop is a "
                                 f"discrete step), got {stop_tau!r}")
        self.stop_time = positive(stop_time, "stop_time", allow_zero=True)
        self.rest_velocity = positive(rest_velocity, "rest_velocity")
        pos = []  # (q index, lo, hi, joint name) with the margin applied
        lo, hi = np.asarray(m.lowerPositionLimit), np.asarray(m.upperPositionLimit)
        for jid in range(1, m.njoints):
            j = m.joints[jid]
            i = j.idx_q
            if j.nq == 1 and np.isfinite(lo[i]) and np.isfinite(hi[i]) and hi[i] - lo[i] < 1e6:
                pad = position_margin * (hi[i] - lo[i])
                pos.append((i, lo[i] + pad, hi[i] - pad, m.names[jid]))
        self._pos = pos
        # the same guards as arrays: one vectorised test per period (the loop's budget is a fraction of a ms)
        self._pos_index = np.array([p[0] for p in pos], dtype=np.intp)
        self._pos_lo = np.array([p[1] for p in pos], dtype=float)
        self._pos_hi = np.array([p[2] for p in pos], dtype=float)
        self.reset()

    def reset(self) -> None:
        self.fault: str | None = None
        self.fault_time: float | None = None
        self.stopped = False
        self.stopped_time: float | None = None
        self._controlled = None
        self._last_tau = np.zeros(self.robot.nv)
        self._last_seq = None
        self.clamped = 0

    # -- checks ----------------------------------------------------------------------------------------
    def _check_state(self, now: float, stamp: float, seq, q, v) -> str | None:
        if not (np.isfinite(q).all() and np.isfinite(v).all()):
            return "the measured state is not finite"
        if now - stamp > self.max_age:
            return f"the state is {1e3 * (now - stamp):.1f} ms old (at most {1e3 * self.max_age:.1f} ms)"
        if self._last_seq is not None and seq is not None and seq <= self._last_seq:
            return f"the state's sequence number {seq} is not new (last {self._last_seq})"
        qi = q[self._pos_index]
        outside = (qi < self._pos_lo) | (qi > self._pos_hi)
        if outside.any():
            i, lo, hi, name = self._pos[int(np.argmax(outside))]
            return f"joint {name!r} at {q[i]:.4f} is outside its guarded range [{lo:.4f}, {hi:.4f}]"
        over = np.abs(v) > self.velocity_limit
        if over.any():
            j = int(np.argmax(over))
            return (f"joint {self.robot.dof_names[j]!r} moves at {abs(v[j]):.3f}, over its guard "
                    f"{self.velocity_limit[j]:.3f}")
        return None

    def trip(self, reason: str, t: float) -> None:
        """Record the fault (the first one counts) and start the stop sequence."""
        if self.fault is None:
            self.fault, self.fault_time = reason, float(t)
            self._controlled = None  # set at the first state after the fault

    # -- per period ------------------------------------------------------------------------------------
    def filter(self, t: float, q, v, tau, *, now: float | None = None, stamp: float | None = None,
               seq=None) -> np.ndarray:
        """The torque to send this period: the controller's ``tau`` checked, clamped and rate-limited, or, after a
        fault, the stop sequence. ``now``/``stamp``: this loop's clock and the state's time stamp [s]."""
        q, v = np.asarray(q, dtype=float), np.asarray(v, dtype=float)
        if self.fault is None:
            why = self._check_state(t if now is None else now, t if stamp is None else stamp, seq, q, v)
            if why is None and not np.all(np.isfinite(tau)):
                why = "the controller's torque is not finite"
            if why is not None:
                self.trip(why, t)
        self._last_seq = seq if seq is not None else self._last_seq
        if self.fault is not None:
            return self._stop(t, q, v)
        return self._shape(np.asarray(tau, dtype=float))

    def _shape(self, tau: np.ndarray) -> np.ndarray:
        step = self._step
        out = np.minimum(np.maximum(tau, self._last_tau - step), self._last_tau + step)
        np.minimum(np.maximum(out, self._neg_limit, out=out), self.torque_limit, out=out)
        if (out != tau).any():
            self.clamped += 1
        self._last_tau = out
        return out

    def _stop(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The controlled stop (module docstring) until at rest or ``stop_time``, then zero."""
        at_rest = bool(np.all(np.abs(v) < self.rest_velocity))
        if self.stopped or at_rest or t - self.fault_time >= self.stop_time:
            if not self.stopped:
                self.stopped, self.stopped_time = True, float(t)
            out = np.zeros_like(v)
        elif not (np.isfinite(q).all() and np.isfinite(v).all()):  # nothing to hold a state that is not finite by
            out = np.zeros_like(v)
        else:
            if self._controlled is None:
                self._controlled = ControlledStop(self.robot.model, q, v, self.stop_tau)
            out = np.clip(self._controlled.torque(q, v), -self.torque_limit, self.torque_limit)
        self._last_tau = out
        return out

    def describe(self) -> dict:
        lim = [None if not math.isfinite(x) else float(x) for x in self.torque_limit]
        return {"torque_limit": lim, "torque_rate": self.torque_rate.tolist(), "max_age": self.max_age,
                "velocity_guard": [None if not math.isfinite(x) else float(x) for x in self.velocity_limit],
                "position_guards": {name: [float(lo), float(hi)] for _, lo, hi, name in self._pos},
                "stop_time": self.stop_time, "stop_tau": self.stop_tau,
                "rest_velocity": self.rest_velocity, "fault": self.fault, "fault_time": self.fault_time,
                "stopped_time": self.stopped_time,
                "stop_took": None if self.stopped_time is None else self.stopped_time - self.fault_time,
                "clamped_periods": self.clamped}


__all__ = ["ControlledStop", "SafetyLayer"]
