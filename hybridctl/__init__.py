"""hybridctl — robust hybrid tracking control of n-link arms on Pinocchio.

Implements Peng, Wang & Wang, "Neural network based robust hybrid control for
robotic system: an H∞ approach": computed torque on a nominal model (8), plus a
neural-network compensator with a projection learning law (1)–(4), (19),
sliding-mode terms (22)–(23) and an H∞ term (21) whose matrix P solves the
matrix inequality (17).

>>> import hybridctl as hc
>>> nominal = hc.load_model("two_link")
>>> nominal.nv
2
"""

from . import disturbances, plants, trajectories  # noqa: E402
from ._version import __version__
from .controllers import ComputedTorque  # noqa: E402
from .errors import *  # noqa: E402,F403
from .errors import __all__ as _errors_all  # noqa: E402
from .models import RobotModel, load_model  # noqa: E402
from .perturb import perturb  # noqa: E402
from .plants import MeasurementModel, MujocoPlant, PinocchioPlant  # noqa: E402
from .presets import presets  # noqa: E402  (the registry; shadows the submodule name on purpose)
from .protocol import Controller, ControllerBase, Plant  # noqa: E402
from .results import SimResult  # noqa: E402
from .simulate import simulate  # noqa: E402

__all__ = [
    "__version__",
    "load_model",
    "RobotModel",
    "perturb",
    "presets",
    "ComputedTorque",
    "Controller",
    "ControllerBase",
    "Plant",
    "PinocchioPlant",
    "MujocoPlant",
    "MeasurementModel",
    "plants",
    "simulate",
    "SimResult",
    "trajectories",
    "disturbances",
    *_errors_all,
]


def __getattr__(name):  # lazy imports: modules being written by other parts of the package
    if name in ("design_hinf", "HinfDesign"):
        from . import design

        return getattr(design, name)
    if name in ("HybridController",):
        from .controllers import HybridController

        return HybridController
    if name in ("network", "robust"):
        import importlib

        return importlib.import_module(f".controllers.{name}", __name__)
    if name in ("viz", "plots", "metrics", "design", "baselines", "campaign", "scenarios",
                "controllers", "runner", "reproduce"):
        import importlib

        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module 'hybridctl' has no attribute {name!r}")
