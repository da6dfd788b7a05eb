r"""A robustness certificate for Theorem 1 from the arm's actual uncertainty: (10)–(13), (17), (24).

Theorem 1 guarantees the H∞ tracking performance (24), ``∫‖x‖²_Q dt ≤ ρ² ∫‖M0⁻¹τ_d‖² dt + β``,
when P satisfies (17) for an uncertainty structure ``[ΔA, ΔB] = D F [E_a, E_b]`` (Assumption 4)
that *covers* the real model error. :func:`certify` builds that structure from a spread of
physical parameters (link masses ±σ, centres of mass ±δ per axis, a payload 0 … m_p [kg] at a
frame) instead of choosing it by hand, and answers "what does this controller guarantee for my arm?"

What must be covered
--------------------
From (10)–(13), with X = M⁻¹ΔM (the ACTUAL M⁻¹, not M0⁻¹) and ΔC the Coriolis matrix
(Christoffel form, Pinocchio's ``computeCoriolisMatrix``):

    ΔA = [[0, 0], [X Kp, X Kv − M⁻¹ΔC]],      ΔB = [[0], [−X]].

The proof of (30) bounds each cross term by its own completion of squares (x P ΔA x with μ, the
τ̄ term with ξ, the u_h term with ζ), so ΔA and ΔB may use different F's, each with ‖F‖ ≤ 1.
With a constant weight T = Tᵀ ≻ 0 (shape (n, n)) and the bounds, over the covered set,

    b ≥ ‖T X T⁻¹‖₂,        c ≥ ‖T M⁻¹ΔC T⁻¹‖₂  [1/s],

the structure (k = 2n channels, multipliers s > 0 and ε > 0)

    D   = s [[0, 0], [T⁻¹, 0]]                                  (2n × 2n)
    E_a = s⁻¹ [[√(1+ε) b T Kp, √(1+ε) b T Kv], [0, √(1+1/ε) c T]]   (2n × 2n)
    E_b = s⁻¹ [[b T], [0]]                                        (2n × n)

covers them: ‖T ΔA₂ z‖ ≤ b‖T(Kp z₁ + Kv z₂)‖ + c‖T z₂‖ and (α + β)² ≤ (1+ε)α² + (1+1/ε)β² give
ΔA₂ᵀT²ΔA₂ ⪯ E_aᵀE_a·s², hence F_a = [T ΔA₂ E_a⁻¹; 0] with ‖F_a‖ ≤ 1; likewise
F_b = [−T X E_b⁺; 0]. (ΔA₂ is the bottom block row.) With ξ, μ, ζ fixed, (17) depends on s
and ε, so both are searched (the smallest feasible γ, then ρ, on a grid of s reaching down to
0.05·λ_min(T), :func:`_scales`; exact Hamiltonian test of :func:`hybridctl.design.min_feasible_gamma`).
T = M̄^{1/2}/‖M̄^{1/2}‖₂, M̄ the mean nominal inertia over the sampled states (``weight="inertia"``,
default), or T = I (``weight="identity"``):
the Euclidean norm overstates the inertia error (X has eigenvalues below 1 while ‖X‖₂ reaches 2.6
on the Panda), the inertia-weighted one does not.

How the bounds are obtained (what is exact, what is sampled)
------------------------------------------------------------
ΔM(q) and ΔC(q, q̇) are linear in the inertial parameters π (10 per body), obtained exactly from
Pinocchio's regressor (``computeJointTorqueRegressor``: ΔM columns with a = unit vectors, v = 0,
gravity off; ΔC columns by polarisation of the velocity term). The spread is a box of physical
parameters per Pinocchio body (a joint's links merged): mass factor s_j ∈ [1−σ, 1+σ] on the
body's whole inertia, CoM shift d_j ∈ [−δ, δ]³ in the joint frame (rotational inertia about the
CoM scaled with the mass), payload 0 … m_p as a sphere (radius 0.05 m, as :func:`~hybridctl.perturb`)
at the frame. Then ΔM = Σ_i p_i N_i(q) + O(δ²) exactly, with generators N_i for each mass factor,
each CoM axis (its linear part, |p| ≤ (1+σ)δ) and the six entries of the CoM's second moment
(|p| ≤ 2(1+σ) m_j δ²), and the payload.

``cover="bound"`` (default) — **exact over the parameter box, at each sampled state**: two proven
Loewner brackets of ΔM give the eigenvalue range [l, u] of S = M0^{-1/2} ΔM M0^{-1/2} (the better of
the two at each end): (i) the generators' ``ΔM_c − Σ r_i |N_i| ⪯ ΔM ⪯ ΔM_c + Σ r_i |N_i|`` (tight at the
two extreme vertices for the mass and payload generators, which are ⪰ 0; loose for the indefinite CoM
generators, whose |N_i| sent Panda's lower end below −1, i.e. an unbounded b), and (ii) the
*translation bound* of :func:`_translation_bounds`: a body whose CoM moves by d has spatial inertia
s(m GᵀG + diag(0, I_c)), G = [I, −(c0 + d)^], and Young's inequality on the cross term of GᵀG brackets it
between two inertias with the nominal CoM (masses (1 ∓ t) m, rotational inertias I_c ∓ k I), proof in
that function (Young weights t from the CoM's lever |c0| and from the radius of gyration, the best bound
kept). Since X = M0^{-1/2} (I+S)⁻¹S M0^{1/2} and s/(1+s) is increasing,
``‖T X T⁻¹‖ ≤ max(|l|/(1+l), |u|/(1+u)) · ‖T M0^{-1/2}‖ ‖M0^{1/2} T⁻¹‖`` and
``‖T M⁻¹ΔC T⁻¹‖ ≤ ‖T M0^{-1/2}‖ (1+l)⁻¹ max_p ‖M0^{-1/2} ΔC(p) T⁻¹‖``, the last maximum over the box of
generator coefficients p bounded by :func:`_coriolis_bound` (the norm is convex: its maximum over the
joint box of the mass factors and the payload, and over each body's CoM box, is at a vertex; the
triangle inequality splits these groups). Conservative, never optimistic for the parameters.
``cover="sampled"``: the largest values of ‖T X T⁻¹‖, ‖T M⁻¹ΔC T⁻¹‖ over sampled
plants (every vertex of the mass × payload box when there are at most 512, else random vertices,
CoM at random corners, plus ``plants`` uniform interior points) — not a proof.
**Sampled in both modes**: the states, ``states`` points (q_d(t) + e, v_d(t) + ė) with t uniform
over the horizon and (e, ė) in the error box (half at its corners); the largest value found is
multiplied by ``safety`` (default 1.1) to stand for the states in between. The guarantee is local:
it holds while the run stays in the box |e_j| ≤ box.e, |ė_j| ≤ box.edot.

Theorem 1 also needs Assumption 2 (κ bounds what the network misses; not checkable: W* is
unknown), the sign premise sgn(B0ᵀPx) = sgn(BᵀPx) and sgn rather than sat; :func:`check_run`
reports which of these a run meets and checks (24) with β's computable part x(0)ᵀPx(0) only
(‖W̃(0)‖²/η is unknown and ≥ 0, so lhs ≤ the computable right side implies (24)).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

from . import design as _design
from ._io import write_json
from ._validate import as_matrix, as_spd, count, positive, seed_value
from .errors import FrameNotFoundError, InfeasibleDesign, ModelMismatchError, ParameterError, ShapeError
from .models import as_robot_model

__all__ = ["Spread", "Box", "Cover", "Certificate", "certify", "cover_bounds", "structure", "check_run",
           "lmi17_residual", "load_certificate", "in_certified_set", "plant_perturbation", "COVERS", "WEIGHTS",
           "FORMAT", "verify_certificate", "nominal_fingerprint", "check_states"]

FORMAT = "hybridctl-certificate-2"
"""The ``format`` tag of a certificate file (:meth:`Certificate.save`); 2 added the cover's seed and sampled states
(its bounds are recomputed at load) and made the nominal model's fingerprint required."""

_OLD_FORMATS = ("hybridctl-certificate-1",)

COVERS = ("bound", "sampled")
"""How the bounds b, c are obtained (module docstring)."""

WEIGHTS = ("inertia", "identity")
"""The weight T of the structure (module docstring)."""

_PAYLOAD_RADIUS = 0.05  # [m], hybridctl.perturbation's default
_MAX_VERTICES = 512


# --------------------------------------------------------------------------------------------------
# Spread and box
# --------------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Spread:
    """The physical uncertainty: a box of parameters around the nominal arm.

    Attributes
    ----------
    mass:
        Relative ± spread σ of each body's mass (and its rotational inertia), e.g. 0.2 for ±20 %.
    com:
        CoM shift δ of each body, ±δ per axis in its joint frame [m].
    payload:
        Largest payload m_p [kg] (any mass in 0 … m_p), a sphere of radius 0.05 m.
    payload_frame:
        Frame the payload is attached to (needed when ``payload > 0``).
    payload_com:
        Payload centre in that frame [m], shape (3,).
    """

    mass: float = 0.0
    com: float = 0.0
    payload: float = 0.0
    payload_frame: str | None = None
    payload_com: tuple = (0.0, 0.0, 0.0)

    def __post_init__(self):
        positive(self.mass, "spread mass", allow_zero=True)
        if self.mass >= 1:
            raise ParameterError(f"spread mass must be in [0, 1) (a relative ± spread), got {self.mass!r}")
        positive(self.com, "spread com [m]", allow_zero=True)
        positive(self.payload, "spread payload [kg]", allow_zero=True)
        if self.payload > 0 and not self.payload_frame:
            raise ParameterError(f"a payload of {self.payload!r} kg needs a payload_frame (payload=M@frame)")
        if np.shape(self.payload_com) != (3,):
            raise ShapeError(f"payload_com has shape {np.shape(self.payload_com)}, expected (3,)")

    def scaled(self, fraction: float) -> Spread:
        """The spread with mass, CoM and payload all multiplied by ``fraction``."""
        f = positive(fraction, "fraction", allow_zero=True)
        return dataclasses.replace(self, mass=f * self.mass, com=f * self.com, payload=f * self.payload)

    @classmethod
    def parse(cls, text: str, *, payload_frame: str | None = None) -> Spread:
        """``"mass=0.2,com=0.005,payload=1.2@frame"`` → Spread (missing keys are 0)."""
        kw: dict = {"payload_frame": payload_frame}
        for item in filter(None, (s.strip() for s in text.split(","))):
            key, sep, value = item.partition("=")
            if not sep or key.strip() not in ("mass", "com", "payload"):
                raise ParameterError(f"spread item {item!r}: expected mass=X, com=X or payload=X[@frame]")
            key = key.strip()
            if key == "payload" and "@" in value:
                value, kw["payload_frame"] = value.split("@", 1)
            try:
                kw[key] = float(value)
            except ValueError:
                raise ParameterError(f"spread item {item!r}: {value!r} is not a number") from None
        return cls(**kw)

    @classmethod
    def from_preset(cls, preset) -> Spread:
        """A preset's default perturbation as a spread (mass_spread, com_spread, its payload at ee_frame)."""
        if preset.paper:
            raise ParameterError(f"preset {preset.name!r} is the paper's fixed 2x/1.2x plant, not a spread; "
                                 "give the spread explicitly")
        m_p = preset.payload_fraction * preset.rated_payload
        return cls(mass=preset.mass_spread, com=preset.com_spread, payload=m_p,
                   payload_frame=preset.ee_frame if m_p > 0 else None)

    def describe(self) -> str:
        pay = f", payload 0-{self.payload:g} kg at {self.payload_frame}" if self.payload > 0 else ""
        return f"masses ±{100 * self.mass:.4g} %, CoM ±{1000 * self.com:.4g} mm{pay}"


@dataclasses.dataclass(frozen=True)
class Box:
    """The error box the guarantee is local to: |e_j| ≤ e [rad], |ė_j| ≤ edot [rad/s]."""

    e: float = 0.05
    edot: float = 0.5

    def __post_init__(self):
        positive(self.e, "box e [rad]")
        positive(self.edot, "box edot [rad/s]")


# --------------------------------------------------------------------------------------------------
# Linear parametrisation of ΔM and ΔC (regressor)
# --------------------------------------------------------------------------------------------------


class _Param:
    """Generators of Δπ (10 per body) and their ranges for a unit spread (σ = δ = m_p = 1 scaled later)."""

    def __init__(self, robot, spread: Spread):
        m = robot.model
        self.nb = m.njoints - 1
        P = 10 * self.nb
        self.pi0 = np.concatenate([m.inertias[j].toDynamicParameters() for j in range(1, m.njoints)])
        gens, kinds = [], []
        for j in range(1, m.njoints):
            I = m.inertias[j]
            g = np.zeros(P)
            g[10 * (j - 1): 10 * j] = I.toDynamicParameters()
            gens.append(g)
            kinds.append(("mass", j))
            for a in range(3):  # linear part of a CoM shift along axis a (per metre, times the mass)
                d = np.zeros(3)
                d[a] = 1e-3
                plus = pin.Inertia(I.mass, I.lever + d, I.inertia).toDynamicParameters()
                minus = pin.Inertia(I.mass, I.lever - d, I.inertia).toDynamicParameters()
                g = np.zeros(P)
                g[10 * (j - 1): 10 * j] = (plus - minus) / 2e-3
                gens.append(g)
                kinds.append(("com", j))
            for k in (4, 5, 6, 7, 8, 9):  # second moment m(|d|²I − ddᵀ): one generator per entry (for ΔC)
                g = np.zeros(P)
                g[10 * (j - 1) + k] = 1.0
                gens.append(g)
                kinds.append(("com2", j))
            g = np.zeros(P)  # ... and 0 ⪯ m(|d|²I − ddᵀ) ⪯ 3mδ² I, one PSD generator (for ΔM)
            g[[10 * (j - 1) + 4, 10 * (j - 1) + 6, 10 * (j - 1) + 9]] = 1.0
            gens.append(g)
            kinds.append(("com2psd", j))
        if spread.payload > 0:
            try:
                fid = m.getFrameId(spread.payload_frame)
            except Exception:  # noqa: BLE001 - pinocchio raises different types across versions
                fid = m.nframes
            if fid >= m.nframes:
                raise FrameNotFoundError(f"payload frame {spread.payload_frame!r} is not a frame of {robot.name!r}")
            fr = m.frames[fid]
            if fr.parentJoint == 0:
                raise ParameterError(f"payload frame {spread.payload_frame!r} is fixed to the base: it moves nothing")
            Ip = fr.placement.act(pin.Inertia(1.0, np.asarray(spread.payload_com, float),
                                              0.4 * _PAYLOAD_RADIUS**2 * np.eye(3)))
            g = np.zeros(P)
            g[10 * (fr.parentJoint - 1): 10 * fr.parentJoint] = Ip.toDynamicParameters()
            gens.append(g)
            kinds.append(("payload", fr.parentJoint))
            self.payload_joint, self.payload_pi = fr.parentJoint, Ip.toDynamicParameters()
        self.G = np.array(gens).T  # (P, ngen)
        self.kinds = kinds
        self.for_M = np.array([k != "com2" for k, _ in kinds])  # generators bounding ΔM ...
        self.for_C = np.array([k != "com2psd" for k, _ in kinds])  # ... and ΔC
        self.masses = np.array([m.inertias[j].mass for j in range(1, m.njoints)])

    def ranges(self, spread: Spread) -> tuple[np.ndarray, np.ndarray]:
        """(centre, half-width) of each generator's coefficient for ``spread``."""
        c, r = [], []
        s_hi = 1.0 + spread.mass
        for kind, j in self.kinds:
            if kind == "mass":
                c.append(0.0)
                r.append(spread.mass)
            elif kind == "com":
                c.append(0.0)
                r.append(s_hi * spread.com)  # the generator is ∂π/∂d at the body's mass
            elif kind == "com2":  # diagonal entries in [0, 2 s m δ²], off-diagonal ±s m δ²: both in [−1, 2] s m δ²
                c.append(0.5 * s_hi * self.masses[j - 1] * spread.com**2)
                r.append(1.5 * s_hi * self.masses[j - 1] * spread.com**2)
            elif kind == "com2psd":
                c.append(1.5 * s_hi * self.masses[j - 1] * spread.com**2)
                r.append(1.5 * s_hi * self.masses[j - 1] * spread.com**2)
            else:
                c.append(0.5 * spread.payload)
                r.append(0.5 * spread.payload)
        return np.array(c), np.array(r)

    def sample(self, spread: Spread, u: dict) -> np.ndarray:
        """Δπ of one plant from unit draws ``u`` (mass (nb,) in [−1, 1], com (nb, 3), payload in [0, 1])."""
        dpi = np.zeros_like(self.pi0)
        for j in range(1, self.nb + 1):
            sl = slice(10 * (j - 1), 10 * j)
            s = 1.0 + spread.mass * u["mass"][j - 1]
            I = pin.Inertia.FromDynamicParameters(self.pi0[sl])
            new = pin.Inertia(s * I.mass, I.lever + spread.com * u["com"][j - 1], s * I.inertia)
            dpi[sl] = new.toDynamicParameters() - self.pi0[sl]
        if spread.payload > 0:
            j = self.payload_joint
            dpi[10 * (j - 1): 10 * j] += spread.payload * u["payload"] * self.payload_pi
        return dpi


def _regressors(model, data, q, v) -> tuple[np.ndarray, np.ndarray]:
    """YM (n, n, P), YC (n, n, P) with M(q) = YM π (armature excluded) and C(q, v) = YC π (gravity off)."""
    n = model.nv
    z = np.zeros(n)
    eye = np.eye(n)
    reg = pin.computeJointTorqueRegressor
    YM = np.stack([reg(model, data, q, z, eye[k]).copy() for k in range(n)], axis=1)
    Yv = reg(model, data, q, v, z).copy()
    YC = np.stack([0.5 * (reg(model, data, q, v + eye[k], z) - Yv - reg(model, data, q, eye[k], z))
                   for k in range(n)], axis=1)
    return YM, YC


# --------------------------------------------------------------------------------------------------
# Cover: the bounds b, c
# --------------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True, eq=False)
class Cover:
    """Bounds b ≥ ‖T X T⁻¹‖, c ≥ ‖T M⁻¹ΔC T⁻¹‖ [1/s] over a spread, and how they were obtained.

    ``b``, ``c`` are what the structure uses (the chosen mode's maximum × ``safety``); ``bound_b``,
    ``bound_c`` the exact-over-parameters bounds and ``sampled_b``, ``sampled_c`` the sampled
    maxima (both before the safety factor), ``euclid_b``, ``euclid_c`` the sampled ‖X‖₂ and
    ‖M⁻¹ΔC‖₂ (T = I), ``min_eig`` the smallest eigenvalue of M0^{-1/2}ΔM M0^{-1/2} (exact over
    the parameters; > −1 means every covered M is positive definite). ``seed`` and the sampled states ``q``
    (n_states, nq), ``v`` (n_states, nv) are what b, c are recomputed from when a certificate is loaded
    (:func:`verify_certificate`); :func:`check_states` checks that the states are a reference's.
    """

    spread: Spread
    mode: str
    weight: str
    T: np.ndarray
    b: float
    c: float
    bound_b: float
    bound_c: float
    sampled_b: float
    sampled_c: float
    euclid_b: float
    euclid_c: float
    min_eig: float
    safety: float
    n_states: int
    n_vertices: int
    n_interior: int
    vertices_exhaustive: bool
    seed: int = 0
    q: np.ndarray | None = None
    v: np.ndarray | None = None

    def describe(self) -> str:
        how = ("exact over the parameter box (Loewner brackets of the generators and of the translated "
               "inertias; Coriolis at the vertices of each group's box)" if self.mode == "bound" else
               f"sampled: {self.n_vertices} {'(all) ' if self.vertices_exhaustive else ''}vertices of the "
               f"mass x payload box + {self.n_interior} interior plants")
        return (f"b = {self.b:.4g}, c = {self.c:.4g} 1/s ({how}; at {self.n_states} sampled states, "
                f"x {self.safety:g} safety for the states in between)")


def _state_draws(rng, horizon: float, box: Box, states: int, n: int):
    """The random part of the sampled states: times t_k uniform over [0, horizon], errors (e_k, ė_k) in the box
    (even k at its corners); consumes ``rng`` in the same order whatever the reference."""
    times = rng.uniform(0.0, horizon, states)
    errors = []
    for k in range(states):
        corner = k % 2 == 0
        e = box.e * (rng.choice([-1.0, 1.0], n) if corner else rng.uniform(-1, 1, n))
        ed = box.edot * (rng.choice([-1.0, 1.0], n) if corner else rng.uniform(-1, 1, n))
        errors.append((e, ed))
    return times, errors


def _sample_states(robot, reference, horizon: float, box: Box, states: int, rng) -> tuple[np.ndarray, np.ndarray]:
    """The sampled states (q_d(t_k) ⊕ e_k, v_d(t_k) + ė_k), shapes (states, nq), (states, nv)."""
    times, errors = _state_draws(rng, horizon, box, states, robot.nv)
    Q, V = [], []
    for t, (e, ed) in zip(times, errors):
        q_d, v_d, _ = reference(float(t))
        Q.append(pin.integrate(robot.model, np.asarray(q_d, float), e))
        V.append(np.asarray(v_d, float) + ed)
    return np.array(Q, dtype=float), np.array(V, dtype=float)


class _StateData:
    """Per-state quantities that do not depend on the spread's size (computed once), at states ``Q``, ``V``."""

    def __init__(self, robot, param: _Param, Q: np.ndarray, V: np.ndarray):
        m = robot.model.copy()
        m.gravity.linear[:] = 0.0
        d = m.createData()
        arm = np.diag(np.asarray(robot.model.armature, dtype=float))
        self.Q, self.V = np.asarray(Q, float), np.asarray(V, float)
        self.M0, self.YM, self.YC = [], [], []
        for q, v in zip(self.Q, self.V):
            YM, YC = _regressors(m, d, q, v)
            self.M0.append(YM @ param.pi0 + arm)
            self.YM.append(YM)
            self.YC.append(YC)
        self.N = [YM @ param.G for YM in self.YM]  # ΔM generators (n, n, ngen)
        self.K = [YC @ param.G for YC in self.YC]
        Mbar = np.mean(self.M0, axis=0)
        w, V = np.linalg.eigh(0.5 * (Mbar + Mbar.T))
        Th = V @ np.diag(np.sqrt(w)) @ V.T
        self.T_inertia = Th / np.linalg.norm(Th, 2)
        self.Mh, self.Mhi = [], []
        for M0 in self.M0:
            w, V = np.linalg.eigh(0.5 * (M0 + M0.T))
            self.Mh.append(V @ np.diag(np.sqrt(w)) @ V.T)
            self.Mhi.append(V @ np.diag(1.0 / np.sqrt(w)) @ V.T)


def _absm(A: np.ndarray) -> np.ndarray:
    w, V = np.linalg.eigh(0.5 * (A + A.T))
    return (V * np.abs(w)) @ V.T


_THETAS = (0.25, 0.5, 1.0, 2.0, 4.0)
"""Young-inequality weights tried by :func:`_translation_bounds` (t_j = θ·√3δ/|c_j|; each gives a proven bound)."""

_LENGTHS = ("lever", "gyration")
"""Length scales L_j of :func:`_translation_bounds` (t_j = θ·√3δ/L_j): the CoM's distance |c_j| from the joint
origin, or the body's smallest radius of gyration √(λ_min(I_c)/m_j) (the right one when c_j ≈ 0, e.g. UR wrists)."""


def _translation_bounds(param: _Param, spread: Spread, theta: float,
                        length: str = "lever") -> tuple[np.ndarray, np.ndarray]:
    r"""Parameter vectors Δπ_lo, Δπ_hi with Y_M Δπ_lo ⪯ ΔM ⪯ Y_M Δπ_hi over the mass × CoM box (payload excluded).

    Proof. Body j's spatial inertia (Pinocchio's, about its joint origin) with mass factor s, CoM c0 + d and
    rotational inertia about the CoM s·I_c is 𝕀(s, d) = s (m0 GᵀG + diag(0, I_c)) with G = [I₃, −(c0 + d)^]
    (3 × 6; ^ the cross-product matrix), and its contribution to M(q) is J_jᵀ 𝕀 J_j (J_j its 6 × n Jacobian),
    monotone in 𝕀 for the Loewner order. Write G = G0 − H, H = [0, d^]. For any t > 0,
    ±(G0ᵀH + HᵀG0) ⪯ t G0ᵀG0 + t⁻¹ HᵀH (expand (√t G0 ∓ H/√t)ᵀ(…) ⪰ 0), and HᵀH = diag(0, |d|²I − ddᵀ) ⪯
    3δ² diag(0, I₃) on the box |d_a| ≤ δ; hence, for 0 < t < 1,

        (1 − t) G0ᵀG0 − (1/t − 1) 3δ² diag(0, I₃)  ⪯  GᵀG  ⪯  (1 + t) G0ᵀG0 + (1 + 1/t) 3δ² diag(0, I₃).

    The bracket m0 GᵀG + diag(0, I_c) is ⪰ 0, so with s ∈ [1 − σ, 1 + σ] the bounds multiply by 1 − σ and
    1 + σ. Both sides are spatial inertias of "bodies" with the nominal CoM c0: mass (1 ∓ t) m0 and
    rotational inertia about the CoM I_c ∓ k I₃ (k = (1/t − 1) or (1 + 1/t) times 3 m0 δ²), i.e. parameter
    vectors π(·) that the (linear) regressor maps to J_jᵀ(·)J_j exactly, non-physical (I_c − kI may be
    indefinite) as they may be. Summed over bodies, Y_M(π_lo − π0) ⪯ ΔM ⪯ Y_M(π_hi − π0) for every plant
    of the box and every t_j ∈ (0, 1) chosen per body, here t_j = θ √3 δ / max(L_j, √3 δ), capped at 0.9, with
    the length L_j (``length``) either ``"lever"``, |c0_j| (the weight that balances the cross term m|c0||d|
    against m|c0|² and m|d|²), or ``"gyration"``, r_j = √(λ_min(I_c)/m0) (the weight that minimises
    t + (1/t − 1)·3m0δ²/λ_min(I_c), the relative gap of the bracket to the nominal inertia, since
    m0 G0ᵀG0 ⪯ 𝕀0 and diag(0, I₃) ⪯ 𝕀0/λ_min(I_c)). A body whose CoM is at its joint origin (c0 = 0, all of
    the UR10's) gets t = θ from the lever, i.e. a ∓25 % mass bracket at any δ (on the UR10 b was then 13×
    the sampled maximum at 1 % of the spread); the gyration length gives t ≈ √3δ/r_j instead.

    Unlike the generators' triangle bound (|N_i| of each indefinite CoM generator, the absolute value
    over its eigenvalues), this keeps the body's inertia positive: on the Panda the hand body's CoM
    generators alone made the lower bound of M0^{-1/2}ΔM M0^{-1/2} reach −0.77 and the sum cross −1.
    """
    lo, hi = np.zeros_like(param.pi0), np.zeros_like(param.pi0)
    s_lo, s_hi, delta = 1.0 - spread.mass, 1.0 + spread.mass, spread.com
    for j in range(1, param.nb + 1):
        sl = slice(10 * (j - 1), 10 * j)
        I = pin.Inertia.FromDynamicParameters(param.pi0[sl])
        m0, c0, Ic = I.mass, np.asarray(I.lever), np.asarray(I.inertia)
        if m0 <= 0:
            continue
        k0 = 3.0 * m0 * delta**2
        L = np.linalg.norm(c0) if length == "lever" else math.sqrt(max(np.linalg.eigvalsh(Ic).min(), 0.0) / m0)
        t = min(0.9, theta * math.sqrt(3.0) * delta / max(L, math.sqrt(3.0) * delta)) if delta else 0.0
        k_lo = (1.0 / t - 1.0) * k0 if t else 0.0
        k_hi = (1.0 + 1.0 / t) * k0 if t else 0.0
        diag = np.zeros(10)
        diag[[4, 6, 9]] = 1.0  # I_c ± k I₃ moves the diagonal of the inertia about the origin by ± k
        lo[sl] = s_lo * (pin.Inertia((1 - t) * m0, c0, Ic).toDynamicParameters() - k_lo * diag) - param.pi0[sl]
        hi[sl] = s_hi * (pin.Inertia((1 + t) * m0, c0, Ic).toDynamicParameters() + k_hi * diag) - param.pi0[sl]
    return lo, hi


def _eigen_range(sd: _StateData, param: _Param, spread: Spread, k: int, cM, hM, translations) -> tuple[float, float]:
    """Proven [l, u] ∋ every eigenvalue of S = M0^{-1/2}ΔM M0^{-1/2} at state k over the parameter box: the
    best of the generators' Loewner bound and the translation bounds (:func:`_translation_bounds`)."""
    N, Mhi = sd.N[k], sd.Mhi[k]
    dMc = N @ cM
    rad = sum(r * _absm(N[:, :, i]) for i, r in enumerate(hM) if r > 0) if np.any(hM > 0) else 0 * dMc
    lo = np.linalg.eigvalsh(Mhi @ (dMc - rad) @ Mhi).min()
    hi = np.linalg.eigvalsh(Mhi @ (dMc + rad) @ Mhi).max()
    pay = [i for i, (kind, _) in enumerate(param.kinds) if kind == "payload"]
    up_pay = sum(spread.payload * N[:, :, i] for i in pay) if pay else 0.0  # N_p ⪰ 0, coefficient in [0, m_p]
    for dlo, dhi in translations:
        lo = max(lo, np.linalg.eigvalsh(Mhi @ (sd.YM[k] @ dlo) @ Mhi).min())
        hi = min(hi, np.linalg.eigvalsh(Mhi @ (sd.YM[k] @ dhi + up_pay) @ Mhi).max())
    return float(lo), float(hi)


def _bounds_exact(sd: _StateData, param: _Param, spread: Spread, T: np.ndarray) -> tuple[float, float, float]:
    """(b, c, min eigenvalue of S) exact over the parameter box at the sampled states (module docstring)."""
    centre, half = param.ranges(spread)
    cM, hM = np.where(param.for_M, centre, 0.0), np.where(param.for_M, half, 0.0)
    cC, hC = np.where(param.for_C, centre, 0.0), np.where(param.for_C, half, 0.0)
    translations = [_translation_bounds(param, spread, th, ln) for ln in _LENGTHS for th in _THETAS]
    groups = _vertex_groups(param)
    Ti = np.linalg.inv(T)
    b = c = 0.0
    lmin = math.inf
    for k in range(len(sd.M0)):
        K, Mhi, Mh = sd.K[k], sd.Mhi[k], sd.Mh[k]
        lo, hi = _eigen_range(sd, param, spread, k, cM, hM, translations)
        lmin = min(lmin, lo)
        if lo <= -1.0:
            return math.inf, math.inf, lmin
        z = max(abs(lo) / (1 + lo), abs(hi) / (1 + hi))
        tm, mt = np.linalg.norm(T @ Mhi, 2), np.linalg.norm(Mh @ Ti, 2)
        b = max(b, z * tm * mt)
        c = max(c, tm / (1 + lo) * _coriolis_bound(Mhi @ np.moveaxis(K, 2, 0) @ Ti, cC, hC, groups))
    return b, c, lmin


def _vertex_groups(param: _Param) -> list:
    """Generator index groups of ΔC bounded jointly by their box's vertices: the mass factors with the payload
    (if at most 2¹⁰ vertices), each body's three CoM axes; every other generator alone."""
    kinds = param.kinds
    joint = [i for i, (k, _) in enumerate(kinds) if k in ("mass", "payload")]
    groups = [joint] if len(joint) <= 10 else [[i] for i in joint]
    for j in range(1, param.nb + 1):
        groups.append([i for i, (k, jj) in enumerate(kinds) if k == "com" and jj == j])
    groups += [[i] for i, (k, _) in enumerate(kinds) if k == "com2"]
    return [g for g in groups if g]


def _coriolis_bound(G: np.ndarray, centre: np.ndarray, half: np.ndarray, groups: list) -> float:
    """max ‖Σ_i p_i G_i‖₂ over the box |p_i − centre_i| ≤ half_i, bounded above by
    Σ_groups max over the group's vertices ‖G_centre·[first group] + Σ_{i∈g} ±half_i G_i‖₂: the norm is convex,
    so over each group's box its maximum is at a vertex, and the triangle inequality splits the groups."""
    total, base = 0.0, np.tensordot(centre, G, axes=1)
    for g in groups:
        g = [i for i in g if half[i] > 0]
        if not g:
            continue
        H = G[g] * half[g][:, None, None]
        signs = np.array(np.meshgrid(*[[-1.0, 1.0]] * len(g), indexing="ij")).reshape(len(g), -1).T
        mats = np.tensordot(signs, H, axes=1) + base  # the centre goes with the first group only
        total += float(np.linalg.norm(mats, 2, axis=(1, 2)).max())
        base = 0.0 * base
    return total + float(np.linalg.norm(base, 2))


def _unit_plants(param: _Param, plants: int, rng) -> tuple[list[dict], int, bool]:
    """Unit draws: vertices of the mass × payload box (all if ≤ 512), then ``plants`` interior points."""
    nb = param.nb
    has_pay = any(k == "payload" for k, _ in param.kinds)
    dim = nb + (1 if has_pay else 0)
    if 2**dim <= _MAX_VERTICES:
        signs = np.array(np.meshgrid(*[[-1.0, 1.0]] * dim, indexing="ij")).reshape(dim, -1).T
        exhaustive = True
    else:
        signs = rng.choice([-1.0, 1.0], size=(_MAX_VERTICES, dim))
        exhaustive = False
    out = []
    for sv in signs:
        out.append({"mass": sv[:nb], "com": rng.choice([-1.0, 1.0], size=(nb, 3)),
                    "payload": 0.5 * (1 + sv[nb]) if has_pay else 0.0})
    n_vert = len(out)
    for _ in range(plants):
        out.append({"mass": rng.uniform(-1, 1, nb), "com": rng.uniform(-1, 1, (nb, 3)),
                    "payload": rng.uniform(0, 1)})
    return out, n_vert, exhaustive


def _bounds_sampled(sd: _StateData, param: _Param, spread: Spread, units, T) -> tuple[float, float, float, float]:
    """Sampled maxima of ‖T X T⁻¹‖, ‖T M⁻¹ΔC T⁻¹‖, ‖X‖, ‖M⁻¹ΔC‖ over plants × states."""
    Ti = np.linalg.inv(T)
    dpis = np.array([param.sample(spread, u) for u in units])  # (nplants, P)
    b = c = eb = ec = 0.0
    for k in range(len(sd.M0)):
        dM = np.einsum("ijp,sp->sij", sd.YM[k], dpis)
        dC = np.einsum("ijp,sp->sij", sd.YC[k], dpis)
        M = sd.M0[k][None] + dM
        X = np.linalg.solve(M, dM)
        Y = np.linalg.solve(M, dC)
        b = max(b, np.linalg.norm(T @ X @ Ti, 2, axis=(1, 2)).max())
        c = max(c, np.linalg.norm(T @ Y @ Ti, 2, axis=(1, 2)).max())
        eb = max(eb, np.linalg.norm(X, 2, axis=(1, 2)).max())
        ec = max(ec, np.linalg.norm(Y, 2, axis=(1, 2)).max())
    return b, c, eb, ec


class _Coverer:
    """Computes :class:`Cover` for any fraction of a spread, reusing the per-state data and the draws."""

    def __init__(self, robot, spread, reference, horizon, box, *, states, plants, seed, weight, mode, safety):
        if mode not in COVERS:
            raise ParameterError(f"cover must be one of {COVERS}, got {mode!r}")
        if weight not in WEIGHTS:
            raise ParameterError(f"weight must be one of {WEIGHTS}, got {weight!r}")
        rng = np.random.default_rng(seed)
        self.spread, self.mode, self.weight, self.safety, self.seed = spread, mode, weight, safety, seed
        self.param = _Param(robot, spread)
        self.sd = _StateData(robot, self.param, *_sample_states(robot, reference, horizon, box, states, rng))
        self.units, self.n_vert, self.exhaustive = _unit_plants(self.param, plants, rng)
        self.T = self.sd.T_inertia if weight == "inertia" else np.eye(robot.nv)

    def __call__(self, fraction: float) -> Cover:
        sp = self.spread.scaled(fraction)
        bb, bc, lmin = _bounds_exact(self.sd, self.param, sp, self.T)
        sb, sc, eb, ec = _bounds_sampled(self.sd, self.param, sp, self.units, self.T)
        b, c = (bb, bc) if self.mode == "bound" else (sb, sc)
        return Cover(spread=sp, mode=self.mode, weight=self.weight, T=self.T, b=self.safety * b,
                     c=self.safety * c, bound_b=bb, bound_c=bc, sampled_b=sb, sampled_c=sc, euclid_b=eb,
                     euclid_c=ec, min_eig=lmin, safety=self.safety, n_states=len(self.sd.M0),
                     n_vertices=self.n_vert, n_interior=len(self.units) - self.n_vert,
                     vertices_exhaustive=self.exhaustive, seed=self.seed, q=self.sd.Q, v=self.sd.V)


def cover_bounds(nominal, spread: Spread, reference, *, horizon: float = 10.0, box: Box = Box(), states: int = 25,
                 plants: int = 200, seed: int = 0, weight: str = "inertia", cover: str = "bound",
                 safety: float = 1.1) -> Cover:
    """The bounds b, c of the module docstring for ``spread`` around ``nominal`` along ``reference``.

    Parameters
    ----------
    nominal:
        The nominal RobotModel (or pinocchio.Model).
    spread:
        A :class:`Spread`.
    reference:
        ``ref(t) -> (q_d, v_d, a_d)``; states are sampled for t in [0, horizon] [s].
    box:
        The error box (:class:`Box`).
    states, plants, seed:
        Number of sampled states, of interior plants (``cover="sampled"``), and the seed.
    weight, cover, safety:
        See :data:`WEIGHTS`, :data:`COVERS`; ``safety`` ≥ 1 multiplies the maxima (states in between).
    """
    robot = as_robot_model(nominal)
    return _Coverer(robot, spread, reference, positive(horizon, "horizon"), box, states=count(states, "states"),
                    plants=count(plants, "plants", minimum=0), seed=seed_value(seed, "seed"), weight=weight, mode=cover,
                    safety=_safety(safety))(1.0)


def _safety(value) -> float:
    v = positive(value, "safety")
    if v < 1:
        raise ParameterError(f"safety must be >= 1 (it multiplies the sampled maxima), got {value!r}")
    return v


# --------------------------------------------------------------------------------------------------
# Structure and (17)
# --------------------------------------------------------------------------------------------------


def structure(b: float, c: float, T, Kp, Kv, *, scale: float = 1.0, eps: float = 1.0):
    """(D, E_a, E_b) of the module docstring for bounds b, c, weight T (n, n), multipliers s and ε.

    Shapes (2n, 2n), (2n, 2n), (2n, n).
    """
    T = np.asarray(T, dtype=float)
    n = T.shape[0]
    Kp, Kv = as_matrix(Kp, n, "Kp"), as_matrix(Kv, n, "Kv")
    s, eps = positive(scale, "scale"), positive(eps, "eps")
    Z = np.zeros((n, n))
    D = s * np.block([[Z, Z], [np.linalg.inv(T), Z]])
    ka, kc = math.sqrt(1 + eps) * b, math.sqrt(1 + 1 / eps) * c
    Ea = np.block([[ka * T @ Kp, ka * T @ Kv], [Z, kc * T]]) / s
    Eb = np.vstack([b * T, Z]) / s
    return D, Ea, Eb


def lmi17_residual(P, *, Kp, Kv, Q, R, D, Ea, Eb, gamma, xi, mu, zeta) -> float:
    """λ_max of the left side of (17), written out term by term in numpy (independent of design.py)."""
    P = np.asarray(P, dtype=float)
    n = P.shape[0] // 2
    Kp, Kv = as_matrix(Kp, n, "Kp"), as_matrix(Kv, n, "Kv")
    A0 = np.block([[np.zeros((n, n)), np.eye(n)], [-Kp, -Kv]])
    B0 = np.vstack([np.zeros((n, n)), np.eye(n)])
    Q, Ri = as_spd(Q, 2 * n, "Q"), np.linalg.inv(as_spd(R, n, "R"))
    PB, PD = P @ B0, P @ D
    L = (P @ A0 + A0.T @ P + Q + PB @ (np.eye(n) / gamma**2 - 2 * Ri) @ PB.T + (xi**-2 + mu**2) * PD @ PD.T
         + Ea.T @ Ea / mu**2 + zeta**2 * PB @ Ri @ Eb.T @ Eb @ Ri @ PB.T + PD @ PD.T / zeta**2)
    return float(np.linalg.eigvalsh(0.5 * (L + L.T)).max())


_SCALES = np.geomspace(0.05, 20.0, 13)
_EPS = (0.25, 1.0, 4.0)


def _scales(T: np.ndarray) -> np.ndarray:
    """The multipliers s tried: :data:`_SCALES`, extended downwards at the same ratio to 0.05·λ_min(T).

    D = s·[[0], [T⁻¹]] grows like s/λ_min(T) in T's weakest direction, where E_a shrinks like λ_min(T)/s, so
    the feasible s scale with λ_min(T) (T = M̄^{1/2}/‖M̄^{1/2}‖₂, i.e. 1/√cond(M̄)). On the UR10 (λ_min(T) =
    0.0065, the wrist_3 inertia 5e-4 kg m² against 12 for the shoulder) (17) is feasible only for s in about
    [0.004, 0.016], below the fixed grid; the old points are all kept, so an arm certified before keeps its
    fraction or gains.
    """
    ratio = _SCALES[1] / _SCALES[0]
    lam = float(np.linalg.eigvalsh(0.5 * (T + T.T)).min())
    extra = max(0, math.ceil(math.log(1.0 / lam) / math.log(ratio))) if lam > 0 else 0
    return np.concatenate([_SCALES[0] / ratio ** np.arange(extra, 0, -1), _SCALES])


def _best_structure(cov: Cover, Kp, Kv, Q, R, xi, mu, zeta, headroom) -> dict | None:
    """The multipliers (s, ε) minimising ρ at γ = headroom·γ_min; None if (17) fails for all of them."""
    n = cov.T.shape[0]
    best = None
    if not (math.isfinite(cov.b) and math.isfinite(cov.c)):  # the cover admits a singular M: nothing to certify
        return None
    for s in _scales(cov.T):
        for eps in _EPS:
            D, Ea, Eb = structure(cov.b, cov.c, cov.T, Kp, Kv, scale=s, eps=eps)
            g = _design.min_feasible_gamma(n=n, Kp=Kp, Kv=Kv, Q=Q, R=R, D=D, Ea=Ea, Eb=Eb, xi=xi, mu=mu,
                                           zeta=zeta, method="riccati")
            if not math.isfinite(g):
                continue
            gamma = max(headroom * g, 1e-3)
            rho = _design.attenuation_level(gamma, xi, Eb)
            if best is None or rho < best["rho"]:
                best = dict(scale=float(s), eps=eps, gamma_min=g, gamma=gamma, rho=rho, D=D, Ea=Ea, Eb=Eb)
    return best


# --------------------------------------------------------------------------------------------------
# Certificate
# --------------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True, eq=False)
class Certificate:
    """What Theorem 1 guarantees for a spread, gains and error box: (17) solved for a covering structure.

    ``certified`` is True when (17) holds for the whole ``spread``; otherwise ``fraction`` is the
    largest certified fraction λ (masses, CoM and payload all scaled by λ, cover recomputed at each λ)
    and every field describes the certificate at ``certified_spread`` = λ·spread (``P`` None if λ = 0).
    ``blocked`` (None when certified) says what fails at the smallest fraction found infeasible: its ``fraction``,
    bounds ``b``, ``c``, whether (17) holds with ``b`` alone (``b_alone``, c = 0) or ``c`` alone (``c_alone``),
    ``lambda_min_T`` and the multipliers tried (``s_min`` … ``s_max``), ``singular`` (the cover admits a singular M).
    """

    robot: str
    spread: Spread
    certified_spread: Spread
    certified: bool
    fraction: float
    box: Box
    Kp: np.ndarray
    Kv: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    gamma: float | None
    xi: float
    mu: float
    zeta: float
    scale: float | None
    eps: float | None
    D: np.ndarray | None
    Ea: np.ndarray | None
    Eb: np.ndarray | None
    P: np.ndarray | None
    residual: float | None
    rho: float | None
    cover: Cover | None
    full_cover: Cover
    closest: tuple
    nominal: object = dataclasses.field(repr=False, default=None)
    solve_time: float = 0.0
    horizon: float | None = None
    nv: int | None = None
    blocked: dict | None = None
    nominal_model: str | None = None
    """The fingerprint (:func:`nominal_fingerprint`) of the nominal model the file says it was computed for."""

    def lmi_params(self) -> dict:
        """Keywords of (17) (``hybridctl.design`` / :func:`lmi17_residual`) for this certificate."""
        return dict(Kp=self.Kp, Kv=self.Kv, Q=self.Q, R=self.R, D=self.D, Ea=self.Ea, Eb=self.Eb,
                    gamma=self.gamma, xi=self.xi, mu=self.mu, zeta=self.zeta)

    def controller_keywords(self) -> dict:
        """What ``HybridController(nominal, **kw)`` needs to run under this certificate (sgn switching)."""
        if self.P is None:
            raise InfeasibleDesign(f"no certificate for {self.robot!r}: (17) fails even for a tiny fraction of the "
                                   "spread; there is no P to run with")
        return dict(self.lmi_params(), P=self.P, switch="sign")

    def report(self) -> str:
        """A human-readable report."""
        return _report(self)

    def to_dict(self) -> dict:
        """Strict-JSON form (floats exact: JSON keeps the shortest repr; ±inf/nan tagged), nominal excluded."""
        return _encode_certificate(self)

    @classmethod
    def from_dict(cls, data: dict, nominal=None) -> Certificate:
        """The certificate of :meth:`to_dict` (every array and float bit-identical); ``nominal``: its RobotModel."""
        return _decode_certificate(data, nominal)

    def save(self, path) -> Path:
        """Write :meth:`to_dict` to ``path`` as JSON, atomically; returns the path."""
        return write_json(path, self.to_dict(), what="the certificate")

    @classmethod
    def load(cls, path, nominal=None) -> Certificate:
        """Read a certificate written by :meth:`save` (``hybridctl certify --out``)."""
        return load_certificate(path, nominal)

    def fingerprint(self) -> str:
        """SHA-256 (first 16 hex digits) of :meth:`to_dict` without the solve time: identifies the certificate."""
        d = self.to_dict()
        d.pop("solve_time", None)
        d.pop("nominal_model", None)  # the same certificate whether or not its nominal model is attached
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


def certify(nominal, spread: Spread, reference, gains=(100.0, 20.0), *, box: Box = Box(), horizon: float = 10.0,
            Q=20.0, R=3.0, xi: float = 1.0, mu: float = 3.0, zeta: float = 3.0, cover: str = "bound",
            weight: str = "inertia", states: int = 25, plants: int = 200, seed: int = 0, safety: float = 1.1,
            headroom: float = 1.25, try_gains=((100.0, 20.0), (400.0, 40.0), (900.0, 60.0), (2500.0, 100.0)),
            tol: float = 0.01) -> Certificate:
    """Certify Theorem 1's guarantee (24) for a spread of the arm's parameters (module docstring).

    Parameters
    ----------
    nominal:
        The nominal RobotModel.
    spread:
        The physical uncertainty, a :class:`Spread`.
    reference:
        ``ref(t) -> (q_d, v_d, a_d)``: the states covered are the reference ± the box, t ∈ [0, horizon].
    gains:
        (Kp, Kv) of the CTC (8): scalars, per-joint vectors or (n, n).
    box:
        The error box (:class:`Box`, default |e| ≤ 0.05 rad, |ė| ≤ 0.5 rad/s).
    Q, R, xi, mu, zeta:
        The weights and the fixed multipliers of (17) (default Q = 20 I, R = 3 I, ξ = 1, μ = ζ = 3).
    cover, weight, states, plants, seed, safety:
        How the bounds are obtained, see :func:`cover_bounds`.
    headroom:
        γ = headroom × γ_min (> 1, so that P is strictly inside (17)).
    try_gains:
        When the spread is not certifiable, the other (Kp, Kv) also tried for ``closest``.
    tol:
        Absolute accuracy of the certified fraction (bisection).

    Returns
    -------
    Certificate

    Raises
    ------
    ParameterError, ShapeError, FrameNotFoundError
        Invalid spread, gains or options.
    """
    t0 = time.perf_counter()
    robot = as_robot_model(nominal)
    n = robot.nv
    if not isinstance(spread, Spread):
        raise ParameterError(f"spread must be a hybridctl.certificate.Spread, got {type(spread).__name__}")
    Kp, Kv = _gains(gains, n)
    Q, R = as_spd(Q, 2 * n, "Q"), as_spd(R, n, "R")
    xi, mu, zeta = positive(xi, "xi"), positive(mu, "mu"), positive(zeta, "zeta")
    headroom = positive(headroom, "headroom")
    if headroom <= 1:
        raise ParameterError(f"headroom must be > 1 (gamma = headroom * gamma_min), got {headroom!r}")
    coverer = _Coverer(robot, spread, reference, positive(horizon, "horizon"), box, states=count(states, "states"),
                       plants=count(plants, "plants", minimum=0), seed=seed_value(seed, "seed"), weight=weight,
                       mode=cover, safety=_safety(safety))
    lmi = (Q, R, xi, mu, zeta, headroom)
    full = coverer(1.0)
    best = _best_structure(full, Kp, Kv, *lmi)
    fraction, cov = 1.0, full
    closest: tuple = ()
    blocked = None
    if best is None:
        fraction, cov, best, f_block, c_block = _largest_fraction(coverer, Kp, Kv, lmi, positive(tol, "tol"),
                                                                  with_block=True)
        blocked = _blocking(full if c_block is None else c_block, f_block, Kp, Kv, lmi)
        closest = tuple(_closest(coverer, full, g, n, lmi, tol) for g in [gains, *try_gains])
    cert = _certificate(robot, spread, box, Kp, Kv, Q, R, xi, mu, zeta, fraction, cov, full, best, closest,
                        time.perf_counter() - t0, horizon=float(horizon))
    return dataclasses.replace(cert, blocked=blocked) if blocked is not None else cert


def _gains(gains, n):
    try:
        Kp, Kv = gains
    except (TypeError, ValueError):
        raise ParameterError(f"gains must be a pair (Kp, Kv), got {gains!r}") from None
    return as_matrix(Kp, n, "Kp"), as_matrix(Kv, n, "Kv")


def _largest_fraction(coverer, Kp, Kv, lmi, tol, *, with_block: bool = False):
    """Bisection on λ ∈ [0, 1] for the largest fraction of the spread with a feasible structure.

    Returns (λ, cover, best); with ``with_block`` also the smallest fraction found infeasible and its cover
    (1.0 and None when only the full spread, computed by the caller, failed).
    """
    lo, hi, lo_data, hi_cov = 0.0, 1.0, (None, None), None
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        cov = coverer(mid)
        best = _best_structure(cov, Kp, Kv, *lmi) if math.isfinite(cov.b) else None
        if best is None:
            hi, hi_cov = mid, cov
        else:
            lo, lo_data = mid, (cov, best)
    if with_block:
        return lo, lo_data[0], lo_data[1], hi, hi_cov
    return lo, lo_data[0], lo_data[1]


def _blocking(cov: Cover, fraction: float, Kp, Kv, lmi) -> dict:
    """What makes (17) infeasible at ``fraction`` (cover ``cov``): (17) tried with the inertia bound b alone (c = 0)
    and with the Coriolis bound c alone (b = 0), same multiplier search; λ_min(T) (the weight's weakest direction,
    1/√cond(M̄) for ``weight="inertia"``) and the multipliers s tried."""
    out = {"fraction": float(fraction), "b": _f(cov.b), "c": _f(cov.c),
           "lambda_min_T": float(np.linalg.eigvalsh(0.5 * (cov.T + cov.T.T)).min())}
    sc = _scales(cov.T)
    out.update(s_min=float(sc[0]), s_max=float(sc[-1]))
    if not (math.isfinite(cov.b) and math.isfinite(cov.c)):
        out.update(b_alone=False, c_alone=False, singular=True)
        return out
    tiny = 1e-12  # a structure needs b, c > 0 only through s; 1e-12 stands for 0 (D E_a ~ 1e-12)
    out["b_alone"] = _best_structure(dataclasses.replace(cov, c=tiny), Kp, Kv, *lmi) is not None
    out["c_alone"] = _best_structure(dataclasses.replace(cov, b=tiny), Kp, Kv, *lmi) is not None
    out["singular"] = False
    return out


def _closest(coverer, full: Cover, gains, n, lmi, tol) -> dict:
    """For one (Kp, Kv): the largest certified fraction (coarse bisection)."""
    Kp, Kv = _gains(gains, n)
    frac, cov, best = _largest_fraction(coverer, Kp, Kv, lmi, max(tol, 0.02))
    return {"Kp": np.diag(Kp).tolist(), "Kv": np.diag(Kv).tolist(), "fraction": frac,
            "rho": None if best is None else best["rho"]}


def _certificate(robot, spread, box, Kp, Kv, Q, R, xi, mu, zeta, fraction, cov, full, best, closest, dt,
                 horizon=None):
    common = dict(robot=robot.name, spread=spread, box=box, Kp=Kp, Kv=Kv, Q=Q, R=R, xi=xi, mu=mu, zeta=zeta,
                  full_cover=full, closest=closest, nominal=robot, horizon=horizon, nv=robot.nv)
    if best is None:
        return Certificate(certified_spread=spread.scaled(0.0), certified=False, fraction=0.0, gamma=None,
                           scale=None, eps=None, D=None, Ea=None, Eb=None, P=None, residual=None, rho=None,
                           cover=None, solve_time=dt, **common)
    d = _design.design_hinf(n=robot.nv, Kp=Kp, Kv=Kv, Q=Q, R=R, D=best["D"], Ea=best["Ea"], Eb=best["Eb"],
                            gamma=best["gamma"], xi=xi, mu=mu, zeta=zeta, objective="margin")
    residual = lmi17_residual(d.P, Kp=Kp, Kv=Kv, Q=Q, R=R, D=best["D"], Ea=best["Ea"], Eb=best["Eb"],
                              gamma=best["gamma"], xi=xi, mu=mu, zeta=zeta)
    if residual > 0 or np.linalg.eigvalsh(d.P).min() <= 0:
        raise InfeasibleDesign(f"the P returned for (17) fails the numpy check of certify (residual {residual:.3g})")
    return Certificate(certified_spread=cov.spread, certified=fraction >= 1.0, fraction=fraction,
                       gamma=best["gamma"], scale=best["scale"], eps=best["eps"], D=best["D"], Ea=best["Ea"],
                       Eb=best["Eb"], P=d.P, residual=residual, rho=best["rho"], cover=cov, solve_time=dt, **common)


def _blocked_lines(bl: dict | None) -> list[str]:
    """The report's account of what blocks (17) (:attr:`Certificate.blocked`)."""
    if not bl:
        return []
    head = (f"  blocked at fraction {bl['fraction']:.3g} (b = {_unf(bl['b']):.3g}, c = {_unf(bl['c']):.3g} 1/s; "
            f"s tried {bl['s_min']:.3g} ... {bl['s_max']:.3g}): ")
    if bl.get("singular"):
        return [head + "the cover admits a singular inertia matrix (min eig of M0^-1/2 dM M0^-1/2 <= -1)"]
    if not bl["b_alone"] and bl["c_alone"]:
        why = "the inertia bound b: (17) fails with b alone (c = 0) and holds with c alone (b = 0)"
    elif bl["b_alone"] and not bl["c_alone"]:
        why = "the Coriolis bound c: (17) fails with c alone (b = 0) and holds with b alone (c = 0)"
    elif bl["b_alone"] and bl["c_alone"]:
        why = "b and c together: (17) holds with either alone (the other 0)"
    else:
        why = "b and c each: (17) fails with either alone (the other 0)"
    return [head + why,
            f"    the weight T's weakest direction: lambda_min(T) = {bl['lambda_min_T']:.3g} "
            "(D grows like s/lambda_min(T) there, E_a like b/s elsewhere; a small lambda_min(T), i.e. an ill-"
            "conditioned mean inertia, leaves (17) feasible only for a small b)"]


def _report(c: Certificate) -> str:
    lines = [f"Robustness certificate for {c.robot} (Theorem 1, inequality (24))",
             f"  spread asked: {c.spread.describe()}",
             f"  gains: Kp = {np.diag(c.Kp).round(4).tolist()}, Kv = {np.diag(c.Kv).round(4).tolist()}",
             f"  error box: |e| <= {c.box.e:g} rad, |edot| <= {c.box.edot:g} rad/s (the guarantee is local)",
             f"  at the full spread: {c.full_cover.describe()}",
             f"    Euclidean (T = I, sampled): ||M^-1 dM|| = {c.full_cover.euclid_b:.3g}, "
             f"||M^-1 dC|| = {c.full_cover.euclid_c:.3g} 1/s; min eig of M0^-1/2 dM M0^-1/2 = "
             f"{c.full_cover.min_eig:.3g}"]
    if c.certified:
        lines.append("  CERTIFIED for the whole spread.")
    else:
        lines.append("  NOT certifiable for the whole spread: (17) is infeasible for every gamma and every "
                     "multiplier tried.")
        lines.append(f"  largest certified fraction: {c.fraction:.3g} ({c.certified_spread.describe()})")
        lines += _blocked_lines(c.blocked)
    if c.P is not None:
        lines += [f"  certified: {c.cover.describe()}",
                  f"  (17): gamma = {c.gamma:.4g}, xi = {c.xi:g}, mu = {c.mu:g}, zeta = {c.zeta:g}, multipliers "
                  f"s = {c.scale:.4g}, eps = {c.eps:g}; residual (numpy) = {c.residual:.3g}",
                  f"  guarantee: int ||x||_Q^2 dt <= rho^2 int ||M0^-1 tau_d||^2 dt + beta, rho = {c.rho:.4g}, "
                  f"Q = {np.diag(c.Q).round(4).tolist()}",
                  "  while the run stays in the box, with sgn switching, the sign premise and Assumption 2 "
                  "(check a run with hybridctl.certificate.check_run)"]
    for g in c.closest:
        rho = "" if g["rho"] is None else f", rho = {g['rho']:.3g}"
        lines.append(f"  gains Kp = {g['Kp'][0]:g}, Kv = {g['Kv'][0]:g}: largest fraction {g['fraction']:.3g}{rho}")
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------------
# JSON form of a certificate (exact round trip)
# --------------------------------------------------------------------------------------------------

_ARRAYS = ("Kp", "Kv", "Q", "R", "D", "Ea", "Eb", "P")


def _f(x):
    """A float for strict JSON: finite floats as they are (json writes the shortest repr, read back exactly)."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else {"float": repr(x)}


def _unf(x):
    if isinstance(x, dict):
        return float(x["float"])
    return None if x is None else float(x)


def _cover_dict(c: Cover | None):
    if c is None:
        return None
    d = {f.name: getattr(c, f.name) for f in dataclasses.fields(Cover)}
    d["spread"] = dataclasses.asdict(c.spread)
    d["T"] = np.asarray(c.T, float).tolist()
    d["q"] = None if c.q is None else np.asarray(c.q, float).tolist()
    d["v"] = None if c.v is None else np.asarray(c.v, float).tolist()
    for k in ("b", "c", "bound_b", "bound_c", "sampled_b", "sampled_c", "euclid_b", "euclid_c", "min_eig", "safety"):
        d[k] = _f(d[k])
    return d


def _cover_from(d):
    if d is None:
        return None
    d = dict(d)
    d["spread"] = _spread_from(d["spread"])
    d["T"] = np.array(d["T"], dtype=float)
    for k in ("q", "v"):
        if d[k] is None:
            raise ValueError(f"the cover's sampled states {k!r} are missing")
        d[k] = np.array(d[k], dtype=float)
    if not isinstance(d["seed"], int) or isinstance(d["seed"], bool):
        raise TypeError(f"the cover's seed must be an integer, got {d['seed']!r}")
    for k in ("b", "c", "bound_b", "bound_c", "sampled_b", "sampled_c", "euclid_b", "euclid_c", "min_eig", "safety"):
        d[k] = _unf(d[k])
    return Cover(**d)


def _spread_from(d) -> Spread:
    return Spread(**{**d, "payload_com": tuple(d["payload_com"])})


def _encode_certificate(c: Certificate) -> dict:
    out = {"format": FORMAT, "robot": c.robot, "nv": c.nv, "horizon": _f(c.horizon),
           "spread": dataclasses.asdict(c.spread), "certified_spread": dataclasses.asdict(c.certified_spread),
           "certified": bool(c.certified), "fraction": _f(c.fraction), "box": dataclasses.asdict(c.box)}
    for k in ("gamma", "xi", "mu", "zeta", "scale", "eps", "residual", "rho", "solve_time"):
        out[k] = _f(getattr(c, k))
    for k in _ARRAYS:
        a = getattr(c, k)
        out[k] = None if a is None else np.asarray(a, float).tolist()
    out["cover"], out["full_cover"] = _cover_dict(c.cover), _cover_dict(c.full_cover)
    out["nominal_model"] = nominal_fingerprint(c.nominal) if c.nominal is not None else c.nominal_model
    out["closest"] = [dict(g) for g in c.closest]
    out["blocked"] = None if c.blocked is None else dict(c.blocked)
    return out


def _decode_certificate(data, nominal=None) -> Certificate:
    if isinstance(data, dict) and data.get("format") in _OLD_FORMATS:
        raise ParameterError(f"the certificate has the older format {data['format']!r} (its cover's bounds cannot be "
                             "recomputed from it): re-certify with hybridctl certify --robot R ... --out FILE.json")
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        got = data.get("format") if isinstance(data, dict) else type(data).__name__
        raise ParameterError(f"not a hybridctl certificate (format {got!r}, expected {FORMAT!r})")
    stated = data.get("nominal_model")
    if not (isinstance(stated, str) and len(stated) == 16 and all(ch in "0123456789abcdef" for ch in stated)):
        raise _field("nominal_model", f"must be the nominal model's fingerprint (16 hex digits), got {stated!r}")
    try:
        kw = {k: _unf(data[k]) for k in ("gamma", "xi", "mu", "zeta", "scale", "eps", "residual", "rho", "solve_time",
                                          "fraction", "horizon")}
        kw.update({k: None if data[k] is None else np.array(data[k], dtype=float) for k in _ARRAYS})
        if not isinstance(data["robot"], str) or not isinstance(data["certified"], bool):
            raise TypeError("robot must be a string and certified a boolean")
        kw.update(robot=data["robot"], nv=None if data["nv"] is None else count(data["nv"], "nv"),
                  spread=_spread_from(data["spread"]), certified_spread=_spread_from(data["certified_spread"]),
                  certified=data["certified"], box=Box(**data["box"]), cover=_cover_from(data["cover"]),
                  full_cover=_cover_from(data["full_cover"]), closest=tuple(dict(g) for g in data["closest"]),
                  blocked=None if data.get("blocked") is None else dict(data["blocked"]), nominal_model=stated)
    except (KeyError, TypeError, ValueError, AttributeError, OverflowError) as exc:
        if isinstance(exc, ParameterError):
            raise ParameterError(f"certificate data is malformed: {exc}") from None
        raise ParameterError(f"certificate data is incomplete or malformed ({type(exc).__name__}: {exc})") from None
    if nominal is not None:
        robot = as_robot_model(nominal)
        if robot.nv != kw["nv"]:
            raise ModelMismatchError(f"the certificate is for {kw['robot']!r} with nv={kw['nv']}, the model "
                                     f"{robot.name!r} has nv={robot.nv}")
        if kw["robot"] != robot.name:
            raise ModelMismatchError(f"the certificate is for {kw['robot']!r}, the model is {robot.name!r}")
        if stated != nominal_fingerprint(robot):
            raise ModelMismatchError(f"the certificate's nominal_model {stated!r} is not the model {robot.name!r} "
                                     f"({nominal_fingerprint(robot)}): it was computed for other inertias or "
                                     "kinematics")
        nominal = robot
    cert = Certificate(nominal=nominal, **kw)
    verify_certificate(cert)
    return cert


def nominal_fingerprint(robot) -> str:
    """SHA-256 (first 16 hex digits) of a nominal model's joints, placements and inertias: what a certificate is for."""
    m = as_robot_model(robot).model
    parts = []
    for j in range(1, m.njoints):
        parts.append(f"{m.names[j]}|{m.joints[j].shortname()}|{m.parents[j]}|")
        parts.append(",".join(f"{x:.12g}" for x in np.concatenate([m.jointPlacements[j].homogeneous.ravel(),
                                                                   m.inertias[j].toDynamicParameters()])))
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:16]


def _field(name: str, why: str) -> ParameterError:
    return ParameterError(f"certificate field {name!r} {why}; the certificate is refused (re-run hybridctl certify)")


def _finite(value, name: str, *, low: float | None = 0.0, strict: bool = True, high: float | None = None) -> float:
    if value is None or not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        raise _field(name, f"must be a finite number, got {value!r}")
    if low is not None and (value < low or (strict and value == low)):
        raise _field(name, f"must be {'>' if strict else '>='} {low:g}, got {value!r}")
    if high is not None and value > high:
        raise _field(name, f"must be <= {high:g}, got {value!r}")
    return float(value)


def _array(c: Certificate, name: str, shape: tuple) -> np.ndarray:
    a = getattr(c, name)
    if a is None:
        raise _field(name, "is missing")
    if a.shape != shape:
        raise _field(name, f"has shape {a.shape}, expected {shape}")
    if not np.all(np.isfinite(a)):
        raise _field(name, "has an entry that is not finite")
    return a


def _close(a, b, rtol: float = 1e-9) -> bool:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return bool(np.all(np.abs(a - b) <= rtol * max(1.0, float(np.abs(b).max(initial=0.0)))))


def verify_certificate(c: Certificate) -> Certificate:
    """Check a certificate before it is believed (a loaded file is untrusted); returns it, else ParameterError.

    Every claim is recomputed in numpy: the gains (A0 Hurwitz), Q, R SPD, ξ, μ, ζ, γ finite > 0; the structure
    (D, E_a, E_b) the one of :func:`structure` for the cover's b, c, T and the multipliers s, ε; P of shape
    (2n, 2n), finite, symmetric, positive definite; (17)'s residual recomputed (:func:`lmi17_residual`) ≤ 0 and
    equal to the file's; ρ recomputed from γ, ξ and E_b (:func:`hybridctl.design.attenuation_level`) and equal to
    the file's; the fraction in [0, 1] and ``certified`` iff it is 1; the certified spread the fraction of the asked
    one. A certificate without P claims nothing and only needs a consistent fraction (0). With its nominal model
    attached (``c.nominal``: always so where a run is checked, :func:`check_run`), the nominal model's fingerprint
    is checked and the cover's bounds b, c and weight T are recomputed from the certified spread at the cover's
    sampled states (its seed for the sampled plants): a stated b or c below the recomputed one is refused, so a
    spread edited upward is. Whether those states are a given reference's is :func:`check_states`.
    """
    frac = _finite(c.fraction, "fraction", low=0.0, strict=False, high=1.0)
    if c.certified != (frac >= 1.0):
        raise _field("certified", f"is {c.certified} with fraction {frac:g} (certified means the fraction 1)")
    if c.horizon is not None:
        _finite(c.horizon, "horizon")
    if c.P is None:
        if frac != 0.0 or c.certified:
            raise _field("P", f"is missing while the fraction is {frac:g}")
        return c
    n = c.nv if c.nv is not None else (c.P.shape[0] // 2 if c.P.ndim == 2 else 0)
    if n < 1:
        raise _field("P", f"has shape {c.P.shape}, expected (2n, 2n)")
    Kp, Kv = _verify_weights(c, n)
    P = _array(c, "P", (2 * n, 2 * n))
    if not _close(P, P.T, 1e-10):
        raise _field("P", "is not symmetric")
    lam = float(np.linalg.eigvalsh(0.5 * (P + P.T)).min())
    if lam <= 0:
        raise _field("P", f"is not positive definite (smallest eigenvalue {lam:.3g})")
    D, Ea, Eb = _verify_structure(c, n, Kp, Kv)
    lmi = dict(Kp=Kp, Kv=Kv, Q=c.Q, R=c.R, D=D, Ea=Ea, Eb=Eb, gamma=c.gamma, xi=c.xi, mu=c.mu, zeta=c.zeta)
    try:
        residual = lmi17_residual(P, **lmi)
    except (OverflowError, ZeroDivisionError, ValueError, np.linalg.LinAlgError):  # e.g. gamma = 1e300 squared
        raise _field("P", "cannot be checked against (17): its numbers (gamma, xi, mu, zeta, the cover) overflow "
                          "or are degenerate") from None
    if not math.isfinite(residual) or residual > 0:
        raise _field("P", f"does not satisfy (17): its residual recomputed in numpy is {residual:.6g} > 0 "
                          f"(the file says {c.residual!r})")
    stated = _finite(c.residual, "residual", low=None)
    if abs(stated - residual) > 1e-6 * max(1.0, abs(residual)):
        raise _field("residual", f"is {stated!r}, recomputed in numpy {residual!r}")
    try:
        rho = _design.attenuation_level(c.gamma, c.xi, Eb)
    except (OverflowError, ValueError):
        raise _field("rho", "cannot be recomputed: gamma or xi overflows") from None
    if not _close(_finite(c.rho, "rho"), rho):
        raise _field("rho", f"is {c.rho!r}, recomputed from gamma, xi and Eb {rho!r} (rho = sqrt(gamma^2 + "
                            "xi^2 ||Eb||^2))")
    _verify_spreads(c, frac)
    if c.nominal is not None:
        _verify_cover(c)
    return c


_MAX_PLANTS = 20_000
"""The largest number of sampled interior plants a certificate file may ask to be recomputed (certify's is 200)."""

_VERIFIED: dict = {}  # (certificate fingerprint, nominal fingerprint) of the covers recomputed in this process


def _verify_cover(c: Certificate) -> None:
    """The cover's b, c and T recomputed from the nominal model, the certified spread and the cover's states."""
    robot = as_robot_model(c.nominal)
    have = nominal_fingerprint(robot)
    if c.nominal_model is not None and c.nominal_model != have:
        raise ModelMismatchError(f"the certificate's nominal_model {c.nominal_model!r} is not the model "
                                 f"{robot.name!r} ({have})")
    key = (c.fingerprint(), have)
    if key in _VERIFIED:
        return
    cov, cs = c.cover, c.certified_spread
    if cov.mode not in COVERS or cov.weight not in WEIGHTS:
        raise _field("cover", f"mode {cov.mode!r} or weight {cov.weight!r} is not one of {COVERS}, {WEIGHTS}")
    safety = _finite(cov.safety, "cover.safety", low=1.0, strict=False)
    horizon = _finite(c.horizon, "horizon")
    for name, value, high in (("cover.seed", cov.seed, None), ("cover.n_interior", cov.n_interior, _MAX_PLANTS),
                              ("cover.n_states", cov.n_states, None)):
        if not isinstance(value, int) or isinstance(value, bool) or value < 0 or (high and value > high):
            raise _field(name, f"must be an integer in [0, {high or 'inf'}], got {value!r}")
    for name, a, width in (("cover.q", cov.q, robot.nq), ("cover.v", cov.v, robot.nv)):
        a = np.asarray(a)
        if a.shape != (cov.n_states, width) or cov.n_states < 1 or not np.all(np.isfinite(a)):
            raise _field(name, f"has shape {a.shape} or entries not finite, expected finite ({cov.n_states}, {width}) "
                               "(cover.n_states sampled states)")
    try:
        param = _Param(robot, c.spread)
        rng = np.random.default_rng(cov.seed)
        _state_draws(rng, horizon, c.box, cov.n_states, robot.nv)  # the rng as certify left it for the plants
        sd = _StateData(robot, param, cov.q, cov.v)
        T = sd.T_inertia if cov.weight == "inertia" else np.eye(robot.nv)
        if cov.mode == "bound":
            b, cc, _ = _bounds_exact(sd, param, cs, T)
        else:
            units = _unit_plants(param, cov.n_interior, rng)[0]
            b, cc = _bounds_sampled(sd, param, cs, units, T)[:2]
    except (ValueError, RuntimeError, OverflowError, np.linalg.LinAlgError) as exc:
        raise _field("cover", f"cannot be recomputed at its states ({type(exc).__name__}: {exc})") from None
    if not _close(cov.T, T):
        raise _field("cover.T", f"is not the weight ({cov.weight}) recomputed at the cover's states")
    for name, stated, want in (("cover.b", cov.b, safety * b), ("cover.c", cov.c, safety * cc)):
        if not math.isfinite(want) or stated < want * (1.0 - 1e-9) - 1e-12:
            raise _field(name, f"is {stated:.6g}, below {want:.6g}, the bound recomputed for the certified spread "
                               f"({cs.describe()}) at the cover's states: the spread is larger than the one "
                               "the bounds were computed for")
    if len(_VERIFIED) >= 64:
        _VERIFIED.pop(next(iter(_VERIFIED)))
    _VERIFIED[key] = True


def check_states(c: Certificate, reference) -> None:
    """Refuse (ParameterError naming ``cover.q`` or ``cover.v``) a certificate whose cover was not sampled along
    ``reference`` (``ref(t) -> (q_d, v_d, a_d)``) over its horizon and box with its seed, i.e. whose bounds say
    nothing about the states of runs that follow ``reference``. Needs ``c.nominal``."""
    cov = c.cover
    if cov is None or c.P is None:
        return
    robot = as_robot_model(c.nominal)
    horizon = _finite(c.horizon, "horizon")
    Q, V = _sample_states(robot, reference, horizon, c.box, cov.n_states, np.random.default_rng(cov.seed))
    for name, got, want in (("cover.q", cov.q, Q), ("cover.v", cov.v, V)):
        if np.shape(got) != want.shape or not _close(got, want, 1e-8):
            raise _field(name, f"holds states that are not the reference's (sampled over its horizon {horizon:g} s "
                               f"and box with seed {cov.seed}): the certificate was computed along another motion, "
                               "horizon or box; certify along this one (hybridctl certify ... [--trajectory FILE] "
                               "--out FILE)")


_RUN_TOL = 1e-3
"""How far [rad, rad/s] a cover's state may lie from the one rebuilt from a run's recorded reference (the nearest
sample, stepped to the state's time with v_d and a_d): far below what would change the bounds."""


def _states_on_run(c: Certificate, result) -> None:
    """The cover's states at times within ``result``'s are its recorded reference's (q_d, v_d) moved by the
    state's error draw; else ParameterError naming ``cover.q`` or ``cover.v`` (:func:`check_states` for a run)."""
    cov = c.cover
    if cov is None or cov.q is None or c.horizon is None:
        return
    robot = as_robot_model(c.nominal)
    times, errors = _state_draws(np.random.default_rng(cov.seed), c.horizon, c.box, cov.n_states, robot.nv)
    t = np.asarray(result.t, dtype=float)
    for k, (tk, (e, ed)) in enumerate(zip(times, errors)):
        if not t[0] <= tk <= t[-1]:
            continue
        i = int(np.clip(np.searchsorted(t, tk), 1, len(t) - 1))
        i = i if abs(t[i] - tk) <= abs(t[i - 1] - tk) else i - 1
        h = float(tk - t[i])
        v_ref = np.asarray(result.v_d[i], float) + h * np.asarray(result.a_d[i], float)
        q_ref = pin.integrate(robot.model, np.asarray(result.q_d[i], float),
                              h * np.asarray(result.v_d[i], float) + 0.5 * h * h * np.asarray(result.a_d[i], float))
        dq = pin.difference(robot.model, pin.integrate(robot.model, q_ref, e), np.asarray(cov.q[k], float))
        for name, gap in (("cover.q", np.abs(dq).max()), ("cover.v", np.abs(v_ref + ed - cov.v[k]).max())):
            if not gap <= _RUN_TOL:
                raise _field(name, f"state {k} (t = {tk:.6g} s) is {gap:.3g} away from the run's reference there: the "
                                   "certificate's cover was sampled along another motion, horizon or box than this run")


def _verify_weights(c: Certificate, n: int):
    """Kp, Kv (A0 Hurwitz), Q, R SPD, ξ, μ, ζ, γ, s, ε finite > 0 (:func:`verify_certificate`)."""
    from .controllers.ctc import check_gains

    Kp, Kv = _array(c, "Kp", (n, n)), _array(c, "Kv", (n, n))
    try:
        check_gains(Kp, Kv, n)
    except (ParameterError, ShapeError) as exc:
        raise _field("Kp", f"or 'Kv' is not admissible ({exc})") from None
    for name, size in (("Q", 2 * n), ("R", n)):
        try:
            as_spd(_array(c, name, (size, size)), size, name)
        except ParameterError as exc:
            raise _field(name, str(exc).split(name, 1)[-1].strip()) from None
    for k in ("xi", "mu", "zeta", "gamma", "scale", "eps"):
        _finite(getattr(c, k), k)
    return Kp, Kv


def _verify_structure(c: Certificate, n: int, Kp, Kv):
    """(D, E_a, E_b) recomputed from the cover's b, c, T and the multipliers; the file's must be them."""
    cov = c.cover
    if cov is None:
        raise _field("cover", "is missing (the bounds b, c the structure is built from)")
    b, cc = _finite(cov.b, "cover.b", strict=False), _finite(cov.c, "cover.c", strict=False)
    T = np.asarray(cov.T, float)
    if T.shape != (n, n) or not np.all(np.isfinite(T)):
        raise _field("cover.T", f"has shape {T.shape} or entries not finite, expected a finite ({n}, {n})")
    try:
        as_spd(T, n, "cover.T")
    except ParameterError as exc:
        raise _field("cover.T", str(exc).split("cover.T", 1)[-1].strip()) from None
    D, Ea, Eb = structure(b, cc, T, Kp, Kv, scale=c.scale, eps=c.eps)
    for name, want in (("D", D), ("Ea", Ea), ("Eb", Eb)):
        if not _close(_array(c, name, want.shape), want):
            raise _field(name, f"is not the structure of the cover's b = {b:.6g}, c = {cc:.6g}, T and the multipliers "
                               f"s = {c.scale:.6g}, eps = {c.eps:.6g}")
    return D, Ea, Eb


def _verify_spreads(c: Certificate, frac: float) -> None:
    """The certified spread is the fraction of the asked one, and the cover's."""
    want = c.spread.scaled(frac)
    for k in ("mass", "com", "payload"):
        if not _close(getattr(c.certified_spread, k), getattr(want, k)):
            raise _field("certified_spread", f"{k} is {getattr(c.certified_spread, k)!r}, the fraction {frac:g} "
                                             f"of the spread's is {getattr(want, k)!r}")
    cs = c.certified_spread
    if (cs.payload_frame != c.spread.payload_frame and cs.payload > 0) or tuple(cs.payload_com) != tuple(
            c.spread.payload_com):
        raise _field("certified_spread", "has another payload frame or centre than the spread")
    if c.cover.spread != cs:
        raise _field("cover.spread", "is not the certified spread")


def load_certificate(path, nominal=None) -> Certificate:
    """A :class:`Certificate` from a JSON file written by :meth:`Certificate.save` (``hybridctl certify --out``).

    The file is untrusted: it is read bounded (:data:`MAX_FILE_BYTES`) and verified
    (:func:`verify_certificate`) before it is returned. ``nominal`` (the RobotModel it was computed for) is
    needed by :func:`check_run`; its name, nv and (when the file records it) its inertias are checked.
    """
    from ._io import read_bounded

    path = Path(path)
    try:
        data = json.loads(read_bounded(path, MAX_FILE_BYTES, what="the certificate file").decode("utf-8"))
    except OSError as exc:
        raise ParameterError(f"cannot read the certificate file {str(path)!r}: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise ParameterError(f"the certificate file {str(path)!r} is not UTF-8 text: {exc.reason} at byte "
                             f"{exc.start}") from None
    except ValueError as exc:
        raise ParameterError(f"the certificate file {str(path)!r} is not JSON: {exc}") from None
    except RecursionError:
        raise ParameterError(f"the certificate file {str(path)!r} is nested too deeply to be a certificate") from None
    try:
        return _decode_certificate(data, nominal)
    except ParameterError as exc:
        raise ParameterError(f"{str(path)!r}: {exc}") from None


MAX_FILE_BYTES = 16 * 2**20
"""The largest certificate file read (a 7-joint arm's is about 20 kB)."""


# --------------------------------------------------------------------------------------------------
# Plants of the certified set: sampling and membership
# --------------------------------------------------------------------------------------------------


def plant_perturbation(nominal, spread: Spread, seed: int, payload: float = 0.0) -> dict:
    """Keywords of :func:`hybridctl.perturb` for one plant of ``spread``'s parameter set, as certify models it.

    Per Pinocchio body j (a joint's links merged) one mass factor s_j ~ U(1 − σ, 1 + σ) and one CoM shift
    d_j ~ U(−δ, δ)³ in the joint frame (draws of ``np.random.default_rng(seed)``: s then d): every URDF
    link of body j gets the factor s_j and the shift R_lᵀ d_j in its own frame (R_l the link's rotation in
    the joint frame), so the merged body is the nominal one scaled by s_j and translated by d_j, i.e.
    ``Inertia(s m, c + d, s I_c)``, the model of :func:`certify` (``perturb``'s own ``mass_spread`` draws one
    factor per *link*, which for a body of several links is outside that model). ``payload`` [kg] in
    [0, spread.payload] at ``spread.payload_frame``.
    """
    robot = as_robot_model(nominal)
    m = robot.model
    rng = np.random.default_rng(int(seed))
    nb = m.njoints - 1
    s = 1.0 + spread.mass * rng.uniform(-1.0, 1.0, nb)
    d = spread.com * rng.uniform(-1.0, 1.0, (nb, 3))
    mass, shift = {}, {}
    for fr in m.frames:
        if fr.type != pin.FrameType.BODY or fr.parentJoint == 0:
            continue
        j = fr.parentJoint
        mass[fr.name] = float(s[j - 1])
        shift[fr.name] = [float(x) for x in fr.placement.rotation.T @ d[j - 1]]
    kw: dict = {"mass_scale": mass, "com_shift": shift}
    if payload < 0 or payload > spread.payload * (1 + 1e-12):
        raise ParameterError(f"payload {payload!r} kg is outside the spread's 0-{spread.payload:g} kg")
    if payload > 0:
        kw.update(payload=float(payload), payload_frame=spread.payload_frame, payload_com=tuple(spread.payload_com),
                  payload_radius=_PAYLOAD_RADIUS)
    return kw


def _body_in_set(A: pin.Inertia, N: pin.Inertia, sp: Spread, tol: float) -> str | None:
    """Why actual body inertia A is not Inertia(s m, c + d, s I_c) with |s − 1| ≤ σ, |d_a| ≤ δ (None: it is)."""
    m0 = N.mass
    if m0 <= 0:
        return None if abs(A.mass) <= tol and np.abs(A.inertia).max() <= tol else "a massless body gained mass"
    s = A.mass / m0
    if abs(s - 1.0) > sp.mass * (1 + tol) + tol:
        return f"mass factor {s:.6g} outside 1 ± {sp.mass:.4g}"
    d = np.asarray(A.lever) - np.asarray(N.lever)
    if np.abs(d).max() > sp.com * (1 + tol) + 1e-12:
        return f"CoM shift {np.abs(d).max():.4g} m outside ±{sp.com:.4g} m"
    scale = max(np.abs(N.inertia).max(), 1e-12)
    if np.abs(A.inertia - s * N.inertia).max() > 1e-6 * scale + tol:
        return "its rotational inertia about the CoM is not s times the nominal one (links scaled apart)"
    return None


def in_certified_set(cert: Certificate, actual, *, payload: float = 0.0, tol: float = 1e-9) -> tuple[bool, str]:
    """Whether ``actual``'s inertial parameters lie in the certified set (``cert.certified_spread`` around the nominal).

    Body by body (Pinocchio bodies, links merged), from the actual model itself: with the known ``payload``
    [kg] removed from its body, the body must be the nominal one with mass factor |s − 1| ≤ σ, CoM shift
    |d_a| ≤ δ in the joint frame and rotational inertia about the CoM s·I_c (the set :func:`certify` covers);
    payload ≤ m_p. Returns (inside, reason) with reason "" when inside, else the first body that is not.
    """
    if cert.nominal is None:
        raise ParameterError("the certificate has no nominal model (load it with nominal=...)")
    nom, act = as_robot_model(cert.nominal).model, as_robot_model(actual).model
    if act.njoints != nom.njoints:
        raise ModelMismatchError(f"the actual arm has {act.njoints - 1} bodies, the certificate's "
                                 f"{nom.njoints - 1}")
    sp = cert.certified_spread
    if payload > sp.payload * (1 + tol) + tol:
        return False, f"payload {payload:.4g} kg above the certified {sp.payload:.4g} kg"
    pj, pp = None, None
    if payload > 0:
        param = _Param(as_robot_model(cert.nominal), dataclasses.replace(sp, payload=max(sp.payload, payload)))
        pj, pp = param.payload_joint, param.payload_pi
    for j in range(1, nom.njoints):
        pa = act.inertias[j].toDynamicParameters()
        if j == pj:
            pa = pa - payload * pp
        why = _body_in_set(pin.Inertia.FromDynamicParameters(pa), nom.inertias[j], sp, tol)
        if why is not None:
            return False, f"body {nom.names[j]}: {why}"
    return True, ""


# --------------------------------------------------------------------------------------------------
# Checking (24) on a run
# --------------------------------------------------------------------------------------------------


def check_run(cert: Certificate, result, *, actual=None) -> dict:
    """Check (24) on one SimResult run under ``cert``, and say which premises the run meets.

    Parameters
    ----------
    cert:
        The :class:`Certificate` (its P, Q, ρ; its nominal model for M0⁻¹τ_d).
    result:
        A :class:`~hybridctl.results.SimResult` of a controller built with ``cert.controller_keywords()``.
    actual:
        The actual RobotModel, for the sign premise sgn(s) = sgn(M⁻¹s) (default: rebuilt from the result).

    Returns
    -------
    dict
        ``lhs`` = ∫xᵀQx dt, ``rhs`` = ρ²∫‖M0⁻¹τ_d‖²dt + x(0)ᵀPx(0) (β's computable part), ``holds``
        (lhs ≤ rhs), ``in_box`` (every sample inside the box), ``initial_in_box``, ``max_abs_e``,
        ``max_abs_edot``, ``sign_switching`` (the controller used sgn), ``sign_premise`` (fraction of
        control instants with sgn(s) = sgn(M⁻¹s)), ``assumption2`` (None: not checkable, W* unknown),
        ``premises_held`` (all checkable premises met) and ``covered`` (premises held and in the box: (24)
        is guaranteed for this run if its plant is in the certified set and Assumption 2 holds).
    """
    from .metrics import hinf_inequality

    if cert.P is None:
        raise InfeasibleDesign(f"the certificate for {cert.robot!r} has no P (nothing is certified)")
    verify_certificate(cert)  # a certificate that does not verify is never reported "covered"
    _states_on_run(cert, result)  # ... nor one whose cover was sampled along another motion than the run's
    nominal = as_robot_model(cert.nominal)
    m, d = nominal.model, nominal.model.createData()
    N = len(result.tau_d)
    td = np.array([np.linalg.solve(nominal.mass_matrix(result.q[k], d), result.tau_d[k]) for k in range(N)])
    out = hinf_inequality(result, cert.P, cert.Q, cert.rho, td)
    ae, aed = np.abs(result.e), np.abs(result.edot)
    in_box = bool(ae.max() <= cert.box.e and aed.max() <= cert.box.edot)
    init = bool(ae[0].max() <= cert.box.e and aed[0].max() <= cert.box.edot)
    ctrl = result.meta.get("controller", {}) if isinstance(result.meta, dict) else {}
    sign = ctrl.get("switch") == "sign"
    if actual is None:
        from .results import robots_from_result

        actual = robots_from_result(result)[0]
    actual = as_robot_model(actual)
    da = actual.model.createData()
    n = nominal.nv
    S = cert.P[n:, :]
    agree = 0
    for k in range(N):
        s = S @ np.concatenate([result.e[k], result.edot[k]])
        Ms = np.linalg.solve(actual.mass_matrix(result.q[k], da), s)
        agree += bool(np.all(np.sign(s) == np.sign(Ms)))
    frac = agree / max(N, 1)
    premises = sign and frac == 1.0 and init
    out.update(in_box=in_box, initial_in_box=init, max_abs_e=float(ae.max()), max_abs_edot=float(aed.max()),
               sign_switching=sign, sign_premise=frac, assumption2=None, premises_held=premises,
               covered=premises and in_box)
    del m
    return out
