"""The real-time loop: any registered controller on any reference against a robot that does not wait.

A :class:`Robot` gives the measured state with its sequence number and takes a torque tagged with the state it
answers (:class:`UDPRobot` speaks :mod:`hybridctl.live.wire` to the virtual robot, or to anything that speaks it).
:func:`run_live` runs period k when state k arrives: the reference at t_k = k·dt, the controller's update, the
safety layer (:mod:`hybridctl.live.safety`), the torque out. Its deadlines are absolute, D_k = t_first + k·dt +
``budget`` on the monotonic clock (t_first: when the first state came), so a slow period is not forgiven by the
next; a reply after D_k is a missed deadline, and more than ``max_misses`` in a row is a fault that stops the arm.

It records the same :class:`~hybridctl.SimResult` as a simulation (plots, ``replay`` and meshcat work on a live
run; the record ends where the run ended, whatever stopped it) and, per period, the compute time (state in to
torque out; of it, the controller's update, and the rest, the loop's own overhead), the period between states,
and the lateness against D_k, with p50, p99, p99.9 and max (:func:`timing_summary`). The garbage collector is
frozen and disabled for the loop; CPU pinning (``sched_setaffinity``) and real-time priority (``SCHED_FIFO``) are
asked for and the record says which the system granted.
"""

from __future__ import annotations

import gc
import os
import select
import socket
import time
from typing import Protocol

import numpy as np

from .. import _loop
from .._validate import count, positive
from ..errors import LiveError, ParameterError, in_callers_terms
from ..trajectories import evaluate
from . import wire
from .safety import SafetyLayer


class Robot(Protocol):
    """What :func:`run_live` needs of a robot."""

    nq: int
    nv: int

    def connect(self) -> None: ...

    def read(self, timeout: float) -> dict: ...  # {"seq", "t", "q", "v", "status", "reason", "late", "dropped"},
    # and "stale": how many older states it passed over (optional)

    def send(self, seq: int, tau: np.ndarray) -> None: ...

    def stop(self) -> None: ...

    def close(self) -> None: ...


class UDPRobot:
    """A robot behind :mod:`hybridctl.live.wire` at ``udp://host:port`` (loopback, or a host the user names)."""

    def __init__(self, address: str, nq: int, nv: int):
        host, port = parse_address(address)
        self.address, self.nq, self.nv = f"udp://{host}:{port}", nq, nv
        self._peer = (host, port)
        self.sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("::1" if ":" in host else "127.0.0.1", 0) if host in ("127.0.0.1", "::1", "localhost")
                       else ("", 0))
        self.sock.setblocking(False)
        self.dropped = self.stale = 0

    def connect(self) -> None:
        self.sock.sendto(wire.hello(self.nv), self._peer)

    def read(self, timeout: float) -> dict:
        """The newest state from the robot (states queued while this process was held up are counted as stale:
        only the newest counts); LiveError(reason="silent") when none comes within ``timeout`` [s]."""
        deadline = time.monotonic() + timeout
        stale0 = self.stale
        while True:
            msg = self._newest()
            if msg is not None:
                return {"seq": msg[1], "recv": time.monotonic(), "stale": self.stale - stale0, **msg[2]}
            left = deadline - time.monotonic()
            if left <= 0:
                raise LiveError(f"the robot at {self.address} sent no state for {1e3 * timeout:.0f} ms: it stopped "
                                "or the link broke", reason="silent")
            select.select((self.sock,), (), (), left)  # wakes when a packet arrives

    def _newest(self):
        """The newest valid state waiting in the (non-blocking) socket, or None; foreign packets are dropped and
        counted, older states counted as stale."""
        newest = None
        while True:
            try:
                data, addr = self.sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                return newest
            except ConnectionRefusedError:  # nothing listens at the address (an ICMP answer)
                raise LiveError(f"nothing answers at {self.address}", reason="silent") from None
            msg = wire.decode(data, self.nq, self.nv)
            if msg is None or msg[0] != wire.STATE or addr[1] != self._peer[1]:  # foreign, or from another port
                self.dropped += 1
                continue
            if newest is not None:
                self.stale += 1
            newest = msg

    def send(self, seq: int, tau) -> None:
        self.sock.sendto(wire.torque(seq, tau), self._peer)

    def stop(self) -> None:
        try:
            self.sock.sendto(wire.stop(2), self._peer)
        except OSError:
            pass

    def close(self) -> None:
        self.sock.close()


def parse_address(address: str) -> tuple[str, int]:
    """``udp://HOST:PORT`` (or ``HOST:PORT``; an IPv6 host in brackets) as (host, port)."""
    text = str(address)
    rest = text[len("udp://"):] if text.startswith("udp://") else text
    if "://" in rest:
        raise ParameterError(f"--connect {text!r}: a live robot is reached over UDP, udp://HOST:PORT")
    if rest.startswith("["):
        host, _, port = rest[1:].partition("]:")
    else:
        host, _, port = rest.rpartition(":")
    try:
        port_n = int(port)
    except ValueError:
        raise ParameterError(f"--connect {text!r}: expected udp://HOST:PORT (e.g. udp://127.0.0.1:7100)") from None
    if not host or not 0 < port_n < 65536:
        raise ParameterError(f"--connect {text!r}: expected udp://HOST:PORT with a port in 1..65535")
    return ("127.0.0.1" if host == "localhost" else host), port_n


def realtime_setup(cpu: int | None = None, priority: int = 80) -> dict:
    """Ask for CPU pinning and SCHED_FIFO; returns what was granted (nothing is required), and under ``"restore"``
    what :func:`realtime_restore` puts back (a process that keeps SCHED_FIFO after its loop starves everything it
    starts later on a small machine)."""
    out = {"gc": "frozen and disabled", "cpu": None, "sched_fifo": None, "restore": {}}
    if hasattr(os, "sched_getscheduler"):
        try:
            out["restore"]["policy"] = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
        except OSError:
            pass
    if hasattr(os, "sched_getaffinity"):
        out["restore"]["cpus"] = os.sched_getaffinity(0)
    if cpu is not None and hasattr(os, "sched_setaffinity"):
        try:
            os.sched_setaffinity(0, {int(cpu)})
            out["cpu"] = int(cpu)
        except (OSError, ValueError) as exc:
            out["cpu"] = f"not granted ({exc})"
    if hasattr(os, "sched_setscheduler"):
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            out["sched_fifo"] = priority
        except (OSError, PermissionError) as exc:
            out["sched_fifo"] = f"not granted ({exc})"
    return out


def realtime_restore(granted: dict) -> None:
    """Put back the scheduling policy and CPU set :func:`realtime_setup` changed."""
    restore = granted.pop("restore", None) or {}
    if "policy" in restore and granted.get("sched_fifo") is not None and hasattr(os, "sched_setscheduler"):
        try:
            os.sched_setscheduler(0, restore["policy"][0], os.sched_param(restore["policy"][1]))
        except OSError:
            pass
    if "cpus" in restore and isinstance(granted.get("cpu"), int):
        try:
            os.sched_setaffinity(0, restore["cpus"])
        except OSError:
            pass


def timing_summary(compute, period, lateness, missed: int, n: int, controller=None) -> dict:
    """p50/p99/p99.9/max of each per-period time [s], and the missed deadlines. ``controller``: the time of the
    controller's update in each period; the loop's own overhead is the compute time less it, period by period."""
    def stats(x):
        x = np.asarray(x, dtype=float)
        x = x[np.isfinite(x)]
        if not len(x):
            return None
        return {"p50": float(np.percentile(x, 50)), "p99": float(np.percentile(x, 99)),
                "p99.9": float(np.percentile(x, 99.9)), "max": float(np.max(x))}

    out = {"periods": n, "compute": stats(compute), "period": stats(period), "lateness": stats(lateness),
           "missed": int(missed), "missed_fraction": missed / n if n else 0.0}
    if controller is not None:
        out["controller"] = stats(controller)
        out["overhead"] = stats(np.asarray(compute, dtype=float) - np.asarray(controller, dtype=float))
    return out


class _Run:
    """One live run's state: the record, the timing arrays, the safety layer, the deadline count."""

    def __init__(self, robot, controller, reference, nominal, N: int, dt: float, layer, budget: float,
                 max_misses: int):
        self.robot, self.controller, self.reference, self.nominal = robot, controller, reference, nominal
        self.N, self.dt, self.layer, self.budget, self.max_misses = N, dt, layer, budget, max_misses
        self.log = _loop.Log(N, nominal.nq, nominal.nv, dt)
        self.log.tau_d[:] = 0.0
        # the reference over the whole run before it starts, where it has a vectorised form giving exactly its
        # calls (its per-period call costs more than a hybrid update); otherwise it is called period by period
        self.tabulated = _loop.reference_table(reference, self.log)
        self.compute, self.period, self.lateness, self.controller_time = (np.full(N + 1, np.nan) for _ in range(4))
        self.missed = self.run_of_misses = self.skipped = 0
        self.k_done = 0
        self.k_state = -1  # the last period whose state (and reference) the log holds
        self.t_first = self.prev = None
        self.seq0 = None

    def index(self, state: dict) -> int:
        """The period a state belongs to, on the robot's clock: periods the robot skipped are skipped here too."""
        if self.seq0 is None:
            self.seq0 = state["seq"]
        return min(state["seq"] - self.seq0, self.N)

    def _fill(self, k: int, passed: int) -> None:
        """Periods without a state answered before period k (``passed`` of them read too late by this loop, the
        others skipped by the robot, a stall of its own): the last recorded values, held."""
        lg, last = self.log, self.k_done - 1
        for i in range(last + 1, k):
            lg.q[i], lg.v[i] = lg.q[last], lg.v[last]
            lg.q_d[i], lg.v_d[i], lg.a_d[i] = lg.q_d[last], lg.v_d[last], lg.a_d[last]
            lg.tau[i], lg.tau_cmd[i] = lg.tau[last], lg.tau_cmd[last]
        self.skipped += max(0, k - last - 1 - passed)

    def step(self, k: int, state: dict):
        """Period k on ``state``; returns (reason, message) when the run must stop, else None."""
        now, passed = state["recv"], state.get("stale", 0)
        if self.t_first is None:
            self.t_first = now
        elif k > self.k_done:
            self._fill(k, passed)
        if state["status"] != wire.RUNNING:
            return "robot braked", f"the robot brakes: {wire.REASONS.get(state['reason'], state['reason'])}"
        t, q, v = k * self.dt, state["q"], state["v"]
        lg = self.log
        lg.q[k], lg.v[k] = q, v
        if self.tabulated:
            q_d, v_d, a_d = lg.q_d[k], lg.v_d[k], lg.a_d[k]
        else:
            q_d, v_d, a_d = _loop.reference_at(self.reference, t, self.nominal.nq, self.nominal.nv)
            lg.q_d[k], lg.v_d[k], lg.a_d[k] = q_d, v_d, a_d
        self.k_state = k
        if k == self.N:
            self.k_done = self.N
            return None
        layer = self.layer
        if layer is not None and layer.fault is not None:  # after a fault the controller is out of the loop
            tau_cmd = np.zeros(self.nominal.nv)
            self.controller_time[k] = 0.0
        else:
            t_in = time.monotonic()
            tau_cmd = np.asarray(self.controller.update(t, q, v, q_d, v_d, a_d), dtype=float)
            self.controller_time[k] = time.monotonic() - t_in
        tau = tau_cmd if layer is None else layer.filter(t, q, v, tau_cmd, now=time.monotonic(), stamp=now,
                                                          seq=state["seq"])
        self.robot.send(state["seq"], tau)
        sent = time.monotonic()
        lg.tau_cmd[k], lg.tau[k] = tau_cmd, tau
        self.compute[k] = sent - now
        self.period[k] = np.nan if self.prev is None else now - self.prev
        self.prev = now
        self.lateness[k] = sent - (self.t_first + k * self.dt + self.budget * self.dt)
        if self.lateness[k] > 0 or passed:  # passed: states read too late to answer, periods without a command
            self.missed += passed + (self.lateness[k] > 0)
            self.run_of_misses += passed + (self.lateness[k] > 0)
            if self.run_of_misses > self.max_misses and layer is not None:
                layer.trip(f"{self.run_of_misses} missed deadlines in a row (more than {self.max_misses})", t)
        else:
            self.run_of_misses = 0
        self.k_done = k + 1
        if layer is not None and layer.stopped:
            return "safety", f"the safety layer stopped the arm: {layer.fault}"
        return None

    def record(self, controller, T: float, stop, granted: dict, meta):
        """The SimResult up to the last state received (its torques between the states; the command that answered
        the last state, which no state followed, is kept in ``meta["live"]["last_command"]``), or None when no
        state came; and the timing of the periods run."""
        k, n = self.k_state, self.k_done
        timing = timing_summary(self.compute[:n], self.period[:n], self.lateness[:n], self.missed, n,
                                controller=self.controller_time[:n])
        timing["realtime"] = granted
        timing["dropped_by_loop"] = getattr(self.robot, "dropped", 0)
        timing["stale_states"] = getattr(self.robot, "stale", 0)
        timing["skipped_by_robot"] = self.skipped
        if k < 0:
            return None, timing
        nv = self.nominal.nv
        live = {"timing": timing, "stop": stop and stop[1], "safety": self.layer.describe() if self.layer else None,
                "last_command": self.log.tau[k].tolist() if n > k and k < self.N else None}
        info = _loop.run_metadata(self.nominal, _LivePlant(self.robot, self.layer), controller, self.reference, None,
                                  self.dt, T, self.log, k, float(np.nansum(self.period[:n]) + self.dt),
                                  {"live": live, **(meta or {})})
        # the per-period timing in the record too [s] (NaN where a period had no state answered), so that a stop
        # can be read period by period: did the states stop coming (period), or did this loop stall (compute)?
        self.log.signals.update({f"live_{name}": arr[:k].copy() for name, arr in (
            ("compute", self.compute), ("update", self.controller_time), ("period", self.period),
            ("lateness", self.lateness))})
        result = self.log.result(k, self.nominal.model, saturation={
            "count": np.zeros(nv, dtype=int), "max_excess": np.zeros(nv), "limits": np.full(nv, np.inf)}, meta=info)
        return result, timing


def run_live(robot, controller, reference, T: float, *, dt: float = 1e-3, safety=True, budget: float = 0.5,
             max_misses: int = 5, first_timeout: float = 5.0, silent_periods: int = 50, realtime: bool = True,
             cpu: int | None = None, start_tolerance: float = 0.05, approach: bool = False, meta=None, log=print):
    """Drive ``robot`` with ``controller`` on ``reference`` for ``T`` seconds (module docstring).

    Returns ``(SimResult, timing)``. Raises :class:`~hybridctl.errors.LiveError` on a fault (the robot silent for
    ``silent_periods`` periods, the robot braked, the safety layer tripped, more than ``max_misses`` missed
    deadlines in a row: fewer than a robot's own watchdog allows, the virtual robot's default 10, so the loop stops
    the arm itself first), with ``.result`` and ``.timing`` up to the stop; a KeyboardInterrupt stops the arm through
    the safety layer and is raised with ``.result`` and ``.timing`` set on it.

    The arm must start where the reference does: when the first state is more than ``start_tolerance`` (rad, or m
    for a prismatic joint) from the reference's first point on any joint, the run is refused before any torque is
    sent (``reason="start"``), unless ``approach``: then a quintic move from where the arm is to that point, at a
    quarter of each joint's velocity limit (:class:`Approach`), comes first and the run is that much longer.
    """
    from ..models import as_robot_model

    dt, T = positive(dt, "dt"), positive(T, "T")
    if not 0 < budget <= 1:
        raise ParameterError(f"budget (the share of a period the loop may take) must be in (0, 1], got {budget!r}")
    nominal = as_robot_model(controller.robot if hasattr(controller, "robot") else robot)
    N = int(round(T / dt))
    layer = SafetyLayer(nominal, dt) if safety is True else (safety or None)
    start_tolerance = positive(start_tolerance, "start_tolerance")
    max_misses = count(max_misses, "max_misses")
    run = None
    granted = {"gc": "enabled (realtime=False)", "cpu": None, "sched_fifo": None}
    _warm_up(controller, reference, nominal)
    gc_was = gc.isenabled()
    if realtime:  # before the robot is told to send: nothing slow happens between its states from then on
        gc.collect()
        gc.freeze()
        gc.disable()
        granted = realtime_setup(cpu)
    robot.connect()
    stop, interrupted = None, False
    silent = silent_periods * dt
    try:
        state = _ready(robot, first_timeout)
        # the robot holds itself until the first command: the run is prepared on its first state
        reference, T = _start(nominal, reference, T, state["q"], start_tolerance, approach, log)
        N = int(round(T / dt))
        run = _Run(robot, controller, reference, nominal, N, dt, layer, budget, max_misses)
        state = {**robot.read(silent), "stale": 0}  # the newest: states while the run was prepared do not count
        log(f"live: driving {getattr(robot, 'address', robot)} for {N} periods at {1 / dt:g} Hz")
        stop = _drive(run, robot, state, N, silent)
    except KeyboardInterrupt:  # Ctrl-C: the safety layer's stop, in the loop and in the record
        interrupted, stop = True, ("interrupted", "interrupted (Ctrl-C)")
        if layer is not None and run is not None:
            layer.trip("interrupted (Ctrl-C)", run.k_state * dt)
            try:
                _drive(run, robot, robot.read(silent), N, silent)
            except (KeyboardInterrupt, LiveError):  # a second Ctrl-C, or the robot gone: its own brake
                pass
    except LiveError as exc:
        stop = (exc.reason, str(exc))
    finally:
        if stop is None and layer is not None and run is not None:  # the end of the run: stopped as after a fault
            layer.trip("end of the run", T)
            _stop_through(robot, layer, dt)
        robot.stop()
        if realtime:
            gc.unfreeze()
            if gc_was:
                gc.enable()
            realtime_restore(granted)
    result, timing = run.record(controller, T, stop, granted, meta) if run is not None else (None, None)
    if interrupted:
        exc = KeyboardInterrupt(stop[1])
        exc.result, exc.timing = result, timing
        raise exc
    if stop is not None and run is None:  # refused before the run: nothing was sent to the arm
        raise LiveError(stop[1], reason=stop[0])
    if stop is not None:
        raise LiveError(f"the live run stopped after {run.k_done} of {run.N} periods: {stop[1]}", reason=stop[0],
                        result=result, timing=timing)
    log(f"live run: {run.N} periods, compute p99.9 {1e3 * timing['compute']['p99.9']:.3f} ms, missed deadlines "
        f"{run.missed} ({100 * timing['missed_fraction']:.2f} %)")
    return result, timing


class Approach:
    """``reference``, preceded by a quintic move (zero velocity and acceleration at both ends) from ``q_from`` to the
    reference's first point over ``duration`` seconds: the reference's time t is this one's t − duration."""

    def __init__(self, model, reference, q_from, duration: float):
        from ..trajectories import quintic

        self.reference, self.duration = reference, positive(duration, "duration")
        self.move = quintic(model, q_from, reference(0.0)[0], self.duration)
        self.nq, self.nv = self.move.nq, self.move.nv

    def __call__(self, t: float):
        return self.move(t) if t < self.duration else self.reference(t - self.duration)

    def table(self, ts):
        """The values of the calls at ``ts``, the reference's part in one vectorised evaluation where it has one."""
        from ..trajectories import tabulate

        ts = np.asarray(ts, dtype=float)
        q, v, a = np.empty((len(ts), self.nq)), np.empty((len(ts), self.nv)), np.empty((len(ts), self.nv))
        inside = ts < self.duration
        for i in np.flatnonzero(inside):
            q[i], v[i], a[i] = self.move(ts[i])
        rest = np.flatnonzero(~inside)
        if len(rest):
            part = tabulate(self.reference, ts[rest] - self.duration, self.nq, self.nv)
            if part is None:
                part = [np.array(x) for x in zip(*(self.reference(t) for t in ts[rest] - self.duration))]
            q[rest], v[rest], a[rest] = part
        return q, v, a

    def __repr__(self) -> str:
        return f"Approach({self.duration:.3g} s, then {self.reference!r})"


def approach_duration(model, q_from, q_to, fraction: float = 0.25, shortest: float = 1.0) -> float:
    """How long a quintic move from ``q_from`` to ``q_to`` takes at ``fraction`` of each joint's velocity limit
    (a quintic's peak speed is 1.875 Δ / T), and at least ``shortest`` seconds."""
    import pinocchio as pin

    from ..models import as_robot_model

    robot = as_robot_model(model)
    gap = np.abs(pin.difference(robot.model, np.asarray(q_from, dtype=float), np.asarray(q_to, dtype=float)))
    vmax = np.asarray(robot.velocity_limit, dtype=float)
    vmax = np.where(np.isfinite(vmax) & (vmax > 0), vmax, 1.0)
    return float(max(shortest, np.max(1.875 * gap / (fraction * vmax))))


def _start(nominal, reference, T: float, q, tolerance: float, approach: bool, log):
    """The reference and horizon of a run whose arm is at ``q`` (see :func:`run_live`)."""
    import pinocchio as pin

    q_d0 = np.asarray(reference(0.0)[0], dtype=float)
    gap = np.abs(pin.difference(nominal.model, np.asarray(q, dtype=float), q_d0))
    j = int(np.argmax(gap))
    if gap[j] <= tolerance:
        return reference, T
    Ta = approach_duration(nominal, q, q_d0)
    if not approach:
        how = in_callers_terms("approach=True", "--approach")
        raise LiveError(f"the arm is {gap[j]:.3f} from the reference's start on joint {nominal.dof_names[j]!r} (at "
                        f"most {tolerance:g}): move it there first, or let the run do it ({how}: a {Ta:.1f} s move "
                        "at a quarter of the velocity limits)", reason="start")
    log(f"live: approaching the reference's start ({gap[j]:.3f} off on {nominal.dof_names[j]!r}) in {Ta:.1f} s")
    return Approach(nominal, reference, q, Ta), T + Ta


def _drive(run, robot, state: dict, N: int, silent: float):
    """Periods from ``state`` on until the run ends (None) or stops ((reason, message))."""
    while True:
        k = run.index(state)
        stop = run.step(k, state)
        if stop is not None or k >= N:
            return stop
        state = robot.read(silent)


def _ready(robot, timeout: float) -> dict:
    """The first state of a running robot: a braked one (from an earlier session) is waited for while it recovers
    (a hello recovers it once it stands still)."""
    deadline = time.monotonic() + timeout
    state = robot.read(timeout)
    while state["status"] != wire.RUNNING:
        if time.monotonic() > deadline:
            raise LiveError(f"the robot at {getattr(robot, 'address', robot)} is braked "
                            f"({wire.REASONS.get(state['reason'], state['reason'])}) and did not recover within "
                            f"{timeout:g} s", reason="robot braked")
        state = robot.read(timeout)
    return state


def _warm_up(controller, reference, nominal, calls: int = 3) -> None:
    """A few updates on the reference's first point before the robot is connected (the first call of a compiled
    kernel loads it: hundreds of milliseconds that no period has), then a reset."""
    q_d, v_d, a_d = evaluate(reference, 0.0, nominal.nq, nominal.nv)
    controller.reset()
    for _ in range(calls):
        controller.update(0.0, q_d, v_d, q_d, v_d, a_d)
    controller.reset()


class _LivePlant:
    """What the record says of the plant: a live robot at an address, behind the safety layer."""

    def __init__(self, robot, layer):
        self.robot, self.layer = robot, layer

    def describe(self) -> dict:
        return {"plant": "live", "address": getattr(self.robot, "address", repr(self.robot)),
                "integrator": "the robot itself", "substeps": 1}


def _stop_through(robot, layer, dt: float) -> None:
    """Run the safety layer's stop sequence against the robot until it is done (or the robot goes quiet)."""
    start = time.monotonic()
    while not layer.stopped and time.monotonic() < start + layer.stop_time + 10 * dt:
        try:
            state = robot.read(5 * dt)
        except LiveError:
            return
        t = layer.fault_time + (time.monotonic() - start)  # the stop sequence runs on the run's clock
        robot.send(state["seq"], layer.filter(t, state["q"], state["v"], np.zeros(len(state["v"])), seq=None))


__all__ = ["Robot", "UDPRobot", "run_live", "Approach", "approach_duration", "parse_address", "realtime_setup",
           "timing_summary"]
