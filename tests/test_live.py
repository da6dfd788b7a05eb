"""The live wing: the safety layer on its own, the wire format, and real processes and sockets: a virtual robot
served by `hybridctl serve-robot` on 127.0.0.1 driven by the real-time loop, with the faults hardware brings."""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import hybridctl as hc
from hybridctl.errors import LiveError
from hybridctl.live import SafetyLayer, UDPRobot, run_live, wire

ROOT = Path(__file__).resolve().parent.parent
CLI = [sys.executable, "-m", "hybridctl.cli"]


# -- the safety layer on its own -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def panda():
    return hc.presets["panda"].nominal()


def test_safety_clamps_and_rate_limits_the_torque(panda):
    layer = SafetyLayer(panda, 1e-3, torque_rate=1000.0)
    q, v = np.array(panda.q_home), np.zeros(panda.nv)
    out = layer.filter(0.0, q, v, np.full(panda.nv, 500.0), seq=0)
    np.testing.assert_allclose(out, 1.0)  # 1000 N·m/s over 1 ms from zero
    for k in range(1, 200):
        out = layer.filter(k * 1e-3, q, v, np.full(panda.nv, 500.0), seq=k)
    np.testing.assert_allclose(out, panda.effort_limit)  # then the effort limit
    assert layer.fault is None and layer.clamped == 200


@pytest.mark.parametrize("fault, match", [
    ("position", "outside its guarded range"), ("velocity", "moves at"), ("stale", "old"),
    ("sequence", "not new"), ("nan_state", "not finite"), ("nan_torque", "torque is not finite")])
def test_every_fault_starts_the_stop_sequence_and_never_lets_the_controller_back(panda, fault, match):
    layer = SafetyLayer(panda, 1e-3, stop_time=0.01)
    q, v = np.array(panda.q_home, dtype=float), np.full(panda.nv, 0.1)
    tau = np.full(panda.nv, 0.5)
    layer.filter(0.0, q, v, tau, seq=0, now=0.0, stamp=0.0)
    kw = dict(seq=1, now=1e-3, stamp=1e-3)
    if fault == "position":
        q = q.copy()
        q[0] = panda.model.upperPositionLimit[0]
    elif fault == "velocity":
        v = v.copy()
        v[1] = 10.0
    elif fault == "stale":
        kw["stamp"] = -1.0
    elif fault == "sequence":
        kw["seq"] = 0
    elif fault == "nan_state":
        v = v.copy()
        v[2] = np.nan
    else:
        tau = tau.copy()
        tau[3] = np.inf
    out = layer.filter(1e-3, q, v, tau, **kw)
    assert layer.fault is not None and re.search(match, layer.fault), layer.fault
    if fault != "nan_state":  # the controlled stop: computed torque on the nominal model towards q + τ v
        import pinocchio as pin

        m = panda.model
        q_stop = np.clip(q + 0.05 * v, m.lowerPositionLimit, m.upperPositionLimit)
        a = (q_stop - q) / 0.05 ** 2 - 2 * v / 0.05
        d = m.createData()  # M0 a + h0 from crba and the nonlinear effects: another path than RNEA's
        M0 = pin.crba(m, d, q)
        M0 = np.triu(M0) + np.triu(M0, 1).T
        hold = M0 @ a + pin.nonLinearEffects(m, d, q, v)
        np.testing.assert_allclose(out, np.clip(hold, -layer.torque_limit, layer.torque_limit))
    later = layer.filter(0.5, np.array(panda.q_home), np.full(panda.nv, 0.1), np.full(panda.nv, 0.5), seq=9)
    np.testing.assert_array_equal(later, 0.0)  # after stop_time: zero torque, never the controller's again
    assert layer.stopped


# -- the wire --------------------------------------------------------------------------------------------
def test_packets_round_trip_and_anything_else_is_refused():
    q, v = np.arange(9.0), np.arange(7.0)
    kind, seq, f = wire.decode(wire.state(5, 0.25, q, v, late=3, dropped=2), 9, 7)
    assert (kind, seq, f["late"], f["dropped"]) == (wire.STATE, 5, 3, 2)
    np.testing.assert_array_equal(f["q"], q)
    assert wire.decode(wire.torque(7, v), 9, 7)[2]["tau"].tolist() == v.tolist()
    good = wire.state(5, 0.25, q, v)
    bad = [b"", b"garbage", good[:-1], good + b"\0", b"XX" + good[2:], good[:2] + b"\x02" + good[3:],
           wire.state(5, 0.25, q[:8], v), wire.torque(1, np.full(7, np.nan)), wire.torque(1, np.zeros(6)),
           wire.state(5, float("inf"), q, v)]
    assert all(wire.decode(b, 9, 7) is None for b in bad)


# -- real processes ---------------------------------------------------------------------------------------
def _serve(*args, duration=30.0):
    """Start `hybridctl serve-robot` on a free port; returns (process, "udp://127.0.0.1:PORT")."""
    proc = subprocess.Popen([*CLI, "serve-robot", "--port", "0", "--duration", str(duration), *args], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    m = re.search(r"udp://127\.0\.0\.1:(\d+)", line)
    assert m, (line, proc.stderr.read() if proc.poll() is not None else "")
    return proc, f"udp://127.0.0.1:{m.group(1)}"


def _stop(proc):
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@pytest.fixture(scope="module")
def two_link_exp():
    return hc.Experiment.from_preset(hc.presets["ur5"], 0, T=1.0)


def test_a_live_run_tracks_close_to_the_offline_simulation(two_link_exp):
    """1 s of CTC against the virtual robot (the same perturbed UR5, reference and start) tracks within 1.5× of
    the offline simulation's worst-joint L2; the record is a SimResult with the loop's timing."""
    exp = two_link_exp
    proc, address = _serve("--robot", "ur5")
    policy, cpus = os.sched_getscheduler(0), os.sched_getaffinity(0)
    try:
        robot = UDPRobot(address, exp.nominal.nq, exp.nominal.nv)
        result, timing = run_live(robot, exp.controller("ctc"), exp.reference, exp.T, log=lambda *a: None)
        robot.close()
    finally:
        _stop(proc)
    # SCHED_FIFO and pinning end with the loop: a process that kept them starved what it started next (the
    # browser tests after this file hung behind a real-time chromium)
    assert (os.sched_getscheduler(0), os.sched_getaffinity(0)) == (policy, cpus)
    twin = exp.replace(v0=np.zeros(exp.nominal.nv), disturbance=None)  # as the virtual robot: at rest, undisturbed
    offline = twin.run(twin.controller("ctc"), progress=False)
    assert len(result.t) == len(offline.t)
    assert max(result.l2()) <= 1.5 * max(offline.l2()), (result.l2(), offline.l2(), timing)
    assert timing["periods"] == 1000 and timing["compute"]["p99.9"] < 1e-3
    # the update and the loop's own overhead, apart: they add up to the compute time, period by period
    assert 0 < timing["controller"]["p50"] < timing["compute"]["p50"] and timing["overhead"]["p50"] > 0
    assert result.meta["live"]["timing"]["realtime"]["gc"] == "frozen and disabled"
    # and per period in the record, as saved: its p99.9 is the summary's
    compute = result.signals["live_compute"]
    assert len(compute) == len(result.tau) and np.isclose(np.nanpercentile(compute, 99.9), timing["compute"]["p99.9"])


def test_the_virtual_robots_measurement_delay_is_the_simulators(two_link_exp):
    """``serve-robot --delay 3``: the hybrid controller against the virtual robot tracks as the offline
    simulation with a 3-period measurement delay does (the delay makes its worst-joint L2 about 2.7× larger, so
    a delay of another length, or none, would not pass)."""
    from hybridctl.plants.measurement import MeasurementModel

    exp = two_link_exp
    proc, address = _serve("--robot", "ur5", "--delay", "3")
    try:
        robot = UDPRobot(address, exp.nominal.nq, exp.nominal.nv)
        result, _ = run_live(robot, exp.controller("hybrid"), exp.reference, exp.T, log=lambda *a: None)
        robot.close()
    finally:
        _stop(proc)
    twin = exp.replace(v0=np.zeros(exp.nominal.nv), disturbance=None)
    delayed = twin.replace(measure=MeasurementModel(twin.nominal, 0.0, 0.0, 3, 0))
    live, offline = max(result.l2()), max(delayed.run(delayed.controller("hybrid"), progress=False).l2())
    undelayed = max(twin.run(twin.controller("hybrid"), progress=False).l2())
    assert abs(live / offline - 1) < 0.15 and offline > 2 * undelayed, (live, offline, undelayed)


def test_an_arm_away_from_the_start_is_refused_or_approached(two_link_exp):
    """The reference starts 0.3 rad away from where the arm stands: refused before any torque (no record); with
    approach=True a quintic move brings it there first, and by the move's end it tracks the reference."""
    from hybridctl.live import approach_duration

    exp = two_link_exp
    q_start = np.array(exp.q0, dtype=float)
    q_start[0] += 0.3
    reference = hc.trajectories.quintic(exp.nominal, q_start, q_start, 1.0)  # hold there
    proc, address = _serve("--robot", "ur5")
    try:
        robot = UDPRobot(address, exp.nominal.nq, exp.nominal.nv)
        with pytest.raises(LiveError, match="0.300 from the reference's start on joint 'shoulder_pan_joint'") as exc:
            run_live(robot, exp.controller("ctc"), reference, 0.5, log=lambda *a: None)
        assert exc.value.reason == "start" and exc.value.result is None and "approach=True" in str(exc.value)
        robot.close()
        time.sleep(0.5)  # the robot braked on the refusal's stop; a new session recovers it
        robot = UDPRobot(address, exp.nominal.nq, exp.nominal.nv)
        result, _ = run_live(robot, exp.controller("hybrid"), reference, 0.5, approach=True, log=lambda *a: None)
        robot.close()
    finally:
        _stop(proc)
    Ta = approach_duration(exp.nominal, exp.q0, q_start)
    assert Ta >= 1.0 and np.isclose(result.T, 0.5 + Ta, atol=2e-3)
    np.testing.assert_allclose(result.q[0], exp.q0, atol=1e-6)  # it started where the arm stood
    k = int(round(Ta / 1e-3))
    np.testing.assert_allclose(result.q_d[k], q_start, atol=1e-12)  # the move ends on the reference's start
    assert np.max(np.abs(result.e[k:])) < 0.02, np.max(np.abs(result.e[k:]))  # and from there on it tracks it


def test_a_killed_robot_stops_the_loop_with_a_clear_error_and_the_record(two_link_exp):
    exp = two_link_exp
    proc, address = _serve("--robot", "ur5")
    robot = UDPRobot(address, exp.nominal.nq, exp.nominal.nv)
    controller = exp.controller("ctc")
    update = controller.update
    calls = [0]

    def killing(*a):
        calls[0] += 1
        if calls[0] == 300:
            os.kill(proc.pid, signal.SIGKILL)  # the robot dies mid-run, as a crashed driver does
        return update(*a)

    controller.update = killing
    try:
        with pytest.raises(LiveError, match="sent no state for 50 ms") as exc:
            run_live(robot, controller, exp.reference, exp.T, log=lambda *a: None)
    finally:
        robot.close()
        proc.wait(timeout=10)
    assert exc.value.reason == "silent"
    assert os.sched_getscheduler(0) == os.SCHED_OTHER  # restored after a fault too
    assert 250 <= len(exc.value.result.t) <= 400 and np.all(np.isfinite(exc.value.result.q))


def test_the_virtual_arm_moves_on_while_its_process_is_stalled():
    """A stall of the virtual robot's own process (SIGSTOP for 40 ms) does not pause its arm: the periods it missed
    are stepped under the torque it held, so state k is the arm after k periods, as an offline simulation of the
    same plant steps it. (Before, the clock jumped on and the arm stood still: state k was the arm after k − 40.)"""
    exp = hc.Experiment.from_preset(hc.presets["two_link"], 0)
    nv = exp.nominal.nv
    proc, address = _serve("--robot", "two_link", "--watchdog", "1000")
    try:
        robot = UDPRobot(address, exp.nominal.nq, nv)
        robot.connect()
        states, stalled = [], False
        while True:
            s = robot.read(2.0)
            robot.send(s["seq"], np.zeros(nv))  # the arm falls under zero torque
            states.append(s)
            if not stalled and s["seq"] >= 100:
                os.kill(proc.pid, signal.SIGSTOP)
                time.sleep(0.04)
                os.kill(proc.pid, signal.SIGCONT)
                stalled = True
            if s["seq"] >= 300:
                break
        robot.close()
    finally:
        _stop(proc)
    out = proc.stdout.read()
    assert int(re.search(r"(\d+) periods stepped after a stall", out).group(1)) >= 30, out
    assert max(b["seq"] - a["seq"] for a, b in zip(states, states[1:])) >= 30  # no states during the stall
    plant = exp.make_plant()  # the virtual robot's own arm, offline: k steps of zero torque from rest
    plant.reset(exp.q0, np.zeros(nv))
    offline = [plant.q.copy()]
    for k in range(states[-1]["seq"] - states[0]["seq"] + 5):
        plant.step(plant.limit(np.zeros(nv)), k * 1e-3, 1e-3, None)
        offline.append(plant.q.copy())
    # the arm holds itself until the session's first command arrives, which under load may be a period late: align
    # on the first state that has begun to fall, then every later state is the offline arm after as many periods
    i = next(i for i, s in enumerate(states) if not np.allclose(s["q"], exp.q0, atol=1e-12, rtol=0))
    m = next(m for m in range(1, 6) if np.allclose(states[i]["q"], offline[m], atol=1e-9, rtol=0))
    for s in states[i:]:
        np.testing.assert_allclose(s["q"], offline[m + s["seq"] - states[i]["seq"]], atol=1e-9,
                                   err_msg=f"state {s['seq']}")


def test_a_silent_controller_makes_the_robot_brake_within_its_watchdog(two_link_exp):
    """The controller answers 50 states, then goes quiet: the robot brakes at the watchdog (5 periods) and says so
    in every state after; a stop packet is not needed."""
    nq, nv = two_link_exp.nominal.nq, two_link_exp.nominal.nv
    proc, address = _serve("--robot", "ur5", "--watchdog", "5")
    try:
        robot = UDPRobot(address, nq, nv)
        robot.connect()
        last = None
        for _ in range(50):
            s = robot.read(1.0)
            robot.send(s["seq"], np.zeros(nv))
            last = s["seq"]
        t_quiet = time.monotonic()
        while True:
            s = robot.read(1.0)
            if s["status"] != wire.RUNNING:
                break
        took = time.monotonic() - t_quiet
        assert wire.REASONS[s["reason"]].startswith("watchdog")
        assert s["seq"] - last <= 5 + 2, (s["seq"], last)  # the watchdog's periods, and the one being answered
        assert took < 0.5
        robot.close()
    finally:
        _stop(proc)


def test_a_slow_controller_has_its_misses_counted_and_the_safety_layer_stops_the_arm(two_link_exp):
    exp = two_link_exp
    proc, address = _serve("--robot", "ur5", "--watchdog", "1000")
    controller = exp.controller("ctc")
    update = controller.update

    def slow(*a):
        time.sleep(1.5e-3)  # 1.5 ms a period at 1 kHz
        return update(*a)

    controller.update = slow
    robot = UDPRobot(address, exp.nominal.nq, exp.nominal.nv)
    try:
        with pytest.raises(LiveError, match="missed deadlines in a row") as exc:
            run_live(robot, controller, exp.reference, exp.T, max_misses=10, log=lambda *a: None)
    finally:
        robot.close()
        _stop(proc)
    assert exc.value.reason == "safety" and exc.value.timing["missed"] > 10
    # more than 10 in a row: a state read too late to answer is a missed period too, so the run can pass 10 by 2
    fault = exc.value.result.meta["live"]["safety"]["fault"]
    assert re.match(r"1[12] missed deadlines in a row \(more than 10\)", fault), fault


def test_a_fault_stops_the_arm_at_rest_and_the_controller_is_out_of_the_loop(two_link_exp):
    """The controller returns NaN from period 300: the safety layer's controlled stop (computed torque to rest on
    the nominal model) brings the perturbed UR5 to rest within its stop time, without calling the controller
    again; the record ends on the last state received. (A damping-only stop let the arm fall while it was damped:
    not at rest after the whole stop time; and the record's last state was a row never written.)"""
    exp = two_link_exp
    proc, address = _serve("--robot", "ur5")
    controller = exp.controller("ctc")
    update, calls = controller.update, [0]

    def failing(*a):
        calls[0] += 1
        return update(*a) if calls[0] < 300 else np.full(exp.nominal.nv, np.nan)

    controller.update = failing
    robot = UDPRobot(address, exp.nominal.nq, exp.nominal.nv)
    try:
        with pytest.raises(LiveError, match="torque is not finite") as exc:
            run_live(robot, controller, exp.reference, exp.T, log=lambda *a: None)
    finally:
        robot.close()
        _stop(proc)
    safety = exc.value.result.meta["live"]["safety"]
    assert safety["stop_took"] < safety["stop_time"], safety  # at rest before the stop's time ran out
    assert np.max(np.abs(exc.value.result.v[-1])) < safety["rest_velocity"]
    assert calls[0] == 300  # the faulty controller was not called after its fault


def test_foreign_and_malformed_packets_are_dropped_and_counted(two_link_exp):
    exp = two_link_exp
    proc, address = _serve("--robot", "ur5")
    port = int(address.rsplit(":", 1)[1])
    noise = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    robot = UDPRobot(address, exp.nominal.nq, exp.nominal.nv)
    try:
        robot.connect()
        s = robot.read(2.0)
        for payload in (b"hello", wire.torque(s["seq"] + 1, np.zeros(3)), wire.torque(s["seq"] + 1,
                        np.zeros(exp.nominal.nv))):  # junk, a wrong arm, and a right packet from a stranger
            noise.sendto(payload, ("127.0.0.1", port))
        for _ in range(30):
            s = robot.read(1.0)
            robot.send(s["seq"], np.zeros(exp.nominal.nv))
        assert s["dropped"] == 3 and s["status"] == wire.RUNNING
        noise.sendto(b"nonsense", robot.sock.getsockname()[:2])  # and at the loop's own socket
        robot.read(1.0)
        assert robot.dropped == 1
    finally:
        noise.close()
        robot.close()
        _stop(proc)


def test_live_options_need_connect(capsys):
    assert hc.cli.main(["run", "--robot", "ur5", "--torque-fraction", "0.5"]) == 2
    assert "--torque-fraction: only with --connect" in capsys.readouterr().err


def test_run_connect_writes_the_record_and_ctrl_c_stops_the_arm_and_keeps_it(tmp_path):
    """`hybridctl run --connect`: run.npz, summary.json and timing.json; a SIGINT mid-run stops the arm through
    the safety layer, writes the record up to there and exits 130."""
    proc, address = _serve("--robot", "ur5", duration=60)
    try:
        out = tmp_path / "a"
        done = subprocess.run([*CLI, "run", "--robot", "ur5", "--controller", "ctc", "--duration", "0.5",
                               "--connect", address, "--out", str(out), "--torque-fraction", "0.5"],
                              capture_output=True, text=True, timeout=120, cwd=ROOT)
        assert done.returncode == 0, done.stderr
        timing = json.loads((out / "timing.json").read_text())
        assert timing["periods"] == 500 and (out / "run.npz").is_file()
        lim = hc.SimResult.load(out / "run.npz").meta["live"]["safety"]["torque_limit"]
        assert lim == [0.5 * e for e in hc.presets["ur5"].nominal().effort_limit]  # --torque-fraction 0.5
        page = tmp_path / "replay.html"  # the live record replays as a simulated one does
        done = subprocess.run([*CLI, "replay", str(out / "run.npz"), "--html", str(page)], capture_output=True,
                              text=True, timeout=120, cwd=ROOT)
        assert done.returncode == 0 and page.stat().st_size > 1000, done.stderr
        assert json.loads((out / "summary.json").read_text())["plant"] == "live"
        # the first run left the arm away from the reference's start: a second one is refused before any torque
        # is sent, in the command line's terms, and with --approach it moves there first
        done = subprocess.run([*CLI, "run", "--robot", "ur5", "--controller", "ctc", "--duration", "0.5",
                               "--connect", address], capture_output=True, text=True, timeout=120, cwd=ROOT)
        assert done.returncode == 1 and "from the reference's start" in done.stderr, done.stderr
        assert "--approach" in done.stderr and "approach=True" not in done.stderr
        out = tmp_path / "b"
        p = subprocess.Popen([*CLI, "run", "--robot", "ur5", "--controller", "ctc", "--duration", "30",
                              "--connect", address, "--out", str(out), "--approach"], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True, cwd=ROOT)
        line = p.stdout.readline()
        assert line.startswith("live: approaching the reference's start"), (
            line, p.stderr.read() if p.poll() is not None else "")
        line = p.stdout.readline()  # the loop has started
        assert line.startswith("live: driving"), (line, p.stderr.read() if p.poll() is not None else "")
        time.sleep(0.5)
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=60)
        assert p.returncode == 130, err
        assert "Traceback" not in err
        r = hc.SimResult.load(out / "run.npz")
        assert 0 < len(r.t) < 30001
        summary = json.loads((out / "summary.json").read_text())
        assert "interrupted" in summary["stopped"]
        # the stop is part of the record: it ends with the arm at rest, before the stop's time ran out
        safety = r.meta["live"]["safety"]
        assert safety["fault"] == "interrupted (Ctrl-C)" and safety["stop_took"] < safety["stop_time"], safety
        assert np.max(np.abs(r.v[-1])) < safety["rest_velocity"]
    finally:
        _stop(proc)
