"""A virtual robot that behaves like hardware: an arm stepped in wall-clock time at the control rate, in its own
process, speaking :mod:`hybridctl.live.wire` over UDP on 127.0.0.1.

Every period k (absolute deadlines t0 + k·dt on the monotonic clock) it sends its state to the controller that said
hello, waits up to ``reply`` × dt from that send for the torque answering that state, and steps the plant over dt
with it. A stall of its own process longer than a period does not shift its clock: the periods it missed are
stepped at once under the torque it held, and no state is sent for them (a real arm moves on whatever its
controller's process does; ``overruns`` counts those periods). A late command keeps the last torque for that period
(counted); after ``watchdog`` periods in a row without a timely command it brakes, as a real arm's controller does:
a controlled stop on its own model (gravity held, each joint's speed decaying with ``brake_tau``) until the arm is
at rest, then the joints locked, with the reason in every state it sends from then on. A stop packet brakes it too;
a new hello recovers a braked arm at rest, where it stands (as an arm's error recovery does). It can add what
hardware brings: a measurement delay of whole periods, Gaussian noise on q and v, and the package's unmodelled
joint dynamics (the plant's ``unmodelled=``). Packets it cannot read (another length, magic, version, a non-finite
number, a wrong arm) are dropped and counted, never acted on.
"""

from __future__ import annotations

import gc
import select
import socket
import time

import numpy as np

from .._validate import count, positive
from ..errors import ParameterError, PortInUseError
from . import wire
from .safety import ControlledStop


class VirtualRobot:
    """The arm ``plant`` (any :class:`~hybridctl.protocol.Plant`) served at ``1/dt`` Hz on ``host:port``."""

    def __init__(self, plant, dt: float = 1e-3, *, q0=None, v0=None, host: str = "127.0.0.1", port: int = 0,
                 watchdog: int = 10, reply: float = 0.6, delay: int = 0, noise_q: float = 0.0, noise_v: float = 0.0,
                 seed: int = 0, brake_tau: float = 0.05, log=print):
        if host not in ("127.0.0.1", "localhost", "::1"):
            raise ParameterError(f"the virtual robot serves on the loopback only, got host {host!r}")
        self.plant, self.dt = plant, positive(dt, "dt")
        self.robot = plant.robot
        self.nq, self.nv = self.robot.nq, self.robot.nv
        self.watchdog = count(watchdog, "watchdog")
        if not 0 < reply < 1:
            raise ParameterError(f"reply (the share of a period a command may take to arrive) must be in (0, 1), "
                                 f"got {reply!r}")
        self.reply = float(reply)
        self.delay = count(delay, "delay", minimum=0)
        self.noise_q, self.noise_v = positive(noise_q, "noise_q", allow_zero=True), positive(noise_v, "noise_v",
                                                                                            allow_zero=True)
        self.rng = np.random.default_rng(seed)
        self.brake_tau = positive(brake_tau, "brake_tau")
        if self.brake_tau <= self.dt:
            raise ParameterError(f"brake_tau must exceed the period dt = {self.dt:g} s, got {brake_tau!r}")
        self._stop = None  # the brake's controlled stop, set when it starts
        self._hold = None  # from a hello to the session's first command: the arm held where it is
        self.log = log
        q0 = np.asarray(self.robot.q_home if q0 is None else q0, dtype=float)
        v0 = np.zeros(self.nv) if v0 is None else np.asarray(v0, dtype=float)
        self.plant.reset(q0, v0)  # one step first (a compiled kernel loads on its first call), then the start
        self.plant.step(self.plant.limit(np.zeros(self.nv)), 0.0, self.dt, None)
        self.plant.reset(q0, v0)
        self.overruns = 0
        self.sock = socket.socket(socket.AF_INET6 if host == "::1" else socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((host, int(port)))
        except OSError as exc:
            self.sock.close()
            raise PortInUseError(f"the virtual robot cannot listen on {host}:{port}: {exc.strerror}") from None
        self.sock.setblocking(False)
        self.address = self.sock.getsockname()[:2]
        self.client = None
        self.late = self.dropped = self.late_run = 0
        self.status, self.reason = wire.RUNNING, 0
        self.tau = np.zeros(self.nv)
        self._history = [(q0.copy(), v0.copy())] * (self.delay + 1)
        self._recover = False
        self._data = self.robot.model.createData()

    # -- packets ---------------------------------------------------------------------------------------
    def _drain(self, seq: int):
        """Read every waiting packet; returns the torque answering state ``seq`` if one came."""
        answer = None
        while True:
            try:
                data, addr = self.sock.recvfrom(65536)
            except BlockingIOError:
                return answer
            msg = wire.decode(data, self.nq, self.nv)
            if msg is None or (self.client is not None and addr != self.client and msg[0] != wire.HELLO):
                self.dropped += 1
                continue
            kind, s, fields = msg
            if kind == wire.HELLO:
                self.client = addr
                self._hold = ControlledStop(self.robot.model, self.plant.q, np.zeros(self.nv), self.brake_tau)
                if self.status != wire.RUNNING:  # a new session recovers a braked arm, once it stands still
                    self._recover = True
            elif kind == wire.STOP:
                self._brake(wire.STOP if fields["reason"] not in wire.REASONS else fields["reason"])
            elif kind == wire.TORQUE and s == seq:
                answer = fields["tau"]
            # a torque answering an older state arrived too late: ignored (it was counted as late then)

    def _brake(self, reason: int) -> None:
        if self.status == wire.RUNNING:
            self.status, self.reason = wire.BRAKING, reason
            self._stop = ControlledStop(self.robot.model, self.plant.q, self.plant.v, self.brake_tau)
            self.log(f"virtual robot: braking ({wire.REASONS.get(reason, reason)})")

    def _braking(self) -> None:
        """The brake: the arm's own controlled stop on its own model (:class:`~hybridctl.live.safety.ControlledStop`:
        each joint's speed decays with the time constant ``brake_tau``, gravity held), until every joint is below
        0.01 rad/s, then the joints locked; a session that said hello meanwhile gets the arm back there."""
        v_now = self.plant.v
        if self.status == wire.BRAKING and np.all(np.abs(v_now) < 0.01):
            self.status = wire.BRAKED
            self.plant.reset(self.plant.q, np.zeros(self.nv))
            self.log(f"virtual robot: braked ({wire.REASONS.get(self.reason, self.reason)})")
        if self.status == wire.BRAKED and self._recover:
            self.status, self.reason, self.late_run, self._recover = wire.RUNNING, 0, 0, False
            self.tau = self._gravity(self.plant.q)
            self.log("virtual robot: recovered from the brake for a new session")
            return
        self.tau = np.zeros(self.nv) if self.status == wire.BRAKED else self._stop.torque(self.plant.q, v_now)

    def _gravity(self, q) -> np.ndarray:
        import pinocchio as pin

        return pin.computeGeneralizedGravity(self.robot.model, self._data, q).copy()

    def _measured(self):
        q, v = self._history[0]
        if self.noise_q:
            q = q + self.rng.normal(0.0, self.noise_q, q.shape)
        if self.noise_v:
            v = v + self.rng.normal(0.0, self.noise_v, v.shape)
        return q, v

    # -- the clock -------------------------------------------------------------------------------------
    def _advance(self, k: int) -> None:
        """The arm over period k under the torque it holds (or its brake)."""
        if self.status != wire.RUNNING:
            self._braking()
        if self.status != wire.BRAKED:  # braked: the joints are held, nothing moves
            self.plant.step(self.plant.limit(self.tau), k * self.dt, self.dt, None)
        if self.plant.diverged():
            self._brake(5)
            self.plant.reset(self._history[-1][0], np.zeros(self.nv))
        self._history = self._history[1:] + [(self.plant.q.copy(), self.plant.v.copy())]

    def serve(self, duration: float | None = None) -> dict:
        """Serve until ``duration`` [s] of wall time (None: until interrupted); returns the counters."""
        from .loop import realtime_restore, realtime_setup

        dt, reply = self.dt, self.reply * self.dt
        gc_was = gc.isenabled()
        gc.collect()
        gc.freeze()  # a hardware controller does not pause: no collection while it serves
        gc.disable()
        self.realtime = realtime_setup(None)
        t0 = time.monotonic()
        k = 0
        end = None if duration is None else int(round(duration / dt))
        try:
            while end is None or k < end:
                self._drain(-1)  # hellos and stops between periods
                if self.client is not None:
                    q, v = self._measured()
                    self.sock.sendto(wire.state(k, time.monotonic() - t0, q, v, status=self.status,
                                                reason=self.reason, late=self.late, dropped=self.dropped),
                                     self.client)
                    answer, until = None, time.monotonic() + reply  # the command's budget runs from the state's send
                    while answer is None:
                        left = until - time.monotonic()
                        if left <= 0:
                            break
                        select.select((self.sock,), (), (), left)  # wakes when a packet arrives
                        answer = self._drain(k)
                    if self.status == wire.RUNNING:
                        if answer is not None:
                            self.tau, self.late_run, self._hold = answer, 0, None
                        elif self._hold is not None:  # no command yet this session: the arm holds itself
                            self.tau = self._hold.torque(self.plant.q, self.plant.v)
                        else:
                            self.late += 1
                            self.late_run += 1
                            if self.late_run >= self.watchdog:
                                self._brake(1)
                    self._advance(k)
                k += 1
                pause = t0 + k * dt - time.monotonic()
                if pause > 0:
                    time.sleep(pause)
                elif pause < -dt:  # a stall of this process: the arm moved on meanwhile, under the torque it held
                    skipped = int(-pause / dt)
                    if self.client is not None:
                        for i in range(skipped):
                            self._advance(k + i)
                    self.overruns += skipped
                    k += skipped
        except KeyboardInterrupt:  # Ctrl-C ends the service; its counters are still reported
            pass
        finally:
            self.sock.close()
            gc.unfreeze()
            if gc_was:
                gc.enable()
            realtime_restore(self.realtime)
        return {"periods": k, "late": self.late, "dropped": self.dropped, "overruns": self.overruns,
                "status": self.status,
                "reason": wire.REASONS.get(self.reason, self.reason)}


def serve_robot(preset, *, plant: str = "pinocchio", port: int = 0, dt: float = 1e-3,
                duration: float | None = None, seed: int = 0, unmodelled=None, delay: int = 0, noise_q: float = 0.0,
                noise_v: float = 0.0, watchdog: int = 10, ready=None, log=print) -> dict:
    """``hybridctl serve-robot``: the default perturbed arm of ``preset`` (a :class:`~hybridctl.robots.Preset`:
    ``hc.presets[name]``, or what the command's model options name), seeded by ``seed``, as a virtual robot
    starting at rest on the preset's reference start. ``ready(address)`` is called once it listens."""
    from ..experiment import Experiment
    from ..plants import make as make_plant
    from ..plants import parse_unmodelled
    exp = Experiment.from_preset(preset, seed)
    if isinstance(unmodelled, str):
        unmodelled = parse_unmodelled(unmodelled)
    options = {"unmodelled": unmodelled} if unmodelled else {}
    the_plant = make_plant(plant, exp.actual, torque_limits=None if exp.torque_limits else False, **options)
    vr = VirtualRobot(the_plant, dt, q0=exp.q0, v0=np.zeros(len(exp.v0)), port=port, watchdog=watchdog, delay=delay,
                      noise_q=noise_q, noise_v=noise_v, seed=seed, log=log)
    if ready is not None:
        ready(vr.address)
    return vr.serve(duration)


__all__ = ["VirtualRobot", "serve_robot"]
