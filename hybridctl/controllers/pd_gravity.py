"""PD plus gravity compensation (Takegaki & Arimoto 1981), a baseline for the hybrid controller of Eq. (11):

    τ = G0(q) − K_P e − K_D ė,   e = q ⊖ q_d,  ė = q̇ − q̇_d,

gains in torque units, on the nominal model (continuous joints included: ``e = pin.difference(model, q_d, q)``).

Equal bandwidth
---------------
The default gains are matched to computed torque, Eq. (8), with Kp = 100 s⁻², Kv = 50 s⁻¹ (the
paper's gains): K_P = diag(M0(q_home)) Kp, K_D = diag(M0(q_home)) Kv [N·m/rad], [N·m·s/rad]
(joint i alone, the others held, obeys M0_ii ë + K_D,i ė + K_P,i e = 0, i.e. ë + Kv ė + Kp e = 0).
This is the classic decentralised tuning; it is equal bandwidth *per joint*, not for the coupled
arm: on the two-link arm at q_home the modes of M0⁻¹ diag(M0) are 0.53 and 9.47 times the
per-joint ones. ``PDGravity.matched_gains(model, coupled=True)`` gives K_P = M0(q_home) Kp,
K_D = M0(q_home) Kv instead, whose linearisation at rest at q_home is exactly CTC's.

Period limit
------------
The matched damping is a velocity feedback held for one control period: it moves the velocity error
by dt M0(q)⁻¹ K_D ė per period, and with the coupled inertia of a light wrist (Kinova's along its
reference: ρ(dt M0⁻¹ K_D) = 2.4 > 2) the sampled loop is unstable and the torque chatters at the
effort limits. The default gains are therefore scaled by one common factor (the ratio K_P/K_D, hence
the damping ratio, is kept) so that ρ(dt M0(q)⁻¹ K_D) ≤ 1/2 over configurations spread over the joint
ranges (:func:`~hybridctl.controllers.sizing.period_limited`, the
:data:`~hybridctl.controllers.sizing.PERIOD_FRACTION` every default keeps): one period never moves
more than half the velocity error. At ρ ≤ 1 the loop held without delay, but a measurement delay of
two periods (the ``<robot>/delayed`` scenarios) made it chatter at the effort limits on xarm7 (624× CTC's
chattering, 14 % of the periods clamped; issue 10). Gains given explicitly are used as given.
"""

from __future__ import annotations

import warnings

import numpy as np
import pinocchio as pin

from .._validate import as_spd, as_vector, positive
from ..models import RobotModel, as_robot_model
from ..protocol import ControllerBase
from . import sizing
from ._common import (
    CTC_KP,
    CTC_KV,
    check_keywords,
    exclusive,
    home_inertia_diagonal,
    model_description,
    symmetric_mass_matrix,
)


class PDGravity(ControllerBase):
    """PD plus gravity compensation on the nominal model (Takegaki & Arimoto 1981):

        τ = G0(q) − K_P e − K_D ė,   e = q ⊖ q_d,  ė = q̇ − q̇_d.

    With symmetric positive definite K_P, K_D it makes a set point globally asymptotically stable
    on the nominal plant (Takegaki & Arimoto, Theorem 1: V = ½ q̇ᵀ M q̇ + ½ eᵀ K_P e). For a moving
    reference it has no feed-forward of M q̈_d + C q̇_d, so the tracking error stays bounded but
    does not vanish.

    Parameters
    ----------
    model:
        Nominal RobotModel (or pinocchio.Model).
    Kp:
        Stiffness K_P [N·m/rad] (or [N/m]): scalar, (nv,) or symmetric positive definite (nv, nv).
        Default diag(M0(q_home)) × 100 s⁻² (module docstring: equal bandwidth with CTC), period-limited.
    Kv:
        Damping K_D [N·m·s/rad]: same forms. Default diag(M0(q_home)) × 50 s⁻¹, period-limited.
    dt:
        Control period the default gains are limited for [s] (default 1 ms).
    """

    name = "pd"

    def __init__(self, model, Kp=None, Kv=None, *, dt=1e-3, **unknown):
        check_keywords("PDGravity", PDGravity.__init__, unknown)
        self.robot: RobotModel = as_robot_model(model)
        self.model = self.robot.model
        self.data = self.model.createData()
        n = self.nv = self.model.nv
        if Kp is None or Kv is None:
            kp_d, kv_d = period_limited_gains(self.robot, *self.matched_gains(self.robot), dt)
        self.Kp = as_spd(kp_d if Kp is None else Kp, n, "Kp")
        self.Kv = as_spd(kv_d if Kv is None else Kv, n, "Kv")
        self._last: dict = {}

    @classmethod
    def from_ctc_gains(cls, model, Kp=CTC_KP, Kv=CTC_KV, *, coupled=False, **kwargs) -> PDGravity:
        """Deprecated: use ``make(model, Kp=Kp, Kv=Kv, coupled=coupled)`` (the registry factory ``"pd"``)."""
        warnings.warn("PDGravity.from_ctc_gains is deprecated; use hybridctl.controllers.make('pd', robot, Kp=, Kv=)",
                      DeprecationWarning, stacklevel=2)
        K_P, K_D = cls.matched_gains(model, Kp, Kv, coupled=coupled)
        return cls(model, Kp=K_P, Kv=K_D, **kwargs)

    @staticmethod
    def matched_gains(model, Kp=CTC_KP, Kv=CTC_KV, q=None, *, coupled=False) -> tuple[np.ndarray, np.ndarray]:
        """Torque gains matched to CTC gains Kp [1/s²], Kv [1/s] (scalars) at ``q`` (default q_home).

        ``coupled=False``: (diag(M0(q)) Kp, diag(M0(q)) Kv), each (nv,) (the default gains).
        ``coupled=True``: (M0(q) Kp, M0(q) Kv), each (nv, nv) SPD: at rest at q the linearised
        closed loop is then exactly CTC's ë + Kv ė + Kp e = 0.
        """
        robot = as_robot_model(model)
        kp, kv = positive(Kp, "Kp"), positive(Kv, "Kv")
        if coupled:
            m = robot.model
            q = robot.q_home if q is None else as_vector(q, m.nq, "q")
            M = symmetric_mass_matrix(m, m.createData(), q)
            return M * kp, M * kv
        d = home_inertia_diagonal(robot, q)
        return d * kp, d * kv

    def update(self, t, q, v, q_d, v_d, a_d) -> np.ndarray:
        """τ = G0(q) − K_P e − K_D ė, shape (nv,) [N·m]."""
        e, edot = pin.difference(self.model, q_d, q), v - v_d
        g = pin.computeGeneralizedGravity(self.model, self.data, q).copy()
        fb = -(self.Kp @ e + self.Kv @ edot)
        self._last = {"feedforward": g, "feedback": fb}
        return g + fb

    def parts(self) -> dict:
        """``feedforward`` = G0(q) and ``feedback`` = −K_P e − K_D ė of the last update, each (nv,)."""
        return dict(self._last)

    def describe(self) -> dict:
        """Name and gains, JSON-serialisable."""
        return {"name": self.name, "class": type(self).__name__, "Kp": self.Kp.tolist(), "Kv": self.Kv.tolist(),
                **model_description(self.robot)}


def period_limited_gains(robot, K_P, K_D, dt: float = 1e-3):
    """(K_P, K_D) × f, f ≤ 1 the largest factor with ρ(dt M0(q)⁻¹ K_D) ≤ 1/2 over the joint ranges (module docstring).

    ``K_P``, ``K_D``: (nv,) diagonals [N·m/rad], [N·m·s/rad] (the coupled gains M0 Kp, M0 Kv are not limited).
    """
    robot = as_robot_model(robot)
    qs = sizing.operating_configurations(robot)
    K_D = np.asarray(K_D, dtype=float)
    factor = sizing.period_limited(robot, qs, K_D, positive(dt, "dt"))
    return np.asarray(K_P, dtype=float) * factor, K_D * factor


def make(robot, *, seed: int = 0, Kp=None, Kv=None, KP=None, KD=None, coupled: bool = False, dt=1e-3,
         **unknown) -> PDGravity:
    """Registry factory ``"pd"``: PD + gravity matched to the CTC gains Kp, Kv (scalars, default 100, 50),
    period-limited for the control period ``dt`` (module docstring).

    ``KP``, ``KD``: the torque-unit gains themselves (then Kp, Kv must not be given); ``coupled``: see
    :meth:`PDGravity.matched_gains`. ``seed`` is unused.
    """
    check_keywords("pd", make, unknown)
    exclusive("pd", {"Kp": Kp, "Kv": Kv, "coupled": coupled or None, "KP": KP, "KD": KD},
              ("Kp", "Kv", "coupled"), ("KP", "KD"))
    if KP is not None or KD is not None:
        return PDGravity(robot, Kp=KP, Kv=KD)
    K_P, K_D = PDGravity.matched_gains(robot, CTC_KP if Kp is None else Kp, CTC_KV if Kv is None else Kv,
                                       coupled=coupled)
    return PDGravity(robot, Kp=K_P, Kv=K_D) if coupled else PDGravity(robot, *period_limited_gains(robot, K_P, K_D, dt))


#: The keywords that set what Kp, Kv would otherwise set (a preset's CTC gains are not passed with them).
make.gain_keywords = ("KP", "KD")


#: The terms of its own that ``hybridctl tune`` searches: none (its K_P, K_D are matched to the CTC gains,
#: which ``--tune-gains`` searches for every controller alike).
SEARCH_SPACE: dict = {}

__all__ = ["PDGravity", "make", "period_limited_gains", "SEARCH_SPACE"]
