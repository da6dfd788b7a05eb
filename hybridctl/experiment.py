"""One experiment, built once: nominal and actual arms, reference, disturbance, initial state, torque scale.

Every closed-loop run needs the same handful of things, and they depend on each other: the
reference is centred on the nominal arm's home posture and stays inside its limits; the torque
scale is what that reference needs by inverse dynamics of the nominal model; the disturbance and
the hybrid controller's bounds are sized from it; the initial state sits on the reference. An
:class:`Experiment` computes each of them once, in that order, and hands them to whoever runs
it (``hybridctl run``, ``sweep``, ``reproduce``, the tests), so nothing is rebuilt per use.

>>> import hybridctl as hc
>>> exp = hc.Experiment.from_preset(hc.presets["two_link"])
>>> exp.q0.tolist()
[2.0, 2.0]
>>> result = exp.run(exp.controller("ctc"), T=0.01)
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from .controllers import REGISTRY, make, spec
from .controllers import make as make_controller
from .disturbances import Decaying
from .disturbances import paper_two_link as paper_disturbance
from .errors import ParameterError
from .models import RobotModel
from .perturbation import perturb
from .plants import make as make_plant
from .robots import DISTURBANCES
from .simulation import simulate
from .sizing import capped_torque_scale, reference_torque_need, sample_configurations
from .trajectories import paper_two_link, sum_of_sines


def controller_keywords(name: str, params: dict, overrides: dict) -> dict:
    """``params[name]`` with ``overrides`` on top; the given Kp, Kv are dropped when the overrides set the
    gains another way (e.g. slotine_li's ``Lambda``), so they never conflict."""
    gain_keywords = spec(name).gain_keywords
    kw = dict(params.get(name, {}))
    if set(overrides) & set(gain_keywords):
        kw.pop("Kp", None)
        kw.pop("Kv", None)
    kw.update(overrides)
    return kw


@dataclasses.dataclass(frozen=True)
class Experiment:
    """What a run needs, computed once (see the module docstring).

    Attributes
    ----------
    name:
        Where it came from (a preset name, or the robot's).
    nominal, actual:
        The controller's model and the plant's (any :class:`~hybridctl.protocol.Plant`, or a RobotModel).
    reference:
        ``ref(t) -> (q_d, v_d, a_d)``.
    disturbance:
        ``tau_d(t) -> (nv,)`` or None.
    q0, v0:
        Initial state, shapes (nq,), (nv,).
    torque_scale:
        T_j = max over the reference of |τ_j| on the nominal model [N·m], (nv,), or None where the
        controllers' own defaults apply (the paper's arm).
    controller_params:
        Keyword arguments each controller of this experiment gets (gains, the hybrid's model error,
        switching function, terms, torque scale): ``{controller name: {keyword: value}}``.
    T, dt:
        Default horizon and control period [s].
    torque_limits:
        Clamp torques to the URDF effort limits.
    measure:
        Optional measurement model (``measure(k, t, q, v)``), e.g. sensor noise.
    plant, plant_options:
        The simulator that steps ``actual`` (a key of :data:`hybridctl.plants.REGISTRY`) and its options
        (``substeps``, ``unmodelled`` dynamics the nominal model never sees, ``max_velocity``, ...).
    meta:
        Recorded in every result's metadata.
    """

    name: str
    nominal: RobotModel
    actual: Any
    reference: Any
    disturbance: Any = None
    q0: np.ndarray | None = None
    v0: np.ndarray | None = None
    torque_scale: np.ndarray | None = None
    controller_params: dict = dataclasses.field(default_factory=dict)
    T: float = 10.0
    dt: float = 1e-3
    torque_limits: bool = True
    measure: Any = None
    plant: str = "pinocchio"
    plant_options: dict = dataclasses.field(default_factory=dict)
    meta: dict = dataclasses.field(default_factory=dict)

    @classmethod
    def from_preset(cls, preset, seed: int = 0, **options) -> Experiment:
        """The :class:`~hybridctl.robots.Preset`'s experiment, each part computed once: the nominal arm, its
        reference, the torque the reference needs, the disturbance, the initial state and every controller's
        keywords; the actual arm perturbed as the preset says (seeded by ``seed``) unless ``actual=`` is given.

        ``options``: ``actual``, ``load_geometry``, ``T``, ``dt``, ``torque_limits``, ``plant``, ``unmodelled``,
        ``substeps``, and :func:`~hybridctl.perturb` keywords that override the preset's perturbation.
        """
        return _from_preset(preset, seed, **options)

    def controller(self, name: str, *, seed: int = 0, **overrides):
        """Controller ``name`` of :data:`hybridctl.controllers.REGISTRY` for this experiment's nominal arm.

        It gets this experiment's ``controller_params[name]``, with ``overrides`` on top.
        """
        return make_controller(name, self.nominal, seed=seed,
                               **controller_keywords(name, self.controller_params, overrides))

    def replace(self, **changes) -> Experiment:
        """A copy with some fields changed (e.g. ``actual=exp.nominal, disturbance=None``: CTC's perfect-model run)."""
        return dataclasses.replace(self, **changes)

    def make_plant(self, **options):
        """A fresh plant of ``actual``: :attr:`plant` with :attr:`plant_options` (``options`` on top)."""
        if not isinstance(self.actual, RobotModel) and hasattr(self.actual, "step"):
            if options:
                raise ParameterError(f"actual is a ready plant ({self.actual!r}); it takes no options {options}")
            return self.actual
        opts = {"torque_limits": None if self.torque_limits else False, **self.plant_options, **options}
        return make_plant(self.plant, self.actual, **opts)

    def run(self, controller, *, T: float | None = None, plant=None, **simulate_kw):
        """Simulate ``controller`` on this experiment: on ``plant`` if given, else on :meth:`make_plant`.

        Plant options (``substeps``, ``torque_limits``, ``max_velocity``, ...) are set in one place, the plant:
        :attr:`plant_options`, or ``plant=exp.make_plant(max_velocity=...)``.
        """
        if plant is None:
            plant = self.make_plant()
        kw = {"q0": self.q0, "v0": self.v0, "disturbance": self.disturbance, "dt": self.dt,
              "measure": self.measure}
        meta = {**self.meta, **simulate_kw.pop("meta", {})}
        kw.update(simulate_kw)
        return simulate(plant, controller, self.reference, T=self.T if T is None else T, meta=meta, **kw)


# -- what a preset's record makes of an arm ----------------------------------------------------------------
def _feasible_posture(robot, q: np.ndarray) -> np.ndarray:
    """``q``, or the sampled configuration of least gravity load where ``q`` needs > 50 % of an effort limit."""
    import pinocchio as pin

    lim = np.asarray(robot.effort_limit, dtype=float)
    if not np.any(np.isfinite(lim)):
        return q
    m, d = robot.model, robot.model.createData()

    def load(x):
        with np.errstate(divide="ignore", invalid="ignore"):
            return float(np.nanmax(np.where(np.isfinite(lim), np.abs(pin.computeGeneralizedGravity(m, d, x)) / lim,
                                            0.0)))

    if load(q) <= 0.5:
        return q
    candidates = sample_configurations(robot, 256, np.random.default_rng(0))
    best = min(candidates, key=load)
    return best if load(best) < load(q) else q




def preset_perturbation(preset, seed: int = 0) -> dict:
    """Keyword arguments of :func:`~hybridctl.perturb` for the default actual arm."""
    if preset.paper:
        return {"mass_scale": 2.0, "length_scale": 1.2}
    return {"mass_spread": preset.mass_spread, "com_spread": preset.com_spread,
            "payload": preset.payload_fraction * preset.rated_payload, "payload_frame": preset.ee_frame,
            "seed": seed}


def preset_actual(preset, seed: int = 0, *, load_geometry: bool = False, **overrides):
    """The default perturbed "actual" arm (seeded)."""
    kw = preset_perturbation(preset, seed)
    kw.update(overrides)
    return perturb(preset.nominal(load_geometry=load_geometry), load_geometry=load_geometry, **kw)


def preset_reference(preset, model=None):
    """The default reference trajectory (inside position and velocity limits with margin)."""
    if preset.paper:
        return paper_two_link()
    model = model or preset.nominal()
    q_home = preset_home(preset, model)
    amp, om = _amplitudes(preset, model, q_home)
    return sum_of_sines(model, amp, om, q_home=q_home)


def preset_home(preset, robot=None) -> np.ndarray:
    """The reference's centre: the SRDF posture, moved at least 10 % of the range inside each
    joint's limits (an angle outside them is first wrapped by 2π), shape (nq,).

    Where holding that posture against gravity alone takes more than half a joint's effort limit
    (Baxter's SRDF posture holds the arm out horizontally: 56 N·m on a 50 N·m shoulder), the
    configuration of least max_j |G0_j(q)| / limit_j among 256 seeded samples inside the limits is
    used instead, so that the reference is feasible."""
    robot = robot or preset.nominal()
    m = robot.model
    q = _feasible_posture(robot, np.array(robot.q_home, dtype=float))
    for jid in range(1, m.njoints):
        j = m.joints[jid]
        if j.nq == 1 and j.nv == 1:
            i = j.idx_q
            lo, hi = m.lowerPositionLimit[i], m.upperPositionLimit[i]
            if not (np.isfinite(lo) and np.isfinite(hi) and hi - lo < 1e3):
                continue
            for k in (0.0, 2 * np.pi, -2 * np.pi):
                if lo <= q[i] + k <= hi:
                    q[i] += k
                    break
            pad = 0.1 * (hi - lo)
            q[i] = min(max(q[i], lo + pad), hi - pad)
    return q


def _amplitudes(preset, robot, home):
    m = robot.model
    amp = np.full(robot.nv, preset.max_amplitude)
    for jid in range(1, m.njoints):
        j = m.joints[jid]
        if j.nq == 1 and j.nv == 1:
            lo, hi = m.lowerPositionLimit[j.idx_q], m.upperPositionLimit[j.idx_q]
            if np.isfinite(lo) and np.isfinite(hi) and hi - lo < 1e3:
                q = home[j.idx_q]
                room = min(q - lo, hi - q)
                amp[j.idx_v] = min(preset.max_amplitude, preset.amplitude * room)
    om = preset.omega * (1.0 + 0.17 * np.arange(robot.nv))
    vmax = (1.0 - preset.velocity_margin) * robot.velocity_limit
    with np.errstate(divide="ignore", invalid="ignore"):
        om = np.where(amp * om > vmax, vmax / np.maximum(amp, 1e-12), om)
    return amp, om


def preset_disturbance(preset, model=None, *, reference=None, need=None):
    """The default disturbance: τ_d,j = ±f·N_j·e^{−t} (the paper's form), N_j the torque joint j itself
    needs along the reference (max |τ_j| by inverse dynamics of the nominal model, not floored: a light
    wrist gets a disturbance in proportion to its own torque, not 5 % of 2 % of the shoulder's, which on
    UR10's wrist 3 moved the joint by 0.97 rad L2 under CTC on the exact model); signs alternate by joint.
    None with ``disturbance_kind="none"``. ``need``: :func:`~hybridctl.sizing.reference_torque_need` of the
    reference, where it is known already."""
    if preset.disturbance_kind not in DISTURBANCES:
        raise ParameterError(f"disturbance must be one of {DISTURBANCES}, got {preset.disturbance_kind!r}")
    if preset.disturbance_kind == "none":
        return None
    if preset.paper:
        return paper_disturbance()
    model = model or preset.nominal()
    sign = np.where(np.arange(model.nv) % 2 == 0, 1.0, -1.0)
    if need is None:
        ref = preset_reference(preset, model) if reference is None else reference
        need = reference_torque_need(model, ref, horizon=preset.T)
    return Decaying(preset.disturbance_fraction * capped_torque_scale(model, need, floor=False) * sign, tau=1.0)


def preset_torque_scale(preset, model=None, *, reference=None, need=None) -> np.ndarray:
    """T_j = max over the reference of |τ_j| by inverse dynamics of the nominal model [N·m], (nv,).

    What the reference needs; the hybrid controller's bounds are sized from it (a priori: it
    uses the nominal model and the reference only, never the perturbed arm).
    """
    model = model or preset.nominal()
    if need is None:
        ref = preset_reference(preset, model) if reference is None else reference
        need = reference_torque_need(model, ref, horizon=preset.T)
    return capped_torque_scale(model, need)


def preset_controller_params(preset, torque_scale=None) -> dict:
    """Keywords each controller gets from ``preset``, ``{name: {...}}`` (see Experiment.controller_params).

    Each controller gets the values its :attr:`~hybridctl.controllers.ControllerSpec.preset_keywords` name: the
    CTC gains go to every controller but "hybrid_paper" (the paper's own gains); the hybrid and its ablations
    also get the model error, switching function and torque scale, and the hybrid the preset's terms (an
    ablation's terms are its definition).
    """
    values = {"Kp": preset.Kp, "Kv": preset.Kv, "model_error": preset.model_error, "switch": preset.switch,
              "terms": preset.terms, "torque_scale": None if preset.paper else torque_scale}
    return {name: {k: values[k] for k in spec.preset_keywords if values[k] is not None}
            for name, spec in REGISTRY.items()}


def preset_controller(preset, name: str = "hybrid", model=None, *, seed: int = 0, **overrides):
    """A controller for this preset by name: "ctc", "hybrid", "hybrid_paper" (two-link only),
    the ablations "ctc_nn", "ctc_hinf", "ctc_vsc", and the baselines "pd", "smc", "slotine_li".

    For more than one controller, build the :meth:`Experiment.from_preset` once and use its ``controller``.
    """
    model = model or preset.nominal()
    params = preset_controller_params(preset, None if preset.paper else preset_torque_scale(preset, model))
    return make(name, model, seed=seed, **controller_keywords(name, params, overrides))


def preset_initial_state(preset, model=None, *, reference=None):
    """(q0, v0): on the reference (q_d(0), v_d(0)), or the paper's [2, 2] rad at rest."""
    if preset.paper:
        return np.array([2.0, 2.0]), np.zeros(2)
    ref = preset_reference(preset, model) if reference is None else reference
    q0, v0, _ = ref(0.0)
    return q0, v0


#: After the end of a user's reference (its ``end_time``), a run's default horizon goes on this long [s]: the
#: controller settles on the last point, and what it does at rest is part of the record.
SETTLE = 1.0


MAX_ARMATURE_RATIO = 1e3
"""The largest unmodelled armature [kg·m²] of a joint, in units of the arm's largest joint-space inertia (the largest
diagonal entry of M0(q) at the home posture, its own armature included): a reflected rotor inertia a thousand
times the whole arm's is another machine (1e30 kg·m² ran to the end with an arm that did not move)."""


def _check_armature(nominal, unmodelled) -> None:
    """Refuse an unmodelled armature above :data:`MAX_ARMATURE_RATIO` times the arm's inertia (ParameterError)."""
    from .plants import unmodelled_spec

    spec = unmodelled_spec(unmodelled, nominal.dof_names, nominal.joint_dynamics)
    if spec is None or not np.any(spec.armature):
        return
    scale = float(np.max(np.diag(nominal.mass_matrix(np.asarray(nominal.q_home, dtype=float)))))
    limit = MAX_ARMATURE_RATIO * scale
    j = int(np.argmax(spec.armature))
    if spec.armature[j] > limit:
        raise ParameterError(f"unmodelled armature {float(spec.armature[j]):g} kg·m² for joint "
                             f"{nominal.dof_names[j]!r} is above {limit:.4g} kg·m², {MAX_ARMATURE_RATIO:g} times the "
                             f"arm's largest joint inertia ({scale:.4g} kg·m², M0 at the home posture)")


def _from_preset(preset, seed: int = 0, *, actual=None, load_geometry: bool = False, T: float | None = None,
                 dt: float = 1e-3, torque_limits: bool | None = None, plant: str = "pinocchio",
                 unmodelled=None, substeps: int | None = None, reference=None, **perturbation):
    """This preset's :class:`Experiment`, each part computed once (:meth:`Experiment.from_preset`).

    ``actual`` replaces the default perturbed arm (seeded by ``seed``; ``perturbation`` keywords
    override the preset's, as in :func:`preset_actual`). ``plant`` names the simulator
    (:data:`hybridctl.plants.REGISTRY`), ``unmodelled`` the joint damping, armature and friction
    only the plant has (see :func:`hybridctl.plants.unmodelled_spec`), ``substeps`` its integration
    steps per control period (default: the plant's). ``reference`` replaces the preset's (a user's motion,
    :mod:`hybridctl.trajectories`): the torque it needs sizes the disturbance and the controllers over its whole
    length, the arm starts on it, and the default horizon is its ``end_time`` plus :data:`SETTLE`.
    """
    nominal = preset.nominal(load_geometry=load_geometry)
    _check_armature(nominal, unmodelled)
    horizon = preset.T
    if reference is None:
        ref = preset_reference(preset, nominal)
        q0, v0 = preset_initial_state(preset, nominal, reference=ref)
    else:
        ref = reference
        q0, v0, _ = (np.asarray(x, dtype=float).copy() for x in ref(0.0))
        end = getattr(ref, "end_time", None)
        if end is not None:
            horizon = float(end)
            if T is None:
                T = math.ceil((horizon + SETTLE) / dt - 1e-9) * dt
    need = None if preset.paper else reference_torque_need(nominal, ref, horizon=horizon)  # once: scale, disturbance
    scale = None if preset.paper else preset_torque_scale(preset, nominal, need=need)
    if actual is None:
        actual = preset_actual(preset, seed, load_geometry=load_geometry, **perturbation)
    return Experiment(
        name=preset.name, nominal=nominal, actual=actual, reference=ref,
        disturbance=preset_disturbance(preset, nominal, reference=ref, need=need), q0=q0, v0=v0, torque_scale=scale,
        controller_params=preset_controller_params(preset, scale), T=preset.T if T is None else T, dt=dt,
        torque_limits=preset.torque_limits if torque_limits is None else torque_limits, plant=plant,
        plant_options={k: v for k, v in (("unmodelled", unmodelled), ("substeps", substeps)) if v is not None},
        meta={"preset": preset.name, "seed": seed})


#: A joint is weak when its feedback would need a deflection above this [rad] to reject its model error.
WEAK_DEFLECTION = 1.0

#: The reference is sampled every this many seconds [s] along [0, T] for the model error of :func:`weak_joints`.
WEAK_SAMPLE = 0.01


def weak_joints(exp: Experiment, controller, *, limit: float = WEAK_DEFLECTION) -> list[dict]:
    """The joints whose feedback stiffness is dwarfed by the model error they must reject (issue 23, defect 9).

    Computed torque (8) leaves each joint the error dynamics ë + K_v ė + K_p e = M0⁻¹ Δ, with Δ the torque the
    nominal model gets wrong. Along the reference (sampled every :data:`WEAK_SAMPLE` s)

        Δ(t) = RNEA_actual(q_d, q̇_d, q̈_d) − RNEA_nominal(q_d, q̇_d, q̈_d) − τ_d(t)      [N·m]

    (the perturbed arm's inverse dynamics against the nominal's, coupling and gravity included, and the
    disturbance), and joint j's own feedback stiffness is k_j = M0_jj(q_home) · K_p,jj [N·m/rad]. The
    *deflection* δ_j = max_t |Δ_j(t)| / k_j [rad] is the static error joint j's feedback needs to produce that
    torque. A joint with δ_j > ``limit`` (default :data:`WEAK_DEFLECTION`, 1 rad: the error is as large as the
    motion) is weak: its inertia is so small against what the model error pushes on it that CTC's feedback cannot
    hold it (the robust terms of a hybrid controller must). That is honest CTC, but it should be said.

    Parameters
    ----------
    exp:
        The experiment (nominal and actual arms, reference, disturbance, T).
    controller:
        A controller with gains ``Kp`` (nv, nv) (every CTC-based one); without them: ``[]``.
    limit:
        The deflection [rad] above which a joint is weak.

    Returns
    -------
    list of dict
        One per weak joint, by index: ``joint`` (name), ``deflection`` δ_j [rad], ``stiffness`` k_j [N·m/rad],
        ``torque_error`` max_t |Δ_j| [N·m].
    """
    import pinocchio as pin

    Kp = getattr(controller, "Kp", None)
    actual = exp.actual if isinstance(exp.actual, RobotModel) else getattr(exp.actual, "robot", None)
    if Kp is None or not isinstance(actual, RobotModel):
        return []
    nom = exp.nominal
    m0, d0, m1, d1 = nom.model, nom.create_data(), actual.model, actual.create_data()
    worst = np.zeros(nom.nv)
    for t in np.arange(0.0, exp.T + 1e-12, WEAK_SAMPLE):
        q, v, a = (np.asarray(x, dtype=float) for x in exp.reference(float(t)))
        delta = pin.rnea(m1, d1, q, v, a) - pin.rnea(m0, d0, q, v, a)
        if exp.disturbance is not None:
            delta = delta - np.asarray(exp.disturbance(float(t)), dtype=float)
        np.maximum(worst, np.abs(delta), out=worst)
    stiffness = np.diag(nom.mass_matrix(nom.q_home)) * np.diag(np.asarray(Kp, dtype=float))
    with np.errstate(divide="ignore", invalid="ignore"):
        deflection = np.where(stiffness > 0, worst / stiffness, np.inf)
    return [{"joint": nom.dof_names[j], "deflection": float(deflection[j]), "stiffness": float(stiffness[j]),
             "torque_error": float(worst[j])} for j in np.flatnonzero(deflection > limit)]


def weak_joints_note(found: list[dict], controller_name: str) -> str:
    """One line for :func:`weak_joints`' findings (a ModelWarning's text)."""
    listed = ", ".join(f"{w['joint']!r} (M0_jj·Kp = {w['stiffness']:.3g} N·m/rad against a model error of "
                       f"{w['torque_error']:.3g} N·m: {w['deflection']:.3g} rad)" for w in found)
    return (f"weak joints for {controller_name}: {listed}; their feedback stiffness is dwarfed by the model error "
            "they must reject, so expect large tracking errors there (raise their Kp, or give the nominal model "
            "the actual arm's inertias)")


__all__ = ["Experiment", "controller_keywords", "preset_perturbation", "preset_actual", "preset_reference",
           "preset_home", "preset_disturbance", "preset_torque_scale", "preset_controller_params", "preset_controller",
           "preset_initial_state", "weak_joints", "weak_joints_note", "WEAK_DEFLECTION"]
