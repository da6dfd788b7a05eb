"""Plants: the actual arm a controller drives, one class per simulator, chosen by name.

=============  ================================================================================
``pinocchio``  :class:`PinocchioPlant`: RK4 on ``pinocchio.aba`` / ``integrate``, zero-order hold
``mujoco``     :class:`MujocoPlant`: MuJoCo's RK4 on an MJCF built from the actual URDF (extra
               ``hybridctl[mujoco]``)
=============  ================================================================================

Both take ``unmodelled={"damping": ..., "armature": ..., "friction": ...}``: joint dynamics of the
actual arm that the nominal model never sees (:mod:`hybridctl.plants.unmodelled`); ``unmodelled="urdf"``
takes the URDF's own ``<dynamics damping friction>``.

Every plant implements :class:`hybridctl.protocol.Plant` (``reset``, ``limit``, ``step``,
``diverged``, ``divergence``, ``saturation``, ``describe``); :func:`~hybridctl.simulate` takes any
of them, or a model, which it steps with a PinocchioPlant. :func:`make` builds one by name, so the
CLI and campaigns can offer ``--plant NAME``. A new simulator is one module here plus one
``REGISTRY`` entry: a factory ``(actual, **options) -> Plant``.
"""

from __future__ import annotations

from ..errors import ParameterError
from ._base import PlantBase, torque_limits_of
from .measurement import MeasurementModel
from .mujoco import MujocoPlant
from .pinocchio import PinocchioPlant
from .unmodelled import Unmodelled, parse_unmodelled, unmodelled_spec

#: name -> factory ``(actual, **options) -> Plant``
REGISTRY = {"pinocchio": PinocchioPlant, "mujoco": MujocoPlant}


#: The options every plant takes, set on the plant (never on ``simulate``).
PLANT_OPTIONS = ("substeps", "torque_limits", "max_velocity")


def as_plant(actual):
    """``actual`` as a plant: a :class:`~hybridctl.protocol.Plant` as it is, a model in a :class:`PinocchioPlant`
    with its defaults (the convenience behind ``simulate(model, ...)``)."""
    from ..models import RobotModel
    from ..protocol import Plant

    if isinstance(actual, Plant) and not isinstance(actual, RobotModel):
        return actual
    return PinocchioPlant(actual)


def reject_plant_options(caller: str, unknown: dict) -> None:
    """ParameterError for plant options given to ``caller`` (they belong on the plant), UnknownKeywordError for
    any other keyword."""
    from .._validate import reject_unknown

    misplaced = [k for k in PLANT_OPTIONS if k in unknown]
    if misplaced:
        raise ParameterError(f"{caller}(): {', '.join(misplaced)} configure the plant: set them on it, e.g. "
                             f"{caller}(hc.PinocchioPlant(actual, {misplaced[0]}=...), ...) or "
                             f"Experiment.make_plant({misplaced[0]}=...)")
    if unknown:
        reject_unknown(f"{caller}()", set(unknown), ())


def make(name: str, actual, **options):
    """The plant ``name`` of :data:`REGISTRY` for the ``actual`` robot, with its ``options``."""
    try:
        factory = REGISTRY[name]
    except KeyError:
        raise ParameterError(f"unknown plant {name!r}; valid plants are {sorted(REGISTRY)}") from None
    return factory(actual, **options)


__all__ = ["REGISTRY", "make", "as_plant", "reject_plant_options", "PLANT_OPTIONS", "PlantBase", "PinocchioPlant",
           "MujocoPlant", "MeasurementModel", "torque_limits_of", "Unmodelled", "unmodelled_spec", "parse_unmodelled"]
