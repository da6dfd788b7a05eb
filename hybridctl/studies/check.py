"""Dynamics cross-check: Pinocchio against MuJoCo on one arm, before a controller goes near hardware.

Every controller in hybridctl is built on Pinocchio's rigid-body terms of Eq. (5)/(7): the joint-space
inertia M(q) (``crba``), the nonlinear effects H(q, q̇) = C(q, q̇) q̇ + G(q) (``nonLinearEffects``) and
the forward dynamics q̈ = M⁻¹ (τ − H) (``aba``). :func:`cross_check` computes the same terms with
MuJoCo, an independent engine, from the same URDF (as :class:`~hybridctl.plants.MujocoPlant` loads it:
no geometry, locked joints fixed at their posture, gravity copied) on random states, and runs a short
closed loop (the computed torque (8) of the model on itself, from 0.1 rad off a small sum of sines) on both
plants. It reports, per quantity, the largest gap, where (joint names) and whether it is within the
tolerance. A failure points at a URDF MuJoCo and Pinocchio read differently (a mimic joint, an
inertia frame, a joint MuJoCo fused), which would make any simulation result engine-dependent.

Gaps of M and H are relative: ``max |a − b| / max(1, max |b|)`` over the samples (units N·m·s²/rad,
N·m below 1, relative above); the closed-loop gap is ``max |q_pin − q_mj|`` [rad].

The forward dynamics q̈ are judged by their *backward error*: how much Pinocchio's equations of motion must change
to be solved exactly by MuJoCo's acceleration q̈_mj,

    η = ‖M q̈_mj + H − τ‖∞ / (‖M‖∞ ‖q̈_mj‖∞ + ‖H‖∞ + ‖τ‖∞)          (M, H Pinocchio's),

the largest over the samples (Rigal and Gaches' normwise backward error, a relative size comparable with the M and
H gaps). The forward gap ``|q̈_pin − q̈_mj| / max(1, |q̈_mj|)`` is that times up to cond(M): on an ill-conditioned
arm (point-mass links, light wrists far from the root; cond(M) in the tens of thousands) two engines that agree on
M to 1e-9 differ in q̈ by 1e-5, which says nothing about the model. It is shown in the row's detail with cond(M) at
its sample, not judged. Where M differs because MuJoCo raised a link's inertia to its floor (``boundinertia``:
MuJoCo refuses a moving point mass), the M row names those links.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin

from .._validate import count, positive
from ..models import as_robot_model

#: Default tolerances: relative for M, nle, the backward error for aba (module docstring); rad for the closed loop.
TOLERANCES = {"M": 1e-6, "nle": 1e-6, "aba": 1e-6, "closed_loop": 1e-6}


@dataclasses.dataclass
class CheckRow:
    """One compared quantity: its largest ``gap``, ``where`` (joint names), ``tolerance`` and ``ok``."""

    quantity: str
    gap: float
    where: str
    tolerance: float
    detail: str = ""

    @property
    def ok(self) -> bool:
        return bool(np.isfinite(self.gap) and self.gap <= self.tolerance)


@dataclasses.dataclass
class CheckReport:
    """Result of :func:`cross_check`: ``rows`` (one per quantity), the robot and the settings used."""

    robot: str
    urdf: str
    rows: list
    settings: dict

    @property
    def ok(self) -> bool:
        """True when every quantity is within its tolerance."""
        return all(r.ok for r in self.rows)

    def table(self) -> str:
        """A plain-text table of the rows, largest gaps with joint names."""
        lines = [f"dynamics cross-check, Pinocchio vs MuJoCo: {self.robot} ({self.urdf})",
                 f"{'quantity':<12} {'gap':>10} {'tol':>8}  {'ok':<4} where"]
        for r in self.rows:
            lines.append(f"{r.quantity:<12} {r.gap:10.3e} {r.tolerance:8.1e}  {'yes' if r.ok else 'NO':<4} "
                         f"{r.where}{'  ' + r.detail if r.detail else ''}")
        lines.append("all within tolerance" if self.ok else "FAILED: a gap exceeds its tolerance")
        return "\n".join(lines)

    def as_dict(self) -> dict:
        """JSON-serialisable form."""
        return {"robot": self.robot, "urdf": self.urdf, "ok": self.ok, "settings": self.settings,
                "rows": [{**dataclasses.asdict(r), "ok": r.ok} for r in self.rows]}


def _random_state(robot, rng):
    m = robot.model
    lo = np.where(np.isfinite(m.lowerPositionLimit) & (m.lowerPositionLimit > -np.pi), m.lowerPositionLimit, -np.pi)
    hi = np.where(np.isfinite(m.upperPositionLimit) & (m.upperPositionLimit < np.pi), m.upperPositionLimit, np.pi)
    q = pin.randomConfiguration(m, lo, hi)
    v = rng.uniform(-1.0, 1.0, m.nv)
    effort = np.where(np.isfinite(robot.effort_limit), robot.effort_limit, 10.0)
    tau = rng.uniform(-0.5, 0.5, m.nv) * effort
    return q, v, tau


def _mujoco_terms(plant, q, v, tau):
    """(M, nle, qacc) from MuJoCo at (q, v, tau), in Pinocchio's velocity order."""
    mj, m, d = plant._mj, plant.mjmodel, plant.mjdata
    plant._to_mujoco(q, v)
    d.qfrc_applied[:] = 0.0
    d.qfrc_applied[plant._v_mj] = tau[plant._v]
    mj.mj_forward(m, d)
    full = np.zeros((m.nv, m.nv))
    if hasattr(d, "qM"):  # MuJoCo 3.x: mj_fullM(m, dst, qM)
        mj.mj_fullM(m, full, d.qM)
    else:  # MuJoCo >= 4: mj_fullM(m, d, dst)
        mj.mj_fullM(m, d, full)
    perm = np.empty(m.nv, dtype=int)
    perm[plant._v] = plant._v_mj  # pinocchio index -> mujoco index
    return full[np.ix_(perm, perm)], d.qfrc_bias[perm].copy(), d.qacc[perm].copy()


class _Gap:
    """Running largest relative gap of one quantity and where it was."""

    def __init__(self):
        self.gap, self.index, self.sample = 0.0, (0,), 0

    def add(self, a, b, sample: int) -> None:
        diff = np.abs(np.asarray(a) - np.asarray(b)) / max(1.0, float(np.abs(b).max()))
        k = np.unravel_index(int(np.argmax(np.nan_to_num(diff, nan=np.inf))), diff.shape)
        g = float(diff[k]) if np.isfinite(diff[k]) else float("inf")
        if g >= self.gap:
            self.gap, self.index, self.sample = g, tuple(int(i) for i in k), sample


class _Backward:
    """Running largest backward error of MuJoCo's q̈ in Pinocchio's equations, and the forward gap beside it."""

    def __init__(self):
        self.gap, self.index, self.sample = 0.0, 0, 0
        self.forward, self.cond = 0.0, 1.0

    def add(self, M, h, tau, a_mj, a_pin, sample: int) -> None:
        r = np.abs(M @ a_mj + h - tau)
        scale = np.abs(M).sum(axis=1).max() * np.abs(a_mj).max() + np.abs(h).max() + np.abs(tau).max()
        g = float(r.max() / scale) if scale > 0 and np.all(np.isfinite(r)) else float("inf") if scale > 0 else 0.0
        forward = float(np.abs(a_pin - a_mj).max() / max(1.0, float(np.abs(a_mj).max())))
        if forward >= self.forward:
            self.forward, self.cond = forward, float(np.linalg.cond(M))
        if g >= self.gap:
            self.gap, self.index, self.sample = g, int(np.argmax(np.nan_to_num(r, nan=np.inf))), sample

    @property
    def detail(self) -> str:
        return f"(sample {self.sample}, backward error; forward gap {self.forward:.2e} at cond(M) {self.cond:.2g})"


def _floored_links(robot, boundinertia: float) -> list[str]:
    """The moving links of the URDF with a mass whose smallest principal inertia MuJoCo raises to ``boundinertia``
    [kg·m²] (its bodies are the URDF's links: the plant turns static-body fusion off)."""
    from ..models import read_urdf_facts

    if robot.urdf_path is None:
        return []
    facts = read_urdf_facts(robot.urdf_path)
    static, out = facts.static_links(), []
    for name, inertial in facts.links.items():
        if inertial is None or name in static:
            continue
        mass, inertia = inertial.find("mass"), inertial.find("inertia")
        try:
            m = float(mass.get("value")) if mass is not None else 0.0
            i = {k: float(inertia.get(k, 0.0)) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")} \
                if inertia is not None else dict.fromkeys(("ixx", "ixy", "ixz", "iyy", "iyz", "izz"), 0.0)
        except (TypeError, ValueError):
            continue
        full = np.array([[i["ixx"], i["ixy"], i["ixz"]], [i["ixy"], i["iyy"], i["iyz"]],
                         [i["ixz"], i["iyz"], i["izz"]]])
        if m > 0 and np.linalg.eigvalsh(full).min() < boundinertia:
            out.append(name)
    return out


def _closed_loop(robot, plant_mj, T: float, dt: float, substeps: int) -> tuple[float, int, float]:
    """Computed torque of ``robot`` on itself on both plants: (max |Δq| [rad], joint index, time [s])."""
    from ..controllers.ctc import ComputedTorque
    from ..plants import PinocchioPlant
    from ..simulation import simulate
    from ..trajectories import sum_of_sines

    ref = sum_of_sines(robot, 0.1, 1.0 + 0.2 * np.arange(robot.nv), q_home=robot.q_home)
    q0 = pin.integrate(robot.model, ref(0.0)[0], np.full(robot.nv, 0.1))  # a transient, not exact tracking
    kw = dict(T=T, dt=dt, q0=q0, progress=False, on_divergence="return")
    a = simulate(PinocchioPlant(robot, substeps=substeps, torque_limits=False), ComputedTorque(robot), ref, **kw)
    b = simulate(plant_mj, ComputedTorque(robot), ref, **kw)
    n = min(len(a.t), len(b.t))
    gap = np.abs(a.e[:n] - b.e[:n])
    if not np.all(np.isfinite(gap)):
        return float("inf"), 0, float(a.t[n - 1])
    i, j = np.unravel_index(int(np.argmax(gap)), gap.shape)
    return float(gap[i, j]), int(j), float(a.t[i])


def cross_check(robot, *, samples: int = 20, seed: int = 0, T: float = 0.5, dt: float = 1e-3, substeps: int = 10,
                tolerances: dict | None = None) -> CheckReport:
    """Compare Pinocchio and MuJoCo on ``robot``: M, nle and forward dynamics on random states, and a closed loop.

    Parameters
    ----------
    robot:
        A :class:`~hybridctl.models.RobotModel` with a URDF (``hc.load_model(...)``, a preset's
        ``nominal()``, or a perturbed arm).
    samples:
        Random states (q within the joint limits, |q̇| ≤ 1 rad/s, |τ| ≤ half the effort limit).
    seed:
        Seed of the random states.
    T, dt, substeps:
        Closed loop: horizon [s], control period [s], integration steps per period (both plants).
    tolerances:
        Overrides of :data:`TOLERANCES` (keys ``M``, ``nle``, ``aba``, ``closed_loop``).

    Returns
    -------
    CheckReport
        ``.ok``, ``.rows`` and ``.table()``.

    Raises
    ------
    OptionalDependencyError
        mujoco is not installed.
    URDFError
        MuJoCo cannot load the URDF.
    """
    from .._validate import reject_unknown
    from ..plants import MujocoPlant

    robot = as_robot_model(robot)
    samples, substeps = count(samples, "samples"), count(substeps, "substeps")
    T, dt = positive(T, "T"), positive(dt, "dt")
    tol = dict(TOLERANCES)
    reject_unknown("cross_check tolerances", set(tolerances or {}) - set(TOLERANCES), TOLERANCES)
    tol.update({k: positive(v, f"tolerances[{k!r}]") for k, v in (tolerances or {}).items()})
    plant = MujocoPlant(robot, substeps=substeps, torque_limits=False)
    model, data = robot.model, robot.model.createData()
    rng = np.random.default_rng(seed)
    pin.seed(seed)
    gaps = {"M": _Gap(), "nle": _Gap()}
    backward = _Backward()
    for s in range(samples):
        q, v, tau = _random_state(robot, rng)
        M_mj, h_mj, a_mj = _mujoco_terms(plant, q, v, tau)
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        h = pin.nonLinearEffects(model, data, q, v)
        gaps["M"].add(M, M_mj, s)
        gaps["nle"].add(h, h_mj, s)
        backward.add(M, h, tau, a_mj, pin.aba(model, data, q, v, tau), s)
    names = robot.dof_names
    rows = []
    floored = _floored_links(robot, plant.boundinertia)
    for key, g in gaps.items():
        where = "/".join(names[i] for i in g.index)
        detail = f"(sample {g.sample})"
        if key == "M" and floored:
            detail += (f"; MuJoCo raised the inertia of links {floored} to its floor boundinertia = "
                       f"{plant.boundinertia:g} kg·m²")
        rows.append(CheckRow(key, g.gap, where, tol[key], detail))
    rows.append(CheckRow("aba", backward.gap, names[backward.index], tol["aba"], backward.detail))
    gap, j, t = _closed_loop(robot, plant, T, dt, substeps)
    rows.append(CheckRow("closed_loop", gap, names[j], tol["closed_loop"], f"(t={t:.3f} s, CTC, {T:g} s)"))
    settings = {"samples": samples, "seed": seed, "T": T, "dt": dt, "substeps": substeps, "tolerances": tol,
                "gravity": robot.gravity.tolist()}
    return CheckReport(robot.name, str(robot.urdf_path), rows, settings)


__all__ = ["cross_check", "CheckReport", "CheckRow", "TOLERANCES"]
