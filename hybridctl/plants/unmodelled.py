"""Unmodelled joint dynamics of the actual arm: viscous damping, rotor inertia (armature), Coulomb friction.

The paper's case for the hybrid law (11), (15) is robustness to the "unmodeled dynamics" that the
computed torque (8) of the nominal model M0, C0, G0 of Eq. (7) ignores. A real arm's joint adds to the
rigid-body dynamics of Eq. (5)

    (M(q) + diag(J_a)) q̈ + C(q, q̇) q̇ + G(q) = τ + τ_d(t) − b ⊙ q̇ − F_c ⊙ sgn(q̇),

with J_a the armature (rotor inertia reflected through the gear, kg·m²), b the viscous damping
(N·m·s/rad) and F_c the Coulomb friction (N·m), all per joint. Only the actual plant
sees them (``unmodelled=`` of :class:`~hybridctl.plants.PinocchioPlant` and
:class:`~hybridctl.plants.MujocoPlant`); the nominal model, and so every controller, never does.

A URDF may carry b and F_c itself: ``<dynamics damping="b" friction="F_c"/>`` on a joint (no armature:
URDF has none). Pinocchio's parser reads them into ``model.damping`` and ``model.friction``, per
velocity coordinate of the joints the model keeps (a locked joint's are gone with it); the rigid-body
model ignores them, as does every controller. ``unmodelled="urdf"`` (CLI ``--unmodelled urdf``) gives the
plant the file's values, and explicit ones win over them (``"urdf,armature=0.01"``,
``{"urdf": True, "damping": 0.5}``); :func:`hybridctl.load_model` says in one line when a file has them.

Damping and armature are exact on both plants (Pinocchio's ``aba`` and ``crba`` add ``model.armature``
to the joint-space inertia's diagonal; MuJoCo has ``dof_damping`` and ``dof_armature``), and the two
plants agree on them to integration accuracy. Coulomb friction is not smooth: MuJoCo treats it as a
soft constraint (``frictionloss``, force bounded by F_c, solved with the other constraints), while the
Pinocchio plant uses the smooth law

    τ_f = −F_c tanh(q̇ / v_s)                                    (regularisation velocity v_s),

which is a viscous damper of slope F_c / v_s below |q̇| ≈ v_s and within 1 − tanh(3) = 0.5 % of
F_c sgn(q̇) above 3 v_s. The two models differ near velocity reversals; the gap is measured in
``tests/test_unmodelled.py`` and ``benchmarks/bench_plants.py`` and reported, not hidden. Note the
stiffness: RK4 on F_c / v_s needs h F_c / (v_s J) ≲ 2.8 for a joint of effective inertia J, so small
v_s needs ``substeps``: the Pinocchio plant picks them from that criterion when a run starts, and refuses
too few given (:mod:`hybridctl.plants.pinocchio`).

Realistic values per robot, with their sources, are robot data: :func:`hybridctl.robots.unmodelled_defaults`
and :func:`hybridctl.robots.unmodelled_source`. This module takes values, never robot names.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .._validate import reject_unknown
from ..errors import ParameterError, ShapeError

#: Keys of an unmodelled-dynamics spec, with their SI units.
UNMODELLED_KEYS = {"damping": "N·m·s/rad", "armature": "kg·m²", "friction": "N·m"}

#: The spec key (and CLI word) that takes the URDF's own ``<dynamics damping friction>`` of each joint.
URDF_KEY = "urdf"

#: Default regularisation velocity v_s [rad/s] of the Pinocchio plant's smooth Coulomb friction.
FRICTION_VELOCITY = 0.01


@dataclasses.dataclass(frozen=True)
class Unmodelled:
    """Validated unmodelled dynamics: ``damping``, ``armature``, ``friction``, each an (nv,) array >= 0."""

    damping: np.ndarray
    armature: np.ndarray
    friction: np.ndarray

    def as_dict(self) -> dict:
        """JSON-serialisable form (lists), as recorded in a plant's ``describe()``."""
        return {k: getattr(self, k).tolist() for k in UNMODELLED_KEYS}

    @property
    def any(self) -> bool:
        """True when any coefficient is non-zero."""
        return bool(np.any(self.damping) or np.any(self.armature) or np.any(self.friction))


def _coefficient(value, key: str, dof_names) -> np.ndarray:
    nv = len(dof_names)
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(f"unmodelled {key!r} must be a number or {nv} numbers [{UNMODELLED_KEYS[key]}], "
                             f"got {value!r}") from None
    if arr.ndim == 0:
        arr = np.full(nv, float(arr))
    if arr.shape != (nv,):
        raise ShapeError(f"unmodelled {key!r} has shape {arr.shape}, expected a scalar or ({nv},) "
                         f"(one per joint: {list(dof_names)})")
    bad = ~(np.isfinite(arr) & (arr >= 0))
    if bad.any():
        j = int(np.argmax(bad))
        raise ParameterError(f"unmodelled {key!r} must be finite and >= 0 [{UNMODELLED_KEYS[key]}], got "
                             f"{float(arr[j])!r} for joint {dof_names[j]!r}")
    return arr


def _file_values(joint_dynamics, dof_names) -> dict:
    """The URDF's damping and friction per velocity coordinate, checked (finite, >= 0)."""
    if joint_dynamics is None:
        raise ParameterError(f"unmodelled {URDF_KEY!r} takes the joint dynamics of the model's URDF, and this "
                             "plant was given none (a model built in code?); give the values instead")
    out = {}
    for key in ("damping", "friction"):
        arr = np.asarray(joint_dynamics[key], dtype=float).reshape(-1)
        bad = ~(np.isfinite(arr) & (arr >= 0)) if arr.shape == (len(dof_names),) else None
        if bad is None:
            raise ShapeError(f"the URDF's joint {key} has {arr.size} values, the arm {len(dof_names)} joints")
        if bad.any():
            j = int(np.argmax(bad))
            raise ParameterError(f"the URDF's <dynamics {key}> of joint {dof_names[j]!r} is {float(arr[j])!r}; "
                                 f"unmodelled {URDF_KEY!r} needs finite values >= 0 [{UNMODELLED_KEYS[key]}]: "
                                 "give the values instead")
        out[key] = arr.copy()
    return out


def unmodelled_spec(spec, dof_names, joint_dynamics=None) -> Unmodelled | None:
    """Validate ``spec`` for an arm with joints ``dof_names``: None, a dict or an :class:`Unmodelled`.

    Parameters
    ----------
    spec:
        None (no unmodelled dynamics), a mapping with keys among ``damping`` [N·m·s/rad], ``armature``
        [kg·m²] and ``friction`` [N·m], each a scalar (every joint) or one value per joint, or the
        CLI text form ``"damping=0.5,armature=0.01,friction=1.0"`` (see :func:`parse_unmodelled`).
        The key ``"urdf"`` (true), or the text ``"urdf"``, starts from the URDF's own damping and friction
        (``joint_dynamics``); the other keys given win over them.
    dof_names:
        One name per velocity coordinate (``RobotModel.dof_names``), for sizes and messages.
    joint_dynamics:
        The URDF's ``{"damping": (nv,), "friction": (nv,)}`` (``RobotModel.joint_dynamics``), for ``"urdf"``.

    Returns
    -------
    Unmodelled or None
        None when ``spec`` is None or empty.

    Raises
    ------
    UnknownKeywordError
        A key other than damping, armature, friction.
    ParameterError, ShapeError
        A negative or non-finite value, or the wrong number of values.
    """
    if spec is None:
        return None
    if isinstance(spec, Unmodelled):
        spec = spec.as_dict()
    if isinstance(spec, str):
        spec = parse_unmodelled(spec)
    if not hasattr(spec, "keys"):
        raise ParameterError(f"unmodelled must be a dict with keys {sorted(UNMODELLED_KEYS)}, or None; "
                             f"got {type(spec).__name__} {spec!r}")
    reject_unknown("unmodelled", set(spec) - set(UNMODELLED_KEYS) - {URDF_KEY}, [*UNMODELLED_KEYS, URDF_KEY])
    dof_names = list(dof_names)
    base = {k: 0.0 for k in UNMODELLED_KEYS}
    from_file = spec.get(URDF_KEY, False)
    if from_file not in (True, False):
        raise ParameterError(f"unmodelled {URDF_KEY!r} must be True or False, got {from_file!r}")
    if from_file:
        base.update(_file_values(joint_dynamics, dof_names))
    elif not set(spec) - {URDF_KEY}:
        return None
    vals = {k: _coefficient(spec.get(k, base[k]), k, dof_names) for k in UNMODELLED_KEYS}
    return Unmodelled(**vals)


def parse_unmodelled(text: str) -> dict:
    """Parse the CLI form ``damping=0.5,armature=0.01,friction=1.0`` into a spec dict.

    A value is one number (every joint) or per-joint numbers separated by ``:``
    (``friction=0.27:0.44:0.32``). The word ``urdf`` (``"urdf,armature=0.01"``) gives ``{"urdf": True}``:
    the URDF's own damping and friction, under the values given. Keys are checked by :func:`unmodelled_spec`
    (an unknown key is an error there, with the valid keys listed); an empty string gives ``{}``.

    Raises
    ------
    ParameterError
        An item without ``=``, a repeated key, or a value that is not a number.
    """
    out: dict = {}
    for item in (s.strip() for s in str(text).split(",")):
        if not item:
            continue
        key, eq, value = item.partition("=")
        key = key.strip()
        if key == URDF_KEY and not eq:
            if key in out:
                raise ParameterError(f"unmodelled: {URDF_KEY!r} given twice in {text!r}")
            out[key] = True
            continue
        if not eq or not key:
            raise ParameterError(f"unmodelled: {item!r} is not KEY=VALUE (e.g. 'damping=0.5,friction=1.0'; "
                                 f"keys {sorted(UNMODELLED_KEYS)})")
        if key in out:
            raise ParameterError(f"unmodelled: key {key!r} given twice in {text!r}")
        try:
            nums = [float(x) for x in value.split(":")]
        except ValueError:
            raise ParameterError(f"unmodelled: {key}={value!r} is not a number (or numbers separated by ':')") \
                from None
        out[key] = nums[0] if len(nums) == 1 else nums
    reject_unknown("unmodelled", set(out) - set(UNMODELLED_KEYS) - {URDF_KEY}, [*UNMODELLED_KEYS, URDF_KEY])
    return out


def smooth_friction(v: np.ndarray, friction: np.ndarray, velocity: float) -> np.ndarray:
    """The Pinocchio plant's Coulomb friction torque ``−F_c tanh(v / v_s)`` [N·m], shape of ``v``."""
    return -friction * np.tanh(v / velocity)


__all__ = ["UNMODELLED_KEYS", "URDF_KEY", "FRICTION_VELOCITY", "Unmodelled", "unmodelled_spec", "parse_unmodelled",
           "smooth_friction"]
