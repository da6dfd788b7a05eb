"""The robust compensator u_r = u_h + u_s + u_w, Eqs. (20)–(23), on the sliding variable s = B0ᵀ P x.

* H∞ term (21):          u_h = −M0(q) R⁻¹ s
* Sliding-mode term (22): u_s = −κ(x) sgn(s)
* Weight-bound term (23): u_w = −2 w̄ ‖φ‖ sgn(s), where w̄ bounds ‖W*‖_F (the paper writes M_W;
  see :class:`~hybridctl.controllers.hybrid.HybridController` for why the designed configuration uses
  √(M_W + δ) instead).

``sgn`` acts elementwise. A boundary layer replaces it by ``sat(s/ε)`` or
``tanh(s/ε)`` (the classical cure for chattering, Slotine & Li ch. 7): the
guarantees then hold outside the layer |s_i| ≤ ε only.

:meth:`HybridController.update <hybridctl.controllers.hybrid.HybridController.update>` calls
:func:`u_h`, :func:`u_s` and :func:`u_w` on its hot path, so they take precomputed arguments
(R⁻¹, sgn(s), ‖φ‖) and do no validation.
"""

from __future__ import annotations

import numpy as np

from ..errors import ParameterError

SWITCHES = ("sign", "sat", "tanh")


def make_switch(kind: str = "sign", epsilon=None):
    """Return the elementwise switching function for ``kind`` in {"sign", "sat", "tanh"}.

    ``epsilon``: the boundary-layer width, a scalar or one per joint (shape (n,)), in the units of s.
    """
    if kind not in SWITCHES:
        raise ParameterError(f"switch must be one of {SWITCHES}, got {kind!r}")
    if kind == "sign":
        return np.sign
    eps = None if epsilon is None else np.asarray(epsilon, dtype=float)
    if eps is None or not np.all(np.isfinite(eps)) or np.any(eps <= 0):
        raise ParameterError(f"a {kind!r} boundary layer needs epsilon > 0, got {epsilon!r}")
    inv = 1.0 / eps
    if kind == "sat":  # np.minimum/np.maximum: np.clip's Python wrapper costs several µs per call
        return lambda s: np.minimum(np.maximum(s * inv, -1.0), 1.0)
    return lambda s: np.tanh(s * inv)


def u_h(M0: np.ndarray, R_inv: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Eq. (21): −M0 R⁻¹ s, shape (n,)."""
    return -(M0 @ (R_inv @ s))


def u_s(kappa: float, switch_s: np.ndarray) -> np.ndarray:
    """Eq. (22): −κ(x) sgn(s), shape (n,); ``switch_s`` is sgn(s) (or its boundary-layer version)."""
    return -kappa * switch_s


def u_w(w_bar, phi_norm: float, switch_s: np.ndarray) -> np.ndarray:
    """Eq. (23): −2 w̄ ‖φ‖ sgn(s), shape (n,) (w̄ a scalar, or one bound per joint in the per-joint form)."""
    return (-2.0 * phi_norm) * w_bar * switch_s  # scalars first: one array product fewer


def kappa_paper(x: np.ndarray) -> float:
    """The paper's κ(x_e) = 2 √(‖e‖² + ‖ė‖²) = 2‖x‖ (Sect. 4.1, Step 4)."""
    return 2.0 * float(np.sqrt(x @ x))


class AffineKappa:
    """κ(x) = k0 + k1 ‖x‖ [N·m]: a bound of the form Assumption 2 asks for.

    ``k0`` and ``k1`` may be scalars or per-joint vectors (shape (n,)); κ is then per joint.
    """

    def __init__(self, k0, k1):
        k0, k1 = np.asarray(k0, dtype=float), np.asarray(k1, dtype=float)
        if not (np.all(k0 >= 0) and np.all(k1 >= 0)):
            raise ParameterError(f"kappa coefficients must be >= 0, got k0={k0.tolist()}, k1={k1.tolist()}")
        self.k0 = float(k0) if k0.ndim == 0 else k0
        self.k1 = float(k1) if k1.ndim == 0 else k1

    def __call__(self, x: np.ndarray):
        return self.k0 + self.k1 * float(np.sqrt(x @ x))

    def __repr__(self) -> str:
        fmt = lambda v: f"{v:.4g}" if np.ndim(v) == 0 else np.array2string(np.asarray(v), precision=3)  # noqa: E731
        return f"AffineKappa(k0={fmt(self.k0)}, k1={fmt(self.k1)})"


__all__ = ["SWITCHES", "make_switch", "u_h", "u_s", "u_w", "kappa_paper", "AffineKappa"]
