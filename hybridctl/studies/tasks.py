"""One task of a study: a controller on one sampled plant, run alone or in a lockstep batch.

A task is the unit a campaign (:mod:`hybridctl.studies.campaign`) and a tuning study
(:mod:`hybridctl.studies.tune`) hand to their workers: a scenario, a controller, one sample of the scenario's
plant distribution (its perturbation, payload, disturbance scale, sensors), the network's seed, the horizon,
the control period and the plant. :func:`run_one` runs it on Eq. (5)'s perturbed arm and returns its record
(worst-joint L2, chattering, saturation, status); :func:`run_batch` runs the tasks that differ only by their
sample as one lockstep batch (:func:`hybridctl.simulate_batch`), with the same records.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any

import numpy as np

from ..errors import HybridCtlError, ModelNotFoundError, ParameterError, raise_if_interrupted
from ..experiment import Experiment
from . import certified as _cc


@dataclasses.dataclass(frozen=True)
class Task:
    """One run of a study, as its worker gets it: ``controller`` on sample ``sample`` of ``scenario``'s plants.

    The scenario and its preset travel as the records they are (resolved once, at the command's door: a
    worker never looks a robot up by name); the plant and its options travel visibly.

    Attributes
    ----------
    scenario:
        The :class:`~hybridctl.studies.scenarios.Scenario` (its plant distribution, sensors, limits).
    preset:
        The scenario's :class:`~hybridctl.robots.Preset`.
    controller:
        A key of :data:`hybridctl.controllers.REGISTRY`.
    sample:
        ``scenario.sample(i, seed)``: this plant's draw (perturbation, payload, seeds).
    duration, dt:
        Horizon and control period [s].
    net_seed:
        Seed of the controller's random parts.
    plant:
        The simulator (a key of :data:`hybridctl.plants.REGISTRY`); None: the scenario's.
    max_velocity:
        |v| above this [rad/s] ends the run as diverged (a plant option).
    certificate:
        The campaign's certificate (``CertifiedCampaign.task_data()``) for ``sweep --certificate``, or None.
    trajectory:
        The path of the motion every run tracks (``--trajectory``, :func:`hybridctl.trajectories.load`), or None:
        the preset's reference.
    """

    scenario: Any
    preset: Any
    controller: str
    sample: dict
    duration: float
    dt: float
    net_seed: int = 0
    plant: str | None = None
    max_velocity: float = 1e3
    certificate: dict | None = None
    trajectory: str | None = None

    @classmethod
    def of(cls, scenario, controller: str, sample: dict, duration: float, dt: float = 1e-3, *, robot=None,
           **options) -> Task:
        """A task of ``scenario`` (a Scenario or its name), its preset looked up once here (a door for Python
        callers; the commands resolve at theirs and build tasks from the records).

        ``robot``: the campaign's robot where the scenario's name does not find it (a campaign of a URDF, or with
        model options): a :class:`~hybridctl.robots.Preset`, a robot name or URDF path, or the campaign's config
        (``campaign.json``'s ``"config"``, with its ``"robot"`` and ``"model"`` options); see :func:`campaign_preset`.
        """
        scen, preset = _scenario_and_preset(scenario, robot)
        return cls(scenario=scen, preset=preset, controller=controller, sample=sample, duration=duration, dt=dt,
                   **options)

    @property
    def simulator(self) -> str:
        """The plant that runs it: :attr:`plant`, else the scenario's."""
        return self.plant or self.scenario.plant

    def replace(self, **changes) -> Task:
        return dataclasses.replace(self, **changes)


def campaign_preset(robot):
    """The :class:`~hybridctl.robots.Preset` a campaign ran: ``robot`` a Preset, a name or URDF path, or the
    campaign's config (a dict with ``"robot"`` and optional ``"model"`` options, as ``campaign.json`` records it:
    :func:`hybridctl.robots.model_source`)."""
    from ..robots import Preset, resolve

    if isinstance(robot, Preset):
        return robot
    if isinstance(robot, dict):
        if "robot" not in robot:
            raise ParameterError(f"robot: a campaign's config has a 'robot' entry (campaign.json's \"config\"); "
                                 f"got the keys {sorted(robot)}")
        return resolve(robot["robot"], **(robot.get("model") or {}))
    return resolve(robot)


def _scenario_and_preset(scenario, robot):
    """(Scenario, Preset) of a scenario (or its name) and the campaign's robot (None: the scenario's own)."""
    from ..robots import resolve
    from . import scenarios as sc

    preset = None if robot is None else campaign_preset(robot)
    if not isinstance(scenario, str):
        return scenario, preset if preset is not None else resolve(scenario.preset)
    try:
        scen = sc.get(scenario, preset=preset)
    except ModelNotFoundError as exc:
        if robot is not None:
            raise
        raise ModelNotFoundError(
            f"scenario {scenario!r} is not a shipped one: a campaign of a URDF or with model options names its "
            "robot in campaign.json's config; pass it, robot=json.load(open('campaign.json'))['config']") from exc
    return scen, preset if preset is not None else resolve(scen.preset)


def _base(task: Task):
    """(scenario, preset, the record's identity) of a task."""
    s = task.sample
    return task.scenario, task.preset, {"sample": s["index"], "controller": task.controller,
                                        "scenario": task.scenario.name, "params": s}


#: Perturbed arms built in this process, by preset (the whole record) and perturbation (the controllers of one
#: sample share theirs: a batch holds a sample's runs of two controllers, see :func:`batches`); a few dozen at most.
_ACTUALS: dict = {}
_ACTUALS_MAX = 32


def _actual(p, kw: dict):
    """``perturb(p.nominal(), **kw)``, built once per process for the same preset and keywords."""
    from ..perturbation import cache_dir, perturb

    # the preset itself, not its name: two URDFs of one stem, or one with other model options, are other arms
    key = (p, repr(sorted(kw.items())), str(cache_dir()))  # another cache folder: written there too
    actual = _ACTUALS.get(key)
    if actual is None:
        actual = perturb(p.nominal(), load_geometry=False, **kw)
        if len(_ACTUALS) >= _ACTUALS_MAX:  # memory stays flat over a campaign
            _ACTUALS.pop(next(iter(_ACTUALS)))
        _ACTUALS[key] = actual
    return actual


def _perturbation(s: dict, p) -> dict:
    """The keywords of :func:`~hybridctl.perturb` that make sample ``s``'s actual arm of preset ``p``."""
    kw = {"mass_spread": s["mass_spread"], "com_spread": s["com_spread"], "seed": s["perturb_seed"]}
    if s["payload"] > 0:
        kw.update(payload=s["payload"], payload_frame=p.ee_frame)
    if s["mass_scale"] != 1.0:
        kw["mass_scale"] = s["mass_scale"]
    if s["length_scale"] != 1.0:
        kw["length_scale"] = s["length_scale"]
    if s["mass_spread"] == 0 and s["com_spread"] == 0:
        kw.pop("seed")
    if s.get("sampling") in ("certified", "spread"):  # one factor per body, as the certificate models it
        kw = _cc.perturbation(p.nominal(), s)
    return kw


def prepare(task: Task, scen, p):
    """The sample's actual arm and its experiment."""
    s = task.sample
    actual = _actual(p, _perturbation(s, p))
    return actual, _experiment(p, scen, actual, s, task)


def _record(rec: dict, r, dt: float, actual) -> dict:
    """The outcome of a run into its record."""
    sat = r.saturation["count"]
    rec.update({
        "status": "diverged" if r.diverged else "ok",
        "diverged": bool(r.diverged),
        "divergence_time": r.divergence["time"] if r.diverged else None,
        "divergence_joint": r.divergence["joint"] if r.diverged else None,
        "L2": r.l2().tolist(),
        "max_abs_error": float(np.max(np.abs(r.e))),
        "rms_torque": float(np.sqrt(np.mean(r.tau**2))) if len(r.tau) else 0.0,
        "chattering": float(np.mean(np.abs(np.diff(r.tau, axis=0))) / dt) if len(r.tau) > 1 else 0.0,
        "saturated_fraction": float(np.mean(np.any(np.abs(r.tau_cmd) > r.saturation["limits"], axis=1)))
        if len(r.tau) else 0.0,
        "saturated": bool(sat.sum() > 0),
        "actual_urdf": str(actual.urdf_path),
    })
    return rec


def _error(rec: dict, exc: Exception) -> dict:
    raise_if_interrupted(exc)  # a Ctrl-C inside the compiled loop is not the run's error
    if isinstance(exc, HybridCtlError):
        rec.update({"status": "error", "error": f"{type(exc).__name__}: {exc}", "diverged": False})
    else:  # one odd sample must not end a night-long campaign; it is recorded
        rec.update({"status": "error", "error": f"internal {type(exc).__name__}: {exc} (please report)",
                    "diverged": False})
    return rec


def run_one(task: Task) -> dict:
    """Run one (sample, controller) case; returns its JSON record (never raises for a bad run)."""
    t0 = time.perf_counter()
    scen, p, rec = _base(task)
    try:
        actual, exp = prepare(task, scen, p)
        ctrl = _controller(exp, task)
        r = exp.run(ctrl, plant=exp.make_plant(max_velocity=task.max_velocity), on_divergence="return",
                    progress=False, meta={"sample": task.sample["index"]})
        _record(rec, r, task.dt, actual)
        if task.certificate:
            _cc.check(rec, r, task, actual, exp)
    except Exception as exc:  # noqa: BLE001 - recorded (see _error)
        _error(rec, exc)
    rec["wall_time"] = time.perf_counter() - t0
    return rec


#: Controllers built in this process, by what they depend on (see :func:`_controller`); a few at most.
PROTOTYPES: dict = {}
_PROTOTYPES_MAX = 8


def prototype_key(exp, name: str, net_seed, dt: float) -> tuple:
    """What a controller of ``exp`` depends on: its name, network seed, control period, the nominal arm and the
    experiment's parameters for it (never the sample's plant, nor the scenario otherwise)."""
    return (name, net_seed, float(dt), exp.nominal.name, str(exp.nominal.urdf_path), tuple(exp.nominal.locked_joints),
            tuple(exp.nominal.gravity.tolist()), repr(exp.controller_params.get(name)))


def remember(key: tuple, controller) -> None:
    if key not in PROTOTYPES:
        if len(PROTOTYPES) >= _PROTOTYPES_MAX:  # memory stays flat over campaigns in one process
            PROTOTYPES.pop(next(iter(PROTOTYPES)))
        PROTOTYPES[key] = controller


def _controller(exp, task: Task):
    """A fresh copy of this task's controller, designed once per campaign.

    A controller depends on the nominal arm, the experiment's controller parameters, the control period
    and the network seed (:func:`prototype_key`), never on the sample's plant: it is designed (e.g. the LMI (17)
    solved) once, by the campaign's check before it starts (:func:`_preflight`, whose controllers go to
    the workers with their batches) or else by the worker's first run, and deep-copied after, which gives the same
    controller as a new design, in milliseconds.
    """
    import copy
    import warnings

    key = prototype_key(exp, task.controller, task.net_seed, task.dt)
    proto = PROTOTYPES.get(key)
    if proto is None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            proto = exp.controller(task.controller, seed=task.net_seed)
        remember(key, proto)
    return copy.deepcopy(proto)


def _adopt(prototypes: dict | None) -> None:
    """Controllers designed by the parent process (a worker starts with them)."""
    for key, ctrl in (prototypes or {}).items():
        remember(key, ctrl)


def run_batch(tasks: list, prototypes: dict | None = None) -> list:
    """The records of a batch of tasks (one job of a worker), in order: the runs that share a controller,
    horizon and plant kind in lockstep (:func:`hybridctl.batch.simulate_batch`, records identical to
    :func:`run_one`'s), the others one by one. ``prototypes``: controllers already designed (:func:`_key`)."""
    _adopt(prototypes)
    groups: dict = {}
    for j, t in enumerate(tasks):
        key = (t.scenario.name, t.controller, t.net_seed, t.duration, t.dt, t.plant, t.max_velocity)
        groups.setdefault(key, []).append(j)
    out: list = [None] * len(tasks)
    for idx in groups.values():
        recs = _run_lockstep([tasks[j] for j in idx]) if len(idx) > 1 else [run_one(tasks[idx[0]])]
        for j, rec in zip(idx, recs):
            out[j] = rec
    return out


def _run_lockstep(tasks: list) -> list:
    """Tasks that differ only by their sample, as one batch; any setup failure falls back to run_one."""
    from ..batch import simulate_batch

    t0 = time.perf_counter()
    bases = [_base(t) for t in tasks]
    recs = [b[2] for b in bases]
    ready = []
    for j, (t, (scen, p, rec)) in enumerate(zip(tasks, bases)):
        try:
            ready.append((j, *prepare(t, scen, p)))
        except Exception as exc:  # noqa: BLE001 - recorded, as run_one does
            _error(rec, exc)
    if ready:
        first = tasks[ready[0][0]]
        exp0 = ready[0][2]
        try:
            proto = _controller(exp0, first)
            plants_ = [exp.make_plant(max_velocity=first.max_velocity) for _, _, exp in ready]
            results = simulate_batch(
                plants_, proto, exp0.reference, exp0.T, q0=exp0.q0, v0=exp0.v0, disturbance=exp0.disturbance,
                dt=exp0.dt, measure=[exp.measure for _, _, exp in ready], on_divergence="return", on_error="return",
                progress=False, meta=[{**exp.meta, "sample": tasks[j].sample["index"]} for j, _, exp in ready])
        except Exception as exc:  # noqa: BLE001 - e.g. a plant kind that cannot be batched: the runs one by one
            raise_if_interrupted(exc)
            return [run_one(t) for t in tasks]
        for (j, actual, exp), r in zip(ready, results):
            if isinstance(r, Exception):
                _error(recs[j], r)
            else:
                _record(recs[j], r, tasks[j].dt, actual)
                if tasks[j].certificate:
                    _certified_check(recs[j], r, tasks[j], actual, exp)
    share = (time.perf_counter() - t0) / len(tasks)
    for rec in recs:
        rec["wall_time"] = share
    return recs


def prototypes_for(batch: list) -> dict:
    """The controllers designed in this process that ``batch`` runs (see :func:`_controller`)."""
    names = {t.controller for t in batch}
    return {k: c for k, c in PROTOTYPES.items() if k[0] in names}


def batches(tasks: list, workers: int) -> list:
    """The tasks in batches, one job each: about four per worker, at most 16 runs, at most two controllers per
    batch, each sample's runs of a pair of controllers in the same batch (they share its perturbed arm:
    :func:`_actual`), which :func:`run_batch` runs as one lockstep per controller."""
    size = max(1, min(16, math.ceil(len(tasks) / (4 * max(workers, 1)))))
    names = sorted({t.controller for t in tasks})
    pair = {c: i // 2 for i, c in enumerate(names)}  # controllers two by two
    per = max(1, size // 2) if len(names) > 1 else size  # samples per batch
    out = []
    for j in sorted(set(pair.values())):
        ordered = sorted((t for t in tasks if pair[t.controller] == j), key=lambda t: (t.sample["index"], t.controller))
        samples = sorted({t.sample["index"] for t in ordered})
        for k in range(0, len(samples), per):
            chunk = set(samples[k:k + per])
            out.append([t for t in ordered if t.sample["index"] in chunk])
    return out


#: The preset's experiments built in this process, by what they depend on besides the plant (the
#: reference, torque scale, disturbance and initial state come from the nominal arm); a few at most.
_EXPERIMENTS: dict = {}
_EXPERIMENTS_MAX = 8


def _base_experiment(preset, scen, actual, task: Task):
    """``Experiment.from_preset(preset, actual=actual, ...)`` for this task's horizon, period and plant, built once per
    process: only its ``actual`` depends on the sample (the caller replaces it)."""
    plant = task.simulator
    key = (preset, float(task.duration), float(task.dt), scen.torque_limits, plant,
           repr(scen.unmodelled), scen.substeps, task.trajectory)
    exp = _EXPERIMENTS.get(key)
    if exp is None:
        reference = None
        if task.trajectory is not None:
            from ..trajectories import load

            reference = load(task.trajectory, preset.nominal())
        exp = Experiment.from_preset(preset, actual=actual, T=task.duration, dt=task.dt,
                                     torque_limits=scen.torque_limits, plant=plant, unmodelled=scen.unmodelled,
                                     substeps=scen.substeps, reference=reference)
        if len(_EXPERIMENTS) >= _EXPERIMENTS_MAX:
            _EXPERIMENTS.pop(next(iter(_EXPERIMENTS)))
        _EXPERIMENTS[key] = exp
    return exp


def _experiment(preset, scen, actual, sample: dict, task: Task):
    """The preset's experiment on this sample's plant, with the scenario's disturbance scale and sensors."""
    from ..plants import MeasurementModel

    exp = _base_experiment(preset, scen, actual, task).replace(actual=actual)
    changes = {}
    if scen.disturbance_scale != 1.0:
        changes["disturbance"] = lambda t, d=exp.disturbance, k=scen.disturbance_scale: k * d(t)
    if scen.noise_q or scen.noise_v or scen.delay:
        changes["measure"] = MeasurementModel(actual.model, scen.noise_q, scen.noise_v, scen.delay,
                                              sample["noise_seed"])
    exp = exp.replace(**changes) if changes else exp
    return _cc.apply(exp, task) if task.certificate else exp


def _certified_check(rec: dict, r, task: dict, actual, exp) -> None:
    """The certificate's fields of a lockstep run (an error in the check is the run's error, as in run_one)."""
    try:
        _cc.check(rec, r, task, actual, exp)
    except Exception as exc:  # noqa: BLE001 - recorded (see _error)
        _error(rec, exc)


def rerun(record: dict, *, duration: float, dt: float = 1e-3, certificate=None, trajectory=None, robot=None):
    """Re-run one line of samples.jsonl alone; returns its record (the same numbers, wall time aside).

    ``robot``: the campaign's robot, needed where the record's scenario does not name a shipped one (a campaign of
    a URDF or with model options): its config, ``json.load(open(out / "campaign.json"))["config"]``, or a Preset
    (see :func:`campaign_preset`).

    ``certificate``: the campaign's :class:`~hybridctl.certificate.Certificate` (``<out>/certificate.json``) for a
    record of ``sweep --certificate`` (its plant is in the record; its hybrid controller and checks need it);
    ``trajectory``: the campaign's ``--trajectory`` file (``campaign.json``'s config names it).
    """
    scen, preset = _scenario_and_preset(record["scenario"], robot)  # a record names its scenario: this door
    task = Task(scenario=scen, preset=preset, controller=record["controller"],  # resolves it
                sample=record["params"], duration=duration, dt=dt, plant=record.get("plant"),
                certificate=None if certificate is None else _cc.CertifiedCampaign(certificate).task_data(),
                trajectory=None if trajectory is None else str(trajectory))
    return run_one(task)


__all__ = ["Task", "campaign_preset", "run_one", "run_batch", "rerun", "prepare", "batches", "prototypes_for",
           "prototype_key", "remember", "PROTOTYPES"]
