"""What the safety layer and the virtual robot stop, and how long each stop takes: the fault tests of
tests/test_live.py as a measurement.

    python benchmarks/live_faults.py [--robot panda] [--plant mujoco] [--write docs/results/live_faults.json]

Each row is one live run of the default hybrid controller at 1 kHz against `hybridctl serve-robot` (a real process,
real sockets) with one fault injected at period 1000 (t = 1 s): a real SIGINT to this process (Ctrl-C); a
controller that takes 1.5 ms a period from then on; one that takes 6 ms once; one that pushes a joint towards
its limit; one that returns NaN; the robot's process SIGKILLed; and, on the robot's side, a controller that stops
answering. Per row: who stopped the arm and why (the record's words), the period of the fault, how long the stop
took (safety layer: from the fault to zero torque, through its damping; robot: from the last command to its
brake), and the fastest joint at the end.
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np

import hybridctl as hc
from hybridctl.live import UDPRobot, run_live, wire

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _results  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
AT = 1000  # the period the fault comes at


def _serve(robot: str, plant: str, *extra: str):
    proc = subprocess.Popen([sys.executable, "-m", "hybridctl.cli", "serve-robot", "--robot", robot, "--plant", plant,
                             "--port", "0", "--duration", "60", *extra], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    m = re.search(r"udp://127\.0\.0\.1:(\d+)", proc.stdout.readline())
    return proc, f"udp://127.0.0.1:{m.group(1)}"


def _faulty(controller, fault: str, nv: int, proc):
    update, k = controller.update, [0]

    def faulty(t, q, v, q_d, v_d, a_d):
        k[0] += 1
        tau = np.array(update(t, q, v, q_d, v_d, a_d), dtype=float)
        if k[0] < AT:
            return tau
        if fault == "ctrl-c" and k[0] == AT:
            os.kill(os.getpid(), signal.SIGINT)
        elif fault == "slow":
            time.sleep(1.5e-3)
        elif fault == "stall" and k[0] == AT:
            time.sleep(6e-3)
        elif fault == "push":
            tau[0] += 40.0 * (k[0] - AT) / 100.0  # a growing push on the first joint
        elif fault == "nan":
            tau[nv // 2] = np.nan
        elif fault == "kill" and k[0] == AT:
            os.kill(proc.pid, signal.SIGKILL)
        return tau

    controller.update = faulty
    return controller


FAULTS = {"ctrl-c": "SIGINT to the loop's process (Ctrl-C)", "slow": "the controller takes 1.5 ms a period",
          "stall": "the controller takes 6 ms once", "push": "the controller pushes joint 1 towards its limit",
          "nan": "the controller returns NaN", "kill": "the robot's process is SIGKILLed"}


def loop_fault(preset, fault: str, plant: str) -> dict:
    exp = hc.Experiment.from_preset(preset, 0, T=10.0, dt=1e-3, plant=plant)
    proc, address = _serve(preset.name, plant)
    robot = UDPRobot(address, exp.nominal.nq, exp.nominal.nv)
    ctrl = _faulty(exp.controller("hybrid"), fault, exp.nominal.nv, proc)
    t0 = time.monotonic()
    try:
        try:
            run_live(robot, ctrl, exp.reference, exp.T, log=lambda *a: None)
            r, stop, by = None, "not stopped", None
        except hc.LiveError as exc:
            r, stop, by = exc.result, str(exc), exc.reason
        except KeyboardInterrupt as exc:
            r, stop, by = exc.result, str(exc), "interrupted"
    finally:
        wall = time.monotonic() - t0
        robot.close()
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=30)
    safety = r.meta["live"]["safety"] if r is not None else {}
    end_v = float(np.max(np.abs(r.v[-1]))) if r is not None else None
    return {"fault": fault, "what": FAULTS[fault], "stopped_by": by, "message": stop,
            "safety_fault": safety.get("fault"), "fault_period": None if safety.get("fault_time") is None
            else int(round(safety["fault_time"] / 1e-3)), "stop_took": safety.get("stop_took"),
            "periods_recorded": None if r is None else len(r.t), "end_speed": end_v, "wall": wall}


def robot_watchdog(preset, plant: str, watchdog: int = 10) -> dict:
    """The controller stops answering: the robot's own watchdog brakes; from the last command to the brake."""
    exp = hc.Experiment.from_preset(preset, 0)
    nv = exp.nominal.nv
    proc, address = _serve(preset.name, plant, "--watchdog", str(watchdog))
    robot = UDPRobot(address, exp.nominal.nq, nv)
    import pinocchio as pin

    data = exp.nominal.model.createData()
    try:
        robot.connect()
        for _ in range(AT):
            s = robot.read(1.0)
            robot.send(s["seq"], pin.computeGeneralizedGravity(exp.nominal.model, data, s["q"]))
        last, t_last = s["seq"], time.monotonic()
        while s["status"] == wire.RUNNING:
            s = robot.read(1.0)
        t_brake, seq_brake = time.monotonic(), s["seq"]
        while s["status"] != wire.BRAKED:
            s = robot.read(2.0)
        t_braked = time.monotonic()
    finally:
        robot.close()
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=30)
    return {"fault": "silent", "what": "the controller stops answering (robot watchdog "
            f"{watchdog} periods)", "stopped_by": "robot", "message": wire.REASONS[s["reason"]],
            "periods_to_brake": seq_brake - last, "brake_after": t_brake - t_last, "stop_took": t_braked - t_brake,
            "end_speed": float(np.max(np.abs(s["v"])))}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="panda")
    ap.add_argument("--plant", default="mujoco")
    ap.add_argument("--write", default=None, metavar="JSON")
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    prov = _results.provenance(_results.command_line())
    preset = hc.presets[args.robot]
    rows = []
    for fault in FAULTS:
        rows.append(loop_fault(preset, fault, args.plant))
        print(rows[-1], flush=True)
    rows.append(robot_watchdog(preset, args.plant))
    print(rows[-1], flush=True)
    if args.write:
        _results.write(args.write, "live_faults", {"robot": args.robot, "plant": args.plant, "at": AT,
                                                   "rows": rows}, prov)
    return 0


if __name__ == "__main__":
    sys.exit(main())
