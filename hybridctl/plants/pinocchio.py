"""The actual plant, Eq. (5), stepped by Pinocchio.

A plant holds the state (q, v) of the *actual* arm and advances it over one
control period with the torque held constant (zero-order hold), as on a real
digital controller:

    M(q) q̈ + C(q, q̇) q̇ + G(q) = τ + τ_d(t).

:class:`PinocchioPlant` integrates (5) with classical RK4 (``substeps`` steps per
period), accelerations from ``pinocchio.aba`` on the actual model, configurations
advanced with ``pinocchio.integrate`` so continuous joints stay on their circle;
the disturbance is evaluated at the RK4 stage times. It clamps torques to the
effort limits and keeps count of how often and by how much, and it says when the
state has diverged. Any other simulator is one more class with the same methods
(:class:`hybridctl.protocol.Plant`).

Unmodelled joint dynamics (:mod:`hybridctl.plants.unmodelled`, ``unmodelled=``) enter the actual arm
only: the armature is added to a private copy of the model's ``armature`` (which ``aba`` adds to the
diagonal of M(q)), viscous damping −b q̇ and the smooth Coulomb friction −F_c tanh(q̇ / v_s) are
added to τ + τ_d at every RK4 stage, with the stage's velocity.

That torque is stiff: its slope is K = diag(F_c / v_s + b) at rest, and v̇ = M(q)⁻¹(… − K v) decays at the
rates λ of M(q)⁻¹ K, up to λ_max (the largest eigenvalue of K^½ M(q)⁻¹ K^½; a light wrist's (F_c / v_s) / J
can be 10⁴ /s). RK4 is stable on v̇ = −λ v only for h λ ≤ 2.785; past it the wrist's velocity rings
and the run is not converged (the torque chatters). So the substeps are the fewest with
h λ_max ≤ :data:`STIFFNESS_LIMIT` (h = dt / substeps; λ_max the larger at the initial state and the home
posture, the limit below 2.785 for M(q) along the motion), chosen by :meth:`PinocchioPlant.prepare` when
a run starts and the control period is known (``simulate`` calls it), and recorded in ``describe()``.
Substeps given by the user that break the criterion are refused with the number needed: a plant never
runs unconverged silently. Without unmodelled damping or friction it is one substep.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from .. import _kernels
from .._validate import count, positive
from ..errors import ParameterError, in_callers_terms
from ..models import is_vector_space
from ._base import PlantBase
from .unmodelled import FRICTION_VELOCITY, smooth_friction, unmodelled_spec

#: The largest h λ_max the plant integrates (RK4's real-axis stability bound is 2.785; the margin is for M(q)
#: changing along the motion): see the module docstring.
STIFFNESS_LIMIT = 2.5

#: The most substeps the plant chooses by itself; a stiffer arm is refused (a larger ``friction_velocity`` helps).
MAX_SUBSTEPS = 1000


class PinocchioPlant(PlantBase):
    """The actual arm stepped by Pinocchio: RK4 on ``aba`` / ``integrate`` with a held torque.

    Parameters
    ----------
    actual:
        A :class:`~hybridctl.models.RobotModel` (e.g. from :func:`~hybridctl.perturb`) or a
        ``pinocchio.Model``.
    substeps:
        RK4 steps per control period (the held torque is constant over each). Default: the fewest that integrate
        the unmodelled damping and friction stably (h λ_max ≤ :data:`STIFFNESS_LIMIT`, see the module docstring),
        1 without them; a number given that is too few for them is refused when a run starts.
    torque_limits:
        See :func:`~hybridctl.plants.torque_limits_of` (default: the URDF effort limits, if any).
    max_velocity:
        |v| above this [rad/s] counts as divergence (as does any non-finite state).
    unmodelled:
        Unmodelled joint dynamics of the actual arm, ``{"damping": b, "armature": J_a, "friction": F_c}``
        (scalars or per joint, N·m·s/rad, kg·m², N·m), or None; see :mod:`hybridctl.plants.unmodelled`.
        The ``actual`` model itself is not changed (the armature goes into a copy).
    friction_velocity:
        Regularisation v_s [rad/s] of the smooth Coulomb friction −F_c tanh(q̇ / v_s) (default 0.01).
    lean:
        Use the compiled RK4 arithmetic, divergence check and clamp where they give the same numbers
        (numba installed, all joints revolute or prismatic, no unmodelled torque); False: the numpy step.
    """

    name = "pinocchio"
    integrator = "RK4 (pinocchio.aba, pinocchio.integrate), zero-order hold"

    def __init__(self, actual, *, substeps: int | None = None, torque_limits=None, max_velocity: float = 1e4,
                 unmodelled=None, friction_velocity: float = FRICTION_VELOCITY, lean: bool = True):
        self._substeps_given = substeps is not None
        self._setup(actual, substeps=1 if substeps is None else substeps, torque_limits=torque_limits,
                    max_velocity=max_velocity)
        self._dt, self._stiffness = None, None
        self.model = self.robot.model
        self.unmodelled = unmodelled_spec(unmodelled, self.robot.dof_names, self.robot.joint_dynamics)
        self.friction_velocity = positive(friction_velocity, "friction_velocity")
        self._passive = None
        if self.unmodelled is not None:
            self._install_unmodelled(self.unmodelled)
        self.data = self.model.createData()
        self._zero = np.zeros(self.model.nv)
        self.q = np.asarray(pin.neutral(self.model), dtype=float)
        self.v = np.zeros(self.model.nv)
        self._reset_counts()
        self._setup_lean(bool(lean))

    def _setup_lean(self, lean: bool) -> None:
        """The compiled RK4 arithmetic, divergence check and clamp (:mod:`hybridctl._kernels`),
        where they give the same numbers: numba present, every joint revolute or prismatic (integrate is
        q + dq), no unmodelled torque."""
        kernels = _kernels.PLANT_KERNELS
        self._lean = lean and kernels is not None and self._passive is None and is_vector_space(self.model)
        if self._lean:
            self._k_start, self._k_stage, self._k_finish, self._k_clamp = kernels
            self._rk = np.zeros((10, self.model.nv))
            self._qs, self._vs = self._rk[2], self._rk[3]  # the stage state, written in place by the kernel
        self._checked = None  # (q, v, diverged) of the last lean step

    def _install_unmodelled(self, um) -> None:
        if np.any(um.armature):
            self.model = pin.Model(self.model)  # a copy: the caller's model (maybe the nominal) is untouched
            self.model.armature = np.asarray(self.model.armature, dtype=float) + um.armature
        b, F, vs = um.damping, um.friction, self.friction_velocity
        if np.any(F):
            self._passive = lambda v: smooth_friction(v, F, vs) - b * v
        elif np.any(b):
            self._passive = lambda v: -b * v

    def passive_stiffness(self, q) -> float:
        """λ_max [1/s] of the unmodelled torque at configuration ``q``: the largest eigenvalue of M(q)⁻¹ K,
        K = diag(F_c / v_s + b) its slope at rest, M with the armature (0 without damping or friction)."""
        return self._stiffest(q)[0]

    def _stiffest(self, q) -> tuple[float, int]:
        """(λ_max [1/s], the index of the joint its mode moves most) at ``q``; (0, 0) without damping or friction."""
        um = self.unmodelled
        if um is None or not (np.any(um.friction) or np.any(um.damping)):
            return 0.0, 0
        k = np.sqrt(um.friction / self.friction_velocity + um.damping)
        M = pin.crba(self.model, self.data, np.asarray(q, dtype=float))
        M = np.triu(M) + np.triu(M, 1).T
        lam, vec = np.linalg.eigh(k[:, None] * np.linalg.inv(M) * k[None, :])
        return float(lam[-1]), int(np.argmax(np.abs(vec[:, -1])))

    def prepare(self, dt: float) -> None:
        """Fit the substeps to the control period ``dt`` [s] before a run (see the module docstring): the fewest
        with h λ_max ≤ :data:`STIFFNESS_LIMIT` when they were not given; a ParameterError when the given ones are
        too few. ``step`` calls it when ``dt`` changes."""
        dt = positive(dt, "dt")
        self._dt = dt
        lam, j = max(self._stiffest(self.q), self._stiffest(self.robot.q_home))
        if lam == 0.0:
            self._stiffness = None
            return
        needed = max(1, math.ceil(dt * lam / STIFFNESS_LIMIT - 1e-9))
        self._stiffness = (lam, needed)
        joint = self.robot.dof_names[j]
        if self._substeps_given:
            if self.substeps < needed:
                given = in_callers_terms(f"substeps={self.substeps}", f"--substeps {self.substeps}")
                fix = in_callers_terms(f"substeps={needed} or more (or leave substeps unset: the plant picks them)",
                                       f"--substeps {needed} or more (or leave --substeps out: the plant picks them)")
                raise ParameterError(
                    f"{given} leaves the unmodelled friction and damping unconverged at dt={dt:g} s: RK4 needs "
                    f"h·λ ≤ {STIFFNESS_LIMIT:g} with λ = {lam:.4g} 1/s ((F_c/v_s + b)/J, stiffest at joint "
                    f"{joint!r}); use {fix}")
            return
        if needed > MAX_SUBSTEPS:
            ways = in_callers_terms("armature (unmodelled={..., 'armature': ...}), a larger friction_velocity, or "
                                    "a smaller dt", "armature (--unmodelled ...,armature=KG_M2) or a smaller --dt")
            raise ParameterError(
                f"the unmodelled friction and damping need {needed} RK4 substeps per period at dt={dt:g} s "
                f"(λ = {lam:.4g} 1/s, more than {MAX_SUBSTEPS}; stiffest at joint {joint!r}, whose inertia is small "
                f"against F_c/v_s + b): give the joints {ways}")
        self.substeps = count(needed, "substeps")

    def passive_torque(self, v: np.ndarray) -> np.ndarray:
        """The unmodelled joint torque at velocity ``v``: −b v − F_c tanh(v / v_s) [N·m] (zeros without)."""
        return np.zeros(self.model.nv) if self._passive is None else self._passive(np.asarray(v, dtype=float))

    def reset(self, q0, v0) -> None:
        """Put the plant at (q0, v0), shapes (nq,), (nv,), and clear the saturation counts."""
        self._start(q0, v0)
        self._checked = None

    def limit(self, tau_cmd: np.ndarray) -> np.ndarray:
        """The torque that reaches the arm: ``tau_cmd`` clamped to the limits, counted per joint."""
        if not self._clamp:
            return tau_cmd
        if self._lean:
            return self._k_clamp(np.asarray(tau_cmd, dtype=float), self.limits, self.saturation_count,
                                 self.saturation_excess)
        return PlantBase.limit(self, tau_cmd)

    def step(self, tau: np.ndarray, t: float, dt: float, disturbance=None) -> np.ndarray:
        """Advance (q, v) over [t, t + dt] with ``tau`` held; returns τ_d(t) (zeros without a disturbance)."""
        if dt != self._dt:
            self.prepare(dt)
        model, data, aba, integrate = self.model, self.data, pin.aba, pin.integrate
        q, v = self.q, self.v
        h = dt / self.substeps
        zero = self._zero
        passive = self._passive
        d_first = zero
        for j in range(self.substeps):
            t0 = t + j * h
            if disturbance is not None:
                d0 = self._disturbance(disturbance, t0)
                d1 = self._disturbance(disturbance, t0 + 0.5 * h)
                d2 = self._disturbance(disturbance, t0 + h)
                self._last_disturbance = (d0, d1, d2)
                if j == 0:
                    d_first = d0
            else:
                d0 = d1 = d2 = zero
            if passive is not None:  # unmodelled joint torque, at each stage's velocity
                q, v = self._rk4_passive(q, v, tau + d0, tau + d1, tau + d2, h)
                continue
            if self._lean:
                q, v = self._rk4_lean(q, v, tau + d0, tau + d1, tau + d2, h)
                continue
            a1 = aba(model, data, q, v, tau + d0)
            v2 = v + 0.5 * h * a1
            a2 = aba(model, data, integrate(model, q, 0.5 * h * v), v2, tau + d1)
            v3 = v + 0.5 * h * a2
            a3 = aba(model, data, integrate(model, q, 0.5 * h * v2), v3, tau + d1)
            v4 = v + h * a3
            a4 = aba(model, data, integrate(model, q, h * v3), v4, tau + d2)
            q = integrate(model, q, (h / 6.0) * (v + 2.0 * v2 + 2.0 * v3 + v4))
            v = v + (h / 6.0) * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        self.q, self.v = q, v
        return d_first

    def _rk4_lean(self, q, v, u0, u1, u2, h):
        """One RK4 step by the compiled stage arithmetic (the same numbers as the numpy step)."""
        model, data, aba, rk, stage = self.model, self.data, pin.aba, self._rk, self._k_stage
        checked = self._checked
        if checked is None or checked[0] is not q or checked[1] is not v:
            self._k_start(rk, q, v)
        qs, vs = self._qs, self._vs
        stage(rk, aba(model, data, q, v, u0), 1, h)
        stage(rk, aba(model, data, qs, vs, u1), 2, h)
        stage(rk, aba(model, data, qs, vs, u1), 3, h)
        q, v, diverged = self._k_finish(rk, aba(model, data, qs, vs, u2), h, self.max_velocity)
        self._checked = (q, v, diverged)
        return q, v

    def _rk4_passive(self, q, v, u0, u1, u2, h):
        """One RK4 step with the unmodelled torque added at every stage (u0, u1, u2: τ + τ_d at t, t+h/2, t+h)."""
        model, data, aba, integrate, f = self.model, self.data, pin.aba, pin.integrate, self._passive
        a1 = aba(model, data, q, v, u0 + f(v))
        v2 = v + 0.5 * h * a1
        a2 = aba(model, data, integrate(model, q, 0.5 * h * v), v2, u1 + f(v2))
        v3 = v + 0.5 * h * a2
        a3 = aba(model, data, integrate(model, q, 0.5 * h * v2), v3, u1 + f(v3))
        v4 = v + h * a3
        a4 = aba(model, data, integrate(model, q, h * v3), v4, u2 + f(v4))
        q = integrate(model, q, (h / 6.0) * (v + 2.0 * v2 + 2.0 * v3 + v4))
        v = v + (h / 6.0) * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        return q, v

    def diverged(self) -> bool:
        """True when the state is non-finite or a joint is faster than ``max_velocity``."""
        q, v = self.q, self.v
        checked = self._checked
        if checked is not None and checked[0] is q and checked[1] is v:  # found by the lean step
            return checked[2]
        return not (np.isfinite(q).all() and np.isfinite(v).all() and np.abs(v).max() <= self.max_velocity)

    def describe(self) -> dict:
        """JSON-serialisable description, recorded in the result's metadata."""
        out = {"plant": self.name, "integrator": self.integrator, "substeps": self.substeps,
               "max_velocity": self.max_velocity}
        if self.unmodelled is not None:
            out["unmodelled"] = self.unmodelled.as_dict()
            out["friction_model"] = f"smooth: -F_c tanh(v / {self.friction_velocity:g} rad/s)"
        if self._stiffness is not None:
            lam, needed = self._stiffness
            how = "given" if self._substeps_given else "chosen"
            out["substeps_rule"] = (f"{how}: h·λ_max = {self._dt / self.substeps * lam:.3g} <= {STIFFNESS_LIMIT:g} "
                                    f"(λ_max = {lam:.4g} 1/s, {needed} needed at dt = {self._dt:g} s)")
        return out

    def __repr__(self) -> str:
        return f"PinocchioPlant({self.robot.name!r}, substeps={self.substeps})"


__all__ = ["PinocchioPlant"]
