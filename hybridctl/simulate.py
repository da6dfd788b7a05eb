"""The digital closed loop (DESIGN.md §3) and its result.

Every control period ``dt`` the controller reads the measured (q, v) and the
reference at t_k and returns τ_k; τ_k is held constant (zero-order hold) while
the actual plant, Eq. (5),

    M(q) q̈ + C(q, q̇) q̇ + G(q) = τ + τ_d(t),

is integrated over [t_k, t_k + dt] with ``substeps`` classical RK4 steps,
accelerations from ``pinocchio.aba`` on the *actual* model and configurations
advanced with ``pinocchio.integrate`` (so continuous joints stay on their
circle). The disturbance τ_d is evaluated at the RK4 stage times. Torques may
be clamped to effort limits before they reach the plant; the result records
how often and by how much.

Signals are sampled at the control instants t_k = k dt, k = 0..N (states,
references, errors: N + 1 samples) and over the N periods (torques and their
parts: N samples, the value held on [t_k, t_k+1)).
"""

from __future__ import annotations

import sys
import time

import numpy as np
import pinocchio as pin

from . import disturbances as _dist
from ._validate import count, positive, state_shapes
from ._version import __version__ as _version
from .errors import DivergenceError, ParameterError, ShapeError
from .models import RobotModel, as_robot_model, check_same_joints
from .results import FORMAT, SimResult
from .trajectories import evaluate


def _torque_limits(robot: RobotModel, torque_limits) -> np.ndarray:
    nv = robot.nv
    if torque_limits is False or torque_limits is None and not np.any(np.isfinite(robot.effort_limit)):
        return np.full(nv, np.inf)
    if torque_limits is None or torque_limits is True or (isinstance(torque_limits, str) and torque_limits == "urdf"):
        return robot.effort_limit
    lim = np.asarray(torque_limits, dtype=float)
    if lim.ndim == 0:
        lim = np.full(nv, float(lim))
    if lim.shape != (nv,):
        raise ShapeError(f"torque_limits has shape {lim.shape}, expected ({nv},) or a scalar")
    if np.any(~(lim > 0)):
        raise ParameterError(f"torque_limits must be > 0 (inf for none), got {lim.tolist()}")
    return lim


def _progress(total_steps: int, progress):
    if progress is False:
        return None
    if progress is None and not (hasattr(sys.stderr, "isatty") and sys.stderr.isatty()):
        return None
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover - tqdm is a dependency
        return None
    # delay: only runs that take more than a couple of seconds of wall time show a bar
    return tqdm(total=total_steps, unit="step", delay=0.0 if progress else 2.0, leave=False, file=sys.stderr)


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
    substeps: int = 1,
    torque_limits=None,
    max_velocity: float = 1e4,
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
        The plant: a RobotModel (e.g. from :func:`~hybridctl.perturb`) or pinocchio.Model with
        the same joints as the controller's nominal model.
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
    substeps:
        RK4 steps per control period (default 1; the ZOH input is constant over each).
    torque_limits:
        None: the URDF effort limits where the URDF gives them (none for the two-link
        arm); False: no limits; a scalar or (nv,) array [N·m].
    max_velocity:
        |v| above this [rad/s] counts as divergence (as does any non-finite state).
    on_divergence:
        "raise" (DivergenceError carrying the partial result) or "return" (a result with
        ``diverged=True``).
    measure:
        Optional ``measure(k, t, q, v) -> (q_meas, v_meas)`` for sensor noise or delay.
    callback:
        Optional ``callback(t, q, v, q_d)`` called every ``callback_every`` periods (live viz).
    viz:
        Live meshcat view while simulating: True (a viewer of ``actual`` with the controller's nominal
        model as a translucent ghost), a :class:`hybridctl.viz.Viewer` or :class:`hybridctl.viz.LiveViz`.
        The run is paced to real time and loaded as an animation at the end (needs ``hybridctl[viz]``).
    progress:
        None: a tqdm bar on a terminal for runs longer than ~2 s of wall time; True/False force it.
    meta:
        Extra metadata stored in the result.
    """
    robot = as_robot_model(actual)
    model = robot.model
    nq, nv = model.nq, model.nv
    T = positive(T, "T")
    dt = positive(dt, "dt")
    substeps = count(substeps, "substeps")
    if on_divergence not in ("raise", "return"):
        raise ParameterError(f"on_divergence must be 'raise' or 'return', got {on_divergence!r}")
    N = int(round(T / dt))
    if N < 1 or abs(N * dt - T) > 1e-9 * max(1.0, T):
        raise ParameterError(f"T={T} must be a positive multiple of dt={dt}")
    nominal = getattr(controller, "robot", None)
    if isinstance(nominal, RobotModel):
        check_same_joints(nominal, robot)
    elif getattr(controller, "model", None) is not None and hasattr(controller.model, "nv"):
        if controller.model.nv != nv:
            raise ShapeError(f"controller is for nv={controller.model.nv}, plant has nv={nv}")
    q_d0, v_d0, a_d0 = evaluate(reference, 0.0, nq, nv)
    q, v = state_shapes(q_d0 if q0 is None else q0, np.zeros(nv) if v0 is None else v0, nq, nv)
    q, v = q.copy(), v.copy()
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
        raise ParameterError(f"q0 and v0 must be finite, got q0={q}, v0={v}")
    dist = _dist.check(disturbance, nv)
    live = None
    if viz is not None and viz is not False:
        from .viz import live_callback

        callback, callback_every, live = live_callback(
            viz, dt, callback=callback, callback_every=callback_every, robot=robot,
            nominal=nominal if isinstance(nominal, RobotModel) else None)
    limits = _torque_limits(robot, torque_limits)
    clamp = bool(np.any(np.isfinite(limits)))
    neg_limits = -limits
    data = model.createData()

    # preallocate every signal
    ts = np.arange(N + 1) * dt
    Q, V = np.empty((N + 1, nq)), np.empty((N + 1, nv))
    QD, VD, AD = np.empty((N + 1, nq)), np.empty((N + 1, nv)), np.empty((N + 1, nv))
    TAU, TAUC, TAUD = np.empty((N, nv)), np.empty((N, nv)), np.zeros((N, nv))
    parts: dict[str, np.ndarray] = {}
    signals: dict[str, np.ndarray] = {}
    sinks: dict[str, np.ndarray] = {}
    sat_count = np.zeros(nv, dtype=int)
    sat_excess = np.zeros(nv)
    controller.reset()
    has_parts = callable(getattr(controller, "parts", None))
    zero = np.zeros(nv)
    h = dt / substeps
    aba, integrate = pin.aba, pin.integrate
    bar = _progress(N, progress)
    wall0 = time.perf_counter()
    div = None
    k_done = N
    qd, vd, ad = q_d0, v_d0, a_d0
    for k in range(N + 1):
        t = ts[k]
        if k > 0:
            qd, vd, ad = reference(t)
        Q[k], V[k], QD[k], VD[k], AD[k] = q, v, qd, vd, ad
        if k == N:
            break
        qm, vm = (q, v) if measure is None else measure(k, t, q, v)
        tau_c = np.asarray(controller.update(t, qm, vm, qd, vd, ad), dtype=float)
        if k == 0 and tau_c.shape != (nv,):
            raise ShapeError(f"controller returned torque of shape {tau_c.shape}, expected ({nv},)")
        TAUC[k] = tau_c
        if clamp:
            tau = np.minimum(np.maximum(tau_c, neg_limits), limits)
            over = np.abs(tau_c) - limits
            hit = over > 0
            if hit.any():
                sat_count += hit
                np.maximum(sat_excess, np.where(hit, over, 0.0), out=sat_excess)
        else:
            tau = tau_c
        TAU[k] = tau
        if has_parts:
            for name, val in controller.parts().items():
                arr = sinks.get(name)
                if arr is None:  # first time this part is seen: allocate its log
                    if np.ndim(val):
                        arr = parts[name] = np.zeros((N, np.size(val)))
                    else:
                        arr = signals[name] = np.zeros(N)
                    sinks[name] = arr
                arr[k] = val
        # RK4 substeps on the manifold, ZOH torque, disturbance at stage times
        for j in range(substeps):
            t0 = t + j * h
            if dist is not None:
                d0, d1, d2 = dist(t0), dist(t0 + 0.5 * h), dist(t0 + h)
                if j == 0:
                    TAUD[k] = d0
            else:
                d0 = d1 = d2 = zero
            a1 = aba(model, data, q, v, tau + d0)
            v2 = v + 0.5 * h * a1
            a2 = aba(model, data, integrate(model, q, 0.5 * h * v), v2, tau + d1)
            v3 = v + 0.5 * h * a2
            a3 = aba(model, data, integrate(model, q, 0.5 * h * v2), v3, tau + d1)
            v4 = v + h * a3
            a4 = aba(model, data, integrate(model, q, h * v3), v4, tau + d2)
            q = integrate(model, q, (h / 6.0) * (v + 2.0 * v2 + 2.0 * v3 + v4))
            v = v + (h / 6.0) * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        if not (np.isfinite(q).all() and np.isfinite(v).all() and np.abs(v).max() <= max_velocity):
            mag = np.abs(np.nan_to_num(v, nan=np.inf))  # the joint that is furthest gone
            j_bad = int(np.argmax(mag))
            div = {"time": float(ts[k + 1]), "joint": robot.dof_names[j_bad], "index": j_bad,
                   "velocity": float(v[j_bad]) if np.isfinite(v[j_bad]) else str(v[j_bad])}
            k_done = k + 1
            Q[k + 1], V[k + 1] = q, v
            QD[k + 1], VD[k + 1], AD[k + 1] = reference(ts[k + 1])
            break
        if callback is not None and k % callback_every == 0:
            callback(t, q, v, qd)
        if bar is not None and k % 200 == 0:
            bar.update(200 if k else 1)
    if bar is not None:
        bar.close()
    wall = time.perf_counter() - wall0
    E = np.array([pin.difference(model, QD[i], Q[i]) for i in range(k_done + 1)]) if model.nq != model.nv \
        else Q[: k_done + 1] - QD[: k_done + 1]
    describe = getattr(controller, "describe", None)
    info = {
        "robot": robot.name,
        "actual_urdf": str(robot.urdf_path) if robot.urdf_path else None,
        "nominal_urdf": str(nominal.urdf_path) if isinstance(nominal, RobotModel) and nominal.urdf_path else None,
        "nominal_robot": nominal.name if isinstance(nominal, RobotModel) else None,
        "locked_joints": list(robot.locked_joints),
        "perturbation": robot.perturbation,
        "gravity": robot.gravity.tolist(),
        "controller": describe() if callable(describe) else {"class": type(controller).__name__},
        "reference": repr(reference),
        "disturbance": repr(disturbance),
        "dt": dt, "substeps": substeps, "T": T, "q0": Q[0].tolist(), "v0": V[0].tolist(),
        "wall_time": wall, "real_time_factor": (k_done * dt) / wall if wall > 0 else float("inf"),
        "integrator": "RK4 (pinocchio.aba, pinocchio.integrate), zero-order hold",
        "nq": nq, "nv": nv, "dof_names": robot.dof_names, "hybridctl": _version,
    }
    if meta:
        info.update(meta)
    n_states = k_done + 1
    result = SimResult(
        t=ts[:n_states], q=Q[:n_states], v=V[:n_states], q_d=QD[:n_states], v_d=VD[:n_states],
        a_d=AD[:n_states], e=E, edot=V[:n_states] - VD[:n_states],
        tau=TAU[:k_done], tau_cmd=TAUC[:k_done], tau_d=TAUD[:k_done],
        parts={n: a[:k_done] for n, a in parts.items()}, signals={n: a[:k_done] for n, a in signals.items()},
        saturation={"count": sat_count, "max_excess": sat_excess, "limits": limits,
                    "fraction": sat_count / max(k_done, 1)},
        meta=info, diverged=div is not None, divergence=div,
    )
    if live is not None:
        live.finish(result)
    if div is not None and on_divergence == "raise":
        raise DivergenceError(
            f"simulation diverged at t={div['time']:.4f} s: joint {div['joint']!r} has velocity "
            f"{div['velocity']} (limit {max_velocity:g}); the partial result is in .result",
            time=div["time"], joint=div["joint"], result=result,
        )
    return result


__all__ = ["SimResult", "simulate", "FORMAT"]
