"""A Universal Robots e-series arm behind the live loop, through ur_rtde's direct torque control
(``RTDEControlInterface.directTorque``, PolyScope 5.23 or later). **Untested on hardware here**: no UR controller
(nor URSim, which needs a container engine this project's machines lack) has been driven by it. What is tested
(tests/test_ur_rtde.py) is what can be without an arm: that the installed ur_rtde has every call this adapter
makes, with the arguments it passes; that a host with no controller is a one-line :class:`~hybridctl.errors.LiveError`
at once; and the torque arithmetic below.

:class:`URRTDERobot` is a :class:`~hybridctl.live.Robot`: ``run_live(URRTDERobot(...), controller, reference, T)``.
Each :meth:`~URRTDERobot.read` waits for the controller box's next period (``waitPeriod`` of the previous
``initPeriod``, so the wait is not counted as compute time), starts the next one and reads ``getActualQ``,
``getActualQd`` and the safety and robot modes; anything but a normal (or reduced) safety mode with the robot
running is reported as a braked robot, which stops the loop. :meth:`~URRTDERobot.send` commands the torque with
``directTorque``.

**Gravity.** hybridctl's controllers command the whole joint torque, gravity included (τ0 = M0 a + C0 v + G0).
Whether a torque interface adds gravity compensation of its own differs between controllers and firmware
versions (libfranka's torque commands, for one, are on top of the robot's own gravity compensation), so the
adapter does not guess: ``robot_compensates_gravity`` has no default. With True, the nominal model's G0(q) is
taken off each command before it is sent (:func:`commanded_torque`); with False the command is sent as is. Read
your controller's manual, and try it first with the safety layer's torque fraction low.
"""

from __future__ import annotations

import time

import numpy as np

from ..errors import LiveError, ParameterError
from ..models import as_robot_model

#: ur_rtde's safety modes (``RTDEReceiveInterface.getSafetyMode``) under which the arm may be driven.
DRIVABLE_SAFETY_MODES = {1: "normal", 2: "reduced"}
SAFETY_MODES = {3: "protective stop", 4: "recovery", 5: "safeguard stop", 6: "system emergency stop",
                7: "robot emergency stop", 8: "violation", 9: "fault", 10: "validate joint id",
                11: "undefined", 12: "automatic mode safeguard stop", 13: "system three-position enabling stop"}
ROBOT_MODE_RUNNING = 7


def commanded_torque(tau, gravity, robot_compensates_gravity: bool) -> np.ndarray:
    """What is sent for the controller's whole torque ``tau``: ``tau − gravity`` where the robot adds its own
    gravity compensation, ``tau`` where it does not."""
    tau = np.asarray(tau, dtype=float)
    return tau - np.asarray(gravity, dtype=float) if robot_compensates_gravity else tau


class URRTDERobot:
    """The UR arm at ``host`` (module docstring), for the nominal ``model`` (6 joints, UR order: base, shoulder,
    elbow, wrist 1–3)."""

    def __init__(self, host: str, model, *, robot_compensates_gravity: bool, frequency: float = 500.0,
                 friction_compensation: bool = True, rt_priority: int = 0):
        if not isinstance(robot_compensates_gravity, bool):
            raise ParameterError("robot_compensates_gravity must be True or False (read the controller's manual: "
                                 "does its torque command add gravity compensation?), got "
                                 f"{robot_compensates_gravity!r}")
        self.robot = as_robot_model(model)
        if self.robot.nv != 6:
            raise ParameterError(f"a UR arm has 6 joints; the model {self.robot.name!r} has {self.robot.nv}")
        if not 0 < float(frequency) <= 500:
            raise ParameterError(f"frequency must be in (0, 500] Hz (the e-series' RTDE rate), got {frequency!r}")
        self.host, self.frequency, self.rt_priority = str(host), float(frequency), int(rt_priority)
        self.compensates_gravity, self.friction_compensation = robot_compensates_gravity, bool(friction_compensation)
        self.address, self.nq, self.nv = f"ur-rtde://{self.host}", self.robot.nq, self.robot.nv
        self.dropped = self.stale = 0
        self._c = self._r = None
        self._period = None
        self._seq = -1
        self._data = self.robot.model.createData()
        self._q = None

    def connect(self) -> None:
        try:
            import rtde_control
            import rtde_receive
        except ImportError:
            raise ParameterError('the UR adapter needs ur_rtde: pip install "hybridctl[ur]"') from None
        try:
            self._r = rtde_receive.RTDEReceiveInterface(self.host, self.frequency, [], False, False, self.rt_priority)
            self._c = rtde_control.RTDEControlInterface(self.host, self.frequency,
                                                        rtde_control.RTDEControlInterface.FLAGS_DEFAULT, 50002,
                                                        self.rt_priority)
        except RuntimeError as exc:
            self.close()
            raise LiveError(f"no UR controller answers at {self.host}: {exc}", reason="silent") from None

    def read(self, timeout: float) -> dict:
        if self._period is not None:
            self._c.waitPeriod(self._period)
        self._period = self._c.initPeriod()
        q, v = np.array(self._r.getActualQ(), dtype=float), np.array(self._r.getActualQd(), dtype=float)
        safety, mode = int(self._r.getSafetyMode()), int(self._r.getRobotMode())
        status, reason = 0, 0
        if safety not in DRIVABLE_SAFETY_MODES or mode != ROBOT_MODE_RUNNING:
            status = 2
            reason = (f"UR safety mode {safety} ({SAFETY_MODES.get(safety, 'unknown')}), robot mode {mode}")
        self._seq += 1
        self._q = q
        return {"seq": self._seq, "recv": time.monotonic(), "t": float(self._r.getTimestamp()), "q": q, "v": v,
                "status": status, "reason": reason, "late": 0, "dropped": 0, "stale": 0}

    def send(self, seq: int, tau) -> None:
        import pinocchio as pin

        gravity = pin.computeGeneralizedGravity(self.robot.model, self._data, self._q) if self.compensates_gravity \
            else 0.0
        cmd = commanded_torque(tau, gravity, self.compensates_gravity)
        scales = {} if self.friction_compensation else {"viscous_scale": [0.0] * 6, "coulomb_scale": [0.0] * 6}
        if not self._c.directTorque(cmd.tolist(), **scales):
            raise LiveError(f"the UR controller at {self.host} refused the torque command", reason="robot braked")

    def stop(self) -> None:
        if self._c is not None:
            try:
                self._c.stopScript()
            except RuntimeError:
                pass

    def close(self) -> None:
        for iface in (self._c, self._r):
            if iface is not None:
                try:
                    iface.disconnect()
                except RuntimeError:
                    pass
        self._c = self._r = None


__all__ = ["URRTDERobot", "commanded_torque", "DRIVABLE_SAFETY_MODES", "SAFETY_MODES"]
