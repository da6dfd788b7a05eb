"""Lockstep batches: N plants of the closed loop of Eq. (5) advanced together, one controller state each.

A Monte Carlo campaign runs the same controller on many perturbed arms along the same reference.
:func:`simulate_batch` advances them period by period in one loop: the reference q_d(t_k), its
derivatives and the disturbance τ_d(t) are evaluated once per instant for the whole batch, and each
sample runs exactly the period of :func:`hybridctl.simulate` (the same code: the controller's update,
the plant's clamp and RK4 step, the divergence check, the logging), so every record of a sample is
identical to its single run. A sample that diverges or fails stops there; the others go on.

Where every plant is a :class:`~hybridctl.plants.PinocchioPlant` on its lean step and every controller
the compiled hybrid or CTC (numba installed), the batch goes further: the controllers' kernels, the RK4
stage arithmetic, the divergence check and the clamp run as one compiled call each for the whole
batch (the same per-sample loops as a single run, so the records are still identical), and only the
Pinocchio calls (crba, nonLinearEffects or rnea, 4 aba) are made per sample.

The controllers come from ``controller_factory``: a zero-argument callable returning a fresh controller,
or a controller, copied once per sample (``copy.deepcopy``: no design step is repeated, e.g. the LMI
(17) of the hybrid controller is solved once).
"""

from __future__ import annotations

import copy
import time

import numpy as np
import pinocchio as pin

from . import _loop
from . import disturbances as _dist
from ._validate import positive, state_shapes
from .errors import DivergenceError, ParameterError, ShapeError, SourceError
from .plants import as_plant, reject_plant_options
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
                   dt: float = 1e-3,
                   on_divergence: str = "return", on_error: str = "raise", measure=None, progress=None,
                   meta=None, **unknown) -> list:
    """Simulate one controller per plant, all in lockstep; the list of their :class:`~hybridctl.SimResult`.

    Parameters
    ----------
    plants:
        N plants: :class:`~hybridctl.protocol.Plant` objects or models (RobotModel, e.g. from
        :func:`~hybridctl.perturb`, each stepped by a PinocchioPlant with its defaults), all with the same joints;
        plant options are set on the plants.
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
    reject_plant_options("simulate_batch", unknown)
    plants = [as_plant(p) for p in plants]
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
        _loop.check_controller_fits(c, p.robot)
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
        if callable(getattr(p, "prepare", None)):  # e.g. PinocchioPlant fits its substeps to dt
            p.prepare(dt)
        c.reset()
        lanes.append(_loop.Lane(p, c, reference, m, d, _loop.Log(N, nq, nv, dt)))
    lockstep = _Lockstep.of(lanes)
    with _loop.progress(N, progress) as bar:
        run = _run if lockstep is None else lockstep.run
        ends, wall = run(lanes, reference, ref0, shared, N, nq, nv, bar)
    metas = [{"batch": {"lockstep": lockstep is not None}, **(m or {})} for m in metas]
    return _results(lanes, ends, wall, robot, reference, disturbance, dists, dt, T, metas, on_divergence, on_error)


def _run(lanes, reference, ref0, shared, N: int, nq: int, nv: int, bar):
    """The lockstep loop; per lane ``(k_done, failure, wall)``, and the batch's wall time."""
    ends: list = [None] * len(lanes)
    running = list(range(len(lanes)))
    ts = lanes[0].log.t.tolist()
    qd, vd, ad = ref0
    wall0 = time.perf_counter()
    for k in range(N + 1):
        t = ts[k]
        if k > 0:
            qd, vd, ad = _loop.reference_at(reference, t, nq, nv)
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
    return ends, time.perf_counter() - wall0


class _Lockstep:
    """The compiled lockstep of a batch of lean PinocchioPlants and compiled controllers (module docstring)."""

    @classmethod
    def of(cls, lanes):
        """A lockstep for ``lanes``, or None where one of them needs the general period."""
        from . import _kernels as K
        from .controllers.ctc import ComputedTorque
        from .controllers.hybrid import HybridController
        from .plants import PinocchioPlant

        if K.BATCH_KERNELS is None:
            return None
        from .controllers import REGISTRY

        if not all(getattr(REGISTRY.get(getattr(lane.controller, "name", None)), "batches", False) for lane in lanes):
            return None  # the controller's record says it has no compiled lockstep
        for lane in lanes:
            p = lane.plant
            if type(p) is not PinocchioPlant or not p._lean or p.substeps != 1 or lane.measure is not None \
                    or lane.dist is not lanes[0].dist:
                return None
        ctrls = [lane.controller for lane in lanes]
        if all(type(c) is HybridController and c.kernel == "numba" and c._e_slot is None for c in ctrls) \
                and len({c._C.size for c in ctrls}) == 1:
            return cls(lanes, "hybrid", K)
        if all(type(c) is ComputedTorque and c._fast for c in ctrls):
            return cls(lanes, "ctc", K)
        return None

    def __init__(self, lanes, kind: str, K):
        self.lanes, self.kind, self.K = lanes, kind, K
        self.kernels = K.BATCH_KERNELS
        plants = [lane.plant for lane in lanes]
        n_s, log = len(lanes), lanes[0].log
        N, nq, nv = log.N, log.q.shape[1], log.v.shape[1]
        self.RK = np.zeros((n_s, 10, nv))
        for i, p in enumerate(plants):
            self.RK[i, K.RK_Q], self.RK[i, K.RK_V] = p.q, p.v
        self.A = np.zeros((n_s, nv))
        self.U = np.zeros((3, n_s, nv))  # the stage torques of a period
        self.TAU_CTC = np.zeros((n_s, nv))
        self.LIM = np.array([p.limits for p in plants])
        self.COUNT = np.array([p.saturation_count for p in plants])
        self.EXCESS = np.array([p.saturation_excess for p in plants])
        self.clamp = any(p._clamp for p in plants)
        self.MAXV = np.array([p.max_velocity for p in plants])
        # the signals of every sample in one array each; each sample's log holds views of its rows
        self.Q, self.V = np.empty((n_s, N + 1, nq)), np.empty((n_s, N + 1, nv))
        self.QD, self.VD, self.AD = np.empty((n_s, N + 1, nq)), np.empty((n_s, N + 1, nv)), np.empty((n_s, N + 1, nv))
        self.TAU, self.TAUC, self.TAUD = np.empty((n_s, N, nv)), np.empty((n_s, N, nv)), np.zeros((n_s, N, nv))
        ctrls = [lane.controller for lane in lanes]
        if kind == "hybrid":
            from .controllers.hybrid import PART_ROWS

            self.Cs = np.array([c._C for c in ctrls])
            self.STs = np.array([c._ST for c in ctrls])
            self.Ms, self.Hs = np.zeros((n_s, nv, nv)), np.zeros((n_s, nv))
            self.OUT = np.zeros((n_s, 9, nv))
            self.PARTS, self.WN = np.zeros((n_s, N, len(PART_ROWS), nv)), np.zeros((n_s, N))
        else:
            self.KP, self.KV = np.array([c._kp for c in ctrls]), np.array([c._kv for c in ctrls])
        for i, lane in enumerate(lanes):
            lg = lane.log
            lg.q, lg.v, lg.q_d, lg.v_d, lg.a_d = self.Q[i], self.V[i], self.QD[i], self.VD[i], self.AD[i]
            lg.tau, lg.tau_cmd, lg.tau_d = self.TAU[i], self.TAUC[i], self.TAUD[i]
            if kind == "hybrid":
                lg.parts = {name: self.PARTS[i, :, j] for j, name in enumerate(PART_ROWS)}
                lg.signals = {"W_norm": self.WN[i]}
            else:
                lg.parts = {"tau0": self.TAU[i]}  # CTC's torque is τ0

    def _views(self, act, models) -> None:
        """Per active sample, its models and the rows of the batch arrays its Pinocchio calls read and write
        (built once per set of active samples: no view is made per call)."""
        RK, A, U, T = self.RK, self.A, self.U, self.TAU_CTC
        self.control_views = [(*models[i], RK[i, 0], RK[i, 1], self.Ms[i], self.Hs[i]) if self.kind == "hybrid"
                              else (*models[i], RK[i, 0], RK[i, 1], A[i], T[i]) for i in act]
        self.step_views = [(*self.plant_models[i], RK[i, 0], RK[i, 1], RK[i, 2], RK[i, 3], A[i], U[0, i], U[1, i],
                            U[2, i]) for i in act]

    def _control(self, t, k, qd, vd, ad, sel):
        """The commanded torques of the active samples, (n_s, nv); the parts logged (``sel``: the active rows, a
        slice when all are)."""
        RK, kern = self.RK, self.kernels
        if self.kind == "hybrid":
            crba, nle = pin.crba, pin.nonLinearEffects
            for m, d, q, v, M, H in self.control_views:
                M[:] = crba(m, d, q)
                H[:] = nle(m, d, q, v)
            kern["hybrid_step_batch_loops"](t, RK, qd, vd, ad, self.Ms, self.Hs, self.Cs, self.STs, self.active,
                                            self.OUT)
            self.PARTS[sel, k] = self.OUT[sel, 1:7]
            self.WN[sel, k] = self.STs[sel, self.K.S_NORM]
            return self.OUT[:, 0]
        kern["ctc_accel_batch_loops"](RK, qd, vd, ad, self.KP, self.KV, self.active, self.A)
        rnea = pin.rnea
        for m, d, q, v, a, tau in self.control_views:
            tau[:] = rnea(m, d, q, v, a)
        return self.TAU_CTC

    def _step(self, tau, t, h, dist, act):
        """One RK4 period of the active samples; their divergence flags."""
        RK, A, U, kern = self.RK, self.A, self.U, self.kernels
        if dist is not None:  # checked as the plant checks it (a SourceError ends every sample's run)
            check = self.lanes[act[0]].plant._disturbance
            d0, d1, d2 = check(dist, t), check(dist, t + 0.5 * h), check(dist, t + h)
            for i in act:
                self.lanes[i].plant._last_disturbance = (d0, d1, d2)
            np.add(tau, d0, out=U[0])  # the stage torques τ + τ_d(t), τ + τ_d(t + h/2), τ + τ_d(t + h)
            np.add(tau, d1, out=U[1])
            np.add(tau, d2, out=U[2])
        else:
            d0 = None
            U[:] = tau
        aba, stage = pin.aba, kern["rk4_stage_batch_loops"]
        views = self.step_views
        for m, d, q, v, _, _, a, u0, _, _ in views:
            a[:] = aba(m, d, q, v, u0)
        stage(RK, A, 1, h, self.active)
        for s in (2, 3):
            for m, d, _, _, qs, vs, a, _, u1, _ in views:
                a[:] = aba(m, d, qs, vs, u1)
            stage(RK, A, s, h, self.active)
        for m, d, _, _, qs, vs, a, _, _, u2 in views:
            a[:] = aba(m, d, qs, vs, u2)
        div = np.zeros(len(self.lanes), dtype=np.bool_)
        kern["rk4_finish_batch_loops"](RK, A, h, self.MAXV, self.active, div)
        return d0, div

    def _log_states(self, k: int, t: float, sel, reference, table: bool, ref: tuple, nq: int, nv: int) -> tuple:
        """Period k's reference (``ref`` at k = 0; tabulated, or called) with the states and reference logged."""
        if table:
            ref = self.QD[0, k], self.VD[0, k], self.AD[0, k]
        elif k > 0:
            ref = _loop.reference_at(reference, t, nq, nv)
        self.Q[sel, k], self.V[sel, k] = self.RK[sel, 0], self.RK[sel, 1]
        if not table:
            self.QD[sel, k], self.VD[sel, k], self.AD[sel, k] = ref
        return ref

    def run(self, lanes, reference, ref0, shared, N: int, nq: int, nv: int, bar):
        """The lockstep loop; per lane ``(k_done, failure, wall)`` as :func:`_run` returns them."""
        from .plants.pinocchio import PinocchioPlant  # noqa: F401 - the plants' own state is synced below

        n_s = len(lanes)
        ends: list = [None] * n_s
        models = [(lane.controller.ctc.model, lane.controller.ctc.data) if self.kind == "hybrid"
                  else (lane.controller.model, lane.controller.data) for lane in lanes]
        self.plant_models = [(lane.plant.model, lane.plant.data) for lane in lanes]
        act = list(range(n_s))
        self.active = np.array(act, dtype=np.int64)
        self._views(act, models)
        ts, h = lanes[0].log.t.tolist(), lanes[0].log.dt
        dist = lanes[0].dist
        qd, vd, ad = ref0
        table = _loop.reference_table(reference, lanes[0].log)  # the reference over the grid at once, as one run
        if table:  # tabulates it (the same values as its calls), for every sample
            self.QD[1:], self.VD[1:], self.AD[1:] = self.QD[0], self.VD[0], self.AD[0]
        # the active rows of the batch arrays: a slice while every sample runs (a row assignment costs 0.4 µs so,
        # 4.7 µs through a list of 8 indices), the index array once some have stopped; the same rows either way
        sel = slice(None)
        wall0 = time.perf_counter()
        try:
            for k in range(N + 1):
                t = ts[k]
                if shared is not None:
                    shared.clear()
                qd, vd, ad = self._log_states(k, t, sel, reference, table, (qd, vd, ad), nq, nv)
                if k == N:
                    for i in act:
                        ends[i] = (N, None, time.perf_counter() - wall0)
                    break
                tau_c = self._control(t, k, qd, vd, ad, sel)
                self.TAUC[sel, k] = tau_c[sel]
                if self.clamp:
                    tau = np.empty_like(tau_c)
                    self.kernels["clamp_batch_loops"](tau_c, self.LIM, self.COUNT, self.EXCESS, self.active, tau)
                else:
                    tau = tau_c
                self.TAU[sel, k] = tau[sel]
                try:
                    d0, div = self._step(tau, t, h, dist, act)
                except SourceError as exc:  # a bad disturbance value: every sample keeps its run so far
                    for i in act:
                        ends[i] = (k, (exc.source, k, f"{exc} (period {k})"), time.perf_counter() - wall0)
                    break
                if d0 is not None:
                    self.TAUD[sel, k] = d0
                if div.any():
                    act = self._stop_diverged(act, div, k, t, reference, ends, wall0)
                    self.active = np.array(act, dtype=np.int64)
                    sel = self.active
                    self._views(act, models)
                    if not act:
                        break
                if bar is not None and k % 200 == 0:
                    bar.update(200 if k else 1)
        finally:
            self._sync()
        return ends, time.perf_counter() - wall0

    def _stop_diverged(self, act, div, k, t, reference, ends, wall0):
        """The samples that diverged in period k end there, as in :meth:`hybridctl._loop.Lane.period`."""

        still = []
        for i in act:
            if not div[i]:
                still.append(i)
                continue
            lane = self.lanes[i]
            log, plant = lane.log, lane.plant
            self._sync_one(i)
            log.q[k + 1], log.v[k + 1] = plant.q, plant.v
            log.q_d[k + 1], log.v_d[k + 1], log.a_d[k + 1] = reference(log.t[k + 1])
            blamed = _loop.blame(log, k, plant)
            failure = ("divergence", k, None) if blamed is None else \
                (blamed[0], k, _loop.located(f"the {blamed[0]} {blamed[1]}", t, k))
            ends[i] = (k + 1, failure, time.perf_counter() - wall0)
        return still

    def _sync_one(self, i: int) -> None:
        """Sample i's plant and controller state from the batch arrays."""
        lane = self.lanes[i]
        p = lane.plant
        p.q, p.v = self.RK[i, 0].copy(), self.RK[i, 1].copy()
        p._checked = None
        p.saturation_count[:] = self.COUNT[i]
        p.saturation_excess[:] = self.EXCESS[i]
        if self.kind == "hybrid":
            c = lane.controller
            c._ST[:] = self.STs[i]
            c._rows[:] = self.OUT[i]
            c._fresh = True

    def _sync(self) -> None:
        for i in range(len(self.lanes)):
            self._sync_one(i)


def _results(lanes, ends, wall, robot, reference, disturbance, dists, dt, T, metas, on_divergence, on_error):
    n = len(lanes)
    out, first_error, first_div = [], None, None
    for i, (lane, (k_done, failure, _)) in enumerate(zip(lanes, ends)):
        plant, log = lane.plant, lane.log
        div = None
        if failure is not None and failure[0] == "divergence":
            div = {"time": float(log.t[k_done]), **plant.divergence()}
        meta = {**metas[i], "batch": {"index": i, "size": n, **metas[i]["batch"]}}
        d_repr = disturbance if not isinstance(disturbance, (list, tuple)) else disturbance[i]
        # the batch's wall time shared among its samples: each one's share of the CPU
        result = log.result(k_done, plant.robot.model, saturation=plant.saturation(k_done),
                            meta=_loop.run_metadata(plant.robot, plant, lane.controller, reference, d_repr, dt, T, log,
                                           k_done, wall / n, meta),
                            diverged=div is not None, divergence=div)
        if failure is not None and failure[0] != "divergence":
            source, k, message = failure
            err = SourceError(f"{message}; the partial result is in .result", source=source,
                              time=float(log.t[k]), result=result)
            err.sample = i  # which sample of the batch (the message is the single run's)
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
