"""Lockstep batches: N plants of the closed loop of Eq. (5) advanced together, one controller state each.

A Monte Carlo campaign runs the same controller on many perturbed arms along the same reference.
:func:`simulate_batch` advances them period by period in one loop: the reference q_d(t_k), its
derivatives and the disturbance τ_d(t) are evaluated once per instant for the whole batch, and each
sample runs exactly the period of :func:`hybridctl.simulate` (the same code: the controller's update,
the plant's clamp and RK4 step, the divergence check, the logging), so every record of a sample is
identical to its single run. A sample that diverges or fails stops there; the others go on.

The controllers come from ``controller_factory``: a zero-argument callable returning a fresh controller,
or a controller, copied once per sample (``copy.deepcopy``: no design step is repeated, e.g. the LMI
(17) of the hybrid controller is solved once).
"""

from __future__ import annotations

import copy
import time

import numpy as np

from . import disturbances as _dist
from ._validate import positive, state_shapes
from .errors import DivergenceError, ParameterError, ShapeError, SourceError
from .simulate import _check_controller_fits, _Lane, _Log, _metadata, _progress, _reference, as_plant
from .trajectories import evaluate


class _SharedDisturbance:
    """τ_d(t) evaluated once per instant for the whole batch (a deterministic function of t is assumed)."""

    def __init__(self, disturbance):
        self.disturbance = disturbance
        self._cache: dict = {}

    def clear(self) -> None:
        self._cache.clear()

    def __call__(self, t):
        d = self._cache.get(t)
        if d is None:
            d = self._cache[t] = self.disturbance(t)
        return d

    def __repr__(self) -> str:
        return repr(self.disturbance)


def _controllers(controller_factory, n: int) -> list:
    if callable(getattr(controller_factory, "update", None)):
        return [copy.deepcopy(controller_factory) for _ in range(n)]
    if not callable(controller_factory):
        raise ParameterError(f"controller_factory must be a controller or a callable returning one, got "
                             f"{controller_factory!r}")
    return [controller_factory() for _ in range(n)]


def _per_sample(value, n: int, name: str) -> list:
    """``value`` for each of the n samples: a list/tuple of n, or one value shared."""
    if isinstance(value, (list, tuple)):
        if len(value) != n:
            raise ShapeError(f"{name} has {len(value)} entries, expected one per plant ({n})")
        return list(value)
    return [value] * n


def _initial_states(q0, v0, n: int, nq: int, nv: int, q_d0) -> list:
    """(q0, v0) per sample: shared ((nq,), (nv,)) or one row per sample; default q_d(0), 0."""
    qs = np.asarray(q_d0 if q0 is None else q0, dtype=float)
    vs = np.zeros(nv) if v0 is None else np.asarray(v0, dtype=float)
    qs = np.broadcast_to(qs, (n, nq)) if qs.ndim == 1 else qs
    vs = np.broadcast_to(vs, (n, nv)) if vs.ndim == 1 else vs
    if qs.shape != (n, nq) or vs.shape != (n, nv):
        raise ShapeError(f"q0, v0 have shapes {np.shape(q0)}, {np.shape(v0)}: expected ({nq},) or ({n}, {nq}), "
                         f"and ({nv},) or ({n}, {nv})")
    return [state_shapes(q, v, nq, nv) for q, v in zip(qs, vs)]


def simulate_batch(plants, controller_factory, reference, T: float, *, q0=None, v0=None, disturbance=None,
                   dt: float = 1e-3, substeps: int | None = None, torque_limits=None, max_velocity: float | None = None,
                   on_divergence: str = "return", on_error: str = "raise", measure=None, progress=None,
                   meta=None) -> list:
    """Simulate one controller per plant, all in lockstep; the list of their :class:`~hybridctl.SimResult`.

    Parameters
    ----------
    plants:
        N plants: :class:`~hybridctl.protocol.Plant` objects or models (RobotModel, e.g. from
        :func:`~hybridctl.perturb`), all with the same joints.
    controller_factory:
        A zero-argument callable returning a fresh controller, or a controller (deep-copied per plant).
    reference:
        ``ref(t) -> (q_d, v_d, a_d)``, shared (evaluated once per period).
    T, dt:
        Horizon and control period [s], as in :func:`~hybridctl.simulate`.
    q0, v0:
        Initial state, shared ((nq,), (nv,)) or per plant ((N, nq), (N, nv)); default q_d(0), 0.
    disturbance:
        ``tau_d(t)``: one, shared and evaluated once per instant (it must be a function of t alone), or a
        list of N (one per plant), or None.
    substeps, torque_limits, max_velocity:
        Options of the PinocchioPlant built for a model (see :func:`~hybridctl.simulate`).
    on_divergence:
        "return" (default: a diverged sample's result has ``diverged=True``) or "raise" (the first
        diverged sample's DivergenceError, once the batch has run).
    on_error:
        A sample whose reference, controller or disturbance returned a bad value: "raise" (its SourceError,
        once the batch has run) or "return" (the SourceError, with ``.result`` the partial run, in its place).
    measure:
        ``measure(k, t, q, v)``: one shared (it must then hold no state), or a list of N, or None.
    progress:
        As in :func:`~hybridctl.simulate` (counts periods of the batch).
    meta:
        Extra metadata: one dict for all, or a list of N.

    Returns
    -------
    list
        N results (or, with ``on_error="return"``, SourceErrors for the samples that failed), in order.
    """
    plants = [as_plant(p, substeps=substeps, torque_limits=torque_limits, max_velocity=max_velocity) for p in plants]
    if not plants:
        raise ParameterError("simulate_batch needs at least one plant")
    n = len(plants)
    robot = plants[0].robot
    nq, nv = robot.nq, robot.nv
    for p in plants[1:]:
        if (p.robot.nq, p.robot.nv, list(p.robot.dof_names)) != (nq, nv, list(robot.dof_names)):
            raise ShapeError(f"every plant must have the joints of the first ({robot.dof_names}); "
                             f"{p!r} has {p.robot.dof_names}")
    T, dt = positive(T, "T"), positive(dt, "dt")
    for name, value, choices in (("on_divergence", on_divergence, ("raise", "return")),
                                 ("on_error", on_error, ("raise", "return"))):
        if value not in choices:
            raise ParameterError(f"{name} must be one of {choices}, got {value!r}")
    N = int(round(T / dt))
    if N < 1 or abs(N * dt - T) > 1e-9 * max(1.0, T):
        raise ParameterError(f"T={T} must be a positive multiple of dt={dt}")
    controllers = _controllers(controller_factory, n)
    for c, p in zip(controllers, plants):
        _check_controller_fits(c, p.robot)
    ref0 = evaluate(reference, 0.0, nq, nv)
    shared = None
    if isinstance(disturbance, (list, tuple)):
        dists = [_dist.check(d, nv) for d in _per_sample(disturbance, n, "disturbance")]
    else:
        d = _dist.check(disturbance, nv)
        shared = None if d is None else _SharedDisturbance(d)
        dists = [shared] * n
    measures, metas = _per_sample(measure, n, "measure"), _per_sample(meta, n, "meta")
    lanes = []
    for p, c, d, m, (q, v) in zip(plants, controllers, dists, measures, _initial_states(q0, v0, n, nq, nv, ref0[0])):
        p.reset(q, v)
        c.reset()
        lanes.append(_Lane(p, c, reference, m, d, _Log(N, nq, nv, dt)))
    ends, wall = _run(lanes, reference, ref0, shared, N, nq, nv, _progress(N, progress))
    return _results(lanes, ends, wall, robot, reference, disturbance, dists, dt, T, metas, on_divergence, on_error)


def _run(lanes, reference, ref0, shared, N: int, nq: int, nv: int, bar):
    """The lockstep loop; per lane ``(k_done, failure, wall)``, and the batch's wall time."""
    ends: list = [None] * len(lanes)
    running = list(range(len(lanes)))
    ts = lanes[0].log.t.tolist()
    qd, vd, ad = ref0
    wall0 = time.perf_counter()
    try:
        for k in range(N + 1):
            t = ts[k]
            if k > 0:
                qd, vd, ad = _reference(reference, t, nq, nv)
            if shared is not None:
                shared.clear()
            still = []
            for i in running:
                end = lanes[i].period(k, t, qd, vd, ad)
                if end is None:
                    still.append(i)
                else:
                    ends[i] = (*end, time.perf_counter() - wall0)
            running = still
            if not running:
                break
            if bar is not None and k % 200 == 0:
                bar.update(200 if k else 1)
    finally:
        if bar is not None:
            bar.close()
    return ends, time.perf_counter() - wall0


def _results(lanes, ends, wall, robot, reference, disturbance, dists, dt, T, metas, on_divergence, on_error):
    n = len(lanes)
    out, first_error, first_div = [], None, None
    for i, (lane, (k_done, failure, _)) in enumerate(zip(lanes, ends)):
        plant, log = lane.plant, lane.log
        div = None
        if failure is not None and failure[0] == "divergence":
            div = {"time": float(log.t[k_done]), **plant.divergence()}
        meta = {"batch": {"index": i, "size": n}, **(metas[i] or {})}
        d_repr = disturbance if not isinstance(disturbance, (list, tuple)) else disturbance[i]
        # the batch's wall time shared among its samples: each one's share of the CPU
        result = log.result(k_done, plant.robot.model, saturation=plant.saturation(k_done),
                            meta=_metadata(plant.robot, plant, lane.controller, reference, d_repr, dt, T, log,
                                           k_done, wall / n, meta),
                            diverged=div is not None, divergence=div)
        if failure is not None and failure[0] != "divergence":
            source, k, message = failure
            err = SourceError(f"sample {i}: {message}; the partial result is in .result", source=source,
                              time=float(log.t[k]), result=result)
            first_error = first_error or err
            out.append(err if on_error == "return" else result)
            continue
        if div is not None and first_div is None:
            max_v = getattr(plant, "max_velocity", float("nan"))
            first_div = DivergenceError(
                f"sample {i}: simulation diverged at t={div['time']:.4f} s: joint {div['joint']!r} has velocity "
                f"{div['velocity']} (limit {max_v:g}); the partial result is in .result",
                time=div["time"], joint=div["joint"], result=result)
        out.append(result)
    if first_error is not None and on_error == "raise":
        raise first_error
    if first_div is not None and on_divergence == "raise":
        raise first_div
    return out


__all__ = ["simulate_batch"]
