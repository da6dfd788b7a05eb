"""From simulation to the robot: a real-time loop, a safety layer, and a virtual robot that behaves like hardware.

====================  =======================================================================================
``loop``              :func:`run_live`: any controller on any reference against a :class:`Robot` that does not
                      wait (absolute deadlines, the same record as a simulation, per-period timing, the
                      start checked or approached: :class:`Approach`); :class:`UDPRobot`
``safety``            :class:`SafetyLayer`: torque and torque-rate limits, position and velocity guards, a fresh
                      state, and the stop sequence (a controlled stop to rest, then zero) on any fault
``virtual``           :class:`VirtualRobot`, :func:`serve_robot` (``hybridctl serve-robot``): an arm stepped in
                      wall-clock time in its own process, with a watchdog, measurement delay and noise
``wire``              the UDP protocol of the virtual robot: state out, torque in, hello and stop
``ur_rtde``           :class:`~hybridctl.live.ur_rtde.URRTDERobot`: a Universal Robots e-series arm through
                      ur_rtde's direct torque control (``pip install "hybridctl[ur]"``; imported on its own)
====================  =======================================================================================

Real arms: the protocol is small enough that a vendor SDK can sit behind it (a process that reads the arm and
writes the packets), or an adapter can be a :class:`Robot` itself, as ``ur_rtde`` is. Nothing here has been tried
on hardware.
"""

from __future__ import annotations

from .loop import Approach, Robot, UDPRobot, approach_duration, parse_address, run_live, timing_summary
from .safety import ControlledStop, SafetyLayer
from .virtual import VirtualRobot, serve_robot

__all__ = ["Robot", "UDPRobot", "run_live", "Approach", "approach_duration", "parse_address", "timing_summary",
           "ControlledStop", "SafetyLayer", "VirtualRobot", "serve_robot"]
