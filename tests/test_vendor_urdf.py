"""A vendor's URDF on the first try (issue 23): what vendor exports carry, each written to a tmp file here.

Each test names the defect of issue 23 it covers.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import warnings

import numpy as np
import pytest

import hybridctl as hc
from hybridctl.errors import ModelWarning

_LIMIT = '<limit lower="-3" upper="3" effort="50" velocity="3"/>'


def _inertial(mass, i, xyz="0.1 0 0"):
    return (f'<inertial><origin xyz="{xyz}"/><mass value="{mass}"/>'
            f'<inertia ixx="{i}" ixy="0" ixz="0" iyy="{i}" iyz="0" izz="{i}"/></inertial>')


def _arm(flange: str = _inertial("0", "0.2", "0 0 0"), j2_extra: str = "") -> str:
    """A two-joint arm whose flange (on a fixed joint after the last link) is ``flange`` (default: a vendor
    export's grasp frame, mass 0 with a non-zero inertia)."""
    return f"""<?xml version="1.0"?>
<robot name="vendor">
  <link name="base"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><origin xyz="0 0 0.1"/>
    <axis xyz="0 0 1"/>{_LIMIT}</joint>
  <link name="l1">{_inertial("1.0", "0.01")}</link>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0.2 0 0"/>
    <axis xyz="0 1 0"/>{_LIMIT}{j2_extra}</joint>
  <link name="l2">{_inertial("0.5", "0.005")}</link>
  <joint name="flange_joint" type="fixed"><parent link="l2"/><child link="flange"/><origin xyz="0.2 0 0"/></joint>
  <link name="flange">{flange}</link>
</robot>
"""



# -- defect 1: a zero-mass link that carries inertia ----------------------------------------------------
def test_zero_mass_link_with_inertia_is_warned_and_both_engines_keep_its_inertia(write):
    """Defect 1: MuJoCo's static-body fusion dropped the flange's inertia (M 0.2 kg·m² smaller on the
    diagonal); the MuJoCo plant must simulate the arm Pinocchio models, and loading says the link is odd."""
    mujoco = pytest.importorskip("mujoco")
    path = write(_arm())
    with pytest.warns(ModelWarning, match=r"link 'flange'.*mass 0.*non-zero inertia"):
        robot = hc.load_model(path, load_geometry=False)
    plant = hc.MujocoPlant(robot)
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = rng.uniform(-2, 2, 2)
        M_pin = robot.mass_matrix(q)
        plant._to_mujoco(q, np.zeros(2))
        mujoco.mj_forward(plant.mjmodel, plant.mjdata)
        M_mj = np.zeros((2, 2))
        mujoco.mj_fullM(plant.mjmodel, plant.mjdata, M_mj)
        assert M_pin[1, 1] > 0.2  # the flange's 0.2 kg·m² is in Pinocchio's M, so the comparison could fail
        np.testing.assert_allclose(M_mj, M_pin, rtol=1e-12, atol=1e-14)


def test_zero_mass_link_with_inertia_passes_the_cross_check(write):
    """Defect 1: `hybridctl check` no longer reports FAILED on a correct arm with such a link."""
    pytest.importorskip("mujoco")
    from hybridctl.studies.check import cross_check

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModelWarning)
        robot = hc.load_model(write(_arm()), load_geometry=False)
    report = cross_check(robot, samples=3, T=0.1)
    assert report.ok, report.table()


def test_a_link_welded_to_the_base_with_an_unphysical_tiny_inertia_is_checked_by_both_engines(write):
    """What hybridctl accepts MuJoCo accepts (defect 6): tiago's antennas, fixed to its base, carry a 1e-8 kg·m²
    tensor that is not positive definite (its products of inertia exceed its moments). Pinocchio merges it into
    the world, where it plays no part; MuJoCo refused the whole arm ('inertia must have positive eigenvalues'),
    so `hybridctl check` failed a correct arm, and with a wrong hint (the link does not move)."""
    pytest.importorskip("mujoco")
    from hybridctl.studies.check import cross_check

    antenna = ('<joint name="antenna_joint" type="fixed"><parent link="base"/><child link="antenna"/>'
               '<origin xyz="-0.2 0.1 0.2"/></joint><link name="antenna"><inertial><mass value="0.000001"/>'
               '<inertia ixx="2.371e-08" ixy="6.119e-08" ixz="1.179e-08" iyy="2.833e-08" iyz="7.74e-09" '
               'izz="3.849e-08"/></inertial></link>\n</robot>')
    text = _arm(flange=_inertial("0.1", "0.0001", "0 0 0")).replace("</robot>", antenna)
    robot = hc.load_model(write(text), load_geometry=False)
    hc.MujocoPlant(robot)  # loads
    report = cross_check(robot, samples=3, T=0.1)
    assert report.ok, report.table()


def test_a_physical_flange_loads_without_warning(write):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        hc.load_model(write(_arm(flange=_inertial("0.1", "0.0001", "0 0 0"))), load_geometry=False)


# -- defect 4: the CLI's refusals speak flags, the library's speak Python ---------------------------------
#: Python keyword syntax in a message: ``name=[...]``, ``name='...'``, ``name=...``, ``Call(name=``.
PYTHON_SYNTAX = re.compile(r"\b[a-z_]+=(\[|'|\"|\.\.\.|True\b|False\b)|\b[A-Za-z_]+\([a-z_]+=")

_MIMIC = _arm(j2_extra='<mimic joint="j1" multiplier="1"/>')
_FLOATING = _arm().replace('type="fixed"', 'type="floating"')
_MASSLESS_TIP = _arm(flange="").replace('type="fixed"', f'type="revolute"><axis xyz="0 0 1"/>{_LIMIT}<x')\
    .replace("<x><parent", "<parent")
_SINGULAR = _MASSLESS_TIP
_TINY_TIP = _arm(flange=_inertial("0", "1e-11", "0 0 0")).replace(
    'type="fixed"', f'type="revolute"><axis xyz="0 0 1"/>{_LIMIT}<x').replace("<x><parent", "<parent")
_TRIANGLE = _arm(flange='<inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" '
                 'izz="0.03"/></inertial>')

#: (id, file text, argv after the URDF's path is put in) — every refusal the CLI prints for a model problem.
REFUSALS = [
    ("run: mimic follower", _MIMIC, ["run", "--urdf", "{path}", "--duration", "0.01", "--mimic", "error"]),
    ("check: mimic follower", _MIMIC, ["check", "--urdf", "{path}", "--mimic", "error"]),
    ("run: floating joint", _FLOATING, ["run", "--urdf", "{path}", "--duration", "0.01"]),
    ("check: floating joint", _FLOATING, ["check", "--urdf", "{path}"]),
    ("run: singular M", _SINGULAR, ["run", "--urdf", "{path}", "--duration", "0.01"]),
    ("check: MuJoCo refuses a massless tip", _TINY_TIP, ["check", "--urdf", "{path}"]),
    ("run --plant mujoco: MuJoCo refuses a massless tip", _TINY_TIP,
     ["run", "--urdf", "{path}", "--actual", "{path}", "--duration", "0.01", "--plant", "mujoco"]),
    ("run: triangle inequality", _TRIANGLE, ["run", "--urdf", "{path}", "--duration", "0.01"]),
    ("run: floating-base robot", None, ["run", "--robot", "solo12", "--duration", "0.01"]),
    ("check: floating-base robot", None, ["check", "--robot", "solo12"]),
]


def _cli(argv, capsys):
    from hybridctl.cli import main

    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    return code, *capsys.readouterr()


@pytest.mark.parametrize("text, argv", [c[1:] for c in REFUSALS], ids=[c[0] for c in REFUSALS])
def test_cli_refusals_name_flags_not_python_keywords(text, argv, tmp_path, capsys):
    """Defect 4: each refusal is one line, exit 2, and has no Python keyword syntax (lock_joints=[...],
    floating_base='fix', MujocoPlant(boundmass=...)); where it names a way on, it names a flag."""
    pytest.importorskip("mujoco")
    path = tmp_path / "arm.urdf"
    if text is not None:
        path.write_text(text)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModelWarning)
        code, _, err = _cli([a.replace("{path}", str(path)) for a in argv], capsys)
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "error:" in lines[0], err
    assert not PYTHON_SYNTAX.search(lines[0]), lines[0]


@pytest.mark.parametrize("text, call, words", [
    (_MIMIC, lambda p: hc.load_model(p, load_geometry=False, mimic="error"), "lock_joints=['j2'"),
    (_FLOATING, lambda p: hc.load_model(p, load_geometry=False), "floating_base='fix'"),
    (_TINY_TIP, lambda p: hc.MujocoPlant(hc.load_model(p, load_geometry=False)), "MujocoPlant(boundmass="),
], ids=["mimic", "floating", "mujoco"])
def test_library_refusals_name_python_keywords(text, call, words, tmp_path):
    """Defect 4, the other side: called from Python, the same refusals name the keyword to pass."""
    pytest.importorskip("mujoco")
    path = tmp_path / "arm.urdf"
    path.write_text(text)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModelWarning)
        with pytest.raises(hc.HybridCtlError) as info:
            call(str(path))
    assert words in str(info.value)


# -- defect 10: each ModelWarning once --------------------------------------------------------------------
def test_run_prints_each_model_warning_once(write, tmp_path):
    """Defect 10: `hybridctl run` printed every ModelWarning twice (the model is loaded at two places)."""
    path = write(_arm())
    out = subprocess.run([sys.executable, "-m", "hybridctl.cli", "run", "--urdf", path, "--duration", "0.02",
                          "--controller", "ctc"], capture_output=True, text=True, timeout=300, cwd=str(tmp_path))
    assert out.returncode == 0, out.stderr
    assert out.stderr.count("link 'flange'") == 1, out.stderr


# -- defect 3: one set of model options on every command that takes a robot ---------------------------------
#: Every command that takes a robot, and whether it simulates a plant given as a file (--actual).
ROBOT_COMMANDS = {"run": True, "check": False, "certify": False, "sweep": False, "tune": False, "trajectory": False,
                  "serve-robot": False}
#: option -> (dest, default, choices) every one of them has.
MODEL_OPTIONS = {"--robot": ("robot", None, None), "--urdf": ("urdf", None, None), "--srdf": ("srdf", None, None),
                 "--fix-inertia": ("fix_inertia", False, None), "--mimic": ("mimic", None, ("lock", "error")),
                 "--lock": ("lock", "", None), "--lock-grippers": ("lock_grippers", False, None),
                 "--gravity": ("gravity", None, None), "--floating-base": ("floating_base", None, ("error", "fix"))}


def _subparsers():
    import argparse

    from hybridctl.cli import build_parser

    action = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return action.choices


def test_every_command_that_takes_a_robot_has_the_same_model_options():
    """Defect 3: a walk over the parsers. Every command with --robot has --urdf and the same model options,
    with the same names, defaults and choices; --robot and --urdf exclude each other; replay's --robot and
    --urdf name a saved result's robot (not a model to build), so it is the one command left out."""
    parsers = _subparsers()
    with_robot = {name for name, p in parsers.items() if any("--robot" in a.option_strings for a in p._actions)}
    assert with_robot - {"replay"} == set(ROBOT_COMMANDS)
    for name, actual in ROBOT_COMMANDS.items():
        p = parsers[name]
        options = {s: a for a in p._actions for s in a.option_strings}
        for flag, (dest, default, choices) in MODEL_OPTIONS.items():
            assert flag in options, f"{name} lacks {flag}"
            a = options[flag]
            assert (a.dest, a.default, tuple(a.choices) if a.choices else None) == (dest, default, choices), \
                f"{name} {flag}"
        assert ("--actual" in options) == actual, name
        assert "--lock-joints" not in options, name
        group = next(g for g in p._mutually_exclusive_groups if options["--robot"] in g._group_actions)
        assert options["--urdf"] in group._group_actions and group.required, name


def test_check_takes_a_floating_base_robot_with_the_run_flag(tmp_path, capsys):
    """Defect 3: no floating-base robot could be checked; `check --floating-base fix` does it, as run does."""
    pytest.importorskip("mujoco")
    path = tmp_path / "arm.urdf"
    path.write_text(_FLOATING)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModelWarning)
        code, out, err = _cli(["check", "--urdf", str(path), "--floating-base", "fix", "--samples", "2",
                               "--duration", "0.05"], capsys)
    assert code == 0, err
    assert "closed_loop" in out


def test_certify_takes_a_urdf(write, capsys):
    """Defect 3: certify took no URDF; it takes --urdf and the model options like run."""
    path = write(_arm(flange=_inertial("0.1", "0.0001", "0 0 0")))
    code, out, err = _cli(["certify", "--urdf", path, "--states", "3", "--horizon", "0.5"], capsys)
    assert code in (0, 1), err
    assert "vendor" in out


def test_sweep_takes_a_urdf_and_resumes_it(write, tmp_path, capsys):
    """Defect 3: a campaign took a preset or an example-robot-data name only ("a campaign takes a preset ...");
    it takes --urdf with the model options, its workers get the URDF's generic preset, and its resume command
    names the same model."""
    from hybridctl.studies.campaign import resume_command

    path = write(_arm(flange=_inertial("0.1", "0.0001", "0 0 0"), j2_extra='<mimic joint="j1" multiplier="1"/>'))
    out = tmp_path / "camp"
    argv = ["sweep", "--urdf", path, "--lock", "j2", "--gravity", "9.0", "--controllers", "ctc", "--samples", "2",
            "--duration", "0.05", "--workers", "1", "--out", str(out)]
    code, _, err = _cli(argv, capsys)
    assert code == 0, err
    recs = [json.loads(line) for line in (out / "samples.jsonl").read_text().splitlines()]
    assert len(recs) == 2 and all(r["status"] == "ok" for r in recs), recs
    cfg = json.loads((out / "campaign.json").read_text())["config"]
    command = resume_command(cfg, out)
    assert f"--urdf {path}" in command and "--lock j2" in command and "--gravity 9.0" in command
    code, _, err = _cli(command.split()[1:], capsys)  # the resume command is accepted as the same campaign
    assert code == 0, err


# -- defect 2: a numerically zero inertia is a point mass ------------------------------------------------------
_ROUNDOFF = ('<inertial><origin xyz="0.02 -0.11 0"/><mass value="1.33687"/>'
             '<inertia ixx="0" ixy="0" ixz="2.40741e-35" iyy="0" iyz="0" izz="0"/></inertial>')


def test_a_point_mass_with_export_round_off_loads_and_perturbs(write, tmp_path):
    """Defect 2: icub's head (principal moments ±2.4e-35 kg·m²) failed the PSD test, whose tolerance was relative to
    that scale; the floor is physical (1e-9 kg·m² per kg), so it loads, perturbs and runs on MuJoCo."""
    path = write(_arm(flange=_ROUNDOFF))
    robot = hc.load_model(path, load_geometry=False)
    actual = hc.perturb(robot, mass_spread=0.2, seed=1, load_geometry=False)
    assert actual.nv == 2
    pytest.importorskip("mujoco")
    assert hc.MujocoPlant(actual).mjmodel.nv == 2


def test_a_negative_inertia_above_the_floor_is_still_refused(write):
    bad = _inertial("1.0", "0.01").replace('iyy="0.01"', 'iyy="-1e-6"')
    with pytest.raises(hc.InertiaError, match="not positive semidefinite"):
        hc.load_model(write(_arm(flange=bad)), load_geometry=False)


# -- defect 11: ur3 is a UR3 ----------------------------------------------------------------------------------
def test_ur3_is_the_ur3():
    """Defect 11: example-robot-data maps "ur3" to ur5_robot.urdf; hybridctl loads the UR3's own file (shipped in
    the same package), whose moving links weigh 8.63 kg (the UR5's 17.0 kg)."""
    robot = hc.load_model("ur3", load_geometry=False)
    assert robot.urdf_path.name == "ur3_robot.urdf"
    moving = sum(robot.model.inertias[j].mass for j in range(1, robot.model.njoints))
    assert moving == pytest.approx(3.42 + 1.26 + 0.8 + 0.8 + 0.35 + 2.0, abs=1e-9)
    assert robot.nv == 6


# -- defect 6: a way past a vendor's invalid inertia, and what hybridctl accepts MuJoCo accepts ----------------
def _moments(c: float) -> str:
    return (f'<inertial><origin xyz="0.1 0 0"/><mass value="0.5"/>'
            f'<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="{c!r}"/></inertial>')


_OVER_13 = _moments(0.02 / (1 - 0.135))  # λ3 exceeds λ1 + λ2 by 13.5 % of λ3
_OVER_079 = _moments(0.02 / (1 - 0.0079))  # by 0.79 %


def _mass_matrices(robot, plant, q):
    import mujoco

    plant._to_mujoco(q, np.zeros(robot.nv))
    mujoco.mj_forward(plant.mjmodel, plant.mjdata)
    M = np.zeros((robot.nv, robot.nv))
    mujoco.mj_fullM(plant.mjmodel, plant.mjdata, M)
    return robot.mass_matrix(q), M


def test_an_invalid_inertia_is_refused_naming_the_option_and_fixed_with_it(write, tmp_path, capsys):
    """Defect 6: a link 13.5 % over the triangle inequality is refused, the refusal names fix_inertia=True (Python)
    or --fix-inertia (the command line); with it, the link gets the nearest consistent inertia, each change is said,
    and both plants simulate that same corrected arm."""
    pytest.importorskip("mujoco")
    path = write(_arm(flange=_OVER_13))
    with pytest.raises(hc.InertiaError, match=r"link 'flange'.*13\.50%.*fix_inertia=True"):
        hc.load_model(path, load_geometry=False)
    with pytest.warns(ModelWarning, match=r"link 'flange'.*nearest consistent inertia.*principal moments"):
        robot = hc.load_model(path, load_geometry=False, fix_inertia=True)
    assert robot.urdf_path != hc.models.resolve_source(path).urdf  # the corrected arm is a file both plants read
    lam = np.linalg.eigvalsh(robot.model.inertias[2].inertia)
    assert lam[2] <= lam[0] + lam[1] + 1e-12 and hc.models.triangle_violation(robot.model.inertias[2].inertia) == 0
    plant = hc.MujocoPlant(robot)
    for q in (np.array([0.3, -0.4]), np.array([1.0, 2.0])):
        M_pin, M_mj = _mass_matrices(robot, plant, q)
        np.testing.assert_allclose(M_mj, M_pin, rtol=1e-10, atol=1e-14)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModelWarning)
        code, _, err = _cli(["run", "--urdf", path, "--duration", "0.01"], capsys)
        assert code == 2 and "--fix-inertia" in err and not PYTHON_SYNTAX.search(err), err
        code, _, err = _cli(["run", "--urdf", path, "--duration", "0.01", "--fix-inertia", "--plant", "mujoco"],
                            capsys)
    assert code == 0, err


def test_what_hybridctl_accepts_mujoco_accepts(write):
    """Defect 6: a 0.79 % violation loads with a warning; MuJoCo refused it. Now both get the nearest consistent
    inertia (the warning says so) and agree on M."""
    pytest.importorskip("mujoco")
    with pytest.warns(ModelWarning, match=r"link 'flange'.*0\.790%"):
        robot = hc.load_model(write(_arm(flange=_OVER_079)), load_geometry=False)
    plant = hc.MujocoPlant(robot)
    M_pin, M_mj = _mass_matrices(robot, plant, np.array([0.3, -0.4]))
    np.testing.assert_allclose(M_mj, M_pin, rtol=1e-10, atol=1e-14)


def test_mujocos_triangle_refusal_is_not_called_a_zero_mass(write, tmp_path):
    """Defect 6: MuJoCo's "inertia must satisfy A + B >= C" was hinted as a near-zero mass (the hint tested
    "inertia must" before "triangle")."""
    import dataclasses

    pytest.importorskip("mujoco")
    good = hc.load_model(write(_arm(flange=_inertial("0.1", "0.0001", "0 0 0"))), load_geometry=False)
    bad = tmp_path / "bad.urdf"
    bad.write_text(_arm(flange=_OVER_13))
    with pytest.raises(hc.URDFError) as info:
        hc.MujocoPlant(dataclasses.replace(good, urdf_path=bad))
    assert "triangle" in str(info.value) and "zero mass" not in str(info.value)


# -- defect 5: a mimic-coupled gripper runs on the first try ----------------------------------------------------
def test_a_mimic_coupled_gripper_is_locked_by_default_with_one_line(capsys):
    """Defect 5: hc.load_model("panda") (README's tour) and a vendor Panda URDF with its mimic fingers were refused
    until the user found --lock-grippers; the coupled joints are locked by default, one warning says so, and
    mimic="error" (--mimic error) refuses instead."""
    with pytest.warns(ModelWarning, match=r"mimic-coupled joints \['panda_finger_joint1', 'panda_finger_joint2'\]"):
        panda = hc.load_model("panda", load_geometry=False)
    assert panda.nv == 7 and set(panda.locked_joints) == {"panda_finger_joint1", "panda_finger_joint2"}
    with pytest.raises(hc.UnsupportedJointError, match="mimics 'panda_finger_joint1'.*mimic='error'"):
        hc.load_model("panda", load_geometry=False, mimic="error")
    urdf = str(panda.urdf_path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModelWarning)
        code, out, err = _cli(["run", "--urdf", urdf, "--duration", "0.02", "--controller", "ctc"], capsys)
        assert code == 0, err
        code, _, err = _cli(["run", "--urdf", urdf, "--duration", "0.02", "--mimic", "error"], capsys)
    assert code == 2 and "mimics" in err and not PYTHON_SYNTAX.search(err), err
