"""The neural-network compensator, Eqs. (1)–(4), (18), (19).

Network (1)–(3): a three-layer network with fixed random input weights V (p×m)
and offsets θ (p), the bipolar sigmoid (2)

    φ(z) = (1 − e^{−z}) / (1 + e^{−z}) = tanh(z / 2),

and tunable output weights W (p×n):  u_n = Wᵀ φ(V x̂ + θ), Eq. (18). The
paper's block-diagonal Φ with n identical blocks φ is exactly this ``Wᵀ φ``
(its 8–12–2 network with W(0) = 0₁₂ₓ₂ fixes that shape).

Input. x_e = [q, q̇, q̇_d, q̈_d] (Sect. 3). For joints with nq != nv
(continuous joints, stored by Pinocchio as (cos θ, sin θ)) the configuration
enters as Pinocchio stores it: the (cos, sin) pair is continuous through ±π,
whereas an angle would jump by 2π, so m = nq + 3 nv. The input is normalised
before the first layer, x̂ = (x_e − c) / s elementwise (c = 0, s = 1 reproduces
the paper), so that every entry is O(1) whatever its unit.

Adaptation (19):  Ẇ = −η Proj[W, E],  E = φ sᵀ (p×n),  s = B0ᵀ P x, with the
smooth projection of Khalil (the paper's (4) corrected as below):

    Proj[W, E] = E                                   if ‖W‖²_F ≤ M_W or ⟨W, E⟩_F ≥ 0,
               = E − c(W) ⟨W, E⟩_F W / ‖W‖²_F,       c(W) = min(1, (‖W‖²_F − M_W) / δ), otherwise.

(``WᵀW`` of the paper read as ‖W‖²_F and ``WᵀE`` as ⟨W, E⟩_F; the printed
correction term misses the factor W, and its switching condition is stated for
Ẇ = +Proj while (19) uses Ẇ = −η Proj.) With it d‖W‖²_F/dt = 2η⟨W,E⟩(c − 1) ≤ 0
whenever ‖W‖²_F ≥ M_W + δ and the update points outward, so ‖W‖²_F ≤ M_W + δ
for all time. The law is integrated once per control period (explicit Euler);
since a finite step can overshoot the sphere the continuous law never
crosses, the step ends with a radial clip onto ‖W‖²_F ≤ M_W + δ, which is what
the continuous law would have done.

Per-joint form. When η, M_W and δ are given per joint (shape (n,)), the set is
the product of one ball per column w_j of W (‖w_j‖² ≤ M_W,j + δ_j), each column
has its own rate η_j (Lyapunov term ½ Σ_j ‖w̃_j‖²/η_j) and is projected on its
own ball. This is the same construction applied column by column; it lets a
28 N·m wrist and a 150 N·m shoulder have bounds and rates of their own sizes.
"""

from __future__ import annotations

import numpy as np

from .._validate import positive
from ..errors import ParameterError, ShapeError


def bipolar_sigmoid(z):
    """Eq. (2): φ(z) = (1 − e^{−z}) / (1 + e^{−z}), computed as tanh(z/2) (no overflow)."""
    return np.tanh(0.5 * np.asarray(z))


def projection(W: np.ndarray, E: np.ndarray, M_W: float, delta: float) -> np.ndarray:
    """Smooth projection Proj[W, E] for the law Ẇ = −η Proj[W, E] (module docstring). Shapes (p, n)."""
    w2 = float(np.vdot(W, W))
    if w2 <= M_W:
        return E
    inner = float(np.vdot(W, E))
    if inner >= 0.0:  # −ηE points inward (or along the sphere): no correction needed
        return E
    c = min(1.0, (w2 - M_W) / delta)
    return E - (c * inner / w2) * W


class Network:
    """Random-feature network u_n = Wᵀ φ(V x̂ + θ), Eqs. (1)–(3), (18).

    Parameters
    ----------
    n_inputs:
        m, the size of x_e.
    n_hidden:
        p (paper: 12 for n = 2).
    n_outputs:
        n, the number of joints.
    seed:
        Seed of the generator of V and θ (fixed for the life of the network).
    input_scale, input_center:
        s and c of x̂ = (x_e − c)/s, shape (m,) (defaults 1 and 0).
    weight_scale:
        V and θ are drawn i.i.d. uniform on [−a, a] with a = weight_scale
        (V) and θ_j uniform on [−1, 1]·bias_scale (the designed choice of a: see
        :func:`hybridctl.controllers.hybrid.designed_config`).
    """

    def __init__(self, n_inputs: int, n_hidden: int, n_outputs: int, *, seed: int | None = 0,
                 input_scale=1.0, input_center=0.0, weight_scale: float = 1.0, bias_scale: float = 1.0):
        for name, val in (("n_inputs", n_inputs), ("n_hidden", n_hidden), ("n_outputs", n_outputs)):
            if isinstance(val, bool) or not isinstance(val, (int, np.integer)) or val < 1:
                raise ParameterError(f"{name} (hidden size p for n_hidden) must be an integer >= 1, got {val!r}")
        self.m, self.p, self.n = int(n_inputs), int(n_hidden), int(n_outputs)
        self.seed = seed
        rng = np.random.default_rng(seed)
        a = positive(weight_scale, "weight_scale")
        b = positive(bias_scale, "bias_scale", allow_zero=True)
        self.V = rng.uniform(-a, a, size=(self.p, self.m))
        self.theta = rng.uniform(-b, b, size=self.p)
        s = np.broadcast_to(np.asarray(input_scale, dtype=float), (self.m,)).copy()
        if np.any(~(s > 0)) or not np.all(np.isfinite(s)):
            raise ParameterError(f"input_scale must be finite and > 0, got {s.tolist()}")
        c = np.broadcast_to(np.asarray(input_center, dtype=float), (self.m,)).copy()
        self.input_scale, self.input_center = s, c
        # fold the normalisation into the first layer once: V x̂ + θ = (V/s) x_e + (θ − (V/s) c)
        self._Vs = self.V / s
        self._theta_c = self.theta - self._Vs @ c

    def hidden(self, x_e: np.ndarray) -> np.ndarray:
        """φ(V x̂ + θ), shape (p,)."""
        return np.tanh(0.5 * (self._Vs @ x_e + self._theta_c))

    def __repr__(self) -> str:
        return f"Network({self.m}-{self.p}-{self.n}, seed={self.seed})"


def projection_columns(W: np.ndarray, E: np.ndarray, M_W: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """Column-wise smooth projection: :func:`projection` applied to each column j with M_W[j], δ[j]."""
    w2 = np.einsum("ij,ij->j", W, W)
    inner = np.einsum("ij,ij->j", W, E)
    active = (w2 > M_W) & (inner < 0.0)
    if not active.any():
        return E
    c = np.minimum(1.0, (w2 - M_W) / delta)
    coef = np.where(active, c * inner / np.where(w2 > 0, w2, 1.0), 0.0)
    return E - W * coef


class ProjectionLaw:
    """Adaptation (19) with projection: holds W (p×n) and integrates Ẇ = −η Proj[W, φ sᵀ].

    Parameters
    ----------
    shape:
        (p, n).
    eta:
        Learning rate η > 0.
    M_W, delta:
        Projection bounds: ‖W‖²_F ≤ M_W + δ for all time.
    W0:
        Initial weights, shape (p, n) (default 0, the paper's W(0) = 0).
    """

    def __init__(self, shape, eta, M_W, delta, W0=None):
        self.shape = tuple(shape)
        n = self.shape[1]
        scalars = all(np.ndim(x) == 0 for x in (eta, M_W, delta))
        self.per_joint = not scalars

        def _param(x, name):
            arr = np.asarray(x, dtype=float)
            if scalars:
                return positive(x, name)
            arr = np.broadcast_to(arr, (n,)).copy() if arr.ndim == 0 else arr
            if arr.shape != (n,):
                raise ShapeError(f"{name} has shape {arr.shape}, expected a scalar or ({n},) (one per joint)")
            if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
                raise ParameterError(f"{name} must be finite and > 0, got {arr.tolist()}")
            return arr

        self.eta = _param(eta, "eta")
        self.M_W = _param(M_W, "M_W")
        self.delta = _param(delta, "delta")
        W0 = np.zeros(self.shape) if W0 is None else np.asarray(W0, dtype=float)
        if W0.shape != self.shape:
            raise ShapeError(f"W0 has shape {W0.shape}, expected {self.shape}")
        self._bound = self.M_W + self.delta
        sq = np.einsum("ij,ij->j", W0, W0) if self.per_joint else float(np.vdot(W0, W0))
        if np.any(sq > self._bound):
            raise ParameterError(f"W0 is outside the projection set: ‖W0‖² = {sq} > M_W + δ = {self._bound}")
        self.W0 = W0.copy()
        self.W = W0.copy()
        self._norm, self._norm_of, self._w2 = None, None, None
        #: True while another owner (the hybrid controller's compiled step) changes W in place: no caching
        self.in_place = False

    def reset(self) -> None:
        """Restore W(0)."""
        self.W = self.W0.copy()
        self._norm, self._norm_of, self._w2 = None, None, None

    def rate(self, phi: np.ndarray, s: np.ndarray) -> np.ndarray:
        """Ẇ = −η Proj[W, φ sᵀ], shape (p, n) (η per column in the per-joint form)."""
        E = phi[:, None] * s[None, :]
        if self.per_joint:
            return -self.eta * projection_columns(self.W, E, self.M_W, self.delta)
        return -self.eta * projection(self.W, E, self.M_W, self.delta)

    def step(self, phi: np.ndarray, s: np.ndarray, dt: float) -> np.ndarray:
        """One explicit-Euler step of (19) over dt, then the radial clip; returns the new W."""
        W = self.W
        if self.per_joint:
            w2 = self._w2 if self._norm_of is W and self._w2 is not None else np.einsum("ij,ij->j", W, W)
            if (w2 <= self.M_W).all():  # inside every ball: Proj is the identity (the common case, fast)
                W = W - np.multiply.outer(phi, (dt * self.eta) * s)
            else:
                W = W + dt * self.rate(phi, s)
            w2 = np.einsum("ij,ij->j", W, W)
            over = w2 > self._bound
            if over.any():
                W[:, over] *= np.sqrt(self._bound[over] / w2[over])
                w2 = np.minimum(w2, self._bound)
            self._w2 = w2
            self._norm = float(np.sqrt(w2.sum()))
        else:
            W = W + dt * self.rate(phi, s)
            w2 = float(np.vdot(W, W))
            if w2 > self._bound:
                W *= np.sqrt(self._bound / w2)
                w2 = self._bound
            self._norm = float(np.sqrt(w2))
        self.W = W
        self._norm_of = W
        return W

    @property
    def norm(self) -> float:
        """‖W‖_F (cached by step(); recomputed if W was set directly)."""
        if self._norm is None or self._norm_of is not self.W or self.in_place:
            self._norm = float(np.sqrt(np.vdot(self.W, self.W)))
        self._norm_of = self.W
        return self._norm


__all__ = ["bipolar_sigmoid", "projection", "projection_columns", "Network", "ProjectionLaw"]
