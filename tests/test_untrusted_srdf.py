"""An SRDF given with --srdf is untrusted (issue 24): read bounded, with lxml before Pinocchio's parser, and any
value Pinocchio would misread refused in one line naming the posture and the joint.

Old outcomes: a posture value "abc", "nan", "" or two numbers for a one-degree-of-freedom joint made Pinocchio print
"Could not read joint config" and go on with another posture (exit 0); a value of 1e300 became the home posture
and the run diverged ("Nan, Inf or huge value in QACC"); a FIFO given as --srdf blocked for ever; rotor parameters
that are not numbers were read as 0.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import hybridctl as hc
from hybridctl.errors import HybridCtlError, URDFError
from hybridctl.robots import generic_preset

URDF = Path(hc.__file__).resolve().parent.parent / "urdf" / "two_link.urdf"
GOOD = """<?xml version="1.0"?>
<robot name="two_link">
  <group name="arm"><joint name="joint1"/><joint name="joint2"/></group>
  <group name="hand"><joint name="joint2"/></group>
  <group_state name="home" group="arm"><joint name="joint1" value="0.3"/><joint name="joint2" value="-0.2"/>
  </group_state>
  <group_state name="other" group="arm"><joint name="joint1" value="0.1"/><joint name="joint2" value="0.1"/>
  </group_state>
  <rotor_params><joint name="joint1" mass="0.001" gear_ratio="10"/><joint name="joint2" mass="0.001" gear_ratio="10"/>
  </rotor_params>
</robot>
"""


def _load(path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return hc.models.build_from_urdf(URDF, srdf=f"{path}#home", load_geometry=False)


def test_the_valid_srdf_gives_its_posture(tmp_path):
    (tmp_path / "s.srdf").write_text(GOOD)
    np.testing.assert_allclose(_load(tmp_path / "s.srdf").q_home, [0.3, -0.2])


@pytest.mark.parametrize("value", ["abc", "nan", "inf", "", "0.3 0.4", "1e300", "-1e30"])
def test_a_posture_value_pinocchio_would_misread_is_refused(value, tmp_path, capfd):
    (tmp_path / "s.srdf").write_text(GOOD.replace('value="0.3"', f'value="{value}"'))
    with pytest.raises(URDFError) as info:
        _load(tmp_path / "s.srdf")
    msg = str(info.value)
    assert "'home'" in msg and "'joint1'" in msg and "\n" not in msg, msg
    assert "Could not read" not in capfd.readouterr().err


@pytest.mark.parametrize("kind", ["fifo", "huge", "deep"])
def test_an_srdf_is_read_bounded(kind, tmp_path):
    path = tmp_path / "s.srdf"
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "huge":
        path.write_text(GOOD.replace("</robot>", "<!--" + " " * 2**24 + "--></robot>"))
    else:
        path.write_text("<robot>" + "<a>" * 100_000 + "</a>" * 100_000 + "</robot>")
    with pytest.raises(HybridCtlError) as info:
        generic_preset(str(URDF), srdf=str(path)).nominal()
    assert "\n" not in str(info.value) and "SRDF" in str(info.value)


def test_rotor_parameters_that_are_not_numbers_are_refused(tmp_path):
    (tmp_path / "s.srdf").write_text(GOOD.replace('mass="0.001"', 'mass="abc"', 1))
    with pytest.raises(URDFError, match="rotor"):
        hc.models.build_from_urdf(URDF, srdf=f"{tmp_path / 's.srdf'}#home", rotor_parameters=True,
                                  load_geometry=False)


# -- property: mutated SRDFs see only one-line errors (or load, with a finite home posture) ------------------------
_TOKENS = st.sampled_from(["<", ">", "/>", "</robot>", "<robot>", '"', "=", "&", "&amp;", "<!--", "]]>", "\x00",
                           "nan", "1e300", "abc", " ", "joint", "value", "group_state", "<!DOCTYPE r []>", "\xff"])


@st.composite
def _srdfs(draw):
    text = GOOD
    for _ in range(draw(st.integers(1, 4))):
        how = draw(st.sampled_from(["insert", "delete", "replace_value", "replace_name", "cut"]))
        i = draw(st.integers(0, len(text)))
        if how == "insert":
            text = text[:i] + draw(st.one_of(_TOKENS, st.text(max_size=8))) + text[i:]
        elif how == "delete":
            text = text[:i] + text[i + draw(st.integers(1, 40)):]
        elif how == "replace_value":
            text = text.replace('value="-0.2"', f'value="{draw(st.one_of(st.text(max_size=6), _TOKENS))}"')
        elif how == "replace_name":
            text = text.replace('name="joint2" value', f'name="{draw(st.text(max_size=6))}" value')
        else:
            text = text[:i]
    return text


def _hang(*_):
    raise TimeoutError("the SRDF reader hung")


_PEAK = {}


def _peak_rise(name: str) -> int:
    """How far this test has raised the process's peak RSS [kB] since its first example began (the peak is the
    whole pytest process's: an absolute bound would judge the tests that ran before this one)."""
    import resource

    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak - _PEAK.setdefault(name, peak)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(text=_srdfs())
def test_property_mutated_srdfs_load_or_raise_one_line_errors(tmp_path, capfd, text):
    """Through the command line's path (``--urdf`` with ``--srdf``: the preset's posture choice, its gripper groups,
    the model's home posture): only one-line library errors, no hang (an alarm), bounded memory (the peak RSS)."""
    import hashlib
    import signal

    path = tmp_path / f"{hashlib.sha256(text.encode('utf-8', 'surrogatepass')).hexdigest()[:12]}.srdf"
    path.write_bytes(text.encode("utf-8", "surrogatepass"))
    capfd.readouterr()
    _peak_rise("srdf")
    old = signal.signal(signal.SIGALRM, _hang)
    signal.alarm(60)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            robot = generic_preset(str(URDF), srdf=str(path)).nominal()
    except HybridCtlError as exc:
        assert str(exc) and "\n" not in str(exc)
    else:
        assert np.all(np.isfinite(robot.q_home)) and np.all(np.abs(robot.q_home) <= 1e4)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    assert "Could not read" not in capfd.readouterr().err  # Pinocchio never misreads what it is given
    assert _peak_rise("srdf") < 2**20  # kB: no example raises the peak by a GiB


def test_an_srdf_with_a_nul_character_is_one_line(tmp_path):
    """Found by the property test (hypothesis' CI profile): lxml's message for a NUL character holds a newline,
    which the old reader printed as is (a two-line error)."""
    path = tmp_path / "nul.srdf"
    path.write_bytes(b"<\x00?xml version='1.0'?><robot/>")
    with pytest.raises(HybridCtlError) as info:
        generic_preset(str(URDF), srdf=str(path)).nominal()
    assert "\n" not in str(info.value) and "SRDF" in str(info.value)
