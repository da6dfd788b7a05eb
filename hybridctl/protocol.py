"""The controller protocol every controller in hybridctl implements.

A controller is an object with

``reset()``
    Restore the initial internal state (e.g. the network weights W(0)).
``update(t, q, v, q_d, v_d, a_d) -> tau``
    Called once per control period with the measured state and the reference;
    returns the joint torque, shape (nv,) [N·m]. May update internal state
    (an adaptive law integrated at the control rate).
``parts() -> dict[str, ndarray | float]`` (optional)
    Named parts of the last torque (e.g. ``tau0``, ``u_n``, ``u_h``, ``u_s``,
    ``u_w``, each shape (nv,)) and scalar signals (e.g. ``W_norm``), logged by
    the simulator.

Shapes: ``q``, ``q_d`` (nq,); ``v``, ``v_d``, ``a_d`` (nv,).

A plant (:class:`Plant`) is the actual arm the controller drives: it holds the
state, clamps the torque to what the arm can give, advances one control period
with the torque held, and says when its state has diverged.
:class:`hybridctl.plants.PinocchioPlant` is the reference implementation.

A controller factory (:class:`ControllerFactory`, the values of
``hybridctl.controllers.REGISTRY``) builds one from a nominal model and keywords:
``factory(robot, *, seed, **params) -> Controller``, where ``params`` are the CTC gains
``Kp``, ``Kv`` the controller is matched to and every parameter of its own; an unknown
keyword is an UnknownKeywordError, two keywords that set the same thing a ParameterError.
The controller's ``name`` is its registry key.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:
    from .models import RobotModel


@runtime_checkable
class Controller(Protocol):
    """Structural type of a controller (see the module docstring)."""

    def reset(self) -> None: ...

    def update(self, t: float, q: np.ndarray, v: np.ndarray, q_d: np.ndarray, v_d: np.ndarray,
               a_d: np.ndarray) -> np.ndarray: ...


@runtime_checkable
class Plant(Protocol):
    """Structural type of a plant, as :func:`~hybridctl.simulate` uses it.

    Attributes ``robot`` (the actual :class:`~hybridctl.models.RobotModel`: joint names, nq, nv),
    ``q`` (nq,) and ``v`` (nv,) (the current state).
    """

    def reset(self, q0: np.ndarray, v0: np.ndarray) -> None:
        """Put the plant at (q0, v0) and clear its counters."""

    def limit(self, tau_cmd: np.ndarray) -> np.ndarray:
        """The torque that reaches the arm (clamped, and counted, where the arm has limits)."""

    def step(self, tau: np.ndarray, t: float, dt: float, disturbance=None) -> np.ndarray:
        """Advance over [t, t + dt] with ``tau`` held and ``disturbance(t)`` added; return τ_d(t)."""

    def diverged(self) -> bool:
        """True when the state is non-finite or out of its bounds."""

    def divergence(self) -> dict:
        """Where it diverged: at least ``joint`` (name), ``index`` and ``velocity``."""

    def saturation(self, periods: int) -> dict:
        """``count``, ``max_excess``, ``limits`` and ``fraction`` (nv,) of the torque clamping."""

    def describe(self) -> dict:
        """JSON-serialisable description, recorded in results."""


class ControllerFactory(Protocol):
    """Structural type of a registry factory (see the module docstring)."""

    def __call__(self, robot: RobotModel, *, seed: int, **params: Any) -> Controller: ...


class ControllerBase:
    """Convenience base class: no internal state, no named parts."""

    name = "controller"

    def reset(self) -> None:
        """Nothing to reset."""

    def parts(self) -> dict:
        """No named parts."""
        return {}

    def describe(self) -> dict:
        """JSON-serialisable description (recorded in results)."""
        return {"name": self.name, "class": type(self).__name__}


__all__ = ["Controller", "ControllerFactory", "ControllerBase", "Plant"]
