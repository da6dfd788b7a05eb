"""``hybridctl run``: simulate a preset or a URDF with one controller, write run.npz, plot.png, summary.json.

Examples::

    hybridctl run --robot panda --controller hybrid --duration 10 --out out/panda
    hybridctl run --urdf nominal.urdf --actual actual.urdf --controller ctc --out out/mine
    hybridctl run --urdf nominal.urdf --perturb mass=1.2,length=1.0,payload=2.0@tool0 --out out/mine
"""

from __future__ import annotations

import dataclasses
import time
import warnings
from pathlib import Path

import numpy as np

from .._io import check_output_folder, write_json
from ..errors import FrameNotFoundError, ModelWarning, ParameterError
from ..experiment import Experiment, weak_joints, weak_joints_note
from ..perturbation import MAX_COM_SHIFT, MAX_SCALE
from ..plants import parse_unmodelled
from ._settings import check_horizon, seed_value

PERTURB_KEYS = {"mass": "mass_scale", "length": "length_scale", "inertia": "inertia_scale",
                "spread": "mass_spread", "com": "com_spread", "seed": "seed"}


def parse_perturb(spec: str) -> dict:
    """``"mass=1.2,length=1.0,payload=2.0@tool0,spread=0.2,com=0.01,seed=3"`` -> perturb() keywords."""
    out: dict = {}
    for item in filter(None, (s.strip() for s in spec.split(","))):
        key, sep, val = item.partition("=")
        if not sep:
            keys = sorted([*PERTURB_KEYS, "payload"])
            raise ParameterError(f"--perturb item {item!r} is not key=value; keys: {keys}")
        key = key.strip()
        if key == "payload":
            mass, at, frame = val.partition("@")
            if not at or not frame:
                raise ParameterError(f"--perturb payload must be MASS@FRAME (e.g. 2.0@tool0), got {val!r}")
            out["payload"], out["payload_frame"] = _number(mass, "payload"), frame.strip()
        elif key in PERTURB_KEYS:
            out[PERTURB_KEYS[key]] = _seed(val) if key == "seed" else _number(val, key)
            if key in ("mass", "length", "inertia") and not 1 / MAX_SCALE <= out[PERTURB_KEYS[key]] <= MAX_SCALE:
                raise ParameterError(f"--perturb {key}={val.strip()} must be in [{1 / MAX_SCALE:g}, {MAX_SCALE:g}] "
                                     "(a factor that keeps the arm physical)")
            if key == "com" and not abs(out["com_spread"]) <= MAX_COM_SHIFT:
                raise ParameterError(f"--perturb com={val.strip()} must be at most {MAX_COM_SHIFT:g} m (a CoM "
                                     "inside an arm's reach)")
        else:
            raise ParameterError(f"unknown --perturb key {key!r}; valid keys: {sorted([*PERTURB_KEYS, 'payload'])}")
    return out


def _seed(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = -1
    if n < 0:
        raise ParameterError(f"--perturb seed must be an integer >= 0, got {text.strip()!r}")
    return n


def _number(text: str, name: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise ParameterError(f"--perturb {name} must be a number, got {text!r}") from None


def custom_preset(urdf: str, *, gravity=None, **options):
    """A Preset for an arbitrary URDF (:func:`hybridctl.robots.generic_preset`)."""
    from ..robots import generic_preset

    return generic_preset(urdf, gravity=gravity, **options)


def model_preset(robot, urdf, *, srdf=None, lock=(), lock_grippers=False, gravity=None, disturbance=None,
                 floating_base=None, fix_inertia=False, mimic=None):
    """The preset of a command's model options (``--robot``/``--urdf``, ``--srdf``, ``--lock``,
    ``--lock-grippers``, ``--gravity``, ``--floating-base``): a curated one by name, else one derived from the
    model (any example-robot-data name, or a URDF with an optional SRDF)."""
    from ..robots import preset_for

    if (robot is None) == (urdf is None):
        raise ParameterError("give exactly one of --robot NAME or --urdf PATH")
    if srdf and robot is not None:
        raise ParameterError("--srdf goes with --urdf (an example-robot-data robot brings its own SRDF)")
    if isinstance(lock, str):
        lock = [j.strip() for j in lock.split(",") if j.strip()]
    return preset_for(robot or urdf, srdf=srdf, lock_joints=tuple(lock), lock_grippers=lock_grippers,
                      gravity=gravity, disturbance=disturbance, floating_base=floating_base,
                      fix_inertia=fix_inertia or None, mimic=mimic)


def _configuration(q0, nominal) -> np.ndarray:
    """``--q0``: joint values in the model's order (angles of continuous joints as (cos, sin) pairs follow nq)."""
    if isinstance(q0, str):
        try:
            q0 = [float(x) for x in q0.split(",") if x.strip()]
        except ValueError:
            raise ParameterError(f"q0 {q0!r}: expected {nominal.nq} numbers separated by commas") from None
    q = np.asarray(q0, dtype=float)
    if q.shape != (nominal.nq,) or not np.all(np.isfinite(q)):
        raise ParameterError(f"q0 must be {nominal.nq} finite joint values in the order {nominal.dof_names}, got "
                             f"{np.asarray(q0).tolist()}")
    return q


def _actual_arm(preset, nominal, actual_urdf, perturb_spec, load_geometry: bool):
    """The plant asked for on the command line (None: the preset's default perturbed arm)."""
    from ..models import check_same_joints, load_model
    from ..perturbation import perturb

    if actual_urdf and perturb_spec:
        raise ParameterError("give at most one of --actual and --perturb")
    if actual_urdf:
        act = load_model(actual_urdf, lock_joints=preset.lock_joints, q_lock=nominal.q_lock,
                         gravity=nominal.gravity, load_geometry=load_geometry, fix_inertia=preset.fix_inertia,
                         mimic=preset.mimic)
        check_same_joints(nominal, act)
        return act
    if perturb_spec:
        kw = parse_perturb(perturb_spec)
        frame = kw.get("payload_frame")
        if frame and not nominal.model.existFrame(frame):
            names = sorted({f.name for f in nominal.model.frames})
            raise FrameNotFoundError(f"payload frame {frame!r} is not in the model; its frames are {names}")
        return perturb(nominal, load_geometry=load_geometry, **kw)
    return None


def run(*, robot: str | None = None, urdf: str | None = None, actual_urdf: str | None = None,
        perturb_spec: str | None = None, controller: str = "hybrid", duration: float | None = None,
        seed: int = 0, out=None, dt: float = 1e-3, torque_limits: bool | None = None, viz=False,
        plant: str = "pinocchio", unmodelled=None, substeps: int | None = None, srdf: str | None = None,
        lock=(), lock_grippers: bool = False, gravity=None, disturbance: str | None = None,
        floating_base: str | None = None, fix_inertia: bool = False, mimic: str | None = None, params=None,
        trajectory=None, q0=None, connect: str | None = None, live_options: dict | None = None,
        log=print):
    """Run one simulation; returns (SimResult, summary dict). Writes into ``out`` when given.

    ``robot``: a preset name or any example-robot-data name (a generic preset is derived from the
    model, :func:`hybridctl.robots.generic_preset`); ``urdf``: a URDF path, with an optional ``srdf``
    (home posture, armature). ``lock``: joints to lock (names, or one comma-separated string);
    ``lock_grippers``: also lock :func:`~hybridctl.robots.gripper_joints`; ``gravity`` [m/s²];
    ``disturbance``: ``"default"`` or ``"none"``; ``floating_base``: ``"fix"`` bolts a floating base;
    ``fix_inertia``: replace inertias that miss the triangle inequality; ``mimic``: ``"error"`` refuses
    mimic-coupled joints instead of locking them (:func:`hybridctl.load_model`).
    ``params``: keyword overrides of the controller, a dict or the path of a JSON file holding one (e.g.
    ``params/<controller>.json`` of ``hybridctl tune``), on top of the preset's (a ``"seed"`` in it wins).

    ``plant`` names the simulator (:data:`hybridctl.plants.REGISTRY`), ``unmodelled`` the joint damping,
    armature and friction only the plant has (a dict or ``"damping=0.5,friction=1.0"``), ``substeps`` its
    integration steps per control period. ``trajectory``: the reference to track instead of the preset's, a
    file (:func:`hybridctl.trajectories.load`: recorded CSV/NPZ, or JSON/YAML waypoints or Cartesian poses) or a
    reference object; the arm starts on its first point and the default horizon covers it. ``q0``: start the arm
    at rest there instead (a configuration, or one comma-separated string of joint values in the model's order).
    ``connect``: ``udp://HOST:PORT`` of a live robot (:mod:`hybridctl.live`): the run drives it in real time behind
    the safety layer instead of simulating, and ``out`` gets ``timing.json`` too; a fault or Ctrl-C stops the arm
    and the record up to there is written. ``live_options``: ``torque_fraction`` (of the effort limits, what the
    safety layer lets through; default 1), ``cpu`` (the core the loop is pinned to; default none) and ``approach``
    (move the arm to the reference's start first when it is elsewhere; default: refuse).
    """
    from ..controllers import load_params
    from ..plots import plot_tracking
    from ..trajectories import check_limits

    seed_value(seed)
    if isinstance(viz, dict) and "speed" in viz:  # before the viewer starts
        from .._validate import positive

        positive(viz["speed"], "--viz-speed")
    overrides = load_params(params)  # before simulating: a bad file is reported first
    net_seed = overrides.pop("seed", seed)
    if out is not None:
        check_output_folder(out)  # before simulating: nothing is written for a bad --out
    preset = model_preset(robot, urdf, srdf=srdf, lock=lock, lock_grippers=lock_grippers, gravity=gravity,
                     disturbance=disturbance, floating_base=floating_base, fix_inertia=fix_inertia, mimic=mimic)
    load_geometry = bool(viz)
    nominal = preset.nominal(load_geometry=load_geometry)
    check_horizon(preset.T if duration is None else duration, dt, nominal.nv)
    reference = None
    if trajectory is not None:
        from ..trajectories import load

        reference = load(trajectory, nominal) if isinstance(trajectory, (str, Path)) else trajectory
    act = _actual_arm(preset, nominal, actual_urdf, perturb_spec, load_geometry)
    if isinstance(unmodelled, str):
        unmodelled = parse_unmodelled(unmodelled)
    exp = Experiment.from_preset(preset, seed, actual=act, load_geometry=load_geometry, T=duration, dt=dt,
                                 torque_limits=torque_limits, plant=plant, unmodelled=unmodelled, substeps=substeps,
                                 reference=reference)
    if q0 is not None:
        exp = exp.replace(q0=_configuration(q0, nominal), v0=np.zeros(nominal.nv))
    if not preset.paper or reference is not None:
        check_limits(exp.reference, nominal, exp.T)  # before simulating: which joint, when
    ctrl = exp.controller(controller, seed=net_seed, **overrides)
    weak = weak_joints(exp, ctrl)
    if weak:
        warnings.warn(weak_joints_note(weak, controller), ModelWarning, stacklevel=2)
    live = None
    if viz:  # True, or a dict of viewer options {port, open, speed}; the dict receives "live"
        from ..viz import LiveViz, Viewer

        opts = viz if isinstance(viz, dict) else {}
        viewer = Viewer(exp.actual, nominal, port=opts.get("port"), open=opts.get("open", False))  # prints its URL
        live = LiveViz(viewer, speed=opts.get("speed", 1.0), reference=exp.reference, T=exp.T)
        viewer.draw_waypoints(exp.reference)  # a user's motion: its waypoints (and Cartesian targets) marked
        if isinstance(viz, dict):
            viz["live"] = live
    t0 = time.perf_counter()
    meta = {"controller_name": controller, "preset_fields": dataclasses.asdict(preset)}
    if connect is not None:
        return _run_connected(connect, exp, ctrl, preset, controller, out, meta, log, **(live_options or {}))
    r = exp.run(ctrl, on_divergence="return", viz=live, meta=meta)
    wall = time.perf_counter() - t0
    summary = r.summary()
    summary.update({"robot": preset.name, "controller": controller, "seed": seed, "duration": exp.T, "plant": plant,
                    "reference": exp.reference.describe() if hasattr(exp.reference, "describe") else None,
                    "params": overrides or None,
                    "nominal_urdf": str(nominal.urdf_path), "actual_urdf": str(exp.actual.urdf_path),
                    "weak_joints": weak, "wall_time": wall, "effort_limit": [None if not np.isfinite(x) else float(x)
                                                        for x in nominal.effort_limit]})
    if out is not None:
        out = Path(out)
        r.save(out / "run.npz")  # each file atomic: a failure leaves the old file or none
        plot_tracking(r, out / "plot.png", title=f"{preset.name}: {controller}")
        write_json(out / "summary.json", summary, what="the run summary", default=str)
    log(f"{preset.name} / {controller}: L2 = {np.array2string(np.array(summary['L2']), precision=4)} rad, "
        f"max|e| = {max(summary['max_abs_error']):.4f} rad, chattering {sum(summary['chattering']):.4g} N·m/s, "
        f"saturated periods {int(sum(summary['saturated_periods']))}, wall {wall:.2f} s"
        + (f", DIVERGED at t = {r.divergence['time']:.3f} s" if r.diverged else ""))
    return r, summary


def _run_connected(address: str, exp, ctrl, preset, controller: str, out, meta: dict, log, *,
                   torque_fraction: float = 1.0, cpu: int | None = None, approach: bool = False):
    """``run --connect``: the experiment's controller and reference against a live robot (see :func:`run`);
    ``torque_fraction`` of the effort limits is what the safety layer lets through, ``cpu`` the core the loop is
    pinned to."""
    from ..errors import LiveError
    from ..live import SafetyLayer, UDPRobot, run_live

    layer = SafetyLayer(exp.nominal, exp.dt, torque_fraction=torque_fraction)
    robot = UDPRobot(address, exp.nominal.nq, exp.nominal.nv)
    stopped = None
    try:
        r, timing = run_live(robot, ctrl, exp.reference, exp.T, dt=exp.dt, meta=meta, log=log, safety=layer, cpu=cpu,
                             approach=approach)
    except (LiveError, KeyboardInterrupt) as exc:
        r, timing, stopped = getattr(exc, "result", None), getattr(exc, "timing", None), exc
    finally:
        robot.close()
    summary = None
    if r is not None:
        summary = r.summary()
        summary.update({"robot": preset.name, "controller": controller, "duration": exp.T, "plant": "live",
                        "address": robot.address, "stopped": None if stopped is None else str(stopped)})
        if out is not None:  # the record is kept whatever stopped the run
            r.save(Path(out) / "run.npz")
            write_json(Path(out) / "summary.json", summary, what="the run summary", default=str)
    if out is not None and timing is not None:  # the timing too, even of a run that no state reached
        write_json(Path(out) / "timing.json", timing, what="the loop's timing", default=str)
    if stopped is not None:
        raise stopped
    log(f"{preset.name} / {controller} on {robot.address}: L2 = "
        f"{np.array2string(np.array(summary['L2']), precision=4)} rad, missed deadlines {timing['missed']}")
    return r, summary


def compare(robot: str, *, controllers=("ctc", "hybrid"), duration=None, seed: int = 0, out=None,
            viz: bool = False, log=print) -> dict:
    """Run several controllers on one preset's default actual arm and print per-joint L2 side by side."""
    from ..robots import presets

    preset = presets[robot]
    results = {}
    for name in controllers:
        sub = None if out is None else Path(out) / name
        r, summary = run(robot=robot, controller=name, duration=duration, seed=seed, out=sub,
                         viz=viz and name == controllers[-1], log=lambda *a: None)
        results[name] = summary
    names = preset.nominal().dof_names
    width = max(len(n) for n in names)
    head = f"{'joint':<{width}}  " + "  ".join(f"{c + ' L2 [rad]':>16}" for c in controllers)
    log(f"{preset.name}: {duration or preset.T:g} s, seed {seed}, default perturbation "
        f"(mass ±{preset.mass_spread:.0%}, payload {preset.payload_fraction * preset.rated_payload:g} kg)")
    log(head)
    for j, jn in enumerate(names):
        log(f"{jn:<{width}}  " + "  ".join(f"{results[c]['L2'][j]:>16.5f}" for c in controllers))
    for c in controllers:
        s = results[c]
        rel = [x for x in s["max_torque_over_limit"] if x is not None]
        log(f"{c}: max|e| {max(s['max_abs_error']):.4f} rad, max|τ|/limit {max(rel) if rel else float('nan'):.2f}, "
            f"saturated periods {sum(s['saturated_periods'])}, wall {s['wall_time']:.2f} s")
    return results


__all__ = ["run", "compare", "parse_perturb", "custom_preset", "model_preset"]
