"""The UR adapter (hybridctl.live.ur_rtde) as far as it can be tested without an arm: the installed ur_rtde has
every call it makes with the arguments it passes, a host with no controller is one line at once, and the torque
arithmetic. It has not driven a real UR here (module docstring)."""

from __future__ import annotations

import inspect
import re
import socket

import numpy as np
import pinocchio as pin
import pytest

import hybridctl as hc
from hybridctl.errors import LiveError, ParameterError
from hybridctl.live.ur_rtde import URRTDERobot, commanded_torque

rtde_control = pytest.importorskip("rtde_control")
rtde_receive = pytest.importorskip("rtde_receive")


@pytest.fixture(scope="module")
def ur5():
    return hc.presets["ur5"].nominal()


def _params(fn) -> list[str]:
    """The parameter names of a pybind11 method, from the signature line its docstring starts with."""
    head = fn.__doc__.splitlines()[0]
    return re.findall(r"(?:^|, )(\w+): ", head.split("(", 1)[1])


def test_the_sdk_has_every_call_the_adapter_makes_with_its_arguments():
    C, R = rtde_control.RTDEControlInterface, rtde_receive.RTDEReceiveInterface
    source = inspect.getsource(URRTDERobot)
    for name in re.findall(r"self\._c\.(\w+)\(", source):
        assert hasattr(C, name), name
    for name in re.findall(r"self\._r\.(\w+)\(", source):
        assert hasattr(R, name), name
    assert _params(C.directTorque)[:4] == ["self", "torque", "viscous_scale", "coulomb_scale"]
    assert _params(C.__init__)[:6] == ["self", "hostname", "frequency", "flags", "ur_cap_port", "rt_priority"]
    assert _params(R.__init__)[:7] == ["self", "hostname", "frequency", "variables", "verbose",
                                       "use_upper_range_registers", "rt_priority"]
    assert "timedelta" in C.initPeriod.__doc__ and "timedelta" in C.waitPeriod.__doc__
    assert hasattr(C, "FLAGS_DEFAULT")


def test_a_host_with_no_controller_is_one_line_at_once(ur5):
    with socket.socket() as s:  # a local port nothing listens on
        s.bind(("127.0.0.1", 0))
    robot = URRTDERobot("127.0.0.1", ur5, robot_compensates_gravity=True)
    with pytest.raises(LiveError, match="no UR controller answers at 127.0.0.1") as exc:
        robot.connect()
    assert exc.value.reason == "silent" and "\n" not in str(exc.value)
    with pytest.raises(LiveError, match="no UR controller"):  # through the loop too, with nothing recorded
        hold = hc.trajectories.quintic(ur5, ur5.q_home, ur5.q_home, 1.0)
        hc.live.run_live(robot, hc.HybridController(ur5), hold, 0.1, dt=2e-3, log=lambda *a: None)


def test_gravity_is_taken_off_only_where_the_robot_adds_its_own(ur5):
    q = np.array(ur5.q_home, dtype=float)
    g = pin.computeGeneralizedGravity(ur5.model, ur5.model.createData(), q)
    tau = g + np.arange(6.0)
    np.testing.assert_allclose(commanded_torque(tau, g, True), np.arange(6.0))
    np.testing.assert_array_equal(commanded_torque(tau, g, False), tau)


def test_the_gravity_choice_has_no_default_and_the_arm_must_be_a_ur(ur5):
    with pytest.raises(TypeError):
        URRTDERobot("127.0.0.1", ur5)  # the user says whether the controller adds gravity compensation
    with pytest.raises(ParameterError, match="True or False"):
        URRTDERobot("127.0.0.1", ur5, robot_compensates_gravity="yes")
    with pytest.raises(ParameterError, match="has 7"):
        URRTDERobot("127.0.0.1", hc.presets["panda"].nominal(), robot_compensates_gravity=True)
    with pytest.raises(ParameterError, match="frequency"):
        URRTDERobot("127.0.0.1", ur5, robot_compensates_gravity=True, frequency=1000)
