"""Robot models: the nominal model M0, C0, G0 of Eq. (7) and the actual plant of Eq. (5).

A :class:`RobotModel` bundles a Pinocchio model with what the rest of the
library needs to know about where it came from: the URDF path (so a perturbed
copy can be written, or the model reloaded by another tool), the package
directories that resolve its meshes, the visual and collision geometry (for
meshcat), the joints that were locked, and gravity.

Gravity
-------
Pinocchio's default gravity is 9.81 m/s² along −z. ``load_model(...,
gravity=g)`` sets it: a number is a magnitude along −z, a 3-vector is used as
is. The paper's two-link arm (Sect. 4) uses g = 9.8, so load it with
``load_model("urdf/two_link.urdf", gravity=9.8)`` (or ``load_model("two_link")``,
which bundles that setting). Perturbed models inherit the nominal's gravity.

Validation
----------
:func:`load_model` checks the physics when it loads (see its Notes): masses and
inertias of moving links, joint axes, floating / planar / mimic joints, and that
M(q) of Eq. (5) is not singular at the home posture, so that a model that loads
is one the controller of Eq. (11) can run. Every error names the link or joint.
"""

from __future__ import annotations

import collections
import dataclasses
import re
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from .errors import (
    InertiaError,
    ModelNotFoundError,
    ModelWarning,
    ParameterError,
    ShapeError,
    SingularMassMatrixError,
    UnsupportedJointError,
    URDFError,
    in_callers_terms,
)

#: Robots bundled with hybridctl (URDFs in the ``urdf/`` folder), with their default gravity [m/s²].
BUNDLED = {"two_link": ("two_link.urdf", 9.8)}

#: Accepted values of ``load_model(..., floating_base=...)``.
FLOATING_BASE = ("error", "fix")


def bundled_urdf_dir() -> Path:
    """Folder holding hybridctl's own URDFs (``urdf/`` in a checkout, ``hybridctl/urdf`` in a wheel)."""
    here = Path(__file__).resolve().parent
    for candidate in (here / "urdf", here.parent / "urdf"):
        if (candidate / "two_link.urdf").is_file():
            return candidate
    raise ModelNotFoundError(f"hybridctl's bundled URDF folder is missing (looked in {here / 'urdf'})")


@dataclasses.dataclass(eq=False)
class RobotModel:
    """A Pinocchio model and where it came from.

    Attributes
    ----------
    model:
        The Pinocchio model (joints possibly locked), with gravity set.
    name:
        A short name: the example-robot-data name, or the URDF file stem.
    urdf_path:
        Absolute path of the URDF the model was built from (for a perturbed
        model, the URDF that :func:`hybridctl.perturb` wrote), or ``None`` for a
        model built in code.
    package_dirs:
        Folders that resolve ``package://`` mesh paths of ``urdf_path``.
    visual_model, collision_model:
        Pinocchio geometry models (``None`` when not loaded).
    locked_joints:
        Names of the joints that were locked, and ``q_lock`` the full
        configuration (of the unlocked URDF model) they were locked at.
    q_home:
        A reference configuration of shape (nq,): the SRDF's for
        example-robot-data robots, ``pin.neutral`` otherwise.
    source:
        What :func:`load_model` was given (name or path), for the record.
    """

    model: pin.Model
    name: str
    urdf_path: Path | None = None
    package_dirs: tuple[str, ...] = ()
    visual_model: pin.GeometryModel | None = None
    collision_model: pin.GeometryModel | None = None
    locked_joints: tuple[str, ...] = ()
    q_lock: np.ndarray | None = None
    q_home: np.ndarray | None = None
    source: str = ""
    perturbation: dict | None = None

    def __post_init__(self):
        if self.q_home is None:
            self.q_home = pin.neutral(self.model)

    # -- sizes --------------------------------------------------------------------------------------
    @property
    def nq(self) -> int:
        """Configuration size."""
        return self.model.nq

    @property
    def nv(self) -> int:
        """Velocity (and torque) size: the number of degrees of freedom n."""
        return self.model.nv

    @property
    def joint_names(self) -> list[str]:
        """Names of the actuated joints, in model order (the universe joint excluded)."""
        return list(self.model.names)[1:]

    @property
    def dof_names(self) -> list[str]:
        """One name per velocity coordinate (a joint with nv > 1 repeats its name with a suffix)."""
        names = []
        for jid in range(1, self.model.njoints):
            nv = self.model.joints[jid].nv
            jn = self.model.names[jid]
            names += [jn] if nv == 1 else [f"{jn}[{k}]" for k in range(nv)]
        return names

    @property
    def gravity(self) -> np.ndarray:
        """Gravity vector [m/s²], shape (3,)."""
        return np.array(self.model.gravity.linear)

    @property
    def effort_limit(self) -> np.ndarray:
        """Joint effort limits from the URDF [N·m or N], shape (nv,); inf where absent."""
        lim = np.array(self.model.effortLimit, dtype=float)
        return np.where(lim > 0, lim, np.inf)

    @property
    def velocity_limit(self) -> np.ndarray:
        """Joint velocity limits [rad/s or m/s], shape (nv,); inf where absent."""
        lim = np.array(self.model.velocityLimit, dtype=float)
        return np.where(lim > 0, lim, np.inf)

    @property
    def joint_dynamics(self) -> dict:
        """The URDF's own joint dynamics, ``{"damping": (nv,) [N·m·s/rad], "friction": (nv,) [N·m]}``: its
        ``<dynamics damping friction>`` per velocity coordinate (zeros where absent), as Pinocchio's parser reads
        them into ``model.damping`` / ``model.friction``. The rigid-body model of Eq. (5) leaves them out; a plant
        simulates them with ``unmodelled="urdf"`` (:mod:`hybridctl.plants.unmodelled`)."""
        return {"damping": np.array(self.model.damping, dtype=float),
                "friction": np.array(self.model.friction, dtype=float)}

    def create_data(self) -> pin.Data:
        """A fresh ``pin.Data`` for this model (one per thread / per user of the model)."""
        return self.model.createData()

    def mass_matrix(self, q, data: pin.Data | None = None) -> np.ndarray:
        """The joint-space inertia M(q) of Eq. (5) / M0(q) of Eq. (7), symmetric, shape (nv, nv) [kg·m² or kg].

        ``pinocchio.crba`` fills the upper triangle only; this mirrors it
        (``triu(M) + triu(M, 1)ᵀ``) and returns a new array. ``model.armature``
        (rotor inertia reflected through the gearbox) is on the diagonal.

        Parameters
        ----------
        q:
            Configuration, shape (nq,).
        data:
            A ``pin.Data`` of this model to compute in; default: a fresh one.
        """
        q = np.asarray(q, dtype=float)
        if q.shape != (self.model.nq,):
            raise ShapeError(f"q has shape {q.shape}, expected ({self.model.nq},)")
        M = pin.crba(self.model, self.model.createData() if data is None else data, q)
        return np.triu(M) + np.triu(M, 1).T

    def joint_ranges(self) -> tuple[np.ndarray, np.ndarray]:
        """Position range ``(lower, upper)`` of each degree of freedom, two arrays of shape (nv,).

        A 1-dof joint with ``nq == nv == 1`` (revolute, prismatic) gives its
        URDF limits; ``-inf, +inf`` where it has none: a non-finite limit, a
        ``0/0`` range (how some URDFs write "unlimited"; :func:`load_model`
        already stores it as ±inf), a continuous joint (``nq = 2``, its angle
        is unbounded), and every dof of a multi-dof joint.
        """
        m = self.model
        lower, upper = np.full(m.nv, -np.inf), np.full(m.nv, np.inf)
        for jid in range(1, m.njoints):
            j = m.joints[jid]
            if j.nq != 1 or j.nv != 1:
                continue
            lo, hi = float(m.lowerPositionLimit[j.idx_q]), float(m.upperPositionLimit[j.idx_q])
            if lo == 0.0 and hi == 0.0:
                continue
            lower[j.idx_v] = lo if np.isfinite(lo) else -np.inf
            upper[j.idx_v] = hi if np.isfinite(hi) else np.inf
        return lower, upper

    def has_continuous_joints(self) -> bool:
        """True when nq != nv (continuous joints are parametrised by cos/sin pairs)."""
        return self.model.nq != self.model.nv

    def __repr__(self) -> str:
        return f"RobotModel({self.name!r}, nq={self.nq}, nv={self.nv}, urdf={str(self.urdf_path)!r})"


def as_robot_model(obj) -> RobotModel:
    """Accept a :class:`RobotModel` or a bare ``pinocchio.Model`` and return a RobotModel."""
    if isinstance(obj, RobotModel):
        return obj
    if isinstance(obj, pin.Model):
        return RobotModel(model=obj, name=obj.name or "model", source="pinocchio.Model")
    raise ParameterError(f"expected a hybridctl RobotModel or a pinocchio.Model, got {type(obj).__name__}")


def _gravity_vector(gravity) -> np.ndarray | None:
    if gravity is None:
        return None
    g = np.asarray(gravity, dtype=float)
    if g.ndim == 0:
        if not np.isfinite(g) or g < 0:
            raise ParameterError(f"gravity magnitude must be finite and >= 0, got {gravity!r}")
        return np.array([0.0, 0.0, -float(g)])
    if g.shape != (3,) or not np.all(np.isfinite(g)):
        raise ShapeError(f"gravity must be a magnitude or a finite 3-vector, got shape {g.shape}")
    return g


# ------------------------------------------------------------------------------------------------
# What the URDF says, read independently of Pinocchio (urdfdom drops what it cannot parse)
# ------------------------------------------------------------------------------------------------
#: Relative violation ``(λ3 − λ1 − λ2) / λ3`` of the triangle inequality tolerated with a warning.
#: Vendor URDFs often miss it by a fraction of a percent (rounded CAD values); MuJoCo's
#: ``balanceinertia`` accepts such bodies too. Larger violations are refused.
TRIANGLE_TOL = 1e-2

#: Relative tolerance of the symmetry / semidefiniteness checks (``tol · max|I_ij|``).
_PSD_TOL = 1e-9

#: Inertia [kg·m²] per kg of a link's mass (at least 1 kg counted) below which a principal moment is
#: numerically zero: an export's round-off (icub's head: ±2.4e-35 kg·m²), not a negative moment. A link of mass m
#: would need a radius of gyration of ~0.03 mm to have such an inertia.
INERTIA_FLOOR = 1e-9


def inertia_floor(mass: float) -> float:
    """The principal moment [kg·m²] below which a link of ``mass`` [kg] has a numerically zero inertia."""
    return INERTIA_FLOOR * max(float(mass), 1.0)

_INERTIA_KEYS = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")

#: Pinocchio's URDF joint types that :func:`load_model` refuses unless locked (or ``floating_base="fix"``).
_FREE_TYPES = ("floating", "planar")


@dataclasses.dataclass
class _UrdfJoint:
    name: str
    type: str
    parent: str
    child: str
    axis: str | None
    lower: str | None
    upper: str | None
    mimic: str | None


@dataclasses.dataclass
class _UrdfFacts:
    links: dict  # name -> <inertial> element or None
    joints: list  # of _UrdfJoint

    @property
    def root(self) -> str:
        children = {j.child for j in self.joints}
        roots = [name for name in self.links if name not in children]
        return roots[0] if roots else next(iter(self.links), "")

    def static_links(self) -> set[str]:
        """The root link and the links attached to it through fixed joints only: they never move."""
        static, grew = {self.root}, True
        while grew:
            grew = False
            for j in self.joints:
                if j.type == "fixed" and j.parent in static and j.child not in static:
                    static.add(j.child)
                    grew = True
        return static


MAX_LINKS = 5000
"""The most ``<link>`` (and ``<joint>``) elements a URDF may have: an arm has tens, a humanoid with its sensor
frames a few hundred; 300 000 took Pinocchio's parser minutes. Counted by lxml, before Pinocchio sees the file."""


def _count_links(path: Path) -> None:
    """Refuse a URDF with more than :data:`MAX_LINKS` links or joints, counted as a stream (each element dropped
    once counted), before the file is parsed whole: the tree of a 90 MB file of 300 000 links took 1.4 GB."""
    from lxml import etree

    counts = {"link": 0, "joint": 0}
    for _, elem in etree.iterparse(str(path), events=("end",), resolve_entities=False, no_network=True):
        parent = elem.getparent()
        if parent is not None and parent.getparent() is None:  # a child of <robot>
            if elem.tag in counts:
                counts[elem.tag] += 1
            elem.clear()
            while elem.getprevious() is not None:
                del parent[0]
    for tag, count in counts.items():
        if count > MAX_LINKS:
            raise URDFError(f"{str(path)!r} has {count} <{tag}> elements, more than the {MAX_LINKS} hybridctl reads "
                            "(a robot arm has tens)")


def read_urdf_facts(path: Path) -> _UrdfFacts:
    from lxml import etree

    try:
        _count_links(path)
        root = etree.parse(str(path)).getroot()
    except (etree.XMLSyntaxError, OSError) as exc:
        raise URDFError(f"{str(path)!r} is not a readable XML file: {exc}") from exc
    links = {lk.get("name"): lk.find("inertial") for lk in root.iterfind("link")}
    joints = []
    for j in root.iterfind("joint"):
        parent, child, axis, limit, mimic = (j.find(t) for t in ("parent", "child", "axis", "limit", "mimic"))
        joints.append(
            _UrdfJoint(
                name=j.get("name"),
                type=j.get("type"),
                parent=None if parent is None else parent.get("link"),
                child=None if child is None else child.get("link"),
                axis=None if axis is None else axis.get("xyz"),
                lower=None if limit is None else limit.get("lower"),
                upper=None if limit is None else limit.get("upper"),
                mimic=None if mimic is None else mimic.get("joint"),
            )
        )
    _check_tree(root, joints, repr(str(path)))
    return _UrdfFacts(links=links, joints=joints)


def _check_tree(root, joints: list, where: str) -> None:
    """Refuse a joint graph that is not a tree rooted at one link (URDFError), before Pinocchio's parser sees it: it
    crashes the process (a segfault) on some of them, e.g. a fixed joint closing a loop.

    Every link named, once; every joint named, once, with a parent and a child that are links of the file and
    differ; no link the child of two joints; one root (a link that is no joint's child); every link reached from
    it (otherwise a loop or a separate piece)."""
    names = [lk.get("name") for lk in root.iterfind("link")]
    if not names:
        raise URDFError(f"{where} has no <link>")
    if any(not n for n in names):
        raise URDFError(f"{where} has a <link> without a name")
    dup = sorted({n for n in names if names.count(n) > 1}) if len(set(names)) != len(names) else []
    if dup:
        raise URDFError(f"{where} has links named twice: {dup[:5]}")
    links, parent_of, children, seen = set(names), {}, {}, set()
    for j in joints:
        _check_joint_ends(j, links, seen, where)
        if j.parent == j.child:
            raise URDFError(f"joint {j.name!r} of {where} joins link {j.child!r} to itself")
        if j.child in parent_of:
            raise URDFError(f"link {j.child!r} of {where} is the child of two joints ({parent_of[j.child]!r} and "
                            f"{j.name!r}): the joints must form a tree (a kinematic loop is not supported)")
        parent_of[j.child] = j.name
        children.setdefault(j.parent, []).append(j.child)
    roots = [n for n in names if n not in parent_of]
    if len(roots) != 1:
        what = "no root link (every link is a joint's child: a loop)" if not roots else \
            f"{len(roots)} root links {roots[:5]} (separate pieces; one tree is needed)"
        raise URDFError(f"{where} has {what}")
    reached, stack = {roots[0]}, [roots[0]]
    while stack:
        for c in children.get(stack.pop(), ()):
            if c not in reached:
                reached.add(c)
                stack.append(c)
    if len(reached) != len(links):
        loop = sorted(links - reached)[:5]
        raise URDFError(f"links {loop} of {where} are not reached from the root link {roots[0]!r}: their joints form "
                        "a loop")


def _check_joint_ends(j, links: set, seen: set, where: str) -> None:
    """A joint named once, whose parent and child are links of the file (:func:`_check_tree`)."""
    if not j.name:
        raise URDFError(f"{where} has a <joint> without a name")
    if j.name in seen:
        raise URDFError(f"{where} has two joints named {j.name!r}")
    seen.add(j.name)
    for role, link in (("parent", j.parent), ("child", j.child)):
        if not link:
            raise URDFError(f"joint {j.name!r} of {where} has no <{role} link=...>")
        if link not in links:
            raise URDFError(f"joint {j.name!r} of {where} names the {role} link {link!r}, which is not a link "
                            "of the file")


def _float(text) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        return float("nan")


#: A number as Pinocchio's URDF parser (urdfdom) reads it: leading blanks, a plain decimal, no trailing characters.
#: Python's float() also takes "1_0", "0.1 " or other digits, which urdfdom refuses (it then stops reading the
#: element, keeping what it read before).
_URDF_NUMBER = re.compile(r"\s*[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?")
_NON_FINITE = {"nan", "+nan", "-nan", "inf", "+inf", "-inf", "infinity", "+infinity", "-infinity"}


def unreadable_number(text) -> bool:
    """True when ``text`` is a number to Python but not to urdfdom (``"0.1 "``, ``"1_0"``, ...): urdfdom then stops
    reading the element it is in, while code reading the file with ``float`` would see a value. A non-number, or
    nan / inf (both dropped by urdfdom and non-finite to Python, so caught as such), is not "unreadable" here."""
    if text is None or _URDF_NUMBER.fullmatch(text) or text.strip().lower() in _NON_FINITE:
        return False
    try:
        float(text)
    except ValueError:
        return False
    return True


def _inertial_values(inertial) -> tuple[float, np.ndarray] | None:
    """(mass, 3×3 inertia) of an <inertial> element, NaN where unreadable; None if incomplete.

    Incomplete means an element or attribute missing, or a value urdfdom does not read as a number: urdfdom then
    keeps only what it read before (:func:`_partial_read`).
    """
    mass, inertia = inertial.find("mass"), inertial.find("inertia")
    if mass is None or inertia is None or "value" not in mass.attrib:
        return None
    if any(k not in inertia.attrib for k in _INERTIA_KEYS):
        return None
    if any(unreadable_number(t) for t in (mass.get("value"), *(inertia.get(k) for k in _INERTIA_KEYS))):
        return None  # urdfdom reads it only in part, as with a missing attribute
    ixx, ixy, ixz, iyy, iyz, izz = (_float(inertia.get(k, "nan")) for k in _INERTIA_KEYS)
    return _float(mass.get("value")), np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


def _partial_read(inertial) -> str:
    """What Pinocchio's URDF parser (urdfdom) makes of an incomplete <inertial>, checked against it: it reads the
    origin, then the mass, then the inertia, and keeps what it read before the first part it cannot read."""
    mass = inertial.find("mass")
    if mass is None or mass.get("value") is None or unreadable_number(mass.get("value")):
        return ("its <mass value> is missing or not a number Pinocchio's URDF parser reads (such as '4 ' or "
                "'1_0'), so the link is loaded massless")
    return ("an <inertia> attribute is missing or not a number Pinocchio's URDF parser reads (such as '0.1 ' or "
            "'1_0'), so the link is loaded as a point mass: its mass at its centre of mass, no rotational inertia")


def triangle_violation(inertia) -> float:
    """Relative violation ``max(0, λ3 − λ1 − λ2) / λ3`` of a symmetric inertia's principal moments (0 when met)."""
    lam = np.linalg.eigvalsh(0.5 * (np.asarray(inertia, dtype=float) + np.asarray(inertia, dtype=float).T))
    if lam[2] <= 0.0:
        return 0.0
    return max(0.0, float(lam[2] - lam[0] - lam[1])) / float(lam[2])


def nearest_consistent_inertia(inertia) -> np.ndarray:
    """The inertia nearest ``inertia`` (Frobenius norm, same principal axes) whose principal moments satisfy the
    triangle inequality λ3 <= λ1 + λ2: the excess e = λ3 − λ1 − λ2 > 0 is removed by moving each moment e/3
    (λ1, λ2 up, λ3 down: the projection onto the half-space), with a margin of 1e-9 λ3 so that MuJoCo, which
    tests it exactly, takes it too. An inertia that satisfies it is returned unchanged."""
    arr = 0.5 * (np.asarray(inertia, dtype=float) + np.asarray(inertia, dtype=float).T)
    lam, vec = np.linalg.eigh(arr)
    excess = lam[2] - lam[0] - lam[1]
    if not excess > 0.0:
        return arr
    step = (excess + 1e-9 * lam[2]) / 3.0
    fixed = lam + np.array([step, step, -step])
    return (vec * fixed) @ vec.T


def _fix_note(name: str, where: str, before, after) -> str:
    lb, la = np.linalg.eigvalsh(before), np.linalg.eigvalsh(after)
    rel = float(np.abs(np.asarray(after) - np.asarray(before)).max() / np.abs(before).max())
    return (f"link {name!r} of {where}: replaced by the nearest consistent inertia, principal moments "
            f"{np.array2string(lb, precision=6)} -> {np.array2string(la, precision=6)} kg·m² (change {rel:.3%} of "
            "the largest entry)")


def _link_problem(name: str, inertial, where: str) -> str | None:
    """Why a moving link's <inertial> is not a rigid body (None when it is, or when it is only slightly off)."""
    values = _inertial_values(inertial)
    if values is None:
        return None  # an incomplete <inertial>: urdfdom reads it in part (a point mass or nothing; checked through M)
    m, inertia = values
    if not np.isfinite(m) or m < 0:
        return f"link {name!r} of {where} has mass {m!r}: a mass must be finite and >= 0"
    if not np.all(np.isfinite(inertia)):
        return f"link {name!r} of {where} has a non-finite inertia {inertia.tolist()}"
    scale = float(np.abs(inertia).max())
    if scale == 0.0:
        return None  # a point mass
    lam = np.linalg.eigvalsh(inertia)
    if lam[0] < -max(_PSD_TOL * scale, inertia_floor(m)):
        return (
            f"link {name!r} of {where} has an inertia that is not positive semidefinite "
            f"(principal moments {lam.tolist()} kg·m²)"
        )
    return None


def _check_links(facts: _UrdfFacts, where: str, warn: bool, fix_inertia: bool = False) -> dict:
    """Refuse kinematic-only URDFs and unphysical moving links; the inertias to replace (link -> 3×3): those
    that miss the triangle inequality by at most :data:`TRIANGLE_TOL` (warned), and with ``fix_inertia`` any
    that misses it, each by :func:`nearest_consistent_inertia`."""
    fixes = {}
    if not any(inertial is not None for inertial in facts.links.values()):
        raise InertiaError(
            f"{where} has no <inertial> element on any link: it is a kinematic-only description, "
            "and a controller needs masses and inertias (use the robot's dynamic URDF)"
        )
    static = facts.static_links()
    for name, inertial in facts.links.items():
        if inertial is None or name in static:
            continue  # links that never move do not enter M, C or G
        problem = _link_problem(name, inertial, where)
        if problem is not None:
            raise InertiaError(problem)
        values = _inertial_values(inertial)
        if values is None:
            if warn:
                warnings.warn(f"link {name!r} of {where} has an incomplete <inertial>: {_partial_read(inertial)}",
                              ModelWarning, stacklevel=4)
            continue
        if warn and values[0] == 0.0 and np.abs(values[1]).max() > 0.0:
            warnings.warn(
                f"link {name!r} of {where} has mass 0 and a non-zero inertia (principal moments "
                f"{np.linalg.eigvalsh(values[1]).tolist()} kg·m²): no rigid body is like that; loaded as is, its "
                "inertia counts in M (give it its mass, or a zero inertia if it is only a frame)",
                ModelWarning, stacklevel=4)
        if np.abs(np.linalg.eigvalsh(values[1])).max() <= inertia_floor(values[0]):
            continue  # numerically zero (an export's round-off): a point mass
        excess = triangle_violation(values[1])
        if excess > TRIANGLE_TOL and not fix_inertia:
            raise InertiaError(
                f"link {name!r} of {where}: its principal moments violate the triangle inequality "
                f"λ3 <= λ1 + λ2 by {excess:.2%} of λ3 (more than the {TRIANGLE_TOL:.0%} tolerated): no rigid body "
                f"has it; {in_callers_terms('fix_inertia=True', '--fix-inertia')} replaces it by the nearest "
                "consistent inertia (or correct the URDF)"
            )
        if excess > 0.0:
            fixes[name] = nearest_consistent_inertia(values[1])
            if warn and (excess > _PSD_TOL or fix_inertia):
                warnings.warn(f"{_fix_note(name, where, values[1], fixes[name])}: it violated the triangle "
                              f"inequality by {excess:.3%} of λ3", ModelWarning, stacklevel=4)
    return fixes


def _corrected_urdf(urdf_path: Path, fixes: dict) -> Path:
    """A copy of ``urdf_path`` with the inertias ``fixes`` (link -> 3×3), in :func:`cache_dir` (named by content:
    written once), which both plants read."""
    import hashlib

    from lxml import etree

    from ._io import atomic_write

    tree = etree.parse(str(urdf_path))
    here = urdf_path.resolve().parent
    for mesh in tree.getroot().iter("mesh"):  # the copy lives elsewhere: a relative mesh path would not resolve
        name = mesh.get("filename") or ""
        if name and "://" not in name and not Path(name).is_absolute():
            mesh.set("filename", str((here / name).resolve()))
    for link in tree.getroot().iterfind("link"):
        if link.get("name") in fixes:
            inertia, value = link.find("inertial").find("inertia"), fixes[link.get("name")]
            for key, (i, j) in zip(_INERTIA_KEYS, ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))):
                inertia.set(key, repr(float(value[i, j])))
    data = etree.tostring(tree, xml_declaration=True, encoding="utf-8")
    path = cache_dir() / f"{urdf_path.stem}-inertia-{hashlib.sha256(data).hexdigest()[:12]}.urdf"
    if not path.is_file():
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(path, data, what="the URDF with corrected inertias")
    return path


def source_dirs(urdf_path) -> tuple[str, ...]:
    """The folders of a URDF's own package: its folder and, for the usual ``<package>/urdf/robot.urdf`` layout,
    the package folder above it. A copy hybridctl writes elsewhere (a perturbed arm, corrected inertias) carries
    them as package folders, so that its meshes are still the package's (:func:`hybridctl.viz.geometry.mesh_roots`)."""
    here = Path(urdf_path).resolve().parent
    return (str(here), str(here.parent)) if here.name == "urdf" else (str(here),)


def cache_dir() -> Path:
    """Folder for the URDFs hybridctl writes (perturbed arms, corrected inertias).

    ``$HYBRIDCTL_CACHE`` if set (used as is), else ``$XDG_CACHE_HOME/hybridctl/urdf``,
    else ``~/.cache/hybridctl/urdf``.
    """
    import os

    env = os.environ.get("HYBRIDCTL_CACHE")
    if env:
        return Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    root = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return root / "hybridctl" / "urdf"


def _check_joints(facts: _UrdfFacts, where: str, locked: set[str]) -> list[str]:
    """Refuse zero axes and unlocked mimic followers; return the revolute joints with a 0/0 range."""
    zero_range = []
    for j in facts.joints:
        if j.type in ("fixed", "floating", "planar") or j.name in locked:
            continue
        if j.axis is not None:
            axis = np.array([_float(x) for x in j.axis.split()] or [np.nan])
            if axis.shape != (3,) or not np.all(np.isfinite(axis)) or not np.linalg.norm(axis) > 0:
                raise UnsupportedJointError(
                    f"joint {j.name!r} of {where} has axis xyz={j.axis!r}: expected a non-zero 3-vector"
                )
        if j.mimic is not None:
            raise UnsupportedJointError(
                f"joint {j.name!r} of {where} mimics {j.mimic!r} (<mimic>); hybridctl drives every joint "
                "independently, so it refuses mimic joints: lock the follower ("
                + in_callers_terms(f"lock_joints=[{j.name!r}, ...]", f"--lock {j.name}, or --lock-grippers") + "), "
                "or remove the <mimic> element if the joint is really actuated on its own (refused: "
                f"{_refuse_mimic_terms()}; by default the coupled "
                "joints are locked)"
            )
        if j.type == "revolute" and _float(j.lower) == 0.0 and _float(j.upper) == 0.0:
            zero_range.append(j.name)
    return zero_range


def _fix_base_terms() -> str:
    return in_callers_terms("floating_base='fix'", "--floating-base fix")


def _free_joints(facts: _UrdfFacts, locked: set[str]) -> list[str]:
    return [j.name for j in facts.joints if j.type in _FREE_TYPES and j.name not in locked]


# ------------------------------------------------------------------------------------------------
# Checks on the built model
# ------------------------------------------------------------------------------------------------
def _subtree_links(model: pin.Model, jid: int) -> list[str]:
    sub = set(model.subtrees[jid])
    return [f.name for f in model.frames if f.type == pin.FrameType.BODY and f.parentJoint in sub]


def _massless_links(model: pin.Model, facts: _UrdfFacts | None, jid: int) -> list[str]:
    """Links moved by joint ``jid`` that carry no mass (no <inertial>, or mass 0)."""
    names = _subtree_links(model, jid)
    if facts is None:
        return names
    out = []
    for name in names:
        inertial = facts.links.get(name)
        values = None if inertial is None else _inertial_values(inertial)
        if values is None or values[0] == 0.0:
            out.append(name)
    return out


def _check_mass_matrix(robot: RobotModel, facts: _UrdfFacts | None, where: str) -> None:
    """Refuse a model whose M(q_home) is singular, naming the joints that carry no mass and their links."""
    m = robot.model
    M = robot.mass_matrix(robot.q_home)
    lam, vec = np.linalg.eigh(M)
    if np.all(np.isfinite(lam)) and lam[0] > 1e-12 * max(1.0, float(lam[-1])):
        return
    bad, names = [], []
    for jid in range(1, m.njoints):
        sub = m.subtrees[jid]
        if sum(m.inertias[k].mass for k in sub) == 0.0:
            bad.append(f"{m.names[jid]!r} (moves {_massless_links(m, facts, jid)}, all massless)")
            names.append(m.names[jid])
    if not bad:
        names = [robot.dof_names[i] for i in np.flatnonzero(np.abs(vec[:, 0]) > 0.1)]
        bad = [repr(n) for n in names]
    exc = SingularMassMatrixError(
        f"the joint-space inertia M(q) of {where} is singular at the home posture (smallest eigenvalue "
        f"{lam[0]:.3g}, largest {lam[-1]:.3g}); the joints {', '.join(bad)} carry no mass or inertia. "
        f"Give those links an <inertial>, or lock the joints ({lock_terms(names)})"
    )
    exc.joints = tuple(names)
    raise exc


def lock_terms(joints) -> str:
    """How the caller locks ``joints``: ``lock_joints=[...]`` in Python, ``--lock a,b`` on the command line."""
    return in_callers_terms(f"lock_joints={list(joints)!r}", f"--lock {','.join(joints)}")


def erd_robot_names() -> list[str]:
    """Names of the robots example-robot-data can load."""
    from example_robot_data.robots_loader import ROBOTS

    return sorted(ROBOTS)


#: example-robot-data names whose loader points at another robot's URDF, and the robot's own file (shipped in the
#: same package folder). ``ur3``: its loader loads ``ur5_robot.urdf`` (a UR5); the UR3's is ``ur3_robot.urdf``
#: (same joint names, so the loader's SRDF home posture still applies).
_ERD_URDF_FIXES = {"ur3": "ur3_robot.urdf"}


class _Source(NamedTuple):
    """Where a robot's description lives, and what its example-robot-data loader says about it."""

    urdf: Path
    package_dirs: tuple[str, ...]
    name: str
    gravity: float | None = None
    srdf: str = ""  # "<srdf path>#<reference posture>", or ""
    rotor_parameters: bool = False  # the SRDF's rotor inertia and gear ratio are part of the model
    free_flyer: bool = False  # example-robot-data loads it with a free-flyer root joint


def resolve_source(source) -> _Source:
    """Resolve a URDF path, a bundled name or an example-robot-data name."""
    text = str(source)
    path = Path(text).expanduser()
    looks_like_path = path.suffix.lower() in (".urdf", ".xml") or "/" in text or path.exists()
    if looks_like_path:
        if not path.is_file():
            raise ModelNotFoundError(f"URDF file not found: {str(path)!r} (resolved to {path.resolve()})")
        return _Source(path.resolve(), (str(path.resolve().parent),), path.stem)
    if text in BUNDLED:
        fname, g = BUNDLED[text]
        p = bundled_urdf_dir() / fname
        return _Source(p, (str(p.parent),), text, g)
    from example_robot_data.robots_loader import ROBOTS, getModelPath

    if text not in ROBOTS:
        valid = ", ".join(sorted(set(BUNDLED) | set(ROBOTS)))
        raise ModelNotFoundError(f"unknown robot {text!r}: not a file, and not one of: {valid}")
    loader = ROBOTS[text]
    if not loader.urdf_filename:
        raise URDFError(f"robot {text!r} is described by SDF, not URDF; hybridctl needs a URDF")
    rel = str(Path(loader.path) / loader.urdf_subpath / _ERD_URDF_FIXES.get(text, loader.urdf_filename))
    model_path = Path(getModelPath(rel))
    urdf = (model_path / rel).resolve()
    pkg = (str((model_path / "../..").resolve()),)
    srdf = ""
    if loader.srdf_filename:
        srdf_path = (model_path / loader.path / loader.srdf_subpath / loader.srdf_filename).resolve()
        srdf = f"{srdf_path}#{loader.ref_posture}"
    return _Source(urdf, pkg, text, None, srdf, bool(loader.has_rotor_parameters), bool(loader.free_flyer))


#: Postures taken, in this order, when an SRDF lacks the one asked for.
HOME_POSTURES = ("home", "default", "ready", "half_sitting", "standing", "neutral", "zero")


MAX_SRDF_BYTES = 16 * 2**20
"""The largest SRDF file read (example-robot-data's are at most a few hundred kB)."""

MAX_POSTURE_VALUE = 1e4
"""The largest |value| [rad or m] an SRDF posture may give a joint (a posture, not an overflow)."""


def read_srdf(path) -> object:
    """The root ``<robot>`` element of an SRDF file, read as an untrusted input: a regular file of at most
    :data:`MAX_SRDF_BYTES`, parsed by lxml without entities, DTD loading or network (Pinocchio is handed the
    checked text, never the file). ModelNotFoundError (unreadable) or URDFError (not an SRDF), one line."""
    from lxml import etree

    from ._io import read_bounded

    try:
        data = read_bounded(path, MAX_SRDF_BYTES, what="an SRDF file")
    except OSError as exc:
        raise ModelNotFoundError(f"cannot read the SRDF {str(path)!r}: {exc.strerror or exc}") from None
    parser = etree.XMLParser(resolve_entities=False, no_network=True, load_dtd=False)
    try:
        root = etree.fromstring(data, parser)
    except etree.XMLSyntaxError as exc:  # lxml's message may hold a newline (a NUL character): one line
        raise URDFError(f"the SRDF {str(path)!r} is not readable XML: {' '.join(str(exc).split())}") from None
    if root is None or root.tag != "robot":
        raise URDFError(f"the SRDF {str(path)!r} has no <robot> root element")
    return root


def _srdf_text(root) -> str:
    from lxml import etree

    return etree.tostring(root, encoding="unicode")


def _srdf_numbers(text, counts: tuple | None):
    """``text`` as finite numbers of magnitude at most :data:`MAX_POSTURE_VALUE` (as many as one of ``counts``), else
    None."""
    try:
        values = [float(x) for x in str(text).split()]
    except ValueError:
        return None
    if not values or (counts is not None and len(values) not in counts):
        return None
    return values if all(abs(v) <= MAX_POSTURE_VALUE for v in values) else None  # nan fails too


def _check_postures(model: pin.Model, root, path) -> None:
    """Every ``<group_state>`` joint value is what Pinocchio reads right: as many finite numbers as the joint has
    configuration entries (Pinocchio prints "Could not read joint config" and goes on otherwise)."""
    for gs in root.iterfind("group_state"):
        for j in gs.iterfind("joint"):
            name, value = j.get("name"), j.get("value")
            if name is None or value is None:
                continue  # Pinocchio refuses these itself (warned as an SRDF that does not fit)
            jid = model.getJointId(name) if model.existJointName(name) else None
            counts = None if jid is None else tuple(sorted({model.nqs[jid], model.nvs[jid]}))  # a continuous joint:
            if _srdf_numbers(value, counts) is None:  # its angle, or (cos, sin)
                want = "its" if counts is None else " or ".join(map(str, counts))
                raise URDFError(f"the SRDF {str(path)!r}: posture {gs.get('name')!r} gives joint {name!r} the value "
                                f"{value!r}; expected {want} finite number(s) of magnitude <= {MAX_POSTURE_VALUE:g}")


def _check_rotor_params(root, path) -> None:
    for j in root.iterfind("rotor_params/joint"):
        for attr in ("mass", "gear_ratio"):
            value = j.get(attr)
            if value is not None and (_srdf_numbers(value, (1,)) is None or float(value) < 0):
                raise URDFError(f"the SRDF {str(path)!r}: the rotor parameter {attr} of joint {j.get('name')!r} is "
                                f"{value!r}; expected a finite number >= 0")


def _home_from_srdf(model: pin.Model, srdf: str, posture: str = "") -> np.ndarray | None:
    """The SRDF's ``posture``; else (or when none is asked, ``""``) one of :data:`HOME_POSTURES`, else its first
    by name. A posture asked for and missing, or a choice among postures none of which is home-like, is warned
    with the one taken; an SRDF that does not fit the model gives None (neutral), warned: never silent."""
    if not srdf:
        return None
    try:
        root = read_srdf(srdf)  # unreadable (a FIFO, a device, too large): ModelNotFoundError, raised
    except URDFError as exc:  # not XML: as Pinocchio's refusal of it, warned
        root, why = None, exc
    if root is not None:
        _check_postures(model, root, srdf)  # a value Pinocchio would misread: URDFError, raised
        try:
            pin.loadReferenceConfigurationsFromXML(model, _srdf_text(root), False)
            why = None
        except (RuntimeError, ValueError, IndexError) as exc:
            why = exc
    if why is not None:
        exc = why
        warnings.warn(f"the SRDF {srdf!r} does not fit the model ({exc}); the home posture is the neutral one",
                      ModelWarning, stacklevel=3)
        return None
    postures = {entry.key(): np.array(entry.data()) for entry in model.referenceConfigurations}
    if posture in postures:
        return postures[posture]
    if not postures:
        return None
    name = next((p for p in HOME_POSTURES if p in postures), None)
    if posture or (name is None and len(postures) > 1):
        name = name or sorted(postures)[0]
        asked = f"no posture {posture!r}" if posture else "no home-like posture"
        warnings.warn(f"the SRDF {srdf!r} has {asked}; the home posture is {name!r} (its postures: "
                      f"{sorted(postures)})", ModelWarning, stacklevel=3)
    return postures[name or next(iter(postures))]


def _pinocchio_message(exc) -> str:
    """The words of a Pinocchio/Coal exception without its C++ location lines ("From file:", "in function:",
    "at line:"), on one line."""
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    where = ("From file:", "in function:", "at line:")
    words = [ln.removeprefix("message: ") for ln in lines if not ln.startswith(where)]
    return " ".join(words) or type(exc).__name__


def _build_full(urdf_path: Path, pkg: list[str], load_geometry: bool, warn: bool = True):
    """(model, collision, visual) of the whole URDF; geometry that cannot be loaded is dropped, and said so."""
    try:
        if load_geometry:
            return pin.buildModelsFromUrdf(str(urdf_path), pkg)
        return pin.buildModelFromUrdf(str(urdf_path)), None, None
    except (RuntimeError, ValueError) as exc:
        if load_geometry:  # meshes that cannot be resolved should not prevent dynamics
            try:
                full = pin.buildModelFromUrdf(str(urdf_path))
            except (RuntimeError, ValueError) as exc2:
                raise URDFError(f"could not build a model from {str(urdf_path)!r}: {exc2}") from exc2
            if warn:
                why = _pinocchio_message(exc)
                warnings.warn(f"{str(urdf_path)!r}: its geometry could not be loaded ({why}); a viewer draws the arm "
                              "as a stick figure", ModelWarning, stacklevel=4)
            return full, None, None
        raise URDFError(f"could not build a model from {str(urdf_path)!r}: {exc}") from exc


def _apply_srdf(full: pin.Model, srdf: str, rotor_parameters: bool) -> np.ndarray:
    """Home posture from the SRDF (``"<file>#<posture>"``); with ``rotor_parameters``, also the armature.

    The armature is applied as example-robot-data's ``readParamsFromSrdf`` does:
    ``armature = rotorInertia · rotorGearRatio²`` per degree of freedom.
    """
    srdf_file, _, posture = srdf.partition("#")
    home = _home_from_srdf(full, srdf_file, posture) if srdf_file else None
    if srdf_file and rotor_parameters:
        _check_rotor_params(read_srdf(srdf_file), srdf_file)
        try:
            pin.loadRotorParameters(full, srdf_file, False)
        except (RuntimeError, ValueError, IndexError) as exc:
            raise URDFError(f"could not read the rotor parameters of SRDF {srdf_file!r}: {exc}") from exc
        rotor, ratio = np.asarray(full.rotorInertia).ravel(), np.asarray(full.rotorGearRatio).ravel()
        full.armature = rotor * np.square(ratio)
    return pin.neutral(full) if home is None else home


def _reduce(full, geometry, lock_joints: tuple[str, ...], q_lock, home_full, where: str):
    """Lock ``lock_joints`` at ``q_lock`` (default: the home posture): (model, geometry, q_lock, home)."""
    unknown = [j for j in lock_joints if not full.existJointName(j)]
    if unknown:
        raise ModelNotFoundError(
            f"cannot lock joints {unknown}: not in the model; its joints are {list(full.names)[1:]}"
        )
    q_lock = home_full.copy() if q_lock is None else np.asarray(q_lock, dtype=float)
    if q_lock.shape != (full.nq,):
        raise ShapeError(f"q_lock has shape {q_lock.shape}, expected ({full.nq},)")
    ids = [full.getJointId(j) for j in lock_joints]
    _hide_namesakes(full)
    try:
        if geometry is not None:
            model, geometry = pin.buildReducedModel(full, list(geometry), ids, q_lock)
        else:
            model = pin.buildReducedModel(full, ids, q_lock)
    except (RuntimeError, ValueError, IndexError) as exc:
        raise URDFError(f"Pinocchio could not lock joints {list(lock_joints)} of {where}: {exc}") from exc
    finally:
        _restore_namesakes(full)
    _restore_namesakes(model)
    keep = [full.getJointId(j) for j in list(model.names)[1:]]
    home = np.concatenate([home_full[full.idx_qs[j] : full.idx_qs[j] + full.nqs[j]] for j in keep])
    return model, geometry, q_lock, home


#: Appended to a frame's name while it must not match a joint's (see :func:`_hide_namesakes`).
_NAMESAKE = "\0namesake"


def _hide_namesakes(model: pin.Model) -> None:
    """Rename the link frames whose name another frame has too (so100's link and joint are both "gripper", b1_z1
    has a link and a fixed joint "gripperStator"): ``buildReducedModel`` looks frames up by name and fails on
    "Several frames match the filter". :func:`_restore_namesakes` undoes it, in the full model and in the reduced
    one, so the names the user sees are the URDF's."""
    count = collections.Counter(f.name for f in model.frames)
    for i, f in enumerate(model.frames):
        if count[f.name] > 1 and f.type == pin.FrameType.BODY:
            f.name += _NAMESAKE
            model.frames[i] = f


def _restore_namesakes(model: pin.Model) -> None:
    for i, f in enumerate(model.frames):
        if f.name.endswith(_NAMESAKE):
            f.name = f.name.removesuffix(_NAMESAKE)
            model.frames[i] = f


def _unlimit(model: pin.Model, joints: Sequence[str], where: str, warn: bool) -> None:
    """Read a revolute joint's ``lower="0" upper="0"`` as unlimited (±inf), with a warning."""
    names = [j for j in joints if model.existJointName(j)]
    if not names:
        return
    lo, hi = np.array(model.lowerPositionLimit), np.array(model.upperPositionLimit)
    for j in names:
        i = model.joints[model.getJointId(j)].idx_q
        lo[i], hi[i] = -np.inf, np.inf
    model.lowerPositionLimit, model.upperPositionLimit = lo, hi
    if warn:
        warnings.warn(
            f"joints {names} of {where} have the position range lower=0, upper=0: read as unlimited "
            "(a zero range would hold the joint still; give real limits if the joint has them)",
            ModelWarning,
            stacklevel=3,
        )


def _names(names: list[str], at_most: int = 6) -> str:
    """``names`` for a one-line message: all of them, or the first few and how many more."""
    if len(names) <= at_most:
        return str(names)
    return f"{names[:at_most - 2]} and {len(names) - at_most + 2} more"


def _note_joint_dynamics(model: pin.Model, where: str) -> None:
    """One ModelWarning when the file gives its (unlocked) joints damping or friction the nominal model ignores."""
    dofs = {}
    for jid in range(1, model.njoints):
        j = model.joints[jid]
        dofs.update({i: model.names[jid] for i in range(j.idx_v, j.idx_v + j.nv)})
    parts = []
    for key, what, unit in (("damping", "viscous damping", "N·m·s/rad"), ("friction", "Coulomb friction", "N·m")):
        arr = np.asarray(getattr(model, key), dtype=float)
        on = [dofs[i] for i in np.flatnonzero(arr)]
        if on:
            parts.append(f"{what} on {_names(list(dict.fromkeys(on)))} (up to {np.nanmax(np.abs(arr)):.3g} {unit})")
    if parts:
        way = in_callers_terms("unmodelled='urdf' on the plant", "--unmodelled urdf")
        warnings.warn(f"{where} gives joint dynamics the nominal model leaves out: {'; '.join(parts)}; the actual "
                      f"arm simulates them with {way}", ModelWarning, stacklevel=4)


def _refuse_mimic_terms() -> str:
    return in_callers_terms("mimic='error'", "--mimic error")


#: What :func:`load_model` does with ``<mimic>`` joints: lock the coupled joints (default), or refuse them.
MIMIC = ("lock", "error")


def _mimic_policy(facts: _UrdfFacts, lock_joints: tuple[str, ...], mimic: str, where: str, warn: bool):
    """The joints to lock on top of ``lock_joints``: with ``mimic="lock"``, each unlocked ``<mimic>`` follower and
    the joint it mimics (a mimic-coupled gripper, most often), said in one warning."""
    if mimic not in MIMIC:
        raise ParameterError(f"mimic must be one of {MIMIC}, got {mimic!r}")
    locked = set(lock_joints)
    movable = {j.name for j in facts.joints if j.type in ("revolute", "continuous", "prismatic")}
    coupled = [j for j in facts.joints if j.mimic is not None and j.name in movable and j.name not in locked]
    if mimic != "lock" or not coupled:
        return lock_joints
    names = set()
    for j in coupled:
        names |= {j.name, j.mimic}
    extra = [j.name for j in facts.joints if j.name in names & movable and j.name not in locked]
    if warn:
        arm, beyond = _arm_joints(facts, extra, movable - locked)
        honest = (f"; {arm} are not a gripper's: the arm's joints {_names(beyond)} move beyond them, and the arm "
                  "loses these degrees of freedom" if arm else "")
        warnings.warn(f"the mimic-coupled joints {extra} of {where} are locked at the home posture (hybridctl "
                      f"drives every joint on its own; {_refuse_mimic_terms()} refuses them instead){honest}",
                      ModelWarning, stacklevel=4)
    return lock_joints + tuple(extra)


def _arm_joints(facts: _UrdfFacts, coupled: list[str], movable: set[str]) -> tuple[list[str], list[str]]:
    """The ``coupled`` joints that are not a gripper's (movable joints outside the coupled set hang beyond them: the
    rest of an arm, not a finger), and those joints."""
    children = collections.defaultdict(list)
    for j in facts.joints:
        children[j.parent].append(j)
    by_name = {j.name: j for j in facts.joints}
    arm, beyond = [], []
    for name in coupled:
        stack, seen, below = [by_name[name].child], set(), []
        while stack:
            link = stack.pop()
            if link in seen:
                continue
            seen.add(link)
            for j in children.get(link, ()):
                if j.name in movable and j.name not in coupled:
                    below.append(j.name)
                stack.append(j.child)
        if below:
            arm.append(name)
            beyond += [b for b in below if b not in beyond]
    return arm, beyond


def _free_joint_policy(facts: _UrdfFacts, lock_joints: tuple[str, ...], floating_base: str, where: str):
    """The joints to lock on top of ``lock_joints``: floating and planar ones, when ``floating_base="fix"``."""
    free = _free_joints(facts, set(lock_joints))
    if not free:
        return lock_joints
    kinds = {j.name: j.type for j in facts.joints}
    listed = ", ".join(f"{n!r} ({kinds[n]})" for n in free)
    if floating_base != "fix":
        raise UnsupportedJointError(
            f"{where} has unactuated floating or planar joints {listed}; hybridctl drives every joint with a "
            f"torque, so it refuses them: lock them ({lock_terms(free)}) or pass {_fix_base_terms()}"
        )
    warnings.warn(f"{_fix_base_terms()}: locking the joints {listed} of {where} at the home posture",
                  ModelWarning, stacklevel=3)
    return lock_joints + tuple(free)


def build_from_urdf(
    urdf_path: Path,
    *,
    package_dirs: Sequence[str] = (),
    name: str | None = None,
    lock_joints: Sequence[str] = (),
    q_lock=None,
    gravity=None,
    load_geometry: bool = True,
    srdf: str = "",
    source: str = "",
    floating_base: str = "error",
    rotor_parameters: bool = False,
    warn: bool = True,
    fix_inertia: bool = False,
    mimic: str = "lock",
) -> RobotModel:
    """Build a :class:`RobotModel` from a URDF file (used by :func:`load_model` and :func:`perturb`).

    The physics is validated first (see :func:`load_model`); ``warn=False`` silences the
    :class:`~hybridctl.errors.ModelWarning` s (used when a model is rebuilt from a file already checked).
    """
    urdf_path = Path(urdf_path)
    where = repr(str(urdf_path))
    if floating_base not in FLOATING_BASE:
        raise ParameterError(f"floating_base must be one of {FLOATING_BASE}, got {floating_base!r}")
    facts = read_urdf_facts(urdf_path)
    lock_joints = _free_joint_policy(facts, tuple(lock_joints), floating_base, where)
    lock_joints = _mimic_policy(facts, lock_joints, mimic, where, warn)
    fixes = _check_links(facts, where, warn, fix_inertia)
    zero_range = _check_joints(facts, where, set(lock_joints))
    pkg = [str(p) for p in package_dirs]
    if fixes:  # both plants read the corrected arm (the MuJoCo plant and perturb read urdf_path)
        pkg = list(dict.fromkeys([*pkg, *source_dirs(urdf_path)]))  # the copy's meshes are still the package's
        urdf_path = _corrected_urdf(urdf_path, fixes)
    full, collision, visual = _build_full(urdf_path, pkg, load_geometry, warn)
    if full.nv == 0:
        raise URDFError(f"{where} has no movable joints")
    home_full = _apply_srdf(full, srdf, rotor_parameters)
    if lock_joints:
        geometry = (collision, visual) if load_geometry and visual is not None else None
        model, geometry, q_lock, home = _reduce(full, geometry, lock_joints, q_lock, home_full, where)
        if geometry is not None:
            collision, visual = geometry
    else:
        model, q_lock, home = full, None, home_full
    _unlimit(model, zero_range, where, warn)
    if warn:
        _note_joint_dynamics(model, where)
    g = _gravity_vector(gravity)
    if g is not None:
        model.gravity.linear = g
    robot = RobotModel(
        model=model,
        name=name or urdf_path.stem,
        urdf_path=urdf_path.resolve(),
        package_dirs=tuple(pkg),
        visual_model=visual,
        collision_model=collision,
        locked_joints=lock_joints,
        q_lock=None if q_lock is None else np.array(q_lock),
        q_home=home,
        source=source or str(urdf_path),
    )
    _check_mass_matrix(robot, facts, where)
    return robot


def load_model(
    source,
    *,
    lock_joints: Sequence[str] = (),
    q_lock=None,
    gravity=None,
    load_geometry: bool = True,
    floating_base: str = "error",
    fix_inertia: bool = False,
    mimic: str = "lock",
) -> RobotModel:
    """Load a robot model from a URDF path or a robot name, and check that its physics is usable.

    Parameters
    ----------
    source:
        A path to a URDF file, ``"two_link"`` (the paper's arm, bundled), or an
        example-robot-data name such as ``"ur5"`` or ``"panda"``.
    lock_joints:
        Joint names to remove by locking them (``pinocchio.buildReducedModel``),
        e.g. the Panda's finger joints.
    q_lock:
        Full configuration (nq of the unlocked model) the locked joints are held
        at; default: the SRDF reference posture, or neutral.
    gravity:
        A magnitude [m/s²] along −z, or a 3-vector. Default: Pinocchio's
        9.81 m/s² along −z, except for bundled robots (``"two_link"``: 9.8).
    load_geometry:
        Also load visual and collision geometry (needed for meshcat only).
    floating_base:
        ``"error"`` (default): refuse a robot with a floating base (an
        example-robot-data robot loaded with a free-flyer root) and any
        ``floating`` or ``planar`` URDF joint that is not in ``lock_joints``:
        hybridctl drives every degree of freedom with a torque, and those are not
        actuated. ``"fix"``: bolt the base to the world and lock such joints at
        the home posture, with a :class:`~hybridctl.errors.ModelWarning`.
    fix_inertia:
        Replace each moving link's inertia that misses the triangle inequality by more than
        :data:`TRIANGLE_TOL` (refused by default) by the nearest consistent one
        (:func:`nearest_consistent_inertia`), with a ModelWarning per link (before, after, relative change).
        Smaller misses are always replaced so (warned): MuJoCo refuses them. The corrected arm is written to
        :func:`cache_dir`, and ``urdf_path`` is that file: every plant simulates it.
    mimic:
        ``"lock"`` (default): lock each unlocked ``<mimic>`` follower and the joint it mimics (a mimic-coupled
        gripper's fingers) at the home posture, with one ModelWarning naming them; ``"error"``: refuse them
        (:class:`~hybridctl.errors.UnsupportedJointError`). hybridctl drives every joint on its own.

    Notes
    -----
    What loading checks, always with the link or joint name in the message
    (links that never move, the root and those fixed to it, are not checked:
    they do not enter M, C or G):

    * at least one ``<inertial>`` (a kinematic-only URDF is refused);
    * each moving link: a finite mass ≥ 0 and a finite positive semidefinite
      inertia (:class:`~hybridctl.errors.InertiaError`); principal moments that
      miss the triangle inequality by at most :data:`TRIANGLE_TOL` of λ3 load
      with a warning (rounded vendor values), more is refused;
    * joint axes are non-zero 3-vectors, and ``<mimic>`` followers are locked (``mimic``)
      (:class:`~hybridctl.errors.UnsupportedJointError`);
    * M(q_home) is not singular (:class:`~hybridctl.errors.SingularMassMatrixError`
      names the joints that carry no mass and their massless links).

    A revolute joint with ``lower="0" upper="0"`` is read as unlimited (±inf),
    with a warning. For example-robot-data robots whose loader has rotor
    parameters (the Talos family), the SRDF's armature
    ``rotorInertia · rotorGearRatio²`` is applied to ``model.armature``, as
    ``example_robot_data.load`` does.

    Raises
    ------
    ModelNotFoundError
        The path does not exist, or the name is not a known robot (the message lists them).
    URDFError
        The file is not a URDF Pinocchio can build a model from, or Pinocchio refuses an
        operation on it (e.g. locking joints). Its subclasses :class:`~hybridctl.errors.InertiaError`,
        :class:`~hybridctl.errors.SingularMassMatrixError` and
        :class:`~hybridctl.errors.UnsupportedJointError` name what is wrong.
    """
    src = resolve_source(source)
    if floating_base not in FLOATING_BASE:
        raise ParameterError(f"floating_base must be one of {FLOATING_BASE}, got {floating_base!r}")
    if src.free_flyer:
        if floating_base != "fix":
            raise UnsupportedJointError(
                f"robot {src.name!r} has a floating base (example-robot-data loads it with a free-flyer "
                f"root joint); hybridctl controls fixed-base robots: pass {_fix_base_terms()} to bolt its "
                f"base to the world{_also_massless(src, lock_joints, mimic, fix_inertia)}"
            )
        warnings.warn(f"{_fix_base_terms()}: robot {src.name!r} has a floating base; it is bolted to the world",
                      ModelWarning, stacklevel=2)
    return build_from_urdf(
        src.urdf,
        package_dirs=src.package_dirs,
        name=src.name,
        lock_joints=lock_joints,
        q_lock=q_lock,
        gravity=src.gravity if gravity is None else gravity,
        load_geometry=load_geometry,
        srdf=src.srdf,
        source=str(source),
        floating_base=floating_base,
        rotor_parameters=src.rotor_parameters,
        fix_inertia=fix_inertia,
        mimic=mimic,
    )


def _also_massless(src: _Source, lock_joints, mimic: str, fix_inertia: bool) -> str:
    """What a floating-base refusal adds when the bolted robot would be refused next for massless joints: the lock
    that gets it past both in one try ("" when none is needed or the bolted robot fails otherwise)."""
    try:
        build_from_urdf(src.urdf, package_dirs=src.package_dirs, name=src.name, lock_joints=lock_joints,
                        load_geometry=False, srdf=src.srdf, floating_base="fix", warn=False,
                        fix_inertia=fix_inertia, mimic=mimic)
    except SingularMassMatrixError as exc:
        joints = [*lock_joints, *getattr(exc, "joints", ())]
        return f" and lock its joints that carry no mass ({lock_terms(joints)})" if joints else ""
    except (URDFError, ParameterError):  # refused for another reason: said when the user gets there
        return ""
    return ""


def check_same_joints(nominal: RobotModel, actual: RobotModel) -> None:
    """Raise ModelMismatchError unless both models have the same joints, in the same order."""
    from .errors import ModelMismatchError

    a, b = nominal.model, actual.model
    na, nb = list(a.names)[1:], list(b.names)[1:]
    types_a = [a.joints[i].shortname() for i in range(1, a.njoints)]
    types_b = [b.joints[i].shortname() for i in range(1, b.njoints)]
    if na != nb or types_a != types_b:
        only_a = [j for j in na if j not in nb]
        only_b = [j for j in nb if j not in na]
        detail = []
        if only_a:
            detail.append(f"only in nominal: {only_a}")
        if only_b:
            detail.append(f"only in actual: {only_b}")
        if not detail:
            diff = [f"{x}({ta} vs {tb})" for x, y, ta, tb in zip(na, nb, types_a, types_b) if x != y or ta != tb]
            detail.append(f"differing order or type: {diff}")
        raise ModelMismatchError(
            f"actual model {actual.name!r} does not have the nominal's joints ({'; '.join(detail)})"
        )


#: Joints whose configuration is a vector space: ``integrate(q, v) = q + v`` and ``difference(q0, q1) = q1 − q0``.
_VECTOR_JOINTS = frozenset({"JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned",
                            "JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned"})


def is_vector_space(model: pin.Model) -> bool:
    """True when every joint is a bounded revolute or a prismatic one (nq = nv, q ⊖ q_d = q − q_d)."""
    return all(j.shortname() in _VECTOR_JOINTS for j in list(model.joints)[1:])


__all__ = ["is_vector_space", "read_urdf_facts", "resolve_source",
    "RobotModel",
    "load_model",
    "build_from_urdf",
    "as_robot_model",
    "check_same_joints",
    "erd_robot_names",
    "triangle_violation",
    "TRIANGLE_TOL",
    "FLOATING_BASE",
    "INERTIA_FLOOR",
    "inertia_floor",
    "nearest_consistent_inertia",
    "cache_dir",
    "MIMIC",
]
