"""The "actual" plant of Eq. (5) as a perturbed copy of the nominal URDF.

The paper's robust hybrid controller is designed on a nominal model
``M0, C0, G0`` (Eq. (7)) and run on an actual robot whose ``M, C, G`` differ
from it (Sect. 4: nominal m = 4 kg, l = 1 m; actual m = 8 kg, l = 1.2 m).
:func:`perturb` builds such an actual plant: it reads the nominal's URDF with
lxml (once per process and nominal), rescales masses, lengths, inertias and centres
of mass link by link in a copy of that tree (every other element is kept as written),
optionally adds a payload, writes the result as a new URDF and builds a
:class:`~hybridctl.models.RobotModel` from it with the nominal's locked joints,
gravity and home configuration. The written file is kept on disk
(``actual.urdf_path``) so it can be inspected or loaded by any other tool.

Physics of each perturbation, for a link with inertial origin ``c`` (its
centre of mass, CoM, in the link frame), mass ``m`` and rotational inertia
``I`` about the CoM:

* **mass** ``s_m``: ``m -> s_m m``. With ``mass_spread = σ`` each link's
  factor is further multiplied by an independent ``U(1 − σ, 1 + σ)`` draw.
* **length** ``s_l``: the link is scaled geometrically about its own frame:
  the origins of the joints whose *parent* is the link (where the next links
  attach), the CoM ``c``, and the visual / collision origins are multiplied by
  ``s_l``; mesh ``scale`` attributes are multiplied by ``s_l``, and primitive
  shapes (box size, cylinder radius and length, sphere radius) too. Joint
  axes, orientations and joint limits are unchanged. A float scales every
  link, i.e. the whole robot about its root frame.
* **rotational inertia** follows mass and length consistently, as for a body
  of fixed shape scaled by ``s_l`` with its density scaled so its mass is
  ``s_m m``: ``I -> s_m s_l² I``; ``inertia_scale = s_I`` multiplies on top
  (``I -> s_I s_m s_l² I``).
* **CoM shift** ``d`` (explicit ``com_shift`` and/or random ``com_spread``):
  ``c -> s_l c + d`` in the link frame [m]; ``I`` about the CoM is unchanged.
* **payload** ``m_p`` [kg]: a solid sphere of radius ``r`` (``I = 2/5 m_p r² 1``)
  rigidly attached by a new fixed joint at ``payload_com`` [m] in the frame of
  ``payload_frame``. Fixed joints add no degree of freedom: Pinocchio merges
  the payload's inertia into the parent body.

Every link of the result must be physical (:func:`inertia_is_physical`): a
finite mass ≥ 0 and a symmetric positive semidefinite inertia whose principal
moments satisfy the triangle inequality. Point masses (zero inertia, as in the
two-link arm) are physical.

Files
-----
The URDF is written to ``out_dir`` if given, else to :func:`cache_dir`
(``$HYBRIDCTL_CACHE`` if set, else ``$XDG_CACHE_HOME/hybridctl/urdf``, by
default ``~/.cache/hybridctl/urdf``), as ``<name>-<hash>.urdf`` where
``<hash>`` is the first 12 hex digits of a SHA-256 over the nominal URDF's
bytes and every parameter actually used (including the sampled per-link
factors). The same perturbation of the same file therefore always writes the
same file, and files are kept for inspection (delete the folder to clean up).

In the default folder, each file is also indexed by the call's inputs (``index/<key>.json``: the record,
the file's SHA-256): a later call with the same nominal URDF (its bytes), the same inputs and name, by
the same version of this module, is built from that file, without parsing, rescaling and writing the
URDF again (what a campaign's workers repeat for every sample). A file that changed, a nominal modified after loading, a
seed drawn afresh or an ``out_dir`` take the full path.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pinocchio as pin

from ._io import atomic_write
from ._validate import as_vector, positive, reject_unknown
from .errors import (
    FrameNotFoundError,
    ModelMismatchError,
    ModelNotFoundError,
    OutputFileError,
    ParameterError,
    URDFError,
)
from .models import (
    TRIANGLE_TOL,
    RobotModel,
    as_robot_model,
    build_from_urdf,
    cache_dir,
    check_same_joints,
    inertia_floor,
    source_dirs,
    unreadable_number,
)

#: Bumped whenever the writer changes what it writes, so cached files from an older version are not reused.
_FORMAT = "hybridctl.perturb/2"

#: Default relative tolerance of :func:`inertia_is_physical`.
INERTIA_TOL = 1e-9

KEYWORDS = (
    "mass_scale",
    "length_scale",
    "inertia_scale",
    "com_shift",
    "payload",
    "payload_frame",
    "payload_com",
    "payload_radius",
    "mass_spread",
    "com_spread",
    "seed",
    "out_dir",
    "name",
    "load_geometry",
)


# ------------------------------------------------------------------------------------------------
# Physical validity of a rigid body's inertia
# ------------------------------------------------------------------------------------------------
def _inertia_problem(mass, inertia, tol: float = INERTIA_TOL, triangle_tol: float | None = None) -> str | None:
    """Return why ``(mass, inertia)`` is not a physical rigid body, or None when it is.

    ``triangle_tol`` (default ``tol``) is the relative violation of the triangle inequality
    tolerated, as a fraction of the largest principal moment (see ``models.TRIANGLE_TOL``).
    """
    try:
        m = float(mass)
    except (TypeError, ValueError):
        return f"mass {mass!r} is not a number"
    if not np.isfinite(m) or m < 0:
        return f"mass {m!r} is not finite and >= 0"
    arr = np.asarray(inertia, dtype=float)
    if arr.shape != (3, 3):
        return f"inertia has shape {arr.shape}, expected (3, 3)"
    if not np.all(np.isfinite(arr)):
        return f"inertia {arr.tolist()} is not finite"
    scale = float(np.abs(arr).max())
    if scale == 0.0:
        return None  # a point mass (or a massless link)
    atol = tol * scale
    if np.abs(arr - arr.T).max() > atol:
        return f"inertia {arr.tolist()} is not symmetric"
    lam = np.linalg.eigvalsh(0.5 * (arr + arr.T))  # ascending
    if np.abs(lam).max() <= inertia_floor(m):
        return None  # numerically zero (an export's round-off): a point mass
    if lam[0] < -max(atol, inertia_floor(m)):
        return f"inertia is not positive semidefinite (principal moments {lam.tolist()})"
    t_tol = tol if triangle_tol is None else triangle_tol
    if lam[2] > lam[0] + lam[1] + max(atol, t_tol * lam[2]):
        return (
            f"principal moments {lam.tolist()} violate the triangle inequality "
            f"({lam[2]:.6g} > {lam[0]:.6g} + {lam[1]:.6g})"
        )
    return None


def inertia_is_physical(mass, inertia, tol: float = INERTIA_TOL) -> bool:
    """True when ``(mass, inertia)`` can be a rigid body.

    Parameters
    ----------
    mass:
        Mass [kg]: must be finite and ≥ 0.
    inertia:
        Rotational inertia about the centre of mass [kg·m²], shape (3, 3): must
        be finite, symmetric, positive semidefinite, and its principal moments
        ``λ`` must satisfy the triangle inequality ``λ_k ≤ λ_i + λ_j``.
    tol:
        Relative tolerance, applied as ``tol · max|I_ij|`` to the symmetry,
        semidefiniteness and triangle checks. A zero inertia (a point mass) is
        physical.
    """
    return _inertia_problem(mass, inertia, tol) is None


# ------------------------------------------------------------------------------------------------
# Where files go
# ------------------------------------------------------------------------------------------------
def _safe_name(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.+-]+", "_", text).strip("._") or "robot"


# ------------------------------------------------------------------------------------------------
# Reading and writing URDFs (lxml: the nominal's own tree, edited in place)
# ------------------------------------------------------------------------------------------------
_INERTIA_ATTRS = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")

#: Parsed nominal URDFs of this process, by path and SHA-256 of their bytes (a campaign perturbs one nominal
#: hundreds of times: it is parsed once); a few at most.
_NOMINALS: dict = {}
_NOMINALS_MAX = 8


def _parse_nominal(path: Path, data: bytes):
    """The root element of the URDF ``data`` (read from ``path``), parsed and checked (:func:`_check_inertials`)
    once per process; every perturbation edits a deep copy of it. URDFError if it is not well-formed XML or
    has an ``<inertial>`` perturb refuses."""
    from lxml import etree

    key = (str(path), hashlib.sha256(data).digest())
    root = _NOMINALS.get(key)
    if root is None:
        try:
            root = etree.fromstring(data, etree.XMLParser(remove_blank_text=False, resolve_entities=False))
        except etree.XMLSyntaxError as exc:
            raise URDFError(f"{str(path)!r} is not well-formed XML: {exc}") from exc
        if root.tag != "robot":
            raise URDFError(f"{str(path)!r} is not a URDF: its root element is <{root.tag}>, not <robot>")
        _check_inertials(root, path)  # once per parse: a refused file is never kept
        if len(_NOMINALS) >= _NOMINALS_MAX:
            _NOMINALS.pop(next(iter(_NOMINALS)))
        _NOMINALS[key] = root
    return root


def _floats(text, n: int, what: str) -> np.ndarray:
    """``"a b c"`` as a float array of ``n`` values; URDFError naming ``what`` otherwise."""
    try:
        out = np.array([float(x) for x in (text or "").split()], dtype=float)
    except ValueError:
        out = np.zeros(0)
    if out.shape != (n,):
        raise URDFError(f"{what} is {text!r}: expected {n} numbers")
    return out


def _text(values) -> str:
    """Numbers as a URDF attribute, each written so that it reads back exactly (``repr``)."""
    return " ".join(repr(float(v)) for v in np.atleast_1d(values))


def _inertial_defect(inertial) -> str | None:
    """Why Pinocchio's parser (urdfdom) reads only part of this ``<inertial>`` (a part missing, or a value it does
    not read as a number, such as ``"0.1 "`` or ``"1_0"``, which Python's ``float`` would take), or None."""
    inertia, mass = inertial.find("inertia"), inertial.find("mass")
    if inertia is None:
        return "no <inertia>"
    missing = [a for a in _INERTIA_ATTRS if a not in inertia.attrib]
    if missing:
        return f"<inertia> without {missing}"
    if mass is None or "value" not in mass.attrib:
        return "no <mass value=...>"
    texts = {"<mass value>": mass.get("value"), **{f"<inertia {a}>": inertia.get(a) for a in _INERTIA_ATTRS}}
    odd = {k: v for k, v in texts.items() if unreadable_number(v)}
    if odd:
        return f"values Pinocchio's URDF parser does not read as numbers ({odd}: write plain decimals)"
    return None


def _check_inertials(root, path: Path) -> None:
    """Refuse <inertial> elements that Pinocchio would drop while perturb scales them.

    Pinocchio's parser (urdfdom) reads only part of an ``<inertial>`` whose ``<inertia>`` lacks an attribute,
    whose ``<mass>`` has no value, or with a value it does not read as a number (what it read before: a point
    mass, or nothing): the "perturbed" model would then silently keep (or lose) what the record says was scaled.
    """
    for link in root.iterfind("link"):
        for inertial in link.iterfind("inertial"):
            what = _inertial_defect(inertial)
            if what is not None:
                raise URDFError(
                    f"link {link.get('name')!r} of {str(path)!r} has an <inertial> with {what}; Pinocchio "
                    "reads such an <inertial> only in part, so perturb refuses it: complete or correct the element"
                )


class _Link:
    """One <link> of the tree being perturbed, with its <inertial> read as numbers."""

    def __init__(self, elem, path: Path):
        self.elem, self.name = elem, elem.get("name")
        self.inertial = elem.find("inertial")
        self.mass = self.inertia = self.com = None
        if self.inertial is None:
            return
        where = f"link {self.name!r} of {str(path)!r}"
        i = self.inertial.find("inertia")
        try:
            self.mass = float(self.inertial.find("mass").get("value"))
            ixx, ixy, ixz, iyy, iyz, izz = (float(i.get(a)) for a in _INERTIA_ATTRS)
        except ValueError as exc:
            raise URDFError(f"the <inertial> of {where} has a value that is not a number: {exc}") from None
        self.inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        origin = self.inertial.find("origin")
        self.com = np.zeros(3) if origin is None or origin.get("xyz") is None else \
            _floats(origin.get("xyz"), 3, f"the <inertial> origin xyz of {where}")

    def write_inertial(self) -> None:
        """Write mass, inertia and CoM back into the tree."""
        from lxml import etree

        self.inertial.find("mass").set("value", repr(float(self.mass)))
        i = self.inertial.find("inertia")
        for a, (r, c) in zip(_INERTIA_ATTRS, ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))):
            i.set(a, repr(float(self.inertia[r, c])))
        origin = self.inertial.find("origin")
        if origin is None:  # first, as URDFs write it
            origin = etree.Element("origin", rpy="0 0 0")
            self.inertial.insert(0, origin)
            origin.tail = self.inertial.text
        origin.set("xyz", _text(self.com))


class _Tree:
    """A deep copy of the nominal's URDF tree, its links and joints, edited by :func:`perturb`."""

    def __init__(self, nominal_root, path: Path):
        import copy

        self.root, self.path = copy.deepcopy(nominal_root), path
        self.links = [_Link(e, path) for e in self.root.iterfind("link")]
        self.joints = {}
        for j in self.root.iterfind("joint"):
            parent, child = j.find("parent"), j.find("child")
            self.joints[j.get("name")] = (j, j.get("type"), None if parent is None else parent.get("link"),
                                          None if child is None else child.get("link"))

    @property
    def link_names(self) -> list[str]:
        return [lk.name for lk in self.links]

    def static_links(self) -> set[str]:
        """The root link and the links fixed to it (through fixed joints only): they never move.

        Their inertia does not enter M, C or G, so a placeholder there (vendor URDFs put tiny
        non-physical ones on sensors and antennas of the base) never blocks :func:`perturb`.
        """
        children = {c for (_, _, _, c) in self.joints.values()}
        static = {lk.name for lk in self.links if lk.name not in children}
        grew = True
        while grew:
            grew = False
            for _, kind, parent, child in self.joints.values():
                if kind == "fixed" and parent in static and child not in static:
                    static.add(child)
                    grew = True
        return static


def _write_urdf(tree: _Tree, path: Path, src: Path, digest: str) -> bytes:
    """Serialise the edited tree to ``path`` atomically, with a comment saying where it came from; the bytes
    written."""
    from lxml import etree

    comment = f"<!-- written by hybridctl.perturb from {src.name} (perturbation {digest}) -->\n"
    body = etree.tostring(tree.root, encoding="utf-8", xml_declaration=False)
    data = b'<?xml version="1.0" encoding="utf-8"?>\n' + comment.encode() + body + b"\n"
    _write_atomic(path, data)
    return data


def _write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (:func:`hybridctl._io.atomic_write`).

    Readers never see half a file. An OSError becomes :class:`~hybridctl.errors.OutputFileError`
    naming ``path``.
    """
    atomic_write(path, data, what="the perturbed URDF")


# ------------------------------------------------------------------------------------------------
# Parameter handling
# ------------------------------------------------------------------------------------------------
MAX_SCALE = 100.0
"""The largest factor (and 1/MAX_SCALE the smallest) a link's mass, length or inertia may be scaled by: a factor
outside [0.01, 100] makes another machine, not a perturbed arm (a 1e30-times-longer link simulated to the end)."""


MAX_COM_SHIFT = 2.0
"""The largest CoM shift [m] per axis (``com_shift``, ``com_spread``): more than an arm's links are long."""


def _factor(value, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ParameterError(f"{what} must be a finite number > 0, got {value!r}")
    x = float(value)
    if not np.isfinite(x) or x <= 0:
        raise ParameterError(f"{what} must be finite and > 0, got {value!r}")
    if not 1.0 / MAX_SCALE <= x <= MAX_SCALE:
        raise ParameterError(f"{what} must be in [{1.0 / MAX_SCALE:g}, {MAX_SCALE:g}] (a factor that keeps the arm "
                             f"physical), got {value!r}")
    return x


def _check_links(keys, links: list[str], what: str) -> None:
    unknown = [k for k in keys if k not in links]
    if unknown:
        raise ParameterError(f"{what} names unknown links {unknown}; the URDF's links are {links}")


def _per_link_factor(value, links: list[str], what: str) -> dict[str, float]:
    """A float -> that factor for every link; a dict -> its factors, 1 for the other links."""
    if value is None:
        return dict.fromkeys(links, 1.0)
    if isinstance(value, Mapping):
        _check_links(value, links, what)
        out = dict.fromkeys(links, 1.0)
        for link, v in value.items():
            out[link] = _factor(v, f"{what}[{link!r}]")
        return out
    x = _factor(value, what)
    return dict.fromkeys(links, x)


def _jsonable(value):
    """Inputs as they were given, made JSON-serialisable (numpy scalars/arrays -> Python)."""
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.floating,)):
        return float(value)
    if isinstance(value, Path):
        return str(value)
    return value


def _seed(seed, needed: bool):
    if seed is None:
        # Draw one so that even an unseeded perturbation can be reproduced from its record.
        return int(np.random.SeedSequence().entropy) if needed else None
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or int(seed) < 0:
        raise ParameterError(f"seed must be None or an integer >= 0, got {seed!r}")
    return int(seed)


def _resolve_payload_frame(frame, links: list[str], joints: dict) -> str:
    if not isinstance(frame, str):
        raise ParameterError(f"payload_frame must be a URDF link or joint name (str), got {frame!r}")
    if frame in links:
        return frame
    if frame in joints:
        return joints[frame][3]
    raise FrameNotFoundError(
        f"payload_frame {frame!r} is neither a link nor a joint of the URDF; its links are {links}"
    )


def _unique(name: str, taken) -> str:
    if name not in taken:
        return name
    k = 1
    while f"{name}_{k}" in taken:
        k += 1
    return f"{name}_{k}"


# ------------------------------------------------------------------------------------------------
# Geometry scaling
# ------------------------------------------------------------------------------------------------
def _scale_origin(elem, s: float, what: str) -> None:
    """Scale the translation of ``elem``'s <origin> by ``s`` (its rotation is kept as written)."""
    if s == 1.0:
        return
    origin = elem.find("origin")
    if origin is None or origin.get("xyz") is None:
        return  # at the parent frame's origin: scaling keeps it there
    origin.set("xyz", _text(s * _floats(origin.get("xyz"), 3, f"the origin xyz of {what}")))


def _scale_geometry(item, s: float, urdf_dir: Path, what: str) -> None:
    """Scale a <visual> or <collision> geometry by ``s``; make a relative mesh path absolute."""
    geometry = item.find("geometry")
    if geometry is None:
        return
    mesh = geometry.find("mesh")
    if mesh is not None:
        fname = mesh.get("filename") or ""
        # A relative path would no longer resolve once the file is written elsewhere: make it absolute.
        if fname and "://" not in fname and not os.path.isabs(fname):
            mesh.set("filename", str((urdf_dir / fname).resolve()))
        if s != 1.0:
            scale = mesh.get("scale")
            old = np.ones(3) if scale is None else _floats(scale, 3, f"the mesh scale of {what}")
            mesh.set("scale", _text(old * s))
    if s == 1.0:
        return
    for tag, attrs, n in (("box", ("size",), 3), ("cylinder", ("radius", "length"), 1), ("sphere", ("radius",), 1)):
        shape = geometry.find(tag)
        if shape is None:
            continue
        for a in attrs:
            if shape.get(a) is not None:
                shape.set(a, _text(_floats(shape.get(a), n, f"the {tag} {a} of {what}") * s))


# ------------------------------------------------------------------------------------------------
# The public entry point
# ------------------------------------------------------------------------------------------------
def perturb(
    nominal,
    *,
    mass_scale=1.0,
    length_scale=1.0,
    inertia_scale=None,
    com_shift=None,
    payload=0.0,
    payload_frame=None,
    payload_com=(0.0, 0.0, 0.0),
    payload_radius=0.05,
    mass_spread=0.0,
    com_spread=0.0,
    seed=None,
    out_dir=None,
    name=None,
    load_geometry=None,
    **unknown,
) -> RobotModel:
    """Write a perturbed copy of ``nominal``'s URDF and return it as the actual plant of Eq. (5).

    See the module docstring for the physics of each parameter. Links are URDF
    link names; a float applies to every link, a dict ``{link: factor}`` to the
    links it names (the others keep 1).

    Parameters
    ----------
    nominal:
        A URDF-backed :class:`~hybridctl.models.RobotModel` (from :func:`load_model`
        or an earlier :func:`perturb`).
    mass_scale:
        Mass factor(s) ``s_m`` [-], finite and > 0.
    length_scale:
        Length factor(s) ``s_l`` [-], finite and > 0.
    inertia_scale:
        Extra factor(s) ``s_I`` [-] on the rotational inertia, on top of ``s_m s_l²``.
    com_shift:
        ``{link: (dx, dy, dz)}`` [m]: CoM displacement in the link frame, added
        after length scaling.
    payload:
        Payload mass ``m_p`` [kg], ≥ 0 (0: none).
    payload_frame:
        URDF link name, or a joint name meaning its child link, the payload is
        attached to. Required when ``payload > 0``.
    payload_com:
        Payload centre in the ``payload_frame`` link frame [m], shape (3,); not
        length-scaled.
    payload_radius:
        Radius ``r`` [m] of the payload sphere (``I = 2/5 m_p r²``), ≥ 0.
    mass_spread:
        ``σ`` in [0, 1): each link's mass is further multiplied by an
        independent ``U(1 − σ, 1 + σ)`` factor.
    com_spread:
        ``ρ`` [m] ≥ 0: each link's CoM is further shifted by an independent
        ``U(−ρ, ρ)`` draw per axis (link frame).
    seed:
        Seed of ``np.random.default_rng``; the draws are, in this order,
        ``rng.uniform(1 − σ, 1 + σ, n_links)`` then ``rng.uniform(−ρ, ρ, (n_links, 3))``,
        links in URDF order. ``None`` with a spread > 0 draws a fresh seed and
        records it in ``perturbation["seed"]``.
    out_dir:
        Folder to write the URDF to; default :func:`cache_dir`.
    name:
        Name of the returned model and stem of the file; default ``"<nominal.name>-perturbed"``.
    load_geometry:
        Load visual/collision geometry; default: the same as the nominal.

    Returns
    -------
    RobotModel
        Same joints (order and type), locked joints at the same ``q_lock``, same
        gravity and ``q_home`` as ``nominal``; ``urdf_path`` is the written file,
        ``perturbation`` a JSON-serialisable record of every parameter used
        (inputs, the per-link factors actually applied, the payload, the seed,
        the hash), ``source`` says what it was perturbed from.

    Raises
    ------
    UnknownKeywordError
        An unknown keyword argument (also a ``TypeError``).
    ParameterError
        A bad factor (non-finite, ≤ 0), an unknown link, a payload without a
        frame, a nominal without a URDF, or a resulting moving link that is not
        physical (see :func:`inertia_is_physical`; the triangle inequality with the
        tolerance ``models.TRIANGLE_TOL`` that loading allows). Links that never move
        (the root and links fixed to it) are not checked: they do not enter M, C or G.
    OutputFileError
        The URDF cannot be written (also an ``OSError``; the message names the path).
    FrameNotFoundError
        ``payload_frame`` is not a link or joint of the URDF.
    URDFError
        The nominal's URDF is not well-formed, has an incomplete or non-numeric ``<inertial>``, or the
        result cannot be parsed by Pinocchio.
    ModelMismatchError
        ``nominal.model`` no longer matches its URDF (its total mass differs: modified after
        loading), or the perturbed model does not have the nominal's joints (should not happen).

    Examples
    --------
    The paper's actual arm (Sect. 4: m1 = m2 = 8 kg, l1 = l2 = 1.2 m) from its nominal one:

    >>> import hybridctl as hc  # doctest: +SKIP
    >>> nominal = hc.load_model("two_link")  # doctest: +SKIP
    >>> actual = hc.perturb(nominal, mass_scale=2.0, length_scale=1.2)  # doctest: +SKIP
    """
    reject_unknown("perturb()", unknown, KEYWORDS)
    inputs = {
        "mass_scale": mass_scale,
        "length_scale": length_scale,
        "inertia_scale": inertia_scale,
        "com_shift": com_shift,
        "payload": payload,
        "payload_frame": payload_frame,
        "payload_com": payload_com,
        "payload_radius": payload_radius,
        "mass_spread": mass_spread,
        "com_spread": com_spread,
        "seed": seed,
    }
    reuse = _Reuse.of(nominal, inputs, out_dir, name)
    if reuse is not None and reuse.entry is not None:  # written before from the same inputs: built from that file
        return _build(reuse.nominal, reuse.path, reuse.src, reuse.entry["record"], load_geometry, reuse.entry["name"])
    nominal, src, src_bytes, tree = _read_nominal(nominal)
    links, joints = tree.link_names, tree.joints
    static = tree.static_links()

    # -- parameters -------------------------------------------------------------------------------
    factors = _link_factors(links, mass_scale, length_scale, inertia_scale, com_shift, mass_spread, com_spread, seed)
    m_pay = positive(payload, "payload", allow_zero=True)
    arm_mass = float(sum(inertia.mass for inertia in nominal.model.inertias))
    if m_pay > MAX_SCALE * arm_mass:
        raise ParameterError(f"payload={m_pay!r} kg is more than {MAX_SCALE:g} times the arm's mass ({arm_mass:.4g} "
                             "kg): not a payload the arm can carry")
    frame_link = None
    if payload_frame is not None:
        frame_link = _resolve_payload_frame(payload_frame, links, joints)
    if m_pay > 0 and frame_link is None:
        raise ParameterError(
            f"payload={m_pay} kg needs payload_frame=<link or joint name> to attach it to; "
            f"the links are {links}"
        )
    p_com = as_vector(payload_com, 3, "payload_com")
    r_pay = positive(payload_radius, "payload_radius", allow_zero=True)
    geometry = nominal.visual_model is not None if load_geometry is None else bool(load_geometry)

    # -- apply, link by link; payload; validate ---------------------------------------------------
    per_link = _scaled_links(tree, factors, static, src)
    payload_record = None
    if m_pay > 0:
        payload_record = _add_payload(tree, m_pay, r_pay, p_com, payload_frame, frame_link)
    _validate_result(tree, per_link, static)

    # -- record, name, write ----------------------------------------------------------------------
    record = _record(nominal, src, src_bytes, inputs, factors["seed"], per_link, payload_record)
    model_name = name if name is not None else f"{nominal.name}-perturbed"
    if not isinstance(model_name, str) or not model_name:
        raise ParameterError(f"name must be a non-empty string, got {name!r}")
    folder = Path(out_dir).expanduser() if out_dir is not None else cache_dir()
    path = (folder / f"{_safe_name(model_name)}-{record['hash']}.urdf").resolve()
    data = _write_urdf(tree, path, src, record["hash"])
    record["urdf_path"] = str(path)
    if reuse is not None:
        reuse.remember(record, data, _model_mass(nominal), model_name)
    return _build(nominal, path, src, record, geometry, model_name)


def _build(nominal, path: Path, src: Path, record: dict, load_geometry, name: str) -> RobotModel:
    """The perturbed RobotModel from its written URDF ``path`` (joints, locks, gravity, home and armature of
    ``nominal``; ``record`` as its ``perturbation``)."""
    geometry = nominal.visual_model is not None if load_geometry is None else bool(load_geometry)
    actual = build_from_urdf(
        path,
        package_dirs=tuple(dict.fromkeys([*nominal.package_dirs, *source_dirs(src)])),  # its meshes: the nominal's
        name=name,
        lock_joints=nominal.locked_joints,
        q_lock=nominal.q_lock,
        gravity=np.array(nominal.model.gravity.linear),
        load_geometry=geometry,
        source=f"perturb({nominal.source or nominal.name!r}, nominal URDF {str(src)!r})",
        warn=False,
    )
    actual.q_home = np.array(nominal.q_home, dtype=float).copy()
    actual.perturbation = record
    check_same_joints(nominal, actual)
    # Rotor inertia reflected through the gearbox is a property of the drives, not of the links:
    # it comes from the nominal's SRDF and is not in the written URDF.
    actual.model.armature = np.array(nominal.model.armature, dtype=float)
    return actual


def _canonical(value):
    """``value`` as a JSON-serialisable structure that keeps its types (so that 1 and "1" differ); TypeError for
    anything else (then nothing is reused)."""
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, (int, float)):
        return [type(value).__name__, repr(value)]
    if isinstance(value, (np.integer, np.floating)):
        return ["np", value.dtype.str, repr(value.item())]
    if isinstance(value, np.ndarray):
        return ["nd", value.dtype.str, list(value.shape), _canonical(value.tolist())]
    if isinstance(value, (list, tuple)):
        return [type(value).__name__, [_canonical(v) for v in value]]
    if isinstance(value, Mapping):
        return ["map", [[_canonical(k), _canonical(v)] for k, v in value.items()]]
    raise TypeError(type(value).__name__)


def _model_mass(robot: RobotModel) -> float:
    """The total mass of a RobotModel's bodies (what :func:`_read_nominal` compares with its URDF's)."""
    return sum(robot.model.inertias[i].mass for i in range(robot.model.njoints))


_SOURCE: list = []  # this module's source hash, read once


class _Reuse:
    """The perturbed URDFs written before, by their inputs: a perturbation of the same nominal URDF (its bytes),
    with the same inputs (types included), name and folder, by this very code (its source hash), is the
    same file and record; it is built from that file, without parsing, rescaling and writing the URDF again.
    An index entry ``<cache_dir()>/index/<key>.json`` holds the record, the file's
    SHA-256, the model's name and the nominal model's total mass (a nominal modified after loading takes
    the full path, which refuses it); a file that changed or vanished is written again."""

    def __init__(self, nominal, src: Path, path: Path, entry_path: Path):
        self.nominal, self.src, self.entry_path = nominal, src, entry_path
        self.path, self.entry = path, None

    @classmethod
    def of(cls, nominal, inputs: dict, out_dir, name):
        """The reuse slot of this call, or None where nothing can be reused (an unseeded spread, odd inputs)."""
        if inputs["seed"] is None and (inputs["mass_spread"] or inputs["com_spread"]):
            return None  # a fresh seed is drawn: never the same perturbation
        if out_dir is not None:
            return None  # a folder of the caller's: only the URDF goes there, as before
        if isinstance(nominal, pin.Model) or not isinstance(nominal, RobotModel) or nominal.urdf_path is None:
            return None
        try:
            src = Path(nominal.urdf_path)
            src_bytes = src.read_bytes()
            if not _SOURCE:
                _SOURCE.append(hashlib.sha256(Path(__file__).read_bytes()).hexdigest())
            material = json.dumps([_FORMAT, _SOURCE[0], hashlib.sha256(src_bytes).hexdigest(), str(src),
                                   _canonical(inputs), _canonical(name)], sort_keys=True)
        except (OSError, TypeError, ValueError):
            return None
        digest = hashlib.sha256(material.encode()).hexdigest()[:32]
        slot = cls(nominal, src, None, cache_dir() / "index" / f"{digest}.json")
        slot._look()
        return slot

    def _look(self) -> None:
        try:
            entry = json.loads(self.entry_path.read_text())
            path = Path(entry["record"]["urdf_path"])
            if entry["format"] != _FORMAT or not isinstance(entry["name"], str):
                return
            if hashlib.sha256(path.read_bytes()).hexdigest() != entry["urdf_sha256"]:
                return
        except (OSError, ValueError, KeyError, TypeError):
            return
        if _model_mass(self.nominal) != float(entry["nominal_mass"]):
            return  # the nominal model is not the one perturbed then (modified after loading?): the full path
        self.path, self.entry = path, entry

    def remember(self, record: dict, data: bytes, nominal_mass: float, name: str) -> None:
        """Index what was just written (best effort: an index that cannot be written is skipped)."""
        entry = {"format": _FORMAT, "record": record, "urdf_sha256": hashlib.sha256(data).hexdigest(),
                 "nominal_mass": nominal_mass, "name": name}
        try:
            atomic_write(self.entry_path, json.dumps(entry, sort_keys=True, allow_nan=False),
                         what="the perturbation index")
        except (OutputFileError, ValueError):
            pass


# ------------------------------------------------------------------------------------------------
# The steps of perturb(), in order
# ------------------------------------------------------------------------------------------------
def _read_nominal(nominal):
    """(nominal RobotModel, URDF path, its bytes, a :class:`_Tree` to edit), refusing what perturb cannot
    rewrite."""
    if isinstance(nominal, pin.Model) or (isinstance(nominal, RobotModel) and nominal.urdf_path is None):
        what = "a bare pinocchio.Model" if isinstance(nominal, pin.Model) else f"model {nominal.name!r}"
        raise ParameterError(
            f"perturb needs a URDF-backed model (it rewrites the URDF), but got {what} without a "
            "urdf_path; load it with hybridctl.load_model(<urdf path or robot name>)"
        )
    nominal = as_robot_model(nominal)
    src = Path(nominal.urdf_path)
    if not src.is_file():
        raise ModelNotFoundError(f"the nominal's URDF {str(src)!r} does not exist any more")
    src_bytes = src.read_bytes()
    root = _parse_nominal(src, src_bytes)
    tree = _Tree(root, src)
    # perturb works from the file: refuse a nominal whose in-memory model no longer matches it.
    # (A mass urdfdom cannot read, e.g. "nan" on a link that never moves, is dropped by Pinocchio.)
    m_file = sum(lk.mass for lk in tree.links if lk.mass is not None and np.isfinite(lk.mass))
    m_model = sum(nominal.model.inertias[i].mass for i in range(nominal.model.njoints))
    if not abs(m_file - m_model) <= 1e-9 * max(1.0, m_file):
        raise ModelMismatchError(
            f"the nominal model's total mass {m_model:.9g} kg differs from its URDF's {m_file:.9g} kg "
            f"({str(src)!r}); perturb rewrites the URDF, so a model modified after loading cannot be "
            "perturbed: write the modified parameters into a URDF and load that"
        )
    return nominal, src, src_bytes, tree


def _link_factors(links, mass_scale, length_scale, inertia_scale, com_shift, mass_spread, com_spread, seed) -> dict:
    """The per-link factors and shifts, with the random draws (see :func:`perturb`'s ``seed``)."""
    shifts = {}
    if com_shift is not None:
        if not isinstance(com_shift, Mapping):
            raise ParameterError(f"com_shift must be a dict {{link: (dx, dy, dz)}} [m], got {com_shift!r}")
        _check_links(com_shift, links, "com_shift")
        shifts = {k: as_vector(v, 3, f"com_shift[{k!r}]") for k, v in com_shift.items()}
        for k, v in shifts.items():
            if not np.all(np.abs(v) <= MAX_COM_SHIFT):
                raise ParameterError(f"com_shift[{k!r}] must be at most {MAX_COM_SHIFT:g} m per axis (a CoM inside an "
                                     f"arm's reach), got {v.tolist()}")
    sigma_m = positive(mass_spread, "mass_spread", allow_zero=True)
    if sigma_m >= 1.0:
        raise ParameterError(
            f"mass_spread must be in [0, 1) so that every factor stays > 0, got {mass_spread!r}"
        )
    rho_c = positive(com_spread, "com_spread", allow_zero=True)
    if rho_c > MAX_COM_SHIFT:
        raise ParameterError(f"com_spread must be at most {MAX_COM_SHIFT:g} m (a CoM inside an arm's reach), got "
                             f"{com_spread!r}")
    seed_used = _seed(seed, needed=sigma_m > 0 or rho_c > 0)
    n = len(links)
    if sigma_m > 0 or rho_c > 0:
        rng = np.random.default_rng(seed_used)
        spread_m = rng.uniform(1.0 - sigma_m, 1.0 + sigma_m, size=n)
        spread_c = rng.uniform(-rho_c, rho_c, size=(n, 3))
    else:
        spread_m, spread_c = np.ones(n), np.zeros((n, 3))
    return {
        "mass": _per_link_factor(mass_scale, links, "mass_scale"),
        "length": _per_link_factor(length_scale, links, "length_scale"),
        "inertia": _per_link_factor(inertia_scale, links, "inertia_scale"),
        "shifts": shifts,
        "spread_m": spread_m,
        "spread_c": spread_c,
        "seed": seed_used,
    }


def _scaled_links(tree: _Tree, factors: dict, static: set[str], src: Path) -> dict:
    """Scale every link in place (mass, CoM, inertia, geometry) and every joint origin; the per-link record."""
    urdf_dir = src.parent
    per_link = {}
    for i, link in enumerate(tree.links):
        ln = link.name
        sl = factors["length"][ln]
        sm = factors["mass"][ln] * float(factors["spread_m"][i])
        rot = sm * sl**2 * factors["inertia"][ln]
        shift = factors["shifts"].get(ln, np.zeros(3)) + factors["spread_c"][i]
        entry = {
            "length_factor": sl,
            "mass_scale": factors["mass"][ln],
            "mass_spread_factor": float(factors["spread_m"][i]),
            "mass_factor": sm,
            "inertia_scale": factors["inertia"][ln],
            "inertia_factor": rot,
        }
        if link.inertial is not None:
            entry.update(_scale_inertial(link, sl, sm, rot, shift, ln in static, src))
        else:
            entry.update(mass_nominal=0.0, mass=0.0, com_shift=[0.0, 0.0, 0.0], com=None)
        for kind in ("visual", "collision"):
            for item in link.elem.iterfind(kind):
                what = f"a <{kind}> of link {ln!r} of {str(src)!r}"
                _scale_origin(item, sl, what)
                _scale_geometry(item, sl, urdf_dir, what)
        per_link[ln] = entry
    for name, (elem, _, parent, _) in tree.joints.items():
        _scale_origin(elem, factors["length"].get(parent, 1.0), f"joint {name!r} of {str(src)!r}")
    return per_link


def _scale_inertial(link: _Link, sl: float, sm: float, rot: float, shift, static: bool, src: Path) -> dict:
    m0 = link.mass
    if not static:
        problem = _inertia_problem(m0, link.inertia, triangle_tol=TRIANGLE_TOL)
        if problem is not None:
            raise ParameterError(f"link {link.name!r} is not physical in the nominal URDF {str(src)!r}: {problem}")
    link.com = sl * link.com + shift
    link.mass = m0 * sm
    link.inertia = link.inertia * rot
    link.write_inertial()
    return {
        "mass_nominal": m0,
        "mass": float(link.mass),
        "com_shift": [float(x) for x in shift],
        "com": [float(x) for x in link.com],
    }


def _add_payload(tree: _Tree, m_pay, r_pay, p_com, payload_frame, frame_link) -> dict:
    """Append the payload sphere as a new link on a new fixed joint; its record."""
    from lxml import etree

    taken = set(tree.link_names) | set(tree.joints)
    pl_name = _unique("hybridctl_payload", taken)
    pj_name = _unique("hybridctl_payload_joint", taken | {pl_name})
    i_pay = 0.4 * m_pay * r_pay**2
    if len(tree.root):
        tree.root[-1].tail = "\n  "  # the new elements indented as the nominal's top level usually is
    link = etree.SubElement(tree.root, "link", name=pl_name)
    inertial = etree.SubElement(link, "inertial")
    etree.SubElement(inertial, "origin", xyz="0 0 0", rpy="0 0 0")
    etree.SubElement(inertial, "mass", value=repr(float(m_pay)))
    zero = repr(0.0)
    etree.SubElement(inertial, "inertia", ixx=repr(i_pay), ixy=zero, ixz=zero, iyy=repr(i_pay), iyz=zero,
                     izz=repr(i_pay))
    if r_pay > 0:
        visual = etree.SubElement(link, "visual", name=f"{pl_name}_visual")
        etree.SubElement(etree.SubElement(visual, "geometry"), "sphere", radius=repr(float(r_pay)))
    joint = etree.SubElement(tree.root, "joint", name=pj_name, type="fixed")
    etree.SubElement(joint, "parent", link=frame_link)
    etree.SubElement(joint, "child", link=pl_name)
    etree.SubElement(joint, "origin", xyz=_text(p_com), rpy="0 0 0")
    for elem in (link, joint):
        etree.indent(elem, space="  ", level=1)
    link.tail, joint.tail = "\n  ", "\n"
    tree.links.append(_Link(link, tree.path))
    tree.joints[pj_name] = (joint, "fixed", frame_link, pl_name)
    return {
        "mass": m_pay,
        "frame": payload_frame,
        "parent_link": frame_link,
        "com": [float(x) for x in p_com],
        "radius": r_pay,
        "inertia": i_pay,
        "link": pl_name,
        "joint": pj_name,
    }


def _validate_result(tree: _Tree, per_link: dict, static: set[str]) -> None:
    """Every moving link of the perturbed robot must be physical (:func:`inertia_is_physical`)."""
    for link in tree.links:
        if link.inertial is None or link.name in static:
            continue
        problem = _inertia_problem(link.mass, link.inertia, triangle_tol=TRIANGLE_TOL)
        if problem is not None:
            e = per_link.get(link.name, {})
            raise ParameterError(
                f"perturbed link {link.name!r} is not physical: {problem} "
                f"(mass factor {e.get('mass_factor')}, length factor {e.get('length_factor')}, "
                f"inertia factor {e.get('inertia_factor')})"
            )


def _record(nominal, src: Path, src_bytes: bytes, inputs: dict, seed_used, per_link: dict, payload_record) -> dict:
    """The JSON-serialisable record of the perturbation, with its content hash."""
    record = {
        "format": _FORMAT,
        "nominal": {
            "name": nominal.name,
            "source": nominal.source,
            "urdf_path": str(src),
            "urdf_sha256": hashlib.sha256(src_bytes).hexdigest(),
        },
        "inputs": _jsonable(inputs),
        "seed": seed_used,
        "links": per_link,
        "payload": payload_record,
    }
    # The hash covers what was applied, not how it was asked: mass_scale=2 and {each link: 2} share a file.
    applied = {"format": _FORMAT, "links": per_link, "payload": payload_record}
    canonical = json.dumps(applied, sort_keys=True, allow_nan=False).encode()
    record["hash"] = hashlib.sha256(src_bytes + b"\0" + canonical).hexdigest()[:12]
    return record


__all__ = ["perturb", "inertia_is_physical", "cache_dir", "INERTIA_TOL", "MAX_SCALE", "MAX_COM_SHIFT"]
