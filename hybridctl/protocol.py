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


__all__ = ["Controller", "ControllerFactory", "ControllerBase"]
