"""Absurd but finite inputs are refused up front with the limit they break (issue 24).

Old outcomes: ``run --perturb length=1e30`` and ``run --unmodelled armature=1e30`` ran to the end and printed a
result for a 1e30-times-longer arm or a 1e30 kg·m² rotor (exit 0, the arm barely moved); a URDF of 300 000 links
went to Pinocchio's parser and ran for minutes. Each is now a one-line error naming the limit, before any run.
"""

from __future__ import annotations

import time

import pytest

import hybridctl as hc
from hybridctl.cli import main
from hybridctl.errors import ParameterError, URDFError
from hybridctl.perturbation import MAX_SCALE


def _cli(argv, capsys):
    rc = main(argv)
    return rc, capsys.readouterr().err.strip()


@pytest.mark.parametrize("item", ["length=1e30", "mass=1e30", "length=1e-30", "inertia=1e9"])
def test_an_absurd_perturbation_scale_is_refused(item, capsys, tmp_path):
    t0 = time.monotonic()
    rc, err = _cli(["run", "--robot", "two_link", "--duration", "0.2", "--perturb", item, "--out", str(tmp_path)],
                   capsys)
    assert rc == 2 and "\n" not in err and "Traceback" not in err, err
    assert f"{MAX_SCALE:g}" in err and "physical" in err, err
    assert time.monotonic() - t0 < 20
    with pytest.raises(ParameterError, match="length_scale"):
        hc.perturb(hc.presets["two_link"].nominal(), length_scale=1e30)


def test_a_plausible_perturbation_scale_still_runs():
    hc.perturb(hc.presets["two_link"].nominal(), length_scale=1.2, mass_scale=3.0)


@pytest.mark.parametrize("spec", ["armature=1e30", "armature=0.01:1e12"])
def test_an_absurd_armature_is_refused(spec, capsys, tmp_path):
    rc, err = _cli(["run", "--robot", "two_link", "--duration", "0.2", "--unmodelled", spec, "--out", str(tmp_path)],
                   capsys)
    assert rc == 2 and "\n" not in err and "Traceback" not in err, err
    assert "armature" in err and "inertia" in err, err
    with pytest.raises(ParameterError, match="armature"):
        hc.Experiment.from_preset(hc.presets["two_link"], unmodelled={"armature": 1e30})


def test_a_plausible_armature_still_builds():
    hc.Experiment.from_preset(hc.presets["two_link"], unmodelled={"armature": 0.05, "damping": 0.5})


def _chain(links: int) -> str:
    parts = ['<?xml version="1.0"?>\n<robot name="long">\n<link name="l0"/>\n']
    for i in range(1, links):
        parts.append(f'<link name="l{i}"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" '
                     f'ixy="0" ixz="0" iyz="0"/></inertial></link>\n<joint name="j{i}" type="revolute"><parent '
                     f'link="l{i - 1}"/><child link="l{i}"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" '
                     'effort="10" velocity="1"/></joint>\n')
    parts.append("</robot>\n")
    return "".join(parts)


def test_a_300000_link_urdf_is_refused_before_pinocchio(tmp_path, capsys):
    from hybridctl.models import MAX_LINKS

    path = tmp_path / "long.urdf"
    path.write_text(_chain(300_000))
    t0 = time.monotonic()
    with pytest.raises(URDFError) as info:
        hc.load_model(str(path), load_geometry=False)
    msg = str(info.value)
    assert f"{MAX_LINKS}" in msg and "300000" in msg and "\n" not in msg, msg
    rc, err = _cli(["check", "--urdf", str(path)], capsys)
    assert rc in (1, 2) and f"{MAX_LINKS}" in err and "Traceback" not in err, err
    assert time.monotonic() - t0 < 60


@pytest.mark.parametrize("item, limit", [("com=1e30", "2 m"), ("payload=1e30@tool", "times the arm's mass")])
def test_an_absurd_com_spread_or_payload_is_refused(item, limit, capsys, tmp_path):
    """Before: a CoM spread of 1e30 m or a payload of 1e30 kg ran to the end (exit 0)."""
    rc, err = _cli(["run", "--robot", "two_link", "--duration", "0.2", "--perturb", item, "--out", str(tmp_path)],
                   capsys)
    assert rc == 2 and limit in err and "\n" not in err and "Traceback" not in err, err


def test_an_absurd_com_shift_is_refused():
    with pytest.raises(ParameterError, match="2 m"):
        hc.perturb(hc.presets["two_link"].nominal(), com_shift={"link1": (0.0, 0.0, 1e9)})


_PEAK = """
import resource, sys
import hybridctl as hc
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
try:
    hc.load_model(sys.argv[1], load_geometry=False)
except hc.URDFError as exc:
    print(str(exc), file=sys.stderr)
print((resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) // 1024)
"""


def test_a_300000_link_urdf_is_refused_in_bounded_memory(tmp_path):
    """The 90 MB chain is counted as a stream before it is parsed whole (the whole tree took 1.5 GB more than the
    process had, in a process of its own here, to say the file is too long)."""
    import subprocess
    import sys

    path = tmp_path / "long.urdf"
    path.write_text(_chain(300_000))
    done = subprocess.run([sys.executable, "-c", _PEAK, str(path)], capture_output=True, text=True, timeout=120)
    assert "300000 <link> elements" in done.stderr, done.stderr
    assert int(done.stdout) < 200, f"peak memory rose {done.stdout} MiB reading a file it refuses"
