"""Robot presets as data: one frozen :class:`Preset` per arm, in the mapping ``hc.presets``.

Each preset says, for one robot, everything a run needs: how to load the nominal model (joints to
lock), a realistic default "actual" perturbation (seeded link-mass spread, CoM shifts and a payload
at the end effector of a fraction of the arm's rated payload), a reference trajectory that stays
inside the joint position and velocity limits with margin, CTC gains, the hybrid controller's
parameters, a disturbance, and whether torques are clamped to the URDF effort limits.

A preset is data: it loads its nominal arm (:meth:`Preset.nominal`, the one loader) and nothing else. What a
run derives from it (the perturbed arm, the reference, the torque it needs, the disturbance, the initial state,
the controllers' keywords) is built where the experiment is assembled, :mod:`hybridctl.experiment`
(:meth:`~hybridctl.experiment.Experiment.from_preset`, ``preset_reference``, ...).

>>> import hybridctl as hc
>>> sorted(hc.presets)[:3]
['kinova', 'panda', 'talos_arm']
>>> hc.presets["panda"].robot
'panda'
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Mapping
from functools import lru_cache
from pathlib import Path

import numpy as np

from .errors import ModelNotFoundError, ParameterError, URDFError, in_callers_terms
from .models import build_from_urdf, erd_robot_names, load_model, read_urdf_facts, resolve_source
from .plants.unmodelled import UNMODELLED_KEYS

#: The values of ``Preset.disturbance_kind`` (``hybridctl run --disturbance``).
DISTURBANCES = ("default", "none")


@dataclasses.dataclass(frozen=True)
class Preset:
    """One robot's defaults.

    Attributes
    ----------
    name:
        Preset name (``hc.presets[name]``).
    robot:
        What :func:`~hybridctl.load_model` loads: an example-robot-data name or ``"two_link"``.
    lock_joints:
        Joints locked at the SRDF posture (grippers, fingers).
    ee_frame:
        End-effector frame (payload attachment, end-effector path in the viewer).
    rated_payload:
        The manufacturer's rated payload [kg] (documented source in ``notes``).
    payload_fraction:
        Default payload = payload_fraction × rated_payload [kg], attached at ``ee_frame``.
    mass_spread:
        Default ± relative spread of each link's mass (uniform, seeded).
    com_spread:
        Default CoM shift of each link, uniform in ±com_spread per axis [m] (seeded).
    amplitude:
        Reference amplitude as a fraction of the room to the nearest joint limit (capped at
        ``max_amplitude`` [rad]).
    omega:
        Base angular frequency of the reference [rad/s]; joint j moves at omega·(1 + 0.17 j).
    velocity_margin:
        The reference's peak velocity stays below (1 − velocity_margin) × the velocity limit.
    Kp, Kv:
        CTC gains [1/s², 1/s].
    model_error:
        Relative model error the hybrid compensator is sized for (see HybridController).
    switch:
        Switching function of the hybrid's VSC terms ("sat": boundary layer, default width).
    disturbance_fraction:
        Amplitude of the decaying disturbance τ_d = ±f·N_j·e^{−t} per joint, N_j the torque the
        reference needs on the nominal model at joint j (:func:`hybridctl.experiment.preset_disturbance`).
    terms:
        The hybrid controller's compensator terms (see HybridController).
    torque_limits:
        Clamp τ to the URDF effort limits.
    gravity:
        Gravity magnitude [m/s²] (None: Pinocchio's 9.81).
    T:
        Default horizon [s].
    paper:
        True for the paper's two-link arm (its own reference, perturbation and disturbance).
    notes:
        Free text: sources and choices.
    srdf:
        An SRDF for a URDF-path robot (home posture and, for rotor parameters, armature); "" for none
        (example-robot-data names find their own).
    floating_base:
        ``"error"`` or ``"fix"`` (see :func:`~hybridctl.load_model`).
    disturbance_kind:
        ``"default"`` (the decaying τ_d below, or the paper's for two_link) or ``"none"``.
    fix_inertia:
        Load the model with ``fix_inertia=True`` (see :func:`~hybridctl.load_model`).
    mimic:
        ``"lock"`` (mimic-coupled joints locked) or ``"error"`` (see :func:`~hybridctl.load_model`).
    """

    name: str
    robot: str
    lock_joints: tuple[str, ...] = ()
    ee_frame: str = ""
    rated_payload: float = 0.0
    payload_fraction: float = 0.2
    mass_spread: float = 0.2
    com_spread: float = 0.005
    amplitude: float = 0.4
    max_amplitude: float = 0.5
    omega: float = 0.8
    velocity_margin: float = 0.5
    Kp: float = 100.0
    Kv: float = 50.0
    model_error: float | None = None
    switch: str | None = None
    disturbance_fraction: float = 0.05
    terms: tuple[str, ...] = ("nn", "hinf", "vsc")
    torque_limits: bool = True
    gravity: float | None = None
    T: float = 10.0
    paper: bool = False
    notes: str = ""
    srdf: str = ""
    floating_base: str = "error"
    disturbance_kind: str = "default"
    fix_inertia: bool = False
    mimic: str = "lock"

    # -- the one loader: everything a run derives from the record is built in hybridctl.experiment ------
    def nominal(self, *, load_geometry: bool = False):
        """The nominal RobotModel this record names (cached per preset and geometry flag)."""
        return _nominal(self, load_geometry)

@lru_cache(maxsize=32)
def _nominal(preset: Preset, load_geometry: bool):
    if preset.srdf:
        path = Path(preset.robot)
        return build_from_urdf(path, package_dirs=(str(path.parent),), lock_joints=preset.lock_joints,
                               gravity=preset.gravity, load_geometry=load_geometry,
                               srdf=f"{preset.srdf}#{_srdf_posture(preset.srdf)}",
                               floating_base=preset.floating_base, fix_inertia=preset.fix_inertia,
                               mimic=preset.mimic)
    return load_model(preset.robot, lock_joints=preset.lock_joints, gravity=preset.gravity,
                      load_geometry=load_geometry, floating_base=preset.floating_base, fix_inertia=preset.fix_inertia,
                      mimic=preset.mimic)


_PRESETS = {
    "two_link": Preset(
        name="two_link", robot="two_link", ee_frame="tool", paper=True, torque_limits=False, gravity=9.8,
        notes="The paper's arm (Sect. 4): actual = 2x mass, 1.2x length; its references, tau_d and q0."),
    "ur5": Preset(
        name="ur5", robot="ur5", ee_frame="tool0", rated_payload=5.0,
        notes="Universal Robots UR5: rated payload 5 kg (UR5 datasheet)."),
    "panda": Preset(
        name="panda", robot="panda", lock_joints=("panda_finger_joint1", "panda_finger_joint2"),
        ee_frame="panda_hand", rated_payload=3.0,
        notes="Franka Emika Panda, fingers locked: rated payload 3 kg (Franka datasheet)."),
    "talos_arm": Preset(
        name="talos_arm", robot="talos_arm", lock_joints=("gripper_left_joint",), ee_frame="gripper_left_base_link",
        rated_payload=1.0, payload_fraction=0.2,
        notes="PAL TALOS left arm, gripper locked. The URDF's effort limits are low (3 N·m on joint 5); "
              "a 1 kg rated payload keeps the default run within them."),
    "xarm7": Preset(
        name="xarm7", robot="xarm7", ee_frame="link_eef", rated_payload=3.5,
        notes="UFACTORY xArm 7: rated payload 3.5 kg (datasheet)."),
    "z1": Preset(
        name="z1", robot="z1", lock_joints=("jointGripper",), ee_frame="link06", rated_payload=2.0,
        notes="Unitree Z1, gripper locked: rated payload 2 kg (Z1 Air datasheet, conservative)."),
    "kinova": Preset(
        name="kinova", robot="kinova", ee_frame="j2s6s200_link_6", rated_payload=2.6, velocity_margin=0.6,
        notes="Kinova Jaco 2 (j2s6s200): continuous joints (nq = 9, nv = 6), rated payload 2.6 kg. Its wrist "
              "inertia is strongly coupled (the correlation of M0⁻¹ between joints 4 and 6 is 0.6–0.87 over "
              "joint 5's range); the designed boundary layer is sized on the coupled M0⁻¹ (period-limited), "
              "so the switching terms stay on."),
}


class _Registry(Mapping):
    """Read-only mapping preset name -> Preset; an unknown name lists the valid ones."""

    def __getitem__(self, name: str) -> Preset:
        try:
            return _PRESETS[name]
        except KeyError:
            raise ModelNotFoundError(f"unknown preset {name!r}; valid presets are {sorted(_PRESETS)}") from None

    def __contains__(self, name) -> bool:
        return name in _PRESETS

    def __iter__(self):
        return iter(sorted(_PRESETS))

    def __len__(self) -> int:
        return len(_PRESETS)

    def __repr__(self) -> str:
        return f"presets({sorted(_PRESETS)})"


presets = _Registry()


# -- any robot --------------------------------------------------------------------------------------------
#: Joint names that belong to a gripper or a hand (``--lock-grippers``), matched case-insensitively.
GRIPPER_PATTERN = re.compile(r"finger|gripper|hand|thumb|index|middle|ring|pinky|little|palm|knuckle|claw|jaw"
                             r"|_tip|eef_joint", re.IGNORECASE)
_MOVABLE = ("revolute", "continuous", "prismatic")


def _urdf_facts(robot: str, urdf: str | None = None):
    """(URDF path, SRDF path or "", joint facts) of an example-robot-data name or a URDF path."""
    src = resolve_source(urdf or robot)
    return src.urdf, src.srdf.partition("#")[0], read_urdf_facts(src.urdf).joints


#: Names of an SRDF posture to take as home, in order of preference (else the first one).
POSTURES = ("default", "neutral", "home", "half_sitting", "standing", "ready", "zero")


def _srdf_posture(srdf: str) -> str:
    """The SRDF ``<group_state>`` to use as home (:data:`POSTURES`), "" when there is none."""
    from .models import read_srdf

    try:
        names = [g.get("name") for g in read_srdf(srdf).iterfind("group_state")]  # bounded, a regular file only
    except (ModelNotFoundError, URDFError) as exc:
        raise type(exc)(f"{in_callers_terms('srdf', '--srdf')} {srdf!r} is not a readable SRDF file: "
                        f"{str(exc).split(': ', 1)[-1]}") from None
    return next((p for p in POSTURES if p in names), names[0] if names else "")


def _srdf_group_joints(srdf: str) -> set[str]:
    """Joints of the SRDF groups whose name looks like a gripper or hand (``<group name="...hand..."``)."""
    if not srdf or not Path(srdf).is_file():
        return set()
    from .models import read_srdf

    try:
        root = read_srdf(srdf)
    except (ModelNotFoundError, URDFError):
        return set()
    return {j.get("name") for g in root.iterfind("group") if GRIPPER_PATTERN.search(g.get("name", ""))
            for j in g.iterfind("joint") if j.get("name")}


def gripper_joints(robot: str, *, urdf: str | None = None, srdf: str | None = None) -> tuple[str, ...]:
    """The movable joints of a gripper or hand: mimic joints and the joints they mimic, names matching
    :data:`GRIPPER_PATTERN`, the joints of gripper/hand groups of the SRDF, and every movable joint
    below any of those. ``robot``: an example-robot-data name, or a URDF path (then ``urdf`` is unused)."""
    path, own_srdf, joints = _urdf_facts(robot, urdf)
    movable = [j for j in joints if j.type in _MOVABLE]
    hit = {j.name for j in movable if j.mimic is not None or GRIPPER_PATTERN.search(j.name)}
    hit |= {j.mimic for j in movable if j.mimic is not None}
    hit |= _srdf_group_joints(srdf if srdf is not None else own_srdf)
    below = {j.child for j in joints if j.name in hit}
    grew = True
    while grew:  # the subtree under a gripper joint is part of the gripper
        grew = False
        for j in joints:
            if j.parent in below and j.child not in below:
                below.add(j.child)
                grew = True
            if j.parent in below and j.type in _MOVABLE and j.name not in hit:
                hit.add(j.name)
                grew = True
    return tuple(j.name for j in movable if j.name in hit)


def arm_chains(robot: str, *, urdf: str | None = None, exclude=()) -> list[tuple[str, ...]]:
    """Serial chains of movable joints from the root to each leaf, gripper joints and ``exclude`` left out,
    longest first (ties in URDF order), duplicates and chains contained in another removed."""
    path, _, joints = _urdf_facts(robot, urdf)
    skip = set(exclude)
    by_child = {j.child: j for j in joints}
    parents = {j.parent for j in joints}
    chains = []
    for leaf in [j.child for j in joints if j.child not in parents]:
        chain, link = [], leaf
        while link in by_child:
            j = by_child[link]
            if j.type in _MOVABLE and j.name not in skip:
                chain.append(j.name)
            link = j.parent
        if chain:
            chains.append(tuple(reversed(chain)))
    out: list[tuple[str, ...]] = []
    for c in sorted(dict.fromkeys(chains), key=len, reverse=True):
        if not any(set(c) <= set(o) for o in out):
            out.append(c)
    return out


def generic_preset(robot: str, *, srdf: str | None = None, lock_joints=(), lock_grippers: bool = False,
                   chain: tuple[str, ...] | None = None, gravity=None, floating_base: str = "error",
                   fix_inertia: bool = False, mimic: str = "lock") -> Preset:
    """A :class:`Preset` for any example-robot-data name or URDF path, derived from the model alone.

    Generic defaults: the joints in ``lock_joints`` (plus, with ``lock_grippers``, :func:`gripper_joints`
    unless they are every movable joint: a finger or a hand is then the robot itself;
    with ``chain``, every movable joint not in it) locked at the home posture (SRDF, else neutral); the
    default perturbation (±20 % link masses, ±5 mm CoM, no payload: the rated payload is unknown); the
    sum-of-sines reference inside the position and velocity limits; CTC gains 100, 50; the controllers'
    own default rules (nothing tuned per robot); the decaying disturbance of 5 % of the torque scale; torques
    clamped to the effort limits. ``ee_frame`` is the last frame of the model.
    """
    is_path = Path(str(robot)).suffix.lower() in (".urdf", ".xml") or "/" in str(robot)
    locked = list(lock_joints)
    if lock_grippers:
        grippers = gripper_joints(robot, srdf=srdf)
        _, _, joints = _urdf_facts(robot)
        if any(j.type in _MOVABLE and j.name not in grippers for j in joints):  # a hand alone is not locked away
            locked += [j for j in grippers if j not in locked]
    if chain is not None:
        _, _, joints = _urdf_facts(robot)
        locked += [j.name for j in joints if j.type in _MOVABLE and j.name not in chain and j.name not in locked]
    name = Path(str(robot)).stem if is_path else str(robot)
    target = str(Path(str(robot)).resolve()) if is_path else str(robot)
    preset = Preset(name=name, robot=target, lock_joints=tuple(locked), rated_payload=0.0, gravity=gravity,
                    srdf=str(Path(srdf).resolve()) if srdf else "", floating_base=floating_base,
                    fix_inertia=bool(fix_inertia), mimic=mimic, notes=f"generic preset derived from {target}")
    nominal = preset.nominal()
    return dataclasses.replace(preset, ee_frame=nominal.model.frames[len(nominal.model.frames) - 1].name)


def _check_known(robot: str) -> None:
    """ModelNotFoundError for a name that is neither a preset, a file, nor an example-robot-data robot."""
    text = str(robot)
    if Path(text).suffix.lower() in (".urdf", ".xml") or "/" in text or Path(text).exists():
        return  # a path: load_model reports a missing file itself
    if text not in erd_robot_names():
        raise ModelNotFoundError(f"unknown robot {text!r}: valid presets are {sorted(_PRESETS)}, and any "
                                 f"example-robot-data name: {', '.join(erd_robot_names())}")


def preset_for(robot: str, **options) -> Preset:
    """``hc.presets[robot]`` where a preset exists (``options`` then may only change gravity, the
    disturbance and the locked joints), else :func:`generic_preset` (``robot``: any example-robot-data name
    or a URDF path)."""
    disturbance = options.pop("disturbance", None)
    if robot in _PRESETS and not any(options.get(k) for k in ("srdf", "chain", "floating_base")):
        p = _PRESETS[robot]
        extra = list(options.get("lock_joints", ()))
        if options.get("lock_grippers"):
            extra += gripper_joints(p.robot) if p.robot != "two_link" else []
        locked = tuple(dict.fromkeys([*p.lock_joints, *extra]))
        changes = {} if locked == p.lock_joints else {"lock_joints": locked}
        if options.get("gravity") is not None:
            changes["gravity"] = options["gravity"]
        if options.get("fix_inertia"):
            changes["fix_inertia"] = True
        if options.get("mimic") not in (None, p.mimic):
            changes["mimic"] = options["mimic"]
    else:
        _check_known(robot)
        options = {k: v for k, v in options.items() if v is not None}
        p = generic_preset(robot, **options)
        changes = {}
    if disturbance is not None:
        changes["disturbance_kind"] = disturbance
    return dataclasses.replace(p, **changes) if changes else p


@lru_cache(maxsize=16)
def _generic(name: str) -> Preset:
    return generic_preset(name)


def resolve(robot: str, **options) -> Preset:
    """The preset of a robot: ``hc.presets[robot]`` where one exists, else the :func:`generic_preset` of the
    example-robot-data robot ``robot`` with its defaults (built once per process); with model ``options``
    (``srdf``, ``lock_joints``, ``lock_grippers``, ``gravity``, ``floating_base``), or a URDF path,
    :func:`preset_for` ``(robot, **options)``. What ``hybridctl sweep``, ``tune`` and ``certify`` use at their door.

    Raises
    ------
    ModelNotFoundError
        ``robot`` is neither a preset, an example-robot-data name (the message lists both) nor a URDF file.
    """
    text = str(robot)
    if any(v not in (None, False, (), [], "") for v in options.values()) or _is_path(text):
        return preset_for(text, **options)
    if text in _PRESETS:
        return _PRESETS[text]
    _check_known(text)
    return _generic(text)


def _is_path(text: str) -> bool:
    return Path(text).suffix.lower() in (".urdf", ".xml") or "/" in text


def model_source(preset: Preset) -> tuple[str, dict]:
    """``(robot, options)`` such that :func:`resolve` ``(robot, **options)`` rebuilds ``preset``: its name and
    ``{}`` for a preset as :func:`resolve` gives it by name, else its robot (name or URDF path) and the model
    options that differ from the defaults (``lock_joints``, ``gravity``, ``srdf``, ``floating_base``). What a
    campaign records to name its robot (and to say how to resume it)."""
    if preset.name in _PRESETS and _PRESETS[preset.name] == preset:
        return preset.name, {}
    if preset.name == preset.robot and not _is_path(preset.robot) and preset.name not in _PRESETS \
            and _generic(preset.name) == preset:  # (built once per process: a sweep's door built it already)
        return preset.name, {}
    options: dict = {}
    if preset.lock_joints:
        options["lock_joints"] = list(preset.lock_joints)
    if preset.gravity is not None:
        options["gravity"] = preset.gravity
    if preset.srdf:
        options["srdf"] = preset.srdf
    if preset.floating_base not in (None, "error"):
        options["floating_base"] = preset.floating_base
    if preset.fix_inertia:
        options["fix_inertia"] = True
    if preset.mimic != "lock":
        options["mimic"] = preset.mimic
    return preset.robot, options


# -- realistic values per preset ------------------------------------------------------------------------
# Gaz, Cognetti, Oliva, Robuffo Giordano, De Luca, "Dynamic identification of the Franka Emika Panda
# robot with retrieval of feasible parameters using penalty-based optimization", IEEE RA-L 4(4), 2019:
# joint friction τ_f = φ1 / (1 + exp(−φ2 (q̇ + φ3))) − φ1 / (1 + exp(−φ2 φ3)). Up to the small offset φ3
# this is (φ1 / 2) tanh(φ2 q̇ / 2): Coulomb level F_c = φ1 / 2 reached over v_s = 2 / φ2 ≈ 0.1–0.4 rad/s.
_GAZ_PHI1 = (0.54615, 0.87224, 0.64068, 1.2794, 0.83904, 0.30301, 0.56489)
_GAZ_PHI2 = (5.1181, 9.0657, 10.136, 5.5903, 8.3469, 17.133, 10.336)

#: Assumed coefficients where no identified value is used, relative to a joint's URDF effort limit
#: τ_max: Coulomb 2 % τ_max [N·m], viscous 0.5 % τ_max per rad/s, armature 1e-3 τ_max kg·m² per N·m
#: (a rotor of ~1e-5 kg·m² per N·m of joint torque behind a ~100:1 gear: 1e-5 · 100² = 0.1 kg·m²
#: for a 100 N·m joint, the order MuJoCo Menagerie gives the UR5e's joints, armature = 0.1).
_RULE = {"friction": 0.02, "damping": 0.005, "armature": 1e-3}

_SOURCES = {
    "two_link": "illustrative (the paper gives none): damping 0.5 N·m·s/rad, armature 0.01 kg·m², "
                "Coulomb friction 1 N·m per joint, about 1 % of the arm's torques.",
    "panda": "Coulomb friction F_c = φ1/2 identified by Gaz et al., IEEE RA-L 4(4) 2019 (their sigmoid "
             "model: F_c = 0.27, 0.44, 0.32, 0.64, 0.42, 0.15, 0.28 N·m); no viscous term beyond that "
             "model (damping 0); armature assumed by the rotor rule (1e-3 kg·m² per N·m of effort limit).",
}
_RULE_SOURCE = ("assumed, not identified: Coulomb 2 % of the URDF effort limit, viscous damping 0.5 % of it "
                "per rad/s, armature 1e-3 kg·m² per N·m of it (reflected rotor inertia of a ~100:1 gear; "
                "MuJoCo Menagerie's UR5e uses armature 0.1).")


def unmodelled_source(robot_name: str) -> str:
    """Where :func:`unmodelled_defaults` ``(robot_name)`` comes from (citation or the assumption used)."""
    return _SOURCES.get(robot_name, _RULE_SOURCE)


def unmodelled_defaults(robot) -> dict:
    """Realistic unmodelled joint dynamics for ``robot`` (a :class:`Preset`, or a preset or example-robot-data
    name): a spec for ``unmodelled=``.

    * ``panda``: Coulomb friction identified by Gaz et al. (2019), "Dynamic identification of the
      Franka Emika Panda robot with retrieval of feasible parameters using penalty-based optimization",
      IEEE RA-L 4(4): F_c = φ1 / 2 of their sigmoid friction model; damping 0 (their model has none
      beyond the sigmoid's slope); armature by the rotor rule below.
    * ``two_link``: illustrative, the paper gives none (damping 0.5, armature 0.01, friction 1.0).
    * every other preset (ur5, kinova, talos_arm, xarm7, z1): *assumed*, scaled from each joint's URDF
      effort limit τ_max: Coulomb friction 2 % τ_max, viscous damping 0.5 % τ_max per rad/s,
      armature 1e-3 τ_max kg·m² per N·m (reflected rotor inertia of a ~100:1 gear; MuJoCo Menagerie's
      UR5e has armature 0.1 on every joint, the UR5 rule gives 0.15 / 0.028).

    Parameters
    ----------
    robot:
        A :class:`Preset`, a preset name (``hc.presets``) or an example-robot-data name (its generic preset).

    Returns
    -------
    dict
        ``{"damping": [...], "armature": [...], "friction": [...]}``, one float per joint (SI units).
        :func:`unmodelled_source` says where the numbers come from.
    """
    preset = robot if isinstance(robot, Preset) else resolve(robot)
    robot_name = preset.name
    robot = preset.nominal()
    nv = robot.nv
    if robot_name == "two_link":
        return {"damping": [0.5] * nv, "armature": [0.01] * nv, "friction": [1.0] * nv}
    effort = robot.effort_limit
    if not np.all(np.isfinite(effort)):
        raise ParameterError(f"robot {robot_name!r} has no effort limit on every joint ({effort.tolist()}); "
                             "its unmodelled defaults cannot be scaled from them")
    out = {k: (_RULE[k] * effort).tolist() for k in UNMODELLED_KEYS}
    if robot_name == "panda":
        out["friction"] = [0.5 * p for p in _GAZ_PHI1]
        out["damping"] = [0.0] * nv
    return out


__all__ = ["Preset", "presets", "generic_preset", "preset_for", "resolve", "model_source", "gripper_joints",
           "arm_chains",
           "GRIPPER_PATTERN", "DISTURBANCES", "unmodelled_defaults", "unmodelled_source"]
