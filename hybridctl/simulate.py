"""The digital closed loop (docs/design.md, "Simulation scheme").

Every control period ``dt`` the controller reads the measured (q, v) and the
reference at t_k and returns τ_k; the plant clamps it to the arm's limits and
holds it constant (zero-order hold) while it advances the actual arm, Eq. (5),

    M(q) q̈ + C(q, q̇) q̇ + G(q) = τ + τ_d(t),

over [t_k, t_k + dt] (:mod:`hybridctl.plants`: RK4 on ``pinocchio.aba`` by
default, or any :class:`~hybridctl.protocol.Plant`). This module is the loop
only: it checks what each part returns, logs every signal, and says which part
failed when one does.

Signals are sampled at the control instants t_k = k dt, k = 0..N (states,
references, errors: N + 1 samples) and over the N periods (torques and their
parts: N samples, the value held on [t_k, t_k+1)).

A reference or disturbance with a vectorised form (``table(ts)``: :class:`~hybridctl.trajectories.SumOfSines`,
:class:`~hybridctl.disturbances.Decaying`, ...) is evaluated over the run's time grid at once instead of
period by period (:func:`~hybridctl.trajectories.tabulate`, :class:`~hybridctl.disturbances.Tabulated`):
the same values, bit for bit (checked), at a fraction of the calls' cost.
"""

from __future__ import annotations

import sys
import time

import numpy as np
import pinocchio as pin

from . import disturbances as _dist
from ._validate import count, positive, state_shapes
from ._version import __version__ as _version
from .errors import DivergenceError, ParameterError, ShapeError, SourceError, TrajectoryError
from .models import RobotModel, check_same_joints
from .plants import PinocchioPlant
from .protocol import Plant
from .results import FORMAT, SimResult
from .trajectories import evaluate, tabulate


def _progress(total_steps: int, progress):
    if progress is False:
        return None
    if progress is None and not (hasattr(sys.stderr, "isatty") and sys.stderr.isatty()):
        return None
    from tqdm import tqdm

    # delay: only runs that take more than a couple of seconds of wall time show a bar
    return tqdm(total=total_steps, unit="step", delay=0.0 if progress else 2.0, leave=False, file=sys.stderr)


def as_plant(actual, *, substeps=None, torque_limits=None, max_velocity=None) -> Plant:
    """``actual`` as a plant: a :class:`~hybridctl.protocol.Plant` as it is, a model in a :class:`PinocchioPlant`.

    The plant options (``substeps``, ``torque_limits``, ``max_velocity``) configure the PinocchioPlant
    built for a model; a ready plant carries its own, so passing them with one is an error.
    """
    if isinstance(actual, Plant) and not isinstance(actual, RobotModel):
        given = [k for k, v in (("substeps", substeps), ("torque_limits", torque_limits),
                                ("max_velocity", max_velocity)) if v is not None]
        if given:
            raise ParameterError(f"{', '.join(given)} configure the plant: set them on {actual!r}, not in simulate()")
        return actual
    return PinocchioPlant(actual, substeps=1 if substeps is None else substeps, torque_limits=torque_limits,
                          max_velocity=1e4 if max_velocity is None else max_velocity)


def _check_controller_fits(controller, robot: RobotModel) -> None:
    nominal = getattr(controller, "robot", None)
    if isinstance(nominal, RobotModel):
        check_same_joints(nominal, robot)
    elif getattr(controller, "model", None) is not None and hasattr(controller.model, "nv"):
        if controller.model.nv != robot.nv:
            raise ShapeError(f"controller is for nv={controller.model.nv}, plant has nv={robot.nv}")


class _Log:
    """Preallocated signals of a run of N periods, filled in place."""

    def __init__(self, N: int, nq: int, nv: int, dt: float):
        self.t = np.arange(N + 1) * dt
        self.q, self.v = np.empty((N + 1, nq)), np.empty((N + 1, nv))
        self.q_d, self.v_d, self.a_d = np.empty((N + 1, nq)), np.empty((N + 1, nv)), np.empty((N + 1, nv))
        self.tau, self.tau_cmd, self.tau_d = np.empty((N, nv)), np.empty((N, nv)), np.zeros((N, nv))
        self.parts: dict[str, np.ndarray] = {}
        self.signals: dict[str, np.ndarray] = {}
        self._sinks: dict[str, np.ndarray] = {}
        self._blocks: dict[tuple, np.ndarray] = {}
        self.N, self.dt = N, dt

    def record_parts(self, k: int, parts: dict) -> None:
        for name, val in parts.items():
            arr = self._sinks.get(name)
            if arr is None:  # first time this part is seen: allocate its log
                if np.ndim(val):
                    arr = self.parts[name] = np.zeros((self.N, np.size(val)))
                else:
                    arr = self.signals[name] = np.zeros(self.N)
                self._sinks[name] = arr
            arr[k] = val

    def record_block(self, k: int, names: tuple, rows: np.ndarray, signals: dict) -> None:
        """The parts ``names`` as the rows of one (len(names), n) array (one copy), and scalar ``signals``."""
        blk = self._blocks.get(names)
        if blk is None:
            if any(name in self._sinks for name in names):  # logged one by one before: go on that way
                self.record_parts(k, {**dict(zip(names, rows)), **signals})
                return
            blk = self._blocks[names] = np.zeros((self.N, *rows.shape))
            for i, name in enumerate(names):
                self.parts[name] = self._sinks[name] = blk[:, i]
        blk[k] = rows
        for name, val in signals.items():
            arr = self._sinks.get(name)
            if arr is None:
                self.record_parts(k, {name: val})
            else:
                arr[k] = val

    def result(self, k_done: int, model, **fields) -> SimResult:
        n = k_done + 1
        if model.nq != model.nv:
            E = np.array([pin.difference(model, self.q_d[i], self.q[i]) for i in range(n)])
        else:
            E = self.q[:n] - self.q_d[:n]
        return SimResult(
            t=self.t[:n], q=self.q[:n], v=self.v[:n], q_d=self.q_d[:n], v_d=self.v_d[:n], a_d=self.a_d[:n],
            e=E, edot=self.v[:n] - self.v_d[:n], tau=self.tau[:k_done], tau_cmd=self.tau_cmd[:k_done],
            tau_d=self.tau_d[:k_done], parts={k: np.ascontiguousarray(a[:k_done]) for k, a in self.parts.items()},
            signals={k: a[:k_done] for k, a in self.signals.items()}, **fields)


def _blame(log: _Log, k: int, plant) -> tuple[str, str] | None:
    """After the plant's state went bad in period k: the part that fed it a bad value, if any."""
    if not (np.isfinite(log.q_d[k]).all() and np.isfinite(log.v_d[k]).all() and np.isfinite(log.a_d[k]).all()):
        return "reference", "returned a non-finite value"
    if not np.isfinite(log.tau_cmd[k]).all():
        return "controller", f"returned a non-finite torque {log.tau_cmd[k].tolist()}"
    finite = getattr(plant, "disturbance_finite", None)
    if callable(finite) and not finite():
        return "disturbance", "returned a non-finite torque"
    return None


def _metadata(robot, plant, controller, reference, disturbance, dt, T, log, k_done, wall, meta) -> dict:
    nominal = getattr(controller, "robot", None)
    nominal = nominal if isinstance(nominal, RobotModel) else None
    describe = getattr(controller, "describe", None)
    pdesc = plant.describe() if callable(getattr(plant, "describe", None)) else {"plant": type(plant).__name__}
    info = {
        "robot": robot.name,
        "actual_urdf": str(robot.urdf_path) if robot.urdf_path else None,
        "nominal_urdf": str(nominal.urdf_path) if nominal is not None and nominal.urdf_path else None,
        "nominal_robot": nominal.name if nominal is not None else None,
        "locked_joints": list(robot.locked_joints),
        "perturbation": robot.perturbation,
        "gravity": robot.gravity.tolist(),
        "controller": describe() if callable(describe) else {"class": type(controller).__name__},
        "reference": repr(reference),
        "disturbance": repr(disturbance),
        "dt": dt, "substeps": pdesc.get("substeps", 1), "T": T, "q0": log.q[0].tolist(), "v0": log.v[0].tolist(),
        "wall_time": wall, "real_time_factor": (k_done * dt) / wall if wall > 0 else float("inf"),
        "integrator": pdesc.get("integrator", type(plant).__name__), "plant": pdesc,
        "nq": robot.nq, "nv": robot.nv, "dof_names": robot.dof_names, "hybridctl": _version,
    }
    info.update(meta or {})
    return info


def _reference(reference, t: float, nq: int, nv: int):
    out = reference(t)
    try:
        qd, vd, ad = out
    except (TypeError, ValueError):
        raise TrajectoryError(f"reference returned {type(out).__name__} at t={t:.6g} s, expected (q_d, v_d, a_d)") \
            from None
    if type(qd) is np.ndarray and type(vd) is np.ndarray and type(ad) is np.ndarray \
            and qd.shape == (nq,) and vd.shape == ad.shape == (nv,):  # the common case, without np.shape's cost
        return qd, vd, ad
    if np.shape(qd) != (nq,) or np.shape(vd) != (nv,) or np.shape(ad) != (nv,):
        raise TrajectoryError(f"reference returned shapes {np.shape(qd)}, {np.shape(vd)}, {np.shape(ad)} at "
                              f"t={t:.6g} s, expected ({nq},), ({nv},), ({nv},)")
    return qd, vd, ad


def _reference_table(reference, log) -> bool:
    """Fill the log's q_d, v_d, a_d over the whole time grid at once where the reference has a vectorised
    form giving exactly its calls' values (:func:`hybridctl.trajectories.tabulate`); False (nothing
    written) where it has none, and the run calls it period by period."""
    nq, nv = log.q_d.shape[1], log.v_d.shape[1]
    for a in range(0, len(log.t), _TABLE_BLOCK):  # in blocks: the temporaries stay small on long runs
        b = min(a + _TABLE_BLOCK, len(log.t))
        table = tabulate(reference, log.t[a:b], nq, nv)
        if table is None:  # the rows written so far are overwritten by the per-period calls
            return False
        log.q_d[a:b], log.v_d[a:b], log.a_d[a:b] = table
    return True


_TABLE_BLOCK = 8192  # periods of the reference tabulated at once


def _at(message: str, t: float, k: int) -> str:
    return f"{message} at t={t:.6g} s (period {k})"


class _Lane:
    """One closed loop's period, shared by :func:`simulate` and :func:`hybridctl.batch.simulate_batch` (so a
    sample of a batch runs exactly the code of its single run)."""

    def __init__(self, plant, controller, reference, measure, dist, log: _Log):
        self.plant, self.controller, self.reference, self.measure, self.dist, self.log = \
            plant, controller, reference, measure, dist, log
        self.nv = log.v.shape[1]
        self.has_parts = callable(getattr(controller, "parts", None))
        self.rows_of = getattr(controller, "parts_rows", None)  # optional: the parts as one array (one copy)

    def period(self, k: int, t: float, qd, vd, ad):
        """Log the state and reference at t_k, then (k < N) control and step; ``(k_done, failure)`` when
        the run ends here, else None."""
        plant, log, nv = self.plant, self.log, self.nv
        q, v = plant.q, plant.v
        log.q[k], log.v[k], log.q_d[k], log.v_d[k], log.a_d[k] = q, v, qd, vd, ad
        if k == log.N:
            return log.N, None
        qm, vm = (q, v) if self.measure is None else self.measure(k, t, q, v)
        tau_c = np.asarray(self.controller.update(t, qm, vm, qd, vd, ad), dtype=float)
        if tau_c.shape != (nv,):
            if k == 0:  # nothing ran yet: a plain shape error
                raise ShapeError(f"controller returned torque of shape {tau_c.shape}, expected ({nv},)")
            return k, ("controller", k, _at(f"the controller returned torque of shape {tau_c.shape}, expected ({nv},)",
                                            t, k))
        log.tau_cmd[k] = tau_c
        tau = log.tau[k] = plant.limit(tau_c)
        if self.has_parts:
            block = self.rows_of() if self.rows_of is not None else None
            if block is None:
                log.record_parts(k, self.controller.parts())
            else:
                log.record_block(k, *block)
        try:
            log.tau_d[k] = plant.step(tau, t, log.dt, self.dist)
        except SourceError as exc:  # a bad disturbance value: keep the run so far
            return k, (exc.source, k, f"{exc} (period {k})")
        if plant.diverged():
            log.q[k + 1], log.v[k + 1] = plant.q, plant.v
            log.q_d[k + 1], log.v_d[k + 1], log.a_d[k + 1] = self.reference(log.t[k + 1])
            blamed = _blame(log, k, plant)
            return k + 1, ("divergence", k, None) if blamed is None else \
                (blamed[0], k, _at(f"the {blamed[0]} {blamed[1]}", t, k))
        return None


def _loop(plant, controller, reference, measure, dist, log: _Log, ref0, callback, callback_every, bar):
    """Run the N periods; ``(k_done, failure)``, failure = (kind, period, detail) or None."""
    N = log.N
    nq, nv = log.q.shape[1], log.v.shape[1]
    period = _Lane(plant, controller, reference, measure, dist, log).period
    ts = log.t.tolist()  # Python floats: cheaper to index and to pass than numpy scalars (the same values)
    qd, vd, ad = ref0
    table = _reference_table(reference, log)
    for k in range(N + 1):
        t = ts[k]
        if table:
            qd, vd, ad = log.q_d[k], log.v_d[k], log.a_d[k]
        elif k > 0:
            qd, vd, ad = _reference(reference, t, nq, nv)
        end = period(k, t, qd, vd, ad)
        if end is not None:
            return end
        if callback is not None and k % callback_every == 0:
            callback(t, plant.q, plant.v, qd)
        if bar is not None and k % 200 == 0:
            bar.update(200 if k else 1)
    return N, None


def simulate(
    actual,
    controller,
    reference,
    T: float,
    *,
    q0=None,
    v0=None,
    disturbance=None,
    dt: float = 1e-3,
    substeps: int | None = None,
    torque_limits=None,
    max_velocity: float | None = None,
    on_divergence: str = "raise",
    measure=None,
    callback=None,
    callback_every: int = 10,
    viz=None,
    progress=None,
    meta: dict | None = None,
) -> SimResult:
    """Simulate ``controller`` on the ``actual`` plant tracking ``reference`` for ``T`` seconds.

    Parameters
    ----------
    actual:
        The plant: any :class:`~hybridctl.protocol.Plant` (e.g. :class:`~hybridctl.plants.PinocchioPlant`),
        or a RobotModel (e.g. from :func:`~hybridctl.perturb`) or pinocchio.Model with the same joints
        as the controller's nominal model, which is stepped by a PinocchioPlant.
    controller:
        Implements the controller protocol (:mod:`hybridctl.protocol`).
    reference:
        ``ref(t) -> (q_d (nq,), v_d (nv,), a_d (nv,))``.
    T:
        Horizon [s], a multiple of ``dt``.
    q0, v0:
        Initial state, shapes (nq,) and (nv,). Default: q0 = q_d(0), v0 = 0.
    disturbance:
        ``tau_d(t) -> (nv,)`` [N·m] added to τ at the plant, or None.
    dt:
        Control period [s] (default 1 ms).
    substeps, torque_limits, max_velocity:
        Options of the PinocchioPlant built when ``actual`` is a model (defaults 1, the URDF effort
        limits where the URDF gives them, 1e4 rad/s); see :class:`~hybridctl.plants.PinocchioPlant`.
    on_divergence:
        "raise" (DivergenceError carrying the partial result) or "return" (a result with
        ``diverged=True``).
    measure:
        Optional ``measure(k, t, q, v) -> (q_meas, v_meas)`` for sensor noise or delay
        (:class:`~hybridctl.plants.MeasurementModel`).
    callback:
        Optional ``callback(t, q, v, q_d)`` called every ``callback_every`` periods.
    viz:
        A live view: any object with ``attach(robot, nominal, dt, callback=, callback_every=) ->
        (callback, every)`` and ``finish(result)``, such as ``hybridctl.viz.LiveViz()``.
    progress:
        None: a tqdm bar on a terminal for runs longer than ~2 s of wall time; True/False force it.
    meta:
        Extra metadata stored in the result.

    Raises
    ------
    DivergenceError
        The plant's state diverged (with ``on_divergence="raise"``); ``.result`` is the partial run.
    SourceError
        The reference, the controller or the disturbance returned a bad value during the run;
        ``.source`` names it, ``.time`` says when, ``.result`` is the partial run.
    """
    plant = as_plant(actual, substeps=substeps, torque_limits=torque_limits, max_velocity=max_velocity)
    robot = plant.robot
    nq, nv = robot.nq, robot.nv
    T, dt = positive(T, "T"), positive(dt, "dt")
    if on_divergence not in ("raise", "return"):
        raise ParameterError(f"on_divergence must be 'raise' or 'return', got {on_divergence!r}")
    N = int(round(T / dt))
    if N < 1 or abs(N * dt - T) > 1e-9 * max(1.0, T):
        raise ParameterError(f"T={T} must be a positive multiple of dt={dt}")
    _check_controller_fits(controller, robot)
    q_d0, v_d0, a_d0 = evaluate(reference, 0.0, nq, nv)
    q, v = state_shapes(q_d0 if q0 is None else q0, np.zeros(nv) if v0 is None else v0, nq, nv)
    plant.reset(q, v)
    dist = _dist.check(disturbance, nv)
    log = _Log(N, nq, nv, dt)
    if type(plant) is PinocchioPlant:  # its stage times are known: a vectorised disturbance is tabulated
        dist = _dist.tabulated(dist, log.t[:-1], dt, plant.substeps)
    callback, callback_every, live = _attach_viz(viz, robot, controller, dt, callback, callback_every)

    controller.reset()
    bar = _progress(N, progress)
    wall0 = time.perf_counter()
    try:
        k_done, failure = _loop(plant, controller, reference, measure, dist, log, (q_d0, v_d0, a_d0),
                                callback, callback_every, bar)
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - wall0
    div = None
    if failure is not None and failure[0] == "divergence":
        div = {"time": float(log.t[k_done]), **plant.divergence()}
    result = log.result(
        k_done, robot.model, saturation=plant.saturation(k_done),
        meta=_metadata(robot, plant, controller, reference, disturbance, dt, T, log, k_done, wall, meta),
        diverged=div is not None, divergence=div)
    if live is not None:
        live.finish(result)
    if failure is not None and failure[0] != "divergence":
        source, k, message = failure
        raise SourceError(f"{message}; the partial result is in .result", source=source, time=float(log.t[k]),
                          result=result)
    if div is not None and on_divergence == "raise":
        max_v = getattr(plant, "max_velocity", float("nan"))
        raise DivergenceError(
            f"simulation diverged at t={div['time']:.4f} s: joint {div['joint']!r} has velocity "
            f"{div['velocity']} (limit {max_v:g}); the partial result is in .result",
            time=div["time"], joint=div["joint"], result=result,
        )
    return result


def _attach_viz(viz, robot, controller, dt, callback, callback_every):
    """``(callback, callback_every, live)`` for a live view object, without importing any viewer."""
    callback_every = count(callback_every, "callback_every")
    if viz is None or viz is False:
        return callback, callback_every, None
    nominal = getattr(controller, "robot", None)
    nominal = nominal if isinstance(nominal, RobotModel) else None
    if not callable(getattr(viz, "attach", None)):
        raise ParameterError(f"viz must be a live view with attach() and finish(), such as hybridctl.viz.LiveViz() "
                             f"or a hybridctl.viz.Viewer; got {viz!r} (the simulator does not import the viewer)")
    cb, every = viz.attach(robot, nominal, dt, callback=callback, callback_every=callback_every)
    return cb, every, viz


__all__ = ["SimResult", "simulate", "as_plant", "FORMAT"]
