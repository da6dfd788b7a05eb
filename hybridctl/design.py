r"""Design of the matrix P of Theorem 1 from the matrix inequality (17), for any n.

P shapes the sliding variable ``s = B0ᵀ P x`` used by every robust term (19)–(23), and
the attenuation level of the guaranteed performance (24), (31), (33) is

    ρ² = γ² + ξ² ‖E_b‖²,        ‖E_b‖ = spectral norm (largest singular value).

The spectral norm is the one the proof needs: (31) bounds ``τ̄ᵀ E_bᵀ E_b τ̄`` by
``λ_max(E_bᵀ E_b) ‖τ̄‖² = ‖E_b‖₂² ‖τ̄‖²``, which is tight. (The paper's own definition
``‖A‖ = tr(AᵀA)`` is the *squared* Frobenius norm and would give ρ² = 0.16 + 4 for
``E_b = [1, 1]``; the Frobenius norm ``sqrt(tr(AᵀA))`` is never smaller than the spectral one and
equals it for a row, so for the paper's ``E_b = [1, 1]``: ‖E_b‖ = √2 and ρ² = 0.16 + 2 = 2.16.)

The inequality (corrected)
--------------------------
With ``A0 = [[0, I], [−Kp, −Kv]]`` (2n×2n), ``B0 = [[0], [I]]`` (2n×n), the uncertainty structure of
Assumption 4, ``[ΔA, ΔB] = D F [E_a, E_b]`` with ``D`` (2n×k), ``E_a`` (k×2n), ``E_b`` (k×n),
``FᵀF ⪯ I`` (k×k), and weights ``Q = Qᵀ ≻ 0`` (2n×2n), ``R = Rᵀ ≻ 0`` (n×n), inequality (17) reads

    𝓛(P) = P A0 + A0ᵀ P + Q + P B0 (γ⁻² I − 2 R⁻¹) B0ᵀ P + (ξ⁻² + μ²) P D Dᵀ P + μ⁻² E_aᵀ E_a
           + ζ² P B0 R⁻¹ E_bᵀ E_b R⁻¹ B0ᵀ P + ζ⁻² P D Dᵀ P  ⪯ 0,        P = Pᵀ ≻ 0.        (17)

The paper prints the last term as ``ζ⁻² P Dᵀ D P``, which is dimensionally inconsistent
(``Dᵀ D`` is k×k, P is 2n×2n); completing the square of the cross term
``x P B0 R⁻¹ E_bᵀ Fᵀ Dᵀ P x`` in the proof of (30) gives ``ζ⁻² P D Dᵀ P``. In the paper's Step 2,
"E_a" is printed twice; the second one, ``[1, 1]``, is ``E_b`` (k = 1, n = 2).

Collecting terms, 𝓛(P) = P A0 + A0ᵀ P + P C P + Q̄ with

    C = B0 (γ⁻² I − 2 R⁻¹ + ζ² R⁻¹ E_bᵀ E_b R⁻¹) B0ᵀ + (ξ⁻² + μ² + ζ⁻²) D Dᵀ    (2n×2n, may be indefinite)
    Q̄ = Q + μ⁻² E_aᵀ E_a = Lᵀ L,   L = [Q^{1/2}; μ⁻¹ E_a]    ((2n+k)×2n, Q^{1/2} any factor with
                                                               Q^{1/2}ᵀ Q^{1/2} = Q; here Cholesky).

LMI form (derivation)
---------------------
1. Congruence with X = P⁻¹ ≻ 0 (X 𝓛 X ⪯ 0 ⟺ 𝓛 ⪯ 0, strictness kept): since ``X P = I``,
   ``X 𝓛(P) X = A0 X + X A0ᵀ + C + X Lᵀ L X =: f(X)``.
2. f(X) is convex in X (``X Q̄ X`` with Q̄ ≻ 0); by the Schur complement w.r.t. ``−I ≺ 0``,
   ``f(X) ⪯ 0 ⟺ [[A0 X + X A0ᵀ + C, X Lᵀ], [L X, −I]] ⪯ 0``, an LMI in X.
3. P = X⁻¹ is recovered and checked in numpy against (17) written out term by term
   (:func:`lmi_lhs`), never trusted from the solver.

Selection rule (``objective=``)
-------------------------------
(17) is a set, not a point; the design picks one member explicitly:

``"margin"`` (default)
    The interior point in the spirit of MATLAB's ``feasp``, made unique. Stage 1 (cvxpy) computes
    the largest margin on the LMI's (1,1) block,
    ``t* = max t  s.t.  [[A0 X + X A0ᵀ + C + t I, X Lᵀ], [L X, −I]] ⪯ 0,  X ⪰ 0``,
    i.e. ``X 𝓛(P) X ⪯ −t I``. No normalisation is needed: because Q ≻ 0, ``X Lᵀ L X ⪰ λ_min(Q) X²``
    bounds every feasible X (for a unit eigenvector v of X with eigenvalue λ,
    ``λ_min(Q) λ² ≤ 2 |λ| ‖A0‖ + ‖C‖ − t``), hence t; t → −∞ is always feasible, so the problem
    is always solvable, and (17) is strictly feasible iff ``t* > 0``. But the maximiser is not
    unique (for the paper's structure with D = [0, 0, 1, 1]ᵀ, E_a = [0, 0, 2, 2], γ = 0.4, Clarabel
    and SCS both return t* = 0.030190 but P with eigenvalues 4.7 … 106 and 2.3 … 76), so P would
    depend on the solver. Stage 2 (numpy, damped Newton) therefore returns the **analytic centre** of
    ``{X ⪰ 0 : X 𝓛(P) X ⪯ −θ t* I}`` (θ = ``margin_fraction``, default ½), the unique minimiser of
    ``−log det(−θ t* I − f(X)) − log det X`` on that bounded convex set: a point that keeps at
    least half of the best margin and is centred rather than pushed onto the thin optimal face.
    It is solver-independent and deep inside (17) in P coordinates too (for the structure above:
    λ_max(𝓛(P)) ≈ −5.7 against ‖Q‖ = 20; eigenvalues of P 0.31 … 56.7, against 0.20 … 33.9 for
    ``"boundary"``).
    ``margin`` reports ``−λ_max(X 𝓛(P) X)`` recomputed in numpy, ``max_margin`` t*.
``"boundary"``
    The stabilising solution of the Riccati equation 𝓛(P) = 0 (17 at equality), ``A0 + C P``
    Hurwitz, from the stable invariant subspace ``[V1; V2]`` of the Hamiltonian
    ``H = [[A0, C], [−Q̄, −A0ᵀ]]`` (ordered real Schur form, the numerically stable form of the
    eigenvector approach; C may be indefinite, so ``solve_continuous_are`` does not apply):
    ``P = V2 V1⁻¹``. In X coordinates this is the *maximal* solution X₊ = V1 V2⁻¹ of
    ``f(X) = 0`` (the X-Riccati has the definite quadratic term Q̄, so V2 is invertible whenever
    H has no imaginary-axis eigenvalue), and every X with f(X) ⪯ 0 satisfies X ⪯ X₊. Hence
    P = X₊⁻¹ is the **minimal** P satisfying (17) (P ⪰ P_boundary for every feasible P, so it also
    minimises trace P), and (17) is strictly feasible iff H has no eigenvalue on the imaginary
    axis and X₊ ≻ 0 (Willems 1971; Zhou, Doyle & Glover, *Robust and Optimal Control*, ch. 13).
    No convex solver is used. Its margin is 0 by construction (𝓛(P) = 0).

``"surface"``
    Fix the sliding surface, then take the most interior P. Every robust term acts on
    ``s = B0ᵀ P x = P_ve e + P_vv ė``, so the switching terms enforce the sliding dynamics
    ``ė = −P_vv⁻¹ P_ve e`` on s = 0. ``"surface"`` adds the linear constraint ``P_ve = P_vv Λ``
    (default Λ = diag of the slow roots |λ_slow,j| of s² + Kv_j s + Kp_j, i.e. the sliding
    dynamics *are* the slow mode CTC was designed for, which is where the CTC error converges on the
    exact model), and solves (17) in P coordinates: when C ⪰ 0 (true whenever
    γ⁻²I − 2R⁻¹ + ζ²R⁻¹E_bᵀE_bR⁻¹ ⪰ 0) the Schur complement
    ``[[P A0 + A0ᵀ P + Q̄ + t I, P C_h], [C_hᵀ P, −I]] ⪯ 0`` (C = C_h C_hᵀ) is an LMI in P. Stage 1
    maximises t (t* > 0 iff strictly feasible with that surface), posed to Clarabel directly in the
    coordinates of the subspace (SCS through cvxpy), so this default never imports cvxpy; stage 2 returns the analytic
    centre of the set with margin ≥ θ t*, which is unique: damped Newton in numpy
    (:func:`_newton_centre`) on the subspace ``P_ve = P_vv Λ``, from stage 1's maximiser, so that it
    is solver-independent like ``"margin"``'s (cvxpy's log-det cone left P ~1e-4 off the centre, in
    ~0.8 s for n = 7 against 12 ms). With the other two rules
    the surface is whatever P happens to give (for the designed two-link structure: rate 2.02 for
    ``"margin"``, 1.28 for ``"boundary"``, against the CTC's slow pole 2.09).

Units and scale
---------------
(17) is homogeneous: dividing Q, R by α and E_a, E_b, γ by √α and multiplying D by √α gives
Q̄ → Q̄/α, C → αC and 𝓛(αP') = α𝓛'(P'). When ‖Q̄‖₂/‖C‖₂ lies outside [10⁻⁶, 10⁶] the design is
solved on data normalised by α = 4ᵏ (exact in binary) so that the two are balanced, and P = αP' is
verified in the original units; inside that range (every configuration of the package) nothing is
rescaled. The accepted rounding residual is rtol·‖Q̄‖₂, the size of the constant term of (17).
A numerical failure is never reported as infeasibility: before :class:`~hybridctl.errors.InfeasibleDesign`
is raised, the stabilising solutions of 𝓛(P) = −τI (τ = ‖Q̄‖₂·10⁻¹ … 10⁻⁸) are tried as
certificates in numpy; if one satisfies (17), a :class:`~hybridctl.errors.SolverError` saying so is
raised instead. (With Q → 0 alone, Q̄ = Q + μ⁻²E_aᵀE_a can become singular; the ``"margin"`` centre,
defined in X = P⁻¹, then runs off to X → ∞, while ``"boundary"`` (P = V2 V1⁻¹ from the Hamiltonian)
and ``"surface"`` (P coordinates) still return verified designs.)

Decoupled joints
----------------
With diagonal gains, Q, R, E_a = α[Kp, Kv], E_b = αI and D = [0; I] (the designed configuration),
every matrix of (17) has diagonal n×n blocks, so in the per-joint order (e_j, ė_j) the problem is n
independent 2×2 ones. In general the joints split into the connected components of the pattern of
A0, C, Q, Q̄, R (and Λ for ``"surface"``); call the state indices of component c ``I_c = [J_c, n + J_c]``.
Restricting P (or X) to the block-diagonal form loses nothing: for S = diag(σ, σ) with σ = ±1
constant on each component, S commutes with the data, so X ↦ S X S maps {f(X) ⪯ −t I, X ≻ 0}, the
barrier and the surface constraint ``P_ve = P_vv Λ`` onto themselves. The average of S X S over all
2^r such S is X with its cross-component entries zeroed; it is feasible with the same t (the set is
convex), so the largest margin t* is attained block-diagonally and equals the smallest t* of the
blocks; the analytic centres and the stabilising Riccati solution are unique, hence S-invariant,
hence block diagonal, and the barrier separates into a sum over blocks. So each distinct block is
solved once (2×2 for the designed configuration instead of one 2n×2n SDP), with the blocks sharing
t*, and P is assembled and verified in numpy on the full (17). For n ≤ 7 (every bundled robot) the
full formulation is kept, so those results are unchanged bit for bit; the tests check that both
formulations give the same P to solver tolerance.

Feasibility helpers
-------------------
:func:`min_feasible_gamma` (γ⁻² enters C linearly: one LMI maximising g = γ⁻²) and
:func:`max_uncertainty_scale` (largest factor s on the uncertainty, see its docstring) tell how
far a parameter set is from feasibility; :class:`~hybridctl.errors.InfeasibleDesign` quotes both.
Each has ``method="lmi"`` (cvxpy) or ``method="riccati"`` (bisection on the exact Hamiltonian
test above, no solver); the tests check that both agree.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from ._validate import as_matrix, as_spd, count, positive
from .controllers.ctc import check_gains, error_matrices
from .errors import InfeasibleDesign, ParameterError, ShapeError, SolverError

__all__ = [
    "OBJECTIVES",
    "SOLVERS",
    "HinfDesign",
    "design_hinf",
    "lmi_lhs",
    "lmi_residual",
    "attenuation_level",
    "min_feasible_gamma",
    "max_uncertainty_scale",
    "default_surface",
]

OBJECTIVES = ("margin", "boundary", "surface")
"""Selection rules accepted by ``design_hinf(objective=...)``; see the module docstring."""

SOLVERS = ("CLARABEL", "SCS")
"""cvxpy solvers accepted by ``solver=``; ``None`` tries them in this order (SCS as fallback)."""

_SCALES = ("D", "both")
_METHODS = ("lmi", "riccati")
_DEFAULT_RTOL = 1e-7  # accepted positive residual of (17), relative to ‖Q̄‖₂ = ‖Q + μ⁻²E_aᵀE_a‖₂
_BALANCED = 1e6  # ‖Q̄‖₂ / ‖C‖₂ within [1/_BALANCED, _BALANCED]: solved as given, else normalised
_IMAG_AXIS_TOL = 1e-10  # |Re λ(H)| below this (relative to ‖H‖₁) counts as on the imaginary axis


# --------------------------------------------------------------------------------------------------
# Validation of the problem data
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class _Structure:
    """Validated data of (17) except γ: gains, weights and uncertainty structure."""

    n: int
    Kp: np.ndarray  # (n, n)
    Kv: np.ndarray  # (n, n)
    Q: np.ndarray  # (2n, 2n) SPD
    R: np.ndarray  # (n, n) SPD
    D: np.ndarray  # (2n, k)
    Ea: np.ndarray  # (k, 2n)
    Eb: np.ndarray  # (k, n)
    xi: float
    mu: float
    zeta: float
    A0: np.ndarray  # (2n, 2n) Hurwitz
    B0: np.ndarray  # (2n, n)

    @property
    def Rinv(self) -> np.ndarray:
        return np.linalg.inv(self.R)

    def C(self, g: float, d_scale: float = 1.0) -> np.ndarray:
        """C of the module docstring for ``γ⁻² = g`` and ``D → d_scale·D``; shape (2n, 2n)."""
        n = self.n
        Ri = self.Rinv
        G = g * np.eye(n) - 2.0 * Ri + self.zeta**2 * Ri @ self.Eb.T @ self.Eb @ Ri
        cD = self.xi**-2 + self.mu**2 + self.zeta**-2
        C = self.B0 @ G @ self.B0.T + cD * d_scale**2 * (self.D @ self.D.T)
        return 0.5 * (C + C.T)

    def L(self, ea_scale: float = 1.0) -> np.ndarray:
        """L = [Q^{1/2}; μ⁻¹ ea_scale·E_a] with LᵀL = Q̄; shape (2n + k, 2n)."""
        Qh = np.linalg.cholesky(self.Q).T  # Qhᵀ Qh = Q
        return np.vstack([Qh, (ea_scale / self.mu) * self.Ea])

    def Qbar(self, ea_scale: float = 1.0) -> np.ndarray:
        """Q̄ = Q + μ⁻² E_aᵀ E_a (E_a scaled by ea_scale); shape (2n, 2n)."""
        Qb = self.Q + (ea_scale / self.mu) ** 2 * (self.Ea.T @ self.Ea)
        return 0.5 * (Qb + Qb.T)

    def describe(self) -> str:
        return (
            f"n={self.n}, k={self.D.shape[1]}, xi={self.xi:g}, mu={self.mu:g}, zeta={self.zeta:g}, "
            f"||D||={np.linalg.norm(self.D, 2):.4g}, ||Ea||={np.linalg.norm(self.Ea, 2):.4g}, "
            f"||Eb||={np.linalg.norm(self.Eb, 2):.4g}"
        )


def _as_n(n) -> int:
    return count(n, "n (number of joints)")


def _error_matrices(n: int, Kp, Kv) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Kp, Kv as (n, n) and A0 = [[0, I], [−Kp, −Kv]] (Hurwitz, else ParameterError), B0 = [[0], [I]]."""
    Kp, Kv = check_gains(Kp, Kv, n)
    A0, B0 = error_matrices(Kp, Kv)
    return Kp, Kv, A0, B0


def _uncertainty(n: int, D, Ea, Eb) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """D as (2n, k), E_a as (k, 2n), E_b as (k, n); 1-D inputs are a column / a row / a row."""
    D = np.asarray(D, dtype=float)
    Ea = np.asarray(Ea, dtype=float)
    Eb = np.asarray(Eb, dtype=float)
    if D.ndim == 1 and D.shape == (2 * n,):
        D = D[:, None]
    if Ea.ndim == 1 and Ea.shape == (2 * n,):
        Ea = Ea[None, :]
    if Eb.ndim == 1 and Eb.shape == (n,):
        Eb = Eb[None, :]
    if D.ndim != 2 or D.shape[0] != 2 * n or D.shape[1] < 1:
        raise ShapeError(f"D has shape {D.shape}, expected ({2 * n},) or ({2 * n}, k) for n={n}")
    k = D.shape[1]
    if Ea.shape != (k, 2 * n):
        raise ShapeError(
            f"Ea has shape {Ea.shape}, expected ({k}, {2 * n}) (k={k} from D of shape {D.shape})"
            + (f" or ({2 * n},)" if k == 1 else "")
        )
    if Eb.shape != (k, n):
        raise ShapeError(
            f"Eb has shape {Eb.shape}, expected ({k}, {n}) (k={k} from D of shape {D.shape})"
            + (f" or ({n},)" if k == 1 else "")
        )
    for name, arr in (("D", D), ("Ea", Ea), ("Eb", Eb)):
        if not np.all(np.isfinite(arr)):
            raise ParameterError(f"{name} must be finite, got {arr.tolist()}")
    return D, Ea, Eb


def _structure(*, n, Kp, Kv, Q, R, D, Ea, Eb, xi, mu, zeta) -> _Structure:
    n = _as_n(n)
    Kp, Kv, A0, B0 = _error_matrices(n, Kp, Kv)
    Q = as_spd(Q, 2 * n, "Q")
    R = as_spd(R, n, "R")
    D, Ea, Eb = _uncertainty(n, D, Ea, Eb)
    return _Structure(
        n=n,
        Kp=Kp,
        Kv=Kv,
        Q=Q,
        R=R,
        D=D,
        Ea=Ea,
        Eb=Eb,
        xi=positive(xi, "xi"),
        mu=positive(mu, "mu"),
        zeta=positive(zeta, "zeta"),
        A0=A0,
        B0=B0,
    )


def _as_P(P, n: int | None = None) -> np.ndarray:
    P = np.asarray(P, dtype=float)
    if P.ndim != 2 or P.shape[0] != P.shape[1] or P.shape[0] % 2 or P.shape[0] == 0:
        want = f"({2 * n}, {2 * n})" if n else "(2n, 2n)"
        raise ShapeError(f"P has shape {P.shape}, expected a square matrix of shape {want}")
    if n is not None and P.shape[0] != 2 * n:
        raise ShapeError(f"P has shape {P.shape}, expected ({2 * n}, {2 * n})")
    if not np.all(np.isfinite(P)):
        raise ParameterError(f"P must be finite, got {P.tolist()}")
    if not np.allclose(P, P.T, rtol=1e-10, atol=1e-12 * max(1.0, np.abs(P).max())):
        raise ParameterError(f"P must be symmetric, got {P.tolist()}")
    return 0.5 * (P + P.T)


# --------------------------------------------------------------------------------------------------
# (17) in numpy
# --------------------------------------------------------------------------------------------------


def _lhs(s: _Structure, P: np.ndarray, gamma: float) -> np.ndarray:
    """(17) written out term by term in P coordinates (no use of C, L or X)."""
    n = s.n
    A0, B0, D, Ea, Eb = s.A0, s.B0, s.D, s.Ea, s.Eb
    Ri = s.Rinv
    PB0 = P @ B0
    PD = P @ D
    out = (
        P @ A0
        + A0.T @ P
        + s.Q
        + PB0 @ (gamma**-2 * np.eye(n) - 2.0 * Ri) @ PB0.T
        + (s.xi**-2 + s.mu**2) * PD @ PD.T
        + s.mu**-2 * Ea.T @ Ea
        + s.zeta**2 * PB0 @ Ri @ Eb.T @ Eb @ Ri @ PB0.T
        + s.zeta**-2 * PD @ PD.T
    )
    return 0.5 * (out + out.T)


def lmi_lhs(P, *, Kp, Kv, Q, R, D, Ea, Eb, gamma, xi=1.0, mu=1.0, zeta=1.0) -> np.ndarray:
    """Left side 𝓛(P) of the corrected inequality (17), in numpy (no solver).

    Parameters
    ----------
    P:
        Symmetric candidate, shape (2n, 2n); n is taken from it.
    Kp, Kv:
        CTC gains (8): scalar (times I), vector (diagonal) or (n, n); A0 must be Hurwitz.
    Q, R:
        Weights: scalar, vector or matrix, SPD, shapes (2n, 2n) and (n, n).
    D, Ea, Eb:
        Uncertainty structure of Assumption 4, shapes (2n, k), (k, 2n), (k, n); 1-D inputs are
        read as a column (2n,), a row (2n,) and a row (n,).
    gamma, xi, mu, zeta:
        Positive scalars of (17) (paper: 0.4, 1, 1, 1).

    Returns
    -------
    np.ndarray
        𝓛(P) of (17), symmetric, shape (2n, 2n). (17) holds iff its largest eigenvalue is ≤ 0 **and**
        P ≻ 0 (check the latter separately).
    """
    P = _as_P(P)
    s = _structure(n=P.shape[0] // 2, Kp=Kp, Kv=Kv, Q=Q, R=R, D=D, Ea=Ea, Eb=Eb, xi=xi, mu=mu, zeta=zeta)
    return _lhs(s, P, positive(gamma, "gamma"))


def lmi_residual(P, *, Kp, Kv, Q, R, D, Ea, Eb, gamma, xi=1.0, mu=1.0, zeta=1.0) -> float:
    """Largest eigenvalue of 𝓛(P) in (17); ≤ 0 means (17) holds (given P ≻ 0). Arguments: :func:`lmi_lhs`."""
    L = lmi_lhs(P, Kp=Kp, Kv=Kv, Q=Q, R=R, D=D, Ea=Ea, Eb=Eb, gamma=gamma, xi=xi, mu=mu, zeta=zeta)
    return float(np.linalg.eigvalsh(L).max())


def attenuation_level(gamma, xi, Eb) -> float:
    """ρ of (31): ρ = sqrt(γ² + ξ² ‖E_b‖₂²), ‖·‖₂ the spectral norm (see the module docstring).

    ``Eb`` has shape (k, n), or (n,) for one row (the paper: ``[1, 1]``, ρ² = 0.16 + 2 = 2.16).
    """
    gamma, xi = positive(gamma, "gamma"), positive(xi, "xi")
    Eb = np.atleast_2d(np.asarray(Eb, dtype=float))
    if Eb.ndim != 2 or not np.all(np.isfinite(Eb)):
        raise ShapeError(f"Eb must be a finite (k, n) matrix or (n,) row, got shape {np.shape(Eb)}")
    return math.sqrt(gamma**2 + xi**2 * np.linalg.norm(Eb, 2) ** 2)


# --------------------------------------------------------------------------------------------------
# Result
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class HinfDesign:
    """A verified solution P of (17) and the parameters it was designed for.

    Every array is a read-only copy. n = number of joints, k = number of uncertainty channels.
    """

    P: np.ndarray
    """Lyapunov / sliding matrix, P = Pᵀ ≻ 0 satisfying (17), shape (2n, 2n)."""
    rho: float
    """Attenuation level of (24), (31): ρ = sqrt(γ² + ξ² ‖E_b‖₂²), ‖·‖₂ the spectral norm."""
    gamma: float
    """γ of (17), > 0."""
    xi: float
    """ξ of (17), > 0."""
    mu: float
    """μ of (17), > 0."""
    zeta: float
    """ζ of (17), > 0."""
    Kp: np.ndarray
    """Proportional gain of (8), shape (n, n)."""
    Kv: np.ndarray
    """Derivative gain of (8), shape (n, n)."""
    Q: np.ndarray
    """State weight of (17), (24), SPD, shape (2n, 2n)."""
    R: np.ndarray
    """H∞ gain weight of (17), (21), SPD, shape (n, n)."""
    D: np.ndarray
    """Uncertainty input matrix of Assumption 4, shape (2n, k)."""
    Ea: np.ndarray
    """Uncertainty state matrix E_a of Assumption 4, shape (k, 2n)."""
    Eb: np.ndarray
    """Uncertainty input matrix E_b of Assumption 4, shape (k, n)."""
    residual: float
    """λ_max(𝓛(P)) of (17), recomputed in numpy at construction; ≤ 0 (or ≤ rtol·‖Q + μ⁻²E_aᵀE_a‖₂, in status)."""
    status: str
    """cvxpy status (or ``"stabilizing_solution"``), plus a note if a tiny residual > 0 was accepted."""
    solver: str
    """Which solver produced P: ``"CLARABEL"``, ``"SCS"`` or ``"hamiltonian"`` (objective ``"boundary"``)."""
    solve_time: float
    """Wall time of the design (formulation, solve, numpy verification) [s]."""
    objective: str
    """Selection rule used, one of :data:`OBJECTIVES`."""
    margin: float
    """−λ_max(X 𝓛(P) X), X = P⁻¹, in numpy: this P's margin t in ``X 𝓛(P) X ⪯ −t I`` (≈ 0 for "boundary")."""
    max_margin: float
    """t*, the largest margin any P achieves (``"margin"`` keeps ``margin ≥ θ t*``); NaN for "boundary"."""

    def __post_init__(self):
        for name in ("P", "Kp", "Kv", "Q", "R", "D", "Ea", "Eb"):
            arr = np.array(getattr(self, name), dtype=float)  # copy
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @property
    def n(self) -> int:
        """Number of joints (P is 2n×2n)."""
        return self.P.shape[0] // 2

    @property
    def A0(self) -> np.ndarray:
        """A0 = [[0, I], [−Kp, −Kv]] of (13), shape (2n, 2n)."""
        n = self.n
        return np.block([[np.zeros((n, n)), np.eye(n)], [-self.Kp, -self.Kv]])

    @property
    def B0(self) -> np.ndarray:
        """B0 = [[0], [I]] of (13), shape (2n, n)."""
        return np.vstack([np.zeros((self.n, self.n)), np.eye(self.n)])

    @property
    def sliding_gain(self) -> np.ndarray:
        """B0ᵀ P, so that the sliding variable of (19)–(23) is s = B0ᵀ P x; shape (n, 2n)."""
        return self.P[self.n :, :].copy()

    def lhs(self) -> np.ndarray:
        """𝓛(P) of (17) recomputed now with :func:`lmi_lhs`; shape (2n, 2n)."""
        return lmi_lhs(self.P, **self._params())

    def recompute_residual(self) -> float:
        """λ_max(𝓛(P)) of (17) recomputed now with :func:`lmi_residual`."""
        return lmi_residual(self.P, **self._params())

    def _params(self) -> dict:
        return dict(
            Kp=self.Kp, Kv=self.Kv, Q=self.Q, R=self.R, D=self.D, Ea=self.Ea, Eb=self.Eb,
            gamma=self.gamma, xi=self.xi, mu=self.mu, zeta=self.zeta,
        )  # fmt: skip

    def __repr__(self) -> str:
        return (
            f"HinfDesign(n={self.n}, objective={self.objective!r}, rho={self.rho:.6g}, "
            f"residual={self.residual:.3g}, margin={self.margin:.3g}, solver={self.solver!r}, "
            f"status={self.status!r}, solve_time={self.solve_time:.3g})"
        )


# --------------------------------------------------------------------------------------------------
# Exact feasibility test and boundary solution (Hamiltonian)
# --------------------------------------------------------------------------------------------------


def _riccati(
    s: _Structure, g: float, d_scale: float = 1.0, ea_scale: float = 1.0, shift: float = 0.0, q_shift: float = 0.0
) -> tuple[np.ndarray | None, np.ndarray | None, str]:
    """Maximal solution X₊ of f(X) + shift·I = 0 and P = X₊⁻¹ for γ⁻² = g: (X₊, P, "stabilizing_solution").

    ``shift = 0`` gives the stabilising solution of 𝓛(P) = 0 (objective ``"boundary"``); ``shift = τ``
    gives the largest X with ``X 𝓛(P) X ⪯ −τ I``. Returns (None, None, reason) when no X₊ ≻ 0 exists,
    i.e. when (17) (with the shift) is not strictly feasible. ``q_shift = τ`` adds τI to Q̄, so that
    P solves 𝓛(P) = −τI. When X₊ is unbounded (V2 numerically singular: Q̄ nearly singular), X₊ is
    None but P = V2 V1⁻¹ is still returned if V1 is well conditioned and P ≻ 0.
    """
    m = 2 * s.n
    C = s.C(g, d_scale) + shift * np.eye(m)
    Qb = s.Qbar(ea_scale) if q_shift == 0 else s.Qbar(ea_scale) + q_shift * np.eye(m)
    H = np.block([[s.A0, C], [-Qb, -s.A0.T]])
    eig = np.linalg.eigvals(H)
    min_re = float(np.abs(eig.real).min()) if np.all(np.isfinite(eig)) else 0.0
    if min_re <= _IMAG_AXIS_TOL * np.linalg.norm(H, 1):
        return (
            None,
            None,
            (
                "the Hamiltonian [[A0, C], [-Q̄, -A0ᵀ]] has an eigenvalue on the imaginary axis "
                f"(min |Re λ| = {min_re:.3g}), so 𝓛(P) ≺ 0 has no solution"
            ),
        )
    try:
        _, U, sdim = sla.schur(H, output="real", sort="lhp")
    except (np.linalg.LinAlgError, ValueError) as exc:  # reordering fails for eigenvalues near the axis
        return None, None, f"the ordered Schur form of the Hamiltonian failed ({exc})"
    if sdim != m:
        return None, None, f"the Hamiltonian has {sdim} stable eigenvalues, expected {m}"
    V1, V2 = U[:m, :m], U[m:, :m]
    # X₊ = V1 V2⁻¹; V2 is invertible when H has no imaginary eigenvalue (definite quadratic term Q̄).
    if np.linalg.cond(V2) > 1e12:
        return None, *_riccati_p_only(V1, V2)
    X = np.linalg.solve(V2.T, V1.T).T
    X = 0.5 * (X + X.T)
    lam = np.linalg.eigvalsh(X)
    if lam.min() <= 1e-12 * abs(lam).max():
        return (
            None,
            None,
            (
                "the largest solution X₊ of the X-Riccati equation is not positive definite "
                f"(λ_min(X₊) = {lam.min():.3g}), so no P = X⁻¹ ≻ 0 exists"
            ),
        )
    P = np.linalg.solve(V1.T, V2.T).T  # = X₊⁻¹, computed from the subspace directly
    return X, 0.5 * (P + P.T), "stabilizing_solution"


def _riccati_p_only(V1: np.ndarray, V2: np.ndarray) -> tuple[np.ndarray | None, str]:
    """P = V2 V1⁻¹ when X₊ = V1 V2⁻¹ is numerically unbounded: (P, status) or (None, reason)."""
    why = f"the stable subspace is ill-conditioned (cond V2 = {np.linalg.cond(V2):.3g})"
    if np.linalg.cond(V1) > 1e12:
        return None, why + f" and cond V1 = {np.linalg.cond(V1):.3g}"
    P = np.linalg.solve(V1.T, V2.T).T
    P = 0.5 * (P + P.T)
    if np.linalg.eigvalsh(P).min() <= 0:
        return None, why + f"; P = V2 V1⁻¹ is not positive definite (λ_min = {np.linalg.eigvalsh(P).min():.3g})"
    return P, "stabilizing_solution (X₊ unbounded: P = V2 V1⁻¹ is nearly singular)"


def _riccati_feasible(s: _Structure, g: float, d_scale: float = 1.0, ea_scale: float = 1.0) -> bool:
    """Exact test: is (17) strictly feasible (some P ≻ 0 with 𝓛(P) ≺ 0)?"""
    return _riccati(s, g, d_scale, ea_scale)[0] is not None


def _sym_basis(m: int) -> np.ndarray:
    """The basis E_ij + E_ji (i < j), E_ii of the symmetric m×m matrices, shape (m(m+1)/2, m, m)."""
    iu = np.triu_indices(m)
    K = len(iu[0])
    basis = np.zeros((K, m, m))
    basis[np.arange(K), iu[0], iu[1]] = 1.0
    basis[np.arange(K), iu[1], iu[0]] = 1.0
    return basis


def _analytic_centre(
    s: _Structure, g: float, tau: float, X0: np.ndarray, *, tol: float = 1e-12, max_iter: int = 100
) -> tuple[np.ndarray, int]:
    """Analytic centre of {X : f(X) ⪯ −τ I, X ⪰ 0}: the minimiser of the barrier
    φ(X) = −log det(−τ I − f(X)) − log det X, by damped Newton from a strictly feasible X0.

    φ is strictly convex (f is matrix-convex, log det is concave and monotone; −log det X is strictly
    convex) and the set is bounded (module docstring), so the centre exists and is unique.
    Returns (X, number of Newton steps). Raises SolverError if Newton fails.
    """
    return _newton_centre(s.A0, s.C(g), s.Qbar(), _sym_basis(2 * s.n), tau, X0, tol=tol, max_iter=max_iter)


def _newton_centre(
    A: np.ndarray, K0: np.ndarray, Qd: np.ndarray, basis: np.ndarray, tau: float, Z0: np.ndarray, *,
    tol: float = 1e-12, max_iter: int = 100,
) -> tuple[np.ndarray, int]:
    """The minimiser over Z in span(basis) of φ(Z) = −log det(−τ I − h(Z)) − log det Z, with
    h(Z) = A Z + Z Aᵀ + K0 + Z Qd Z (Qd ⪰ 0, so h is matrix-convex and φ strictly convex), by damped
    Newton with backtracking from a strictly feasible Z0 in that span. ``basis``: symmetric matrices,
    shape (K, m, m), linearly independent. For the X of ``"margin"``: A = A0, K0 = C, Qd = Q̄ and every
    symmetric matrix; for the P of ``"surface"``: A = A0ᵀ, K0 = Q̄, Qd = C and the surface's subspace.

    Gradient and Hessian are exact: with S = −τ I − h(Z) and the directional derivative
    dh_a = A E_a + E_a Aᵀ + E_a Qd Z + Z Qd E_a,
    ∂_a φ = tr(S⁻¹ dh_a) − tr(Z⁻¹ E_a) and
    ∂_ab φ = tr(S⁻¹ dh_a S⁻¹ dh_b) + tr(S⁻¹ (E_a Qd E_b + E_b Qd E_a)) + tr(Z⁻¹ E_a Z⁻¹ E_b).
    Stops when the squared Newton decrement is ≤ 2 tol. Returns (Z, number of Newton steps);
    raises SolverError if Newton fails.
    """
    m = A.shape[0]
    Im = np.eye(m)

    def h(Z):
        return A @ Z + Z @ A.T + K0 + Z @ Qd @ Z

    def phi(Z):
        try:
            c1 = np.linalg.cholesky(-tau * Im - h(Z))
            c2 = np.linalg.cholesky(Z)
        except np.linalg.LinAlgError:
            return math.inf
        return float(-2.0 * np.log(np.diag(c1)).sum() - 2.0 * np.log(np.diag(c2)).sum())

    Z = 0.5 * (Z0 + Z0.T)
    val = phi(Z)
    if not math.isfinite(val):
        raise SolverError("analytic centre: the starting point is not strictly feasible")
    for it in range(max_iter):
        Si = np.linalg.inv(-tau * Im - h(Z))
        Zi = np.linalg.inv(Z)
        QZ = Qd @ Z
        dH = A @ basis + basis @ A.T + basis @ QZ + QZ.T @ basis  # dh[E_a], (K, m, m)
        grad = np.einsum("ij,kji->k", Si, dH) - np.einsum("ij,kji->k", Zi, basis)
        hess = np.einsum("aij,bji->ab", Si @ dH @ Si, dH)  # tr(S⁻¹ dh_a S⁻¹ dh_b)
        h2 = np.einsum("aij,bji->ab", Si @ basis @ Qd, basis)  # tr(S⁻¹ E_a Qd E_b)
        hess += h2 + h2.T + np.einsum("aij,bji->ab", Zi @ basis @ Zi, basis)
        step = -np.linalg.solve(0.5 * (hess + hess.T), grad)
        decrement = float(-grad @ step)  # Newton decrement squared
        if decrement <= 2 * tol:
            return Z, it
        D = np.einsum("k,kij->ij", step, basis)
        alpha = 1.0
        while True:  # backtracking (Armijo) inside the domain
            Zn = Z + alpha * D
            vn = phi(Zn)
            if vn <= val - 0.25 * alpha * decrement:
                break
            alpha *= 0.5
            if alpha < 1e-12:
                if decrement < 1e-8:  # converged to rounding
                    return Z, it
                raise SolverError(f"analytic centre: line search failed (Newton decrement² {decrement:.3g})")
        Z, val = 0.5 * (Zn + Zn.T), vn
    raise SolverError(f"analytic centre: no convergence in {max_iter} Newton steps")


# --------------------------------------------------------------------------------------------------
# cvxpy formulations
# --------------------------------------------------------------------------------------------------


def _solver_list(solver) -> tuple[str, ...]:
    if solver is None:
        return SOLVERS
    if not isinstance(solver, str) or solver.upper() not in SOLVERS:
        raise ParameterError(f"solver must be None or one of {SOLVERS}, got {solver!r}")
    return (solver.upper(),)


def _solve(problem, solver: str) -> str:
    """Solve a cvxpy problem, map solver failures to SolverError; return the cvxpy status."""
    import cvxpy as cp

    if solver not in cp.installed_solvers():
        raise SolverError(
            f"solver {solver!r} is not installed (installed: {cp.installed_solvers()}); "
            f"install it with `pip install {solver.lower()}` or pass solver=None"
        )
    opts = {"eps_abs": 1e-8, "eps_rel": 1e-8, "max_iters": 100_000} if solver == "SCS" else {}
    try:
        with warnings.catch_warnings():  # "Solution may be inaccurate": the status says so, and P is verified
            warnings.filterwarnings("ignore", message="Solution may be inaccurate", category=UserWarning)
            problem.solve(solver=solver, **opts)
    except cp.error.SolverError as exc:
        raise SolverError(f"{solver} failed on the LMI of (17): {exc}") from exc
    return str(problem.status)


def _sym(M):
    return 0.5 * (M + M.T)


def _lmi_block(cp, s: _Structure, X, C: np.ndarray, L: np.ndarray, t=None):
    """[[A0 X + X A0ᵀ + C + t I, X Lᵀ], [L X, −I]] as a symmetric cvxpy expression."""
    m = 2 * s.n
    top = s.A0 @ X + X @ s.A0.T + C
    if t is not None:
        top = top + t * np.eye(m)
    return _sym(cp.bmat([[top, X @ L.T], [L @ X, -np.eye(L.shape[0])]]))


def _solve_margin(s: _Structure, g: float, solver: str, d_scale: float = 1.0, ea_scale: float = 1.0):
    """Stage 1 of ``"margin"``: max t s.t. f(X) ⪯ −t I, X ⪰ 0 (LMI form). Returns (status, t, X)."""
    import cvxpy as cp

    m = 2 * s.n
    X = cp.Variable((m, m), symmetric=True)
    t = cp.Variable()
    cons = [_lmi_block(cp, s, X, s.C(g, d_scale), s.L(ea_scale), t) << 0, X >> 0]
    prob = cp.Problem(cp.Maximize(t), cons)
    status = _solve(prob, solver)
    tv = None if t.value is None else float(t.value)
    Xv = None if X.value is None else 0.5 * (X.value + X.value.T)
    return status, tv, Xv


_OK = ("optimal", "optimal_inaccurate")
_INFEASIBLE = ("infeasible", "infeasible_inaccurate")
_UNBOUNDED = ("unbounded", "unbounded_inaccurate")


def _max_linear(s: _Structure, which: str, g: float, solver) -> tuple[str, float | None]:
    """Largest g = γ⁻² (which='gamma') or σ = s² on D (which='D') keeping f(X) ⪯ 0, X ⪰ 0."""
    import cvxpy as cp

    m = 2 * s.n
    X = cp.Variable((m, m), symmetric=True)
    v = cp.Variable()
    if which == "gamma":
        C = s.C(0.0) + v * (s.B0 @ s.B0.T)
    else:
        cD = s.xi**-2 + s.mu**2 + s.zeta**-2
        C = s.C(g, 0.0) + v * (cD * s.D @ s.D.T)
    cons = [_lmi_block(cp, s, X, C, s.L()) << 0, X >> 0]
    if which == "D":
        cons.append(v >= 0)
    prob = cp.Problem(cp.Maximize(v), cons)
    last = None
    for name in _solver_list(solver):
        try:
            status = _solve(prob, name)
        except SolverError as exc:
            last = exc
            continue
        if status in _OK and v.value is not None:
            return status, float(v.value)
        if status in _INFEASIBLE or status in _UNBOUNDED:
            return status, None
        last = SolverError(f"{name} returned status {status!r}")
    raise SolverError(f"no solver could solve the feasibility LMI of (17): {last}")


def default_surface(Kp: np.ndarray, Kv: np.ndarray) -> np.ndarray:
    """Λ = diag(|slow root| of s² + Kv_j s + Kp_j) for diagonal gains, shape (n, n)."""
    if not (np.allclose(Kp, np.diag(np.diag(Kp))) and np.allclose(Kv, np.diag(np.diag(Kv)))):
        raise ParameterError("objective='surface' needs diagonal Kp, Kv for its default surface; pass surface=")
    kp, kv = np.diag(Kp), np.diag(Kv)
    disc = kv**2 - 4 * kp
    slow = np.where(disc >= 0, (kv - np.sqrt(np.maximum(disc, 0.0))) / 2, kv / 2)  # complex pair: real part
    return np.diag(slow)


def _svec(M: np.ndarray) -> np.ndarray:
    """The upper triangle of a symmetric M (or of each of a stack), column by column, off-diagonal entries
    × √2: Clarabel's ``PSDTriangleConeT`` vectorisation (an inner product preserving map)."""
    n = M.shape[-1]
    j, i = np.nonzero(np.tril(np.ones((n, n))))  # column j, row i ≤ j, in column order
    w = np.where(i == j, 1.0, math.sqrt(2.0))
    return M[..., i, j] * w


class _SurfaceLMI:
    """The P-coordinate LMI of ``"surface"`` for one structure: stage 1 (max t) and stage 2 (the analytic
    centre, damped Newton in numpy on the surface's subspace of P, from stage 1's P).

    Stage 1 with Clarabel is posed to Clarabel directly in the coordinates y of the subspace (standard conic
    form, two PSD cones); with SCS it goes through cvxpy. The problem is the same; going direct spares
    cvxpy's import (0.6–1 s per process), which the hybrid's default design would otherwise pay.
    """

    def __init__(self, s: _Structure, g: float, Lam: np.ndarray):
        C = s.C(g)
        w, V = np.linalg.eigh(C)
        if w.min() < -1e-9 * max(1.0, abs(w).max()):
            raise ParameterError(
                "objective='surface' needs C = B0(γ⁻²I − 2R⁻¹ + ζ²R⁻¹EbᵀEbR⁻¹)B0ᵀ + (ξ⁻²+μ²+ζ⁻²)DDᵀ ⪰ 0 "
                f"(its smallest eigenvalue is {w.min():.4g}); use objective='margin' or a smaller gamma")
        keep = w > 1e-12 * max(1.0, w.max())
        self.Ch = V[:, keep] * np.sqrt(w[keep])  # C = Ch Chᵀ
        self.s, self.m, self.Qb, self.C, self.Lam = s, 2 * s.n, s.Qbar(), C, np.asarray(Lam, dtype=float)
        self.P1 = None

    def surface_P(self, Pee: np.ndarray, Pvv: np.ndarray) -> np.ndarray:
        """The P of the surface's subspace with blocks P_ee and P_vv: [[P_ee, Λᵀ P_vv], [P_vv Λ, P_vv]]."""
        L = self.Lam
        return np.block([[Pee, L.T @ Pvv], [Pvv @ L, Pvv]])

    def basis(self) -> np.ndarray:
        """A basis of the surface's subspace {P = Pᵀ : P_ve = P_vv Λ}: P_ee and P_vv free, n(n+1) matrices."""
        n = self.s.n
        sb, z = _sym_basis(n), np.zeros((n, n))
        return np.array([self.surface_P(E, z) for E in sb] + [self.surface_P(z, E) for E in sb])

    def max_margin(self, solver: str) -> tuple[str, float | None]:
        """Stage 1: (status, t*) of max t s.t. [[P A0 + A0ᵀ P + Q̄ + t I, P C_h], [C_hᵀ P, −I]] ⪯ 0, P ⪰ 0, on the
        surface's subspace; keeps the maximiser P (on the subspace) as stage 2's start.

        The solver's t is not trusted: the margin of its P, −λ_max(𝓛(P)) recomputed in numpy, is the t returned
        when it is smaller (an inaccurate solve, e.g. SCS's, can report a t its P does not have), so stage 2's
        start is strictly inside for any θ < 1. A solve whose P has no positive margin where the solver claims
        one is a failure (status says why), never an infeasibility."""
        status, t, P = self._clarabel() if solver == "CLARABEL" else self._cvxpy(solver)
        if status not in _OK or t is None or P is None:
            return status, None
        n, P = self.s.n, 0.5 * (P + P.T)
        P1 = self.surface_P(P[:n, :n], P[n:, n:])  # on the subspace exactly
        L = P1 @ self.s.A0 + self.s.A0.T @ P1 + self.Qb + P1 @ self.C @ P1
        t_p = float(-np.linalg.eigvalsh(0.5 * (L + L.T)).max())
        if t > 0 and (t_p <= 0 or np.linalg.eigvalsh(P1).min() <= 0):
            return f"{status}, but its P has margin {t_p:.3g} (claimed t = {t:.3g})", None
        self.P1 = P1
        return status, min(t, t_p)

    def _clarabel(self):
        """Stage 1 in Clarabel's standard form: x = (y, t), minimise −t s.t. svec(F0 − Σ x_k F_k) ∈ PSD (the
        negated LMI block) and svec(Σ y_k B_k) ∈ PSD (P ⪰ 0), with the subspace basis B_k."""
        import clarabel
        import scipy.sparse as sps

        B, A0, Ch, m = self.basis(), self.s.A0, self.Ch, self.m
        r, K = Ch.shape[1], len(B)
        F = np.zeros((K + 1, m + r, m + r))
        F[:K, :m, :m] = B @ A0 + A0.T @ B
        F[:K, :m, m:] = B @ Ch
        F[:K, m:, :m] = np.swapaxes(F[:K, :m, m:], 1, 2)
        F[K, :m, :m] = np.eye(m)
        F0 = np.zeros((m + r, m + r))
        F0[:m, :m], F0[m:, m:] = -self.Qb, np.eye(r)
        G = np.vstack([_svec(F).T, np.hstack([-_svec(B).T, np.zeros((m * (m + 1) // 2, 1))])])
        h = np.concatenate([_svec(F0), np.zeros(m * (m + 1) // 2)])
        q = np.zeros(K + 1)
        q[K] = -1.0
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        try:
            sol = clarabel.DefaultSolver(sps.csc_matrix((K + 1, K + 1)), q, sps.csc_matrix(G), h,
                                         [clarabel.PSDTriangleConeT(m + r), clarabel.PSDTriangleConeT(m)],
                                         settings).solve()
        except Exception as exc:  # noqa: BLE001 - Clarabel raises assorted errors (bad data, panics)
            raise SolverError(f"CLARABEL failed on the LMI of (17): {type(exc).__name__}: {exc}") from exc
        status = _CLARABEL_STATUS.get(str(sol.status), str(sol.status))
        if status not in _OK:
            return status, None, None
        x = np.asarray(sol.x, dtype=float)
        return status, float(x[K]), np.einsum("k,kij->ij", x[:K], B)

    def _cvxpy(self, solver: str):
        """Stage 1 through cvxpy (for SCS)."""
        import cvxpy as cp

        n, m, A0, Ch = self.s.n, self.m, self.s.A0, self.Ch
        P, t = cp.Variable((m, m), symmetric=True), cp.Variable()
        top = P @ A0 + A0.T @ P + self.Qb + t * np.eye(m)
        block = _sym(cp.bmat([[top, P @ Ch], [Ch.T @ P, -np.eye(Ch.shape[1])]]))
        cons = [block << 0, P[n:, :n] == P[n:, n:] @ self.Lam, P >> 0]
        status = _solve(cp.Problem(cp.Maximize(t), cons), solver)
        if status not in _OK or t.value is None or P.value is None:
            return status, None, None
        return status, float(t.value), np.asarray(P.value, dtype=float)

    def centre(self, tau: float) -> tuple[np.ndarray, int]:
        """Stage 2: (P, Newton steps) minimising −log det(−τI − 𝓛(P)) − log det P on the surface's subspace
        (:func:`_newton_centre`; 𝓛(P) = A0ᵀP + PA0 + Q̄ + PCP), from stage 1's maximiser, strictly inside for
        τ < t*. SolverError if Newton fails."""
        if self.P1 is None:
            raise SolverError("analytic centre: stage 1 gave no start point")
        return _newton_centre(self.s.A0.T, self.Qb, self.C, self.basis(), tau, self.P1)


#: Clarabel's statuses in cvxpy's words (what :data:`_OK` and the messages use).
_CLARABEL_STATUS = {"Solved": "optimal", "AlmostSolved": "optimal_inaccurate", "PrimalInfeasible": "infeasible",
                    "DualInfeasible": "unbounded", "AlmostPrimalInfeasible": "infeasible_inaccurate",
                    "AlmostDualInfeasible": "unbounded_inaccurate"}


def _solve_surface(s: _Structure, g: float, Lam: np.ndarray, theta: float, solver: str):
    """Stages 1 and 2 of ``"surface"`` (P-coordinate LMI). Returns (status, t*, P or None, note)."""
    lmi = _SurfaceLMI(s, g, Lam)
    status, t_star = lmi.max_margin(solver)
    if t_star is None or t_star <= 0:
        return status, t_star, None, ""
    P, steps = lmi.centre(theta * t_star)
    return status, t_star, P, f"{status}; analytic centre in {steps} Newton steps"


# --------------------------------------------------------------------------------------------------
# Decoupled joints: (17) as independent blocks
# --------------------------------------------------------------------------------------------------

_DENSE_MAX_N = 7
"""Up to this n (every bundled robot: two-link, UR5, Panda) the full 2n×2n formulation is solved even
when the joints decouple, so recorded results stay bit-for-bit; above it the blocks are solved apart."""


@dataclass(frozen=True, eq=False)
class _Split:
    """Joints of a structure that (17) does not couple, grouped into blocks.

    ``index[c]`` are the state indices ``[J_c, n + J_c]`` of block c, ``subs[u]`` the distinct
    sub-structures (blocks with identical data share one), ``which[c]`` the sub-structure of block c,
    ``surfaces[u]`` the Λ block of sub-structure u (None unless objective 'surface').
    """

    index: tuple
    subs: tuple
    which: tuple
    surfaces: tuple

    def assemble(self, n: int, parts) -> np.ndarray:
        """The 2n×2n block-diagonal matrix (in the original state order) with block c = parts[which[c]]."""
        out = np.zeros((2 * n, 2 * n))
        for idx, u in zip(self.index, self.which):
            out[np.ix_(idx, idx)] = parts[u]
        return out

    def describe(self) -> str:
        return f"{len(self.index)} decoupled blocks, {len(self.subs)} distinct"


def _coupling(s: _Structure, g: float, Lam) -> np.ndarray:
    """n×n pattern: joints i, j are coupled when any of A0, C, Q, Q̄ (in any of the four n×n blocks),
    R or Λ has an exactly nonzero (i, j) entry."""
    n = s.n
    W = np.abs(s.A0) + np.abs(s.C(g)) + np.abs(s.Qbar()) + np.abs(s.Q)
    W = W[:n, :n] + W[:n, n:] + W[n:, :n] + W[n:, n:] + np.abs(s.R)
    if Lam is not None:
        W = W + np.abs(Lam)
    return (W + W.T) != 0


def _sub_structure(s: _Structure, J: np.ndarray) -> _Structure:
    """The structure of the joints J alone; uncertainty channels that do not touch J are dropped
    (they add nothing to D Dᵀ, E_aᵀE_a or E_bᵀE_b on J)."""
    idx = np.concatenate([J, s.n + J])
    D, Ea, Eb = s.D[idx], s.Ea[:, idx], s.Eb[:, J]
    used = np.flatnonzero(np.any(D != 0, axis=0) | np.any(Ea != 0, axis=1) | np.any(Eb != 0, axis=1))
    used = used if used.size else np.array([0])
    return _Structure(
        n=len(J), Kp=s.Kp[np.ix_(J, J)], Kv=s.Kv[np.ix_(J, J)], Q=s.Q[np.ix_(idx, idx)],
        R=s.R[np.ix_(J, J)], D=D[:, used], Ea=Ea[used], Eb=Eb[used], xi=s.xi, mu=s.mu, zeta=s.zeta,
        A0=s.A0[np.ix_(idx, idx)], B0=np.vstack([np.zeros((len(J), len(J))), np.eye(len(J))]),
    )  # fmt: skip


def _split(s: _Structure, g: float, Lam=None) -> _Split | None:
    """The decoupled blocks of (17), or None when n ≤ _DENSE_MAX_N or the joints form one block.

    Why no solution is lost (module docstring, "Decoupled joints"): with the data block diagonal,
    S = diag(σ, σ), σ = ±1 per block, maps the feasible set, the barrier and the surface constraint
    onto themselves; averaging over all S keeps feasibility (convexity) and zeroes the cross-block
    entries, and the unique centre / Riccati solution is S-invariant, hence block diagonal.
    """
    if s.n <= _DENSE_MAX_N:
        return None
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components

    count, labels = connected_components(csr_matrix(_coupling(s, g, Lam)), directed=False)
    if count < 2:
        return None
    index, which, subs, surfaces, seen = [], [], [], [], {}
    for c in range(count):
        J = np.flatnonzero(labels == c)
        sub = _sub_structure(s, J)
        lam = None if Lam is None else Lam[np.ix_(J, J)]
        key = b"|".join(np.ascontiguousarray(a).tobytes() + str(np.shape(a)).encode() for a in (
            sub.Kp, sub.Kv, sub.Q, sub.R, sub.D, sub.Ea, sub.Eb, () if lam is None else lam))
        if key not in seen:
            seen[key] = len(subs)
            subs.append(sub)
            surfaces.append(lam)
        index.append(np.concatenate([J, s.n + J]))
        which.append(seen[key])
    return _Split(tuple(index), tuple(subs), tuple(which), tuple(surfaces))


def _boundary_split(s: _Structure, g: float, split: _Split) -> tuple[np.ndarray | None, str]:
    """Riccati boundary P of every block, assembled; (None, reason) if a block has none."""
    parts = []
    for sub in split.subs:
        _, P, why = _riccati(sub, g)
        if P is None:
            return None, f"{why} (in a block of joints, {split.describe()})"
        parts.append(P)
    return split.assemble(s.n, parts), f"stabilizing_solution; {split.describe()}"


def _margin_split(req: _Request, split: _Split, name: str):
    """objective='margin' on decoupled blocks, same contract as :func:`_margin_attempt`.

    Stage 1: t* = min over blocks of each block's largest margin (the LMIs share t). Stage 2: the
    barrier is a sum over blocks, so the centre at θ t* is the block-diagonal matrix of block centres.
    """
    g, theta, ts, status = req.g, req.theta, [], "optimal"
    for sub in split.subs:
        try:
            st, t, _ = _solve_margin(sub, g, name)
        except SolverError as exc:
            return "fail", str(exc)
        if st not in _OK or t is None:
            return "fail", f"{name}: status {st!r} ({split.describe()})"
        status = st if st != "optimal" else status
        ts.append(t)
    t = min(ts)
    if t <= 0:
        return "infeasible", f"{name} finds the largest margin t* = {t:.3g} ≤ 0 in a block ({split.describe()})", True
    parts, steps = [], 0
    for sub in split.subs:
        X0 = _riccati(sub, g, shift=0.5 * (1 + theta) * t)[0]
        if X0 is None:
            return "fail", f"{name}: no Riccati start point at ½(1 + θ) t* in a block ({split.describe()})"
        try:
            Xc, k = _analytic_centre(sub, g, theta * t, X0)
        except SolverError as exc:
            return "fail", f"{name} (t* = {t:.3g}, {split.describe()}): {exc}"
        parts.append(np.linalg.inv(Xc))
        steps = max(steps, k)
    P = split.assemble(req.s.n, parts)
    P = 0.5 * (P + P.T)
    ok, residual, reason = _check(req.s, P, req.gamma, req.rtol)
    if ok:
        note = f"{status}; analytic centre in ≤ {steps} Newton steps per block; {split.describe()}"
        return "ok", _result(req, P, residual, note, name, t)
    return "fail", f"{name} (t* = {t:.3g}, {split.describe()}): {reason}"


def _surface_split(req: _Request, split: _Split, name: str):
    """objective='surface' on decoupled blocks: (status, t*, P or None, note) as :func:`_solve_surface`."""
    lmis = [_SurfaceLMI(sub, req.g, lam) for sub, lam in zip(split.subs, split.surfaces)]
    ts = []
    for lmi in lmis:
        status, t = lmi.max_margin(name)
        if t is None:
            return status, None, None, ""
        ts.append(t)
    t = min(ts)
    if t <= 0:
        return status, t, None, ""
    parts, steps = [], 0
    for lmi in lmis:
        P, k = lmi.centre(req.theta * t)
        parts.append(P)
        steps = max(steps, k)
    P = split.assemble(req.s.n, parts)
    return status, t, 0.5 * (P + P.T), (f"{status}; analytic centre in ≤ {steps} Newton steps per block; "
                                        f"{split.describe()}")


# --------------------------------------------------------------------------------------------------
# Public design function
# --------------------------------------------------------------------------------------------------


def _margin_of(s: _Structure, P: np.ndarray, gamma: float) -> float:
    X = np.linalg.inv(P)
    X = 0.5 * (X + X.T)
    XLX = X @ _lhs(s, P, gamma) @ X
    return float(-np.linalg.eigvalsh(0.5 * (XLX + XLX.T)).max())


def _tolerance(s: _Structure, rtol: float) -> float:
    """Accepted positive residual of (17): rtol times ‖Q̄‖₂, the size of its constant term Q + μ⁻²E_aᵀE_a."""
    return rtol * float(np.linalg.norm(s.Qbar(), 2))


def _certificate(s: _Structure, gamma: float, rtol: float) -> tuple[np.ndarray, float] | None:
    """A P verified in numpy to satisfy (17) strictly, or None: the stabilising solutions of
    𝓛(P) = −τI for τ = ‖Q̄‖₂·10⁻ʲ, j = 1 … 8 (P_τ exists for every τ below the best margin of (17)).
    Used before any InfeasibleDesign, so that a numerical failure is never reported as infeasibility."""
    scale = float(np.linalg.norm(s.Qbar(), 2))
    for j in range(1, 9):
        tau = scale * 10.0**-j
        P = _riccati(s, gamma**-2, q_shift=tau)[1]
        if P is not None and _check(s, P, gamma, rtol)[0] and _lhs_max(s, P, gamma) < 0:
            return P, tau
    return None


def _lhs_max(s: _Structure, P: np.ndarray, gamma: float) -> float:
    return float(np.linalg.eigvalsh(_lhs(s, P, gamma)).max())


def _feasible_but(s: _Structure, gamma: float, rtol: float, what: str) -> SolverError | None:
    """SolverError saying (17) is feasible (certificate found) although ``what`` failed; None if no certificate."""
    cert = _certificate(s, gamma, rtol)
    if cert is None:
        return None
    P, tau = cert
    return SolverError(
        f"(17) is feasible (P with 𝓛(P) = −{tau:.3g}·I, λ_min(P) = {np.linalg.eigvalsh(P).min():.3g}, verified in "
        f"numpy), but {what}; this is numerical (e.g. Q̄ = Q + μ⁻²E_aᵀE_a nearly singular: "
        f"cond {np.linalg.cond(s.Qbar()):.3g}), try objective='surface' or 'boundary'"
    )


def _check(s: _Structure, P: np.ndarray, gamma: float, rtol: float) -> tuple[bool, float, str]:
    """Numpy verification of a candidate P: (ok, residual, reason)."""
    if not np.all(np.isfinite(P)):
        return False, math.inf, "P is not finite"
    lam_P = float(np.linalg.eigvalsh(P).min())
    residual = float(np.linalg.eigvalsh(_lhs(s, P, gamma)).max())
    tol = _tolerance(s, rtol)
    if lam_P <= 0:
        return False, residual, f"P is not positive definite (λ_min(P) = {lam_P:.3g})"
    if residual > tol:
        return False, residual, f"λ_max(𝓛(P)) = {residual:.3g} > tolerance {tol:.3g}"
    return True, residual, ""


def _infeasible_message(s: _Structure, gamma: float, detail: str) -> str:
    """Explain infeasibility with min feasible γ and max uncertainty scale (fast Riccati bisections)."""
    parts = [
        f"matrix inequality (17) is infeasible for these parameters (gamma={gamma:g}, {s.describe()}): "
        f"{detail}"
    ]
    try:
        gmin = _min_gamma_riccati(s)
        parts.append(
            "No gamma makes (17) feasible with the other parameters fixed"
            if math.isinf(gmin)
            else f"With the other parameters fixed, (17) is feasible for gamma > {gmin:.6g}"
        )
    except Exception as exc:  # noqa: BLE001 - the diagnosis must never mask the InfeasibleDesign
        parts.append(f"(min_feasible_gamma failed: {exc})")
    try:
        smax = _max_scale_riccati(s, gamma**-2, "D")
        parts.append(
            f"At gamma={gamma:g} the uncertainty can be scaled by at most s = {smax:.6g} "
            "(D -> s*D, i.e. [ΔA, ΔB] -> s*[ΔA, ΔB]; see max_uncertainty_scale)"
            if smax > 0
            else f"At gamma={gamma:g} (17) is infeasible even without the D terms (s = 0)"
        )
    except Exception as exc:  # noqa: BLE001
        parts.append(f"(max_uncertainty_scale failed: {exc})")
    G = gamma**-2 * np.eye(s.n) - 2 * s.Rinv + s.zeta**2 * s.Rinv @ s.Eb.T @ s.Eb @ s.Rinv
    if np.linalg.eigvalsh(0.5 * (G + G.T)).min() >= 0:
        k = s.D.shape[1]
        worst = max(np.linalg.eigvals(s.A0 + s.D @ F @ s.Ea).real.max() for F in (np.eye(k), -np.eye(k)))
        if worst >= 0:
            parts.append(
                "Since γ⁻²I − 2R⁻¹ + ζ²R⁻¹E_bᵀE_bR⁻¹ ⪰ 0, (17) would imply that A0 + D F E_a is Hurwitz for "
                f"every FᵀF ⪯ I, but with F = ±I it has an eigenvalue with real part {worst:.6g}"
            )
    parts.append(
        "Try a larger gamma, a smaller uncertainty (D, Ea, Eb), a smaller Q, or another R, xi, mu, zeta; "
        "min_feasible_gamma() and max_uncertainty_scale() give these numbers for other settings"
    )
    return ". ".join(parts) + "."


def design_hinf(
    *,
    n,
    Kp,
    Kv,
    Q,
    R,
    D,
    Ea,
    Eb,
    gamma,
    xi=1.0,
    mu=1.0,
    zeta=1.0,
    objective: str = "margin",
    solver: str | None = None,
    margin_fraction: float = 0.5,
    rtol: float = _DEFAULT_RTOL,
    surface=None,
) -> HinfDesign:
    """Solve (17) for P and return it verified, with ρ of (31).

    Parameters
    ----------
    n:
        Number of joints; P is 2n×2n.
    Kp, Kv:
        CTC gains (8): scalar (times I), vector (diagonal) or matrix, shape (n, n). A0 must be Hurwitz.
    Q, R:
        SPD weights, shapes (2n, 2n) and (n, n) (scalar / vector accepted).
    D, Ea, Eb:
        Uncertainty structure ``[ΔA, ΔB] = D F [E_a, E_b]`` of Assumption 4, shapes (2n, k), (k, 2n),
        (k, n); 1-D inputs are read as a column (2n,), a row (2n,) and a row (n,).
    gamma, xi, mu, zeta:
        Positive scalars of (17); ξ = μ = ζ = 1 as in the paper unless given.
    objective:
        Selection rule, ``"margin"`` (default), ``"boundary"`` or ``"surface"``; see the module docstring.
    surface:
        For ``"surface"``: the sliding dynamics Λ (ė = −Λe on s = 0), shape (n,) or (n, n);
        default the slow CTC poles (:func:`default_surface`).
    solver:
        ``"CLARABEL"``, ``"SCS"`` or ``None`` (Clarabel, then SCS as fallback). Only for ``"margin"``.
    margin_fraction:
        θ in (0, 1) of ``"margin"``: P is the analytic centre of the set with margin ≥ θ·t*.
    rtol:
        A positive residual λ_max(𝓛(P)) ≤ rtol·‖Q̄‖₂, Q̄ = Q + μ⁻²E_aᵀE_a the constant term of (17)
        (solver / rounding tolerance), is accepted and noted in ``status``; anything larger is never
        returned.

    Returns
    -------
    HinfDesign
        P, ρ and the verification data.

    Raises
    ------
    InfeasibleDesign
        (17) has no solution P ≻ 0; the message gives the smallest feasible γ and the largest
        feasible uncertainty scale for the other parameters fixed. Never raised when a P
        satisfying (17) strictly is found in numpy (stabilising solutions of 𝓛(P) = −τI).
    SolverError
        Every solver failed and no P verified in numpy was found either. (Where the margin design fails
        numerically but a stabilising solution of 𝓛(P) = −τI verifies, that P is returned, its ``status``
        saying so.)
    ParameterError, ShapeError
        Invalid input (non-Hurwitz A0, Q or R not SPD, non-positive γ, ξ, μ, ζ, wrong shapes).

    Examples
    --------
    >>> d = design_hinf(n=2, Kp=100, Kv=50, Q=20, R=10, D=[0, 0, 1, 1], Ea=[0, 0, 2, 2], Eb=[1, 1],
    ...                 gamma=0.4)
    >>> d.P.shape, round(d.rho**2, 6), d.residual < 0, d.margin >= 0.5 * d.max_margin > 0
    ((4, 4), 2.16, True, True)
    """
    t0 = time.perf_counter()
    s = _structure(n=n, Kp=Kp, Kv=Kv, Q=Q, R=R, D=D, Ea=Ea, Eb=Eb, xi=xi, mu=mu, zeta=zeta)
    req = _request(s, gamma, objective, solver, margin_fraction, rtol, surface, t0)
    from . import design_cache  # a disk cache, read and written only inside design_cache.use()

    salt = _cache_salt() if design_cache.enabled() else None
    cached = None if salt is None else design_cache.load(req, salt, _check, _result)
    if cached is not None:
        return cached
    k = _normalisation(s, req.g)
    d = _DESIGNERS[req.objective](req) if k == 0 else _unscaled(req, k)
    if salt is not None:
        design_cache.store(req, salt, d)
    return d


def _cache_salt() -> bytes:
    """What a cached design depends on besides its inputs: this module's source and knobs."""
    with open(__file__, "rb") as fh:
        return fh.read() + repr((_BALANCED, _DENSE_MAX_N, _DEFAULT_RTOL)).encode()


def _normalisation(s: _Structure, g: float) -> int:
    """k of the factor α = 4ᵏ that balances ‖Q̄‖₂ against ‖C‖₂; 0 when they are within _BALANCED.

    (17) is homogeneous: with Q, R, E_a, E_b divided by α, D multiplied and γ divided by √α,
    Q̄ → Q̄/α, C → αC and 𝓛(αP') = α 𝓛'(P'), so P = αP' (and the margin t = t'/α) exactly. A power of 4
    keeps √α a power of 2, so the scaled data carry no rounding.
    """
    q, c = float(np.linalg.norm(s.Qbar(), 2)), float(np.linalg.norm(s.C(g), 2))
    if q == 0 or c == 0 or 1 / _BALANCED <= q / c <= _BALANCED:
        return 0
    return int(round(math.log2(q / c) / 4))


def _unscaled(req: _Request, k: int) -> HinfDesign:
    """Design on the normalised data (α = 4ᵏ, see :func:`_normalisation`), verified in the original units."""
    s, a, r = req.s, 4.0**k, 2.0**k
    scaled = _Structure(
        n=s.n, Kp=s.Kp, Kv=s.Kv, Q=s.Q / a, R=s.R / a, D=s.D * r, Ea=s.Ea / r, Eb=s.Eb / r,
        xi=s.xi, mu=s.mu, zeta=s.zeta, A0=s.A0, B0=s.B0,
    )  # fmt: skip
    note = f"solved normalised by α = 4^{k}: Q, R ÷ α, E_a, E_b, γ ÷ √α, D × √α, P = α P'"
    try:
        d = _DESIGNERS[req.objective](_Request(scaled, req.gamma / r, req.objective, req.solver, req.theta,
                                               req.rtol, req.surface, req.t0))
    except (InfeasibleDesign, SolverError) as exc:
        raise type(exc)(f"{exc} [{note}]") from exc
    P = d.P * a
    ok, residual, reason = _check(s, P, req.gamma, req.rtol)
    if not ok:
        raise SolverError(f"the design of the normalised problem [{note}] fails (17) in the original units: {reason}")
    status = d.status.split("; residual ")[0]
    return _result(req, P, residual, f"{status}; {note}", d.solver, d.max_margin / a)


@dataclass(frozen=True, eq=False)
class _Request:
    """Validated arguments of one :func:`design_hinf` call."""

    s: _Structure
    gamma: float
    objective: str
    solver: str | None
    theta: float
    rtol: float
    surface: object
    t0: float

    @property
    def g(self) -> float:
        """γ⁻², the coefficient of B0 B0ᵀ in C."""
        return self.gamma**-2


def _request(s, gamma, objective, solver, margin_fraction, rtol, surface, t0) -> _Request:
    """Validate the options of :func:`design_hinf` (ParameterError naming the bad value)."""
    gamma = positive(gamma, "gamma")
    rtol = positive(rtol, "rtol", allow_zero=True)
    theta = positive(margin_fraction, "margin_fraction")
    if theta >= 1:
        raise ParameterError(f"margin_fraction must be in (0, 1), got {margin_fraction!r}")
    if objective not in OBJECTIVES:
        raise ParameterError(f"objective must be one of {OBJECTIVES}, got {objective!r}")
    if objective == "boundary" and solver is not None:
        raise ParameterError(
            f"solver={solver!r} applies to objective='margin' only; 'boundary' uses the Hamiltonian"
        )
    return _Request(s, gamma, objective, solver, theta, rtol, surface, t0)


def _result(req: _Request, P, residual, status, solver_name, t_max) -> HinfDesign:
    """The verified design as an :class:`HinfDesign` (margin recomputed in numpy)."""
    s, gamma = req.s, req.gamma
    note = "" if residual <= 0 else f"; residual {residual:+.3g} accepted (≤ rtol·‖Q̄‖₂)"
    return HinfDesign(
        P=P,
        rho=attenuation_level(gamma, s.xi, s.Eb),
        gamma=gamma,
        xi=s.xi,
        mu=s.mu,
        zeta=s.zeta,
        Kp=s.Kp,
        Kv=s.Kv,
        Q=s.Q,
        R=s.R,
        D=s.D,
        Ea=s.Ea,
        Eb=s.Eb,
        residual=residual,
        status=status + note,
        solver=solver_name,
        solve_time=time.perf_counter() - req.t0,
        objective=req.objective,
        margin=_margin_of(s, P, gamma),
        max_margin=t_max,
    )


def _describe_surface(Lam: np.ndarray) -> list:
    """Λ for a message: its diagonal when it is diagonal, else the whole matrix (rounded)."""
    Lam = np.asarray(Lam, dtype=float)
    return (np.diag(Lam) if np.array_equal(Lam, np.diag(np.diag(Lam))) else Lam).round(4).tolist()


def _design_surface(req: _Request) -> HinfDesign:
    """objective='surface': P-coordinate LMI with P_ve = P_vv Λ, analytic centre (module docstring)."""
    s, gamma = req.s, req.gamma
    Lam = default_surface(s.Kp, s.Kv) if req.surface is None else as_matrix(req.surface, s.n, "surface")
    split = _split(s, req.g, Lam)
    failures = []
    for name in _solver_list(req.solver):
        try:
            if split is None:
                status, t, P, note = _solve_surface(s, req.g, Lam, req.theta, name)
            else:
                status, t, P, note = _surface_split(req, split, name)
        except SolverError as exc:
            failures.append(str(exc))
            continue
        if t is not None and t <= 0:
            raise InfeasibleDesign(_infeasible_message(
                s, gamma, f"with the sliding surface fixed to ė = −Λe, Λ = {_describe_surface(Lam)}, "
                f"the largest margin is t* = {t:.3g} ≤ 0 (objective='margin' leaves the surface free)"))
        if P is None:
            failures.append(f"{name}: status {status!r}")
            continue
        ok, residual, reason = _check(s, P, gamma, req.rtol)
        if ok:
            return _result(req, P, residual, note, name, t)
        failures.append(f"{name} (t* = {t:.3g}): {reason}")
    raise SolverError("no solver produced a verified P for (17) with objective='surface': " + "; ".join(failures))


def _design_boundary(req: _Request) -> HinfDesign:
    """objective='boundary': the stabilising solution of 𝓛(P) = 0 (Hamiltonian, no solver)."""
    s, gamma = req.s, req.gamma
    split = _split(s, req.g)
    if split is None:
        _, P, why = _riccati(s, req.g)
    else:
        P, why = _boundary_split(s, req.g, split)
    if P is None:
        raise _feasible_but(s, gamma, req.rtol, f"its boundary solution failed: {why}") or InfeasibleDesign(
            _infeasible_message(s, gamma, why))
    ok, residual, reason = _check(s, P, gamma, req.rtol)
    if not ok:
        raise SolverError(f"the Riccati solution of (17) failed the numpy verification: {reason}")
    return _result(req, P, residual, why, "hamiltonian", math.nan)


def _margin_attempt(req: _Request, name: str):
    """One solver's try at objective='margin': ("ok", HinfDesign), ("infeasible", why, final) or ("fail", why)."""
    s, g, theta = req.s, req.g, req.theta
    try:
        status, t, X = _solve_margin(s, g, name)
    except SolverError as exc:
        return "fail", str(exc)
    if status not in _OK or t is None or X is None:
        return "fail", f"{name}: status {status!r}"
    if t <= 0:
        return "infeasible", f"{name} finds the largest margin t* = {t:.3g} ≤ 0 (status {status})", status == "optimal"
    # Stage 2: analytic centre of {f(X) ⪯ −θ t* I}, started from the Riccati point X₊ at ½(1 + θ) t*.
    X0 = _riccati(s, g, shift=0.5 * (1 + theta) * t)[0]
    if X0 is None:
        if not _riccati_feasible(s, g):
            return "infeasible", f"{name}: margin t* = {t:.3g} > 0, but the Hamiltonian test says no", True
        X0 = X  # the solver's point: strictly feasible for θ t* unless t* is badly off
    try:
        Xc, steps = _analytic_centre(s, g, theta * t, X0)
    except SolverError as exc:
        return "fail", f"{name} (status {status}, t* = {t:.3g}): {exc}"
    P = np.linalg.inv(Xc)
    P = 0.5 * (P + P.T)
    ok, residual, reason = _check(s, P, req.gamma, req.rtol)
    if ok:
        return "ok", _result(req, P, residual, f"{status}; analytic centre in {steps} Newton steps", name, t)
    return "fail", f"{name} (status {status}, t* = {t:.3g}): {reason}"


def _design_margin(req: _Request) -> HinfDesign:
    """objective='margin': max-margin LMI in X = P⁻¹ (cvxpy), then the analytic centre (numpy Newton)."""
    failures: list[str] = []
    infeasible_claims: list[str] = []
    split = _split(req.s, req.g)
    for name in _solver_list(req.solver):
        kind, *rest = _margin_attempt(req, name) if split is None else _margin_split(req, split, name)
        if kind == "ok":
            return rest[0]
        if kind == "fail":
            failures.append(rest[0])
            continue
        infeasible_claims.append(rest[0])
        if rest[1]:
            break
    why = "; ".join(infeasible_claims or failures)
    fallback = _fallback(req, why)  # (17) feasible, a P verified in numpy: returned, not a SolverError
    if fallback is not None:
        return fallback
    if infeasible_claims:
        raise InfeasibleDesign(_infeasible_message(req.s, req.gamma, why))
    raise SolverError("no solver produced a verified P for (17): " + why)


def _fallback(req: _Request, why: str) -> HinfDesign | None:
    """The margin design failed numerically (a nearly singular Q̄ = Q + μ⁻²E_aᵀE_a, e.g. Q = 1e-12 I with a rank-one
    E_a, sends the X = P⁻¹ centre off to infinity): the verified stabilising solution of 𝓛(P) = −τI of largest τ
    tried (:func:`_certificate`), with the failure in its status; None when there is none."""
    cert = _certificate(req.s, req.gamma, req.rtol)
    if cert is None:
        return None
    P, tau = cert
    ok, residual, reason = _check(req.s, P, req.gamma, req.rtol)
    if not ok:
        return None
    return _result(req, P, residual, f"the margin design failed numerically ({why}); fell back to the verified "
                   f"stabilising solution of 𝓛(P) = −{tau:.3g}·I", "hamiltonian", math.nan)


_DESIGNERS = {"margin": _design_margin, "boundary": _design_boundary, "surface": _design_surface}


# --------------------------------------------------------------------------------------------------
# Feasibility helpers
# --------------------------------------------------------------------------------------------------


def _bisect_sup(feasible, lo: float, hi: float, rtol: float = 1e-10, max_iter: int = 200) -> float:
    """Supremum of a monotone feasible set between feasible lo ≥ 0 and infeasible hi > lo."""
    for _ in range(max_iter):
        if hi - lo <= rtol * hi:
            break
        mid = math.sqrt(lo * hi) if lo > 0 and hi / lo > 4 else 0.5 * (lo + hi)
        if feasible(mid):
            lo = mid
        else:
            hi = mid
    return lo


def _sup_positive(feasible, start: float = 1.0, max_doublings: int = 200) -> float:
    """sup{v > 0 : feasible(v)} for a down-closed set: 0 if none, inf if unbounded."""
    if feasible(start):
        lo, hi = start, 2 * start
        for _ in range(max_doublings):
            if not feasible(hi):
                return _bisect_sup(feasible, lo, hi)
            lo, hi = hi, 2 * hi
        return math.inf
    hi, lo = start, start / 2
    for _ in range(max_doublings):
        if feasible(lo):
            return _bisect_sup(feasible, lo, hi)
        hi, lo = lo, lo / 2
    return 0.0


def _min_gamma_riccati(s: _Structure) -> float:
    if not _riccati_feasible(s, 0.0):  # γ → ∞ is the least demanding; infeasible there => for all γ
        return math.inf
    g = _sup_positive(lambda g: _riccati_feasible(s, g))
    return math.inf if g <= 0 else (0.0 if math.isinf(g) else g**-0.5)


def _max_scale_riccati(s: _Structure, g: float, scale: str) -> float:
    ea = scale == "both"
    if not _riccati_feasible(s, g, 0.0, 0.0 if ea else 1.0):
        return 0.0
    return _sup_positive(lambda v: _riccati_feasible(s, g, v, v if ea else 1.0))


def _method(method) -> str:
    if method not in _METHODS:
        raise ParameterError(f"method must be one of {_METHODS}, got {method!r}")
    return method


def min_feasible_gamma(
    *, n, Kp, Kv, Q, R, D, Ea, Eb, xi=1.0, mu=1.0, zeta=1.0, method: str = "lmi", solver=None
) -> float:
    """Smallest γ for which (17) is feasible, the other parameters fixed (an infimum: feasible for γ > it).

    γ⁻² enters C (module docstring) linearly with coefficient B0 B0ᵀ ⪰ 0, so the feasible γ form an
    interval (γ_min, ∞) and γ_min⁻² is the optimum of one LMI:
    ``max g  s.t.  [[A0 X + X A0ᵀ + C(g), X Lᵀ], [L X, −I]] ⪯ 0, X ⪰ 0``.

    Parameters
    ----------
    n, Kp, Kv, Q, R, D, Ea, Eb, xi, mu, zeta:
        As in :func:`design_hinf`.
    method:
        ``"lmi"`` (default, the LMI above via cvxpy) or ``"riccati"`` (bisection on the exact
        Hamiltonian test, no solver, relative accuracy ~1e-10).
    solver:
        As in :func:`design_hinf` (``"lmi"`` only).

    Returns
    -------
    float
        γ_min; ``inf`` if (17) is infeasible for every γ > 0.
    """
    s = _structure(n=n, Kp=Kp, Kv=Kv, Q=Q, R=R, D=D, Ea=Ea, Eb=Eb, xi=xi, mu=mu, zeta=zeta)
    if _method(method) == "riccati":
        return _min_gamma_riccati(s)
    status, g = _max_linear(s, "gamma", 0.0, solver)
    if status in _UNBOUNDED:
        return 0.0
    if g is None or g <= 0:
        return math.inf
    return g**-0.5


def max_uncertainty_scale(
    *,
    n,
    Kp,
    Kv,
    Q,
    R,
    D,
    Ea,
    Eb,
    gamma,
    xi=1.0,
    mu=1.0,
    zeta=1.0,
    scale: str = "D",
    method: str = "lmi",
    solver=None,
) -> float:
    """Largest factor s on the uncertainty for which (17) stays feasible, the other parameters fixed.

    Definitions (``scale=``):

    ``"D"`` (default)
        ``D → s·D``, so the whole uncertainty of Assumption 4 scales linearly,
        ``[ΔA, ΔB] → s·[ΔA, ΔB]``. Then s² enters C linearly and s_max² is the optimum of one LMI
        (``max σ s.t. the LMI of (17) with (ξ⁻² + μ² + ζ⁻²) σ D Dᵀ``). The E_a term μ⁻² E_aᵀ E_a
        of (17) does not vanish at s = 0, so s_max = 0 means (17) fails even without the D terms.
    ``"both"``
        ``D → s·D`` and ``E_a → s·E_a`` (E_b fixed), so ``ΔA → s² ΔA``, ``ΔB → s ΔB`` and s = 0 is
        the nominal H∞ problem. s enters both C and Q̄, so this is a bisection (monotone: both
        terms of f(X) grow with s).

    Parameters
    ----------
    n, Kp, Kv, Q, R, D, Ea, Eb, gamma, xi, mu, zeta:
        As in :func:`design_hinf`.
    scale:
        ``"D"`` or ``"both"``, see above.
    method:
        ``"lmi"`` (cvxpy: the direct LMI for ``"D"``, bisection on the margin LMI for ``"both"``) or
        ``"riccati"`` (bisection on the exact Hamiltonian test, no solver).
    solver:
        As in :func:`design_hinf` (``"lmi"`` only).

    Returns
    -------
    float
        s_max (a supremum); 0.0 if no s > 0 works, ``inf`` if every s works (e.g. D = 0).
    """
    s = _structure(n=n, Kp=Kp, Kv=Kv, Q=Q, R=R, D=D, Ea=Ea, Eb=Eb, xi=xi, mu=mu, zeta=zeta)
    g = positive(gamma, "gamma") ** -2
    if scale not in _SCALES:
        raise ParameterError(f"scale must be one of {_SCALES}, got {scale!r}")
    if _method(method) == "riccati":
        return _max_scale_riccati(s, g, scale)
    if scale == "D":
        status, sigma = _max_linear(s, "D", g, solver)
        if status in _UNBOUNDED:
            return math.inf
        if sigma is None or sigma <= 0:
            return 0.0
        return math.sqrt(sigma)
    names = _solver_list(solver)

    def feasible(v: float) -> bool:
        for name in names:
            status, t, _ = _solve_margin(s, g, name, v, v)
            if status in _OK and t is not None:
                return t > 0
        raise SolverError(f"the margin LMI of (17) returned status {status!r} at scale s = {v:g}")

    if not feasible(0.0):
        return 0.0
    return _sup_positive(feasible)
