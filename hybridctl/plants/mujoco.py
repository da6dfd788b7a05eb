"""The actual plant, Eq. (5), stepped by MuJoCo: a second, independent simulator.

:class:`MujocoPlant` drives the same controllers as :class:`~hybridctl.plants.PinocchioPlant` (the
protocol :class:`hybridctl.protocol.Plant`), with the torque held over each control period
(zero-order hold) and MuJoCo's RK4 at ``timestep = dt / substeps``. Its MJCF is built in memory from
the *actual* URDF (the file :func:`hybridctl.perturb` writes, or any URDF a RobotModel came from):

* visual and collision elements are removed (no meshes to resolve, no contacts);
* joints the model locked (e.g. the Panda's fingers) become fixed joints at the posture the model
  locked them at (``RobotModel.q_lock``: the SRDF's, not zero);
* no static-body fusion (``fusestatic=false``; MuJoCo's URDF import turns it on, and fusing a link of mass 0
  that carries an inertia, a vendor's flange or grasp frame, drops that inertia, which Pinocchio keeps);
* no inertia balancing (``balanceinertia=false``); a body whose principal inertia is below
  ``boundinertia`` (the two-link arm's point masses, which MuJoCo refuses) is raised to it
  (default 1e-10 kg·m², negligible against the arm's ~kg·m²), and recorded in ``describe()``;
* joint limits, URDF ``<dynamics>`` damping and friction and the URDF effort limits are switched off
  in MuJoCo (they are not in the rigid-body model (5) that Pinocchio integrates; torque limits are
  applied by :meth:`MujocoPlant.limit`, exactly as in the Pinocchio plant);
* gravity is the model's (the paper's 9.8 m/s² for the two-link arm, not MuJoCo's 9.81);
* unmodelled joint dynamics (:mod:`hybridctl.plants.unmodelled`) are MuJoCo's own ``damping``,
  ``armature`` and ``frictionloss`` (Coulomb friction as a soft constraint).

Joints are matched by name; a continuous joint (Pinocchio's cos/sin pair) is MuJoCo's hinge angle.
The disturbance τ_d is applied as ``qfrc_applied``, held over each MuJoCo step at its mid-time value.
A MuJoCo load error reaches the user as :class:`~hybridctl.errors.URDFError` saying what to change.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin

from .._validate import positive
from ..errors import OptionalDependencyError, ParameterError, URDFError, in_callers_terms
from ._base import PlantBase
from .unmodelled import unmodelled_spec

#: Default lower bound on the principal inertias of MuJoCo bodies [kg·m²] (MuJoCo rejects point masses).
BOUNDINERTIA = 1e-10


def import_mujoco():
    """The ``mujoco`` module, or OptionalDependencyError naming the pip extra that installs it."""
    try:
        import mujoco
    except ImportError as exc:
        raise OptionalDependencyError(
            "the MuJoCo plant needs the 'mujoco' package: pip install 'hybridctl[mujoco]' "
            f"(or pip install 'mujoco>=3.1'); import failed: {exc}") from exc
    return mujoco


def _joint_offset(joint: ET.Element, motion: pin.SE3) -> None:
    """Make ``joint`` fixed at ``motion`` (the joint's own motion at its locked value): its origin absorbs it."""
    origin = joint.find("origin")
    xyz = np.zeros(3) if origin is None else np.array([float(x) for x in origin.get("xyz", "0 0 0").split()])
    rpy = np.zeros(3) if origin is None else np.array([float(x) for x in origin.get("rpy", "0 0 0").split()])
    new = pin.SE3(pin.rpy.rpyToMatrix(*rpy), xyz) * motion
    if origin is None:
        origin = ET.SubElement(joint, "origin")
    origin.set("xyz", " ".join(repr(float(x)) for x in new.translation))
    origin.set("rpy", " ".join(repr(float(x)) for x in pin.rpy.matrixToRpy(new.rotation)))
    joint.set("type", "fixed")
    for tag in ("axis", "limit", "mimic", "dynamics", "calibration", "safety_controller"):
        for el in joint.findall(tag):
            joint.remove(el)


def _locked_values(robot) -> dict:
    """Locked joint name -> its motion (SE3, in the joint's frame) at the value it was locked at (``q_lock`` of
    the unlocked URDF model): any joint type, a floating base included."""
    if not robot.locked_joints:
        return {}
    full = pin.buildModelFromUrdf(str(robot.urdf_path))
    q_lock = pin.neutral(full) if robot.q_lock is None else robot.q_lock
    data = full.createData()
    pin.forwardKinematics(full, data, q_lock)
    out = {}
    for name in robot.locked_joints:
        jid = full.getJointId(name)
        out[name] = full.jointPlacements[jid].inverse() * data.liMi[jid]  # liMi = placement · motion(q)
    return out


def urdf_for_mujoco(robot) -> str:
    """The URDF text of ``robot`` as MuJoCo should load it: no geometry, locked joints fixed at their posture.

    Parameters
    ----------
    robot:
        A :class:`~hybridctl.models.RobotModel` with a ``urdf_path``.
    """
    if robot.urdf_path is None:
        raise ParameterError(f"the MuJoCo plant needs a URDF file; {robot!r} was built in code (no urdf_path)")
    try:
        tree = ET.parse(str(robot.urdf_path))
    except (ET.ParseError, OSError) as exc:
        raise URDFError(f"could not read {str(robot.urdf_path)!r} for MuJoCo: {exc}") from exc
    root = tree.getroot()
    for link in root.iter("link"):
        for tag in ("visual", "collision"):
            for el in link.findall(tag):
                link.remove(el)
    for tag in ("mujoco", "transmission", "gazebo"):
        for el in root.findall(tag):
            root.remove(el)
    locked = _locked_values(robot)
    static = _static_links(root, set(locked))
    for link in root.iter("link"):
        inertial = link.find("inertial")
        if link.get("name") in static and inertial is not None:  # welded to the world: no part in the dynamics
            link.remove(inertial)
        else:  # what hybridctl loads as a point mass, MuJoCo gets as one (not its round-off)
            _point_mass_as_zero(inertial)
    for joint in root.iter("joint"):
        name = joint.get("name")
        if name in locked:
            _joint_offset(joint, locked[name])
    return ET.tostring(root, encoding="unicode")


def _static_links(root, locked: set) -> set:
    """The links welded to the root link: every joint between them and the root is fixed (or locked). Their
    inertia plays no part in the dynamics of a fixed-base arm; MuJoCo would still check it (tiago's antennas, fixed
    to its base, carry a tensor that is not positive definite, which Pinocchio merges into the world)."""
    children = {}
    child_links = set()
    for joint in root.iter("joint"):
        parent, child = joint.find("parent"), joint.find("child")
        if parent is None or child is None:
            continue
        children.setdefault(parent.get("link"), []).append((joint.get("type"), joint.get("name"), child.get("link")))
        child_links.add(child.get("link"))
    roots = [link.get("name") for link in root.iter("link") if link.get("name") not in child_links]
    static, todo = set(roots[:1]), list(roots[:1])
    while todo:
        for kind, name, child in children.get(todo.pop(), []):
            if (kind == "fixed" or name in locked) and child not in static:
                static.add(child)
                todo.append(child)
    return static


def _point_mass_as_zero(inertial) -> None:
    """An ``<inertial>`` whose principal moments are all below :func:`hybridctl.models.inertia_floor` of its mass
    (an export's round-off, which :func:`~hybridctl.models.load_model` takes as a point mass) written with a zero
    inertia: MuJoCo refuses such a tensor when it is not positive definite (tiago's antennas: 1e-8 kg·m² with
    products of inertia larger than the moments), and raises a zero one to ``boundinertia``."""
    from ..models import inertia_floor

    el = None if inertial is None else inertial.find("inertia")
    mass_el = None if inertial is None else inertial.find("mass")
    if el is None or mass_el is None:
        return
    try:
        mass = float(mass_el.get("value", "0"))
        v = {k: float(el.get(k, "0")) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
    except ValueError:
        return
    tensor = np.array([[v["ixx"], v["ixy"], v["ixz"]], [v["ixy"], v["iyy"], v["iyz"]], [v["ixz"], v["iyz"], v["izz"]]])
    if not np.all(np.isfinite(tensor)) or np.abs(tensor).max() == 0.0:
        return
    if np.abs(np.linalg.eigvalsh(tensor)).max() <= inertia_floor(mass):
        for k in v:
            el.set(k, "0")


def _flat(exc) -> str:
    return " ".join(str(exc).split()).rstrip(".")


def _load_hint(message: str) -> str:
    low = message.lower()
    found = re.search(r"Element name '([^']*)'", message)
    link = f"link {found.group(1)!r}" if found and found.group(1) else "a link"
    if "a + b >= c" in low or "triangle" in low:  # MuJoCo's "inertia must satisfy A + B >= C"
        return ("an <inertial> is not physical (its principal moments must satisfy the triangle inequality): "
                + in_callers_terms("load the model with fix_inertia=True", "pass --fix-inertia"))
    if "mass and inertia" in low or "inertia must" in low or "mjminval" in low:
        way = in_callers_terms("pass MujocoPlant(boundmass=..., boundinertia=...) (MuJoCo then differs from "
                               "Pinocchio by that much)", "lock the joint that moves it (--lock JOINT)")
        return f"{link} moves but has (near-)zero mass or inertia: give it an <inertial> with mass > 0 in the URDF, " \
            f"or {way}"
    if "inertia" in low:
        return "an <inertial> is not physical"
    if "mimic" in low or "equality" in low:
        return f"a mimic joint MuJoCo cannot express: lock it ({in_callers_terms('lock_joints=[...]', '--lock')})"
    return "check the URDF (MuJoCo's message is above)"


def _set_damping(joint, b: float) -> None:
    """Linear viscous damping b [N·m·s/rad] (MuJoCo >= 4 stores a polynomial [b, b2, b3]; 3.x a scalar)."""
    if np.ndim(joint.damping):
        joint.damping = np.array([b] + [0.0] * (np.size(joint.damping) - 1))
    else:
        joint.damping = b


def build_mujoco_model(robot, *, boundinertia: float = BOUNDINERTIA, boundmass: float = 0.0, unmodelled=None):
    """The ``mujoco.MjModel`` of ``robot``'s URDF: see the module docstring for every setting.

    Parameters
    ----------
    robot:
        RobotModel with a ``urdf_path``.
    boundinertia:
        Lower bound [kg·m²] on bodies' principal inertias (MuJoCo refuses point masses).
    boundmass:
        Lower bound [kg] on bodies' masses (default 0: none).
    unmodelled:
        An :class:`~hybridctl.plants.unmodelled.Unmodelled` (validated) or None.

    Raises
    ------
    URDFError
        MuJoCo cannot load the URDF; the message says what to change.
    OptionalDependencyError
        mujoco is not installed.
    """
    mujoco = import_mujoco()
    xml = urdf_for_mujoco(robot)
    try:
        spec = mujoco.MjSpec.from_string(xml)
    except Exception as exc:  # mujoco raises ValueError
        raise URDFError(f"MuJoCo cannot parse {str(robot.urdf_path)!r}: {_flat(exc)}; {_load_hint(str(exc))}") \
            from exc
    spec.compiler.balanceinertia = False
    spec.compiler.fusestatic = False  # MuJoCo's URDF import turns it on; fusing drops a massless link's inertia
    spec.compiler.boundinertia = float(boundinertia)
    spec.compiler.boundmass = float(boundmass)
    spec.compiler.discardvisual = True
    spec.option.gravity = np.asarray(robot.gravity, dtype=float)
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_RK4
    spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    index = {name: i for i, name in enumerate(robot.dof_names)}
    for joint in spec.joints:
        joint.limited = mujoco.mjtLimited.mjLIMITED_FALSE
        joint.actfrclimited = mujoco.mjtLimited.mjLIMITED_FALSE
        i = index.get(joint.name)
        um = unmodelled is not None and i is not None
        _set_damping(joint, float(unmodelled.damping[i]) if um else 0.0)
        joint.armature = float(unmodelled.armature[i]) if um else 0.0
        joint.frictionloss = float(unmodelled.friction[i]) if um else 0.0
    try:
        return spec.compile()
    except Exception as exc:
        raise URDFError(f"MuJoCo cannot load {str(robot.urdf_path)!r}: {_flat(exc)}; {_load_hint(str(exc))}") \
            from exc


def _joint_map(robot, mjmodel, mujoco):
    """Index arrays between Pinocchio (q, v) and MuJoCo (qpos, qvel), matched by joint name."""
    model = robot.model
    simple_q, simple_mj, circ_q, circ_mj, v_pin, v_mj = [], [], [], [], [], []
    for jid in range(1, model.njoints):
        name, j = model.names[jid], model.joints[jid]
        mid = mujoco.mj_name2id(mjmodel, mujoco.mjtObj.mjOBJ_JOINT, name)
        if mid < 0:
            raise URDFError(f"joint {name!r} of the Pinocchio model is not in MuJoCo's model of "
                            f"{str(robot.urdf_path)!r} (MuJoCo has {mjmodel.njnt} joints)")
        if j.nv != 1:
            raise ParameterError(f"the MuJoCo plant supports 1-DoF joints only; {name!r} is {j.shortname()}")
        qadr, dadr = int(mjmodel.jnt_qposadr[mid]), int(mjmodel.jnt_dofadr[mid])
        if j.nq == 1:
            simple_q.append(j.idx_q)
            simple_mj.append(qadr)
        else:
            circ_q.append(j.idx_q)
            circ_mj.append(qadr)
        v_pin.append(j.idx_v)
        v_mj.append(dadr)
    if mjmodel.nv != model.nv:
        way = in_callers_terms("lock_joints=[...]", "--lock JOINT")
        raise URDFError(f"MuJoCo's model of {str(robot.urdf_path)!r} has nv={mjmodel.nv}, Pinocchio's nv={model.nv}"
                        f" (a joint MuJoCo adds or drops: lock it, {way})")
    arr = lambda x: np.asarray(x, dtype=int)  # noqa: E731
    return arr(simple_q), arr(simple_mj), arr(circ_q), arr(circ_mj), arr(v_pin), arr(v_mj)


class MujocoPlant(PlantBase):
    """The actual arm stepped by MuJoCo (RK4 at ``dt / substeps``) with a held torque.

    Parameters
    ----------
    actual:
        A :class:`~hybridctl.models.RobotModel` with a URDF file (e.g. from :func:`~hybridctl.perturb`).
    substeps:
        MuJoCo steps per control period (default 10: 0.1 ms at 1 kHz).
    unmodelled:
        Unmodelled joint dynamics ``{"damping", "armature", "friction"}`` (scalars or per joint, SI),
        MuJoCo's ``damping``, ``armature`` and ``frictionloss``; see :mod:`hybridctl.plants.unmodelled`.
    torque_limits:
        As for :class:`~hybridctl.plants.PinocchioPlant` (default: the URDF effort limits, if any).
    max_velocity:
        |v| above this [rad/s] counts as divergence (as does any non-finite state).
    boundinertia:
        Lower bound on bodies' principal inertias [kg·m²] (default 1e-10; MuJoCo refuses point masses).
    boundmass:
        Lower bound on bodies' masses [kg] (default 0; for URDFs with massless moving links).

    Raises
    ------
    OptionalDependencyError
        mujoco is not installed (``pip install 'hybridctl[mujoco]'``).
    URDFError
        MuJoCo cannot load the URDF (the message says what to change).
    """

    name = "mujoco"

    def __init__(self, actual, *, substeps: int = 10, unmodelled=None, torque_limits=None,
                 max_velocity: float = 1e4, boundinertia: float = BOUNDINERTIA, boundmass: float = 0.0):
        self._mj = import_mujoco()
        self._setup(actual, substeps=substeps, torque_limits=torque_limits, max_velocity=max_velocity)
        self.boundinertia = positive(boundinertia, "boundinertia", allow_zero=True)
        self.boundmass = positive(boundmass, "boundmass", allow_zero=True)
        self.unmodelled = unmodelled_spec(unmodelled, self.robot.dof_names, self.robot.joint_dynamics)
        self.mjmodel = build_mujoco_model(self.robot, boundinertia=self.boundinertia,
                                          boundmass=self.boundmass, unmodelled=self.unmodelled)
        self.mjdata = self._mj.MjData(self.mjmodel)
        self._qs, self._qs_mj, self._qc, self._qc_mj, self._v, self._v_mj = _joint_map(
            self.robot, self.mjmodel, self._mj)
        self.reset(pin.neutral(self.robot.model), np.zeros(self.robot.nv))

    # -- state conversion -------------------------------------------------------------------------------
    def _to_mujoco(self, q, v) -> None:
        d = self.mjdata
        d.qpos[self._qs_mj] = q[self._qs]
        if self._qc.size:
            d.qpos[self._qc_mj] = np.arctan2(q[self._qc + 1], q[self._qc])
        d.qvel[self._v_mj] = v[self._v]

    def _from_mujoco(self) -> None:
        d = self.mjdata
        q = np.empty(self.nq)
        q[self._qs] = d.qpos[self._qs_mj]
        if self._qc.size:
            ang = d.qpos[self._qc_mj]
            q[self._qc], q[self._qc + 1] = np.cos(ang), np.sin(ang)
        v = np.empty(self.nv)
        v[self._v] = d.qvel[self._v_mj]
        self.q, self.v = q, v

    # -- Plant protocol ---------------------------------------------------------------------------------
    def reset(self, q0, v0) -> None:
        """Put the plant at (q0, v0), shapes (nq,), (nv,), and clear the saturation counts."""
        q, v = self._start(q0, v0)
        self._mj.mj_resetData(self.mjmodel, self.mjdata)
        self._to_mujoco(q, v)
        self.mjdata.time = 0.0

    def step(self, tau: np.ndarray, t: float, dt: float, disturbance=None) -> np.ndarray:
        """Advance over [t, t + dt] with ``tau`` held (``substeps`` MuJoCo RK4 steps); returns τ_d(t)."""
        mj, m, d = self._mj, self.mjmodel, self.mjdata
        h = dt / self.substeps
        m.opt.timestep = h
        applied = np.zeros(self.nv)
        d_first = np.zeros(self.nv)
        if disturbance is not None:
            d_first = self._disturbance(disturbance, t)
            self._last_disturbance = (d_first,)
        for j in range(self.substeps):
            u = np.asarray(tau, dtype=float)
            if disturbance is not None:
                dj = self._disturbance(disturbance, t + (j + 0.5) * h)
                self._last_disturbance = (d_first, dj)
                u = u + dj
            applied[self._v_mj] = u[self._v]
            d.qfrc_applied[:] = applied
            mj.mj_step(m, d)
        self._from_mujoco()
        return d_first

    def diverged(self) -> bool:
        """True when the state is non-finite or a joint is faster than ``max_velocity``."""
        q, v = self.q, self.v
        return not (np.isfinite(q).all() and np.isfinite(v).all() and np.abs(v).max() <= self.max_velocity)

    def describe(self) -> dict:
        """JSON-serialisable description, recorded in the result's metadata."""
        out = {"plant": self.name, "integrator": "MuJoCo RK4, zero-order hold", "substeps": self.substeps,
               "max_velocity": self.max_velocity, "mujoco": self._mj.__version__,
               "boundinertia": self.boundinertia, "boundmass": self.boundmass,
               "gravity": self.mjmodel.opt.gravity.tolist()}
        if self.unmodelled is not None:
            out["unmodelled"] = self.unmodelled.as_dict()
            out["friction_model"] = "MuJoCo frictionloss (soft constraint)"
        return out

    def __repr__(self) -> str:
        return f"MujocoPlant({self.robot.name!r}, substeps={self.substeps})"


__all__ = ["MujocoPlant", "build_mujoco_model", "urdf_for_mujoco", "import_mujoco", "BOUNDINERTIA"]
