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

import time

import numpy as np

from . import _loop
from . import disturbances as _dist
from ._validate import count, positive, state_shapes
from .errors import DivergenceError, ParameterError, SourceError
from .models import RobotModel
from .plants import PinocchioPlant, as_plant, reject_plant_options
from .results import FORMAT, SimResult
from .trajectories import evaluate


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
    on_divergence: str = "raise",
    measure=None,
    callback=None,
    callback_every: int = 10,
    viz=None,
    progress=None,
    meta: dict | None = None,
    **unknown,
) -> SimResult:
    """Simulate ``controller`` on the ``actual`` plant tracking ``reference`` for ``T`` seconds.

    Parameters
    ----------
    actual:
        The plant: any :class:`~hybridctl.protocol.Plant` (e.g. :class:`~hybridctl.plants.PinocchioPlant`),
        or a RobotModel (e.g. from :func:`~hybridctl.perturb`) or pinocchio.Model with the same joints
        as the controller's nominal model, which is stepped by a PinocchioPlant with its defaults
        (:func:`hybridctl.plants.as_plant`). The plant's options (``substeps``, ``torque_limits``,
        ``max_velocity``, unmodelled dynamics) are set on the plant, in one place:
        ``simulate(PinocchioPlant(actual, substeps=4), ...)``.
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
    reject_plant_options("simulate", unknown)
    plant = as_plant(actual)
    robot = plant.robot
    nq, nv = robot.nq, robot.nv
    T, dt = positive(T, "T"), positive(dt, "dt")
    if on_divergence not in ("raise", "return"):
        raise ParameterError(f"on_divergence must be 'raise' or 'return', got {on_divergence!r}")
    N = int(round(T / dt))
    if N < 1 or abs(N * dt - T) > 1e-9 * max(1.0, T):
        raise ParameterError(f"T={T} must be a positive multiple of dt={dt}")
    _loop.check_controller_fits(controller, robot)
    q_d0, v_d0, a_d0 = evaluate(reference, 0.0, nq, nv)
    q, v = state_shapes(q_d0 if q0 is None else q0, np.zeros(nv) if v0 is None else v0, nq, nv)
    plant.reset(q, v)
    if callable(getattr(plant, "prepare", None)):  # e.g. PinocchioPlant fits its substeps to dt
        plant.prepare(dt)
    dist = _dist.check(disturbance, nv)
    log = _loop.Log(N, nq, nv, dt)
    if type(plant) is PinocchioPlant:  # its stage times are known: a vectorised disturbance is tabulated
        dist = _dist.tabulated(dist, log.t[:-1], dt, plant.substeps)
    callback, callback_every, live = _attach_viz(viz, robot, controller, dt, callback, callback_every)

    controller.reset()
    wall0 = time.perf_counter()
    with _loop.progress(N, progress) as bar:
        k_done, failure = _loop.loop(plant, controller, reference, measure, dist, log, (q_d0, v_d0, a_d0),
                                     callback, callback_every, bar)
    wall = time.perf_counter() - wall0
    div = None
    if failure is not None and failure[0] == "divergence":
        div = {"time": float(log.t[k_done]), **plant.divergence()}
    result = log.result(
        k_done, robot.model, saturation=plant.saturation(k_done),
        meta=_loop.run_metadata(robot, plant, controller, reference, disturbance, dt, T, log, k_done, wall, meta),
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


__all__ = ["SimResult", "simulate", "FORMAT"]
