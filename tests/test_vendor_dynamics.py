"""A vendor's URDF on the first try (issue 23), continued: the file's own joint dynamics (defect 7), converged
Coulomb friction (defect 8), weak joints (defect 9), a campaign of a URDF rerun, and the cross-check's tolerance.

Each test names the defect of issue 23 it covers.
"""

from __future__ import annotations

import json
import re
import warnings

import numpy as np
import pytest

import hybridctl as hc
from hybridctl.errors import ModelWarning

_LIMIT = '<limit lower="-3" upper="3" effort="50" velocity="3"/>'


def _inertial(mass, i, xyz="0.1 0 0"):
    return (f'<inertial><origin xyz="{xyz}"/><mass value="{mass}"/>'
            f'<inertia ixx="{i}" ixy="0" ixz="0" iyy="{i}" iyz="0" izz="{i}"/></inertial>')


def _arm(d1: str = '<dynamics damping="0.4" friction="0.3"/>', d2: str = '<dynamics damping="0.2"/>') -> str:
    """A two-joint arm whose joints carry the ``<dynamics>`` elements ``d1`` and ``d2``."""
    return f"""<?xml version="1.0"?>
<robot name="vendor">
  <link name="base"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><origin xyz="0 0 0.1"/>
    <axis xyz="0 0 1"/>{_LIMIT}{d1}</joint>
  <link name="l1">{_inertial("1.0", "0.01")}</link>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0.2 0 0"/>
    <axis xyz="0 1 0"/>{_LIMIT}{d2}</joint>
  <link name="l2">{_inertial("0.5", "0.005")}</link>
</robot>
"""



def _cli(argv, capsys):
    from hybridctl.cli import main

    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    return code, *capsys.readouterr()


def _load(path, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModelWarning)
        return hc.load_model(path, load_geometry=False, **kw)


# -- defect 7: the URDF's own joint dynamics ----------------------------------------------------------------
def test_urdf_joint_dynamics_are_said_at_load_in_one_line(write):
    """Defect 7: a file's <dynamics damping friction> were dropped without a word."""
    path = write(_arm())
    with pytest.warns(ModelWarning) as caught:
        hc.load_model(path, load_geometry=False)
    notes = [str(w.message) for w in caught if "joint dynamics" in str(w.message)]
    assert len(notes) == 1, [str(w.message) for w in caught]
    assert "\n" not in notes[0] and "unmodelled='urdf'" in notes[0] and "'j1'" in notes[0], notes[0]


def test_a_file_without_joint_dynamics_says_nothing_of_them(write):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        hc.load_model(write(_arm(d1='<dynamics damping="0" friction="0"/>', d2="")), load_geometry=False)


def test_unmodelled_urdf_takes_the_files_values_per_joint_and_explicit_values_win(write):
    """Defect 7: ``unmodelled="urdf"`` gives the plant the file's damping (viscous) and friction (Coulomb) by joint
    name; explicit values win over the file's; a locked joint's are not the arm's."""
    robot = _load(write(_arm()))
    um = hc.PinocchioPlant(robot, unmodelled="urdf").unmodelled
    np.testing.assert_array_equal(um.damping, [0.4, 0.2])
    np.testing.assert_array_equal(um.friction, [0.3, 0.0])
    np.testing.assert_array_equal(um.armature, [0.0, 0.0])
    um = hc.PinocchioPlant(robot, unmodelled={"urdf": True, "damping": 1.0, "armature": 0.01}).unmodelled
    np.testing.assert_array_equal(um.damping, [1.0, 1.0])
    np.testing.assert_array_equal(um.friction, [0.3, 0.0])
    np.testing.assert_array_equal(um.armature, [0.01, 0.01])
    um = hc.PinocchioPlant(robot, unmodelled="urdf,friction=0.1:0.2").unmodelled
    np.testing.assert_array_equal(um.damping, [0.4, 0.2])
    np.testing.assert_array_equal(um.friction, [0.1, 0.2])
    locked = _load(write(_arm(), "locked.urdf"), lock_joints=["j1"])
    um = hc.PinocchioPlant(locked, unmodelled="urdf").unmodelled
    np.testing.assert_array_equal(um.damping, [0.2])
    np.testing.assert_array_equal(um.friction, [0.0])


def test_unmodelled_urdf_of_a_vendor_arm_matches_its_file_by_joint_name():
    """Defect 7 on a real file (z1: damping and friction on every joint), read independently of Pinocchio."""
    from lxml import etree

    robot = _load("z1")
    root = etree.parse(str(robot.urdf_path)).getroot()
    file = {j.get("name"): j.find("dynamics") for j in root.iterfind("joint")}
    um = hc.PinocchioPlant(robot, unmodelled="urdf").unmodelled
    for i, name in enumerate(robot.dof_names):
        assert um.damping[i] == float(file[name].get("damping")), name
        assert um.friction[i] == float(file[name].get("friction")), name
    assert um.friction.any()


def test_both_plants_simulate_the_files_joint_dynamics_the_same_way(write):
    """Defect 7: the MuJoCo plant takes the file's values as it takes explicit ones (damping, frictionloss)."""
    pytest.importorskip("mujoco")
    robot = _load(write(_arm()))
    plant = hc.MujocoPlant(robot, unmodelled="urdf")
    explicit = hc.MujocoPlant(robot, unmodelled={"damping": [0.4, 0.2], "friction": [0.3, 0.0]})
    np.testing.assert_array_equal(plant.mjmodel.dof_frictionloss, explicit.mjmodel.dof_frictionloss)
    np.testing.assert_array_equal(plant.mjmodel.dof_damping, explicit.mjmodel.dof_damping)
    np.testing.assert_array_equal(plant.mjmodel.dof_frictionloss, [0.3, 0.0])
    assert plant.describe()["unmodelled"] == hc.PinocchioPlant(robot, unmodelled="urdf").describe()["unmodelled"]


def test_cli_runs_the_files_joint_dynamics(write, tmp_path, capsys):
    """Defect 7 from the command line: --unmodelled urdf (with an explicit armature) reaches the plant, recorded."""
    path = write(_arm())
    out = tmp_path / "run"
    code, _, err = _cli(["run", "--urdf", path, "--controller", "ctc", "--duration", "0.05",
                         "--unmodelled", "urdf,armature=0.01", "--out", str(out)], capsys)
    assert code == 0, err
    assert err.count("joint dynamics") == 1 and "--unmodelled urdf" in err, err
    meta = hc.SimResult.load(out / "run.npz").meta
    assert meta["plant"]["unmodelled"] == {"damping": [0.4, 0.2], "armature": [0.01, 0.01], "friction": [0.3, 0.0]}


def test_cli_refuses_urdf_dynamics_twice(write, capsys):
    code, _, err = _cli(["run", "--urdf", write(_arm()), "--duration", "0.05", "--unmodelled", "urdf,urdf"], capsys)
    assert code == 2 and "urdf" in err and "Traceback" not in err, err


# -- defect 8: Coulomb friction converged at the default substeps --------------------------------------------
_FRICTION = "damping=0.5,friction=1.0"  # README's example: no armature, so the Panda's wrist (~7e-3 kg·m²) is stiff


def _panda_runs(plant_options, T=1.0):
    p = hc.presets["panda"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModelWarning)
        exp = hc.Experiment.from_preset(p, 0, unmodelled=_FRICTION, T=T)
    out = []
    for opts in plant_options:
        r = exp.run(exp.controller("ctc"), plant=exp.make_plant(**opts), progress=False)
        out.append(r)
    return out


def test_coulomb_friction_is_converged_at_the_default_substeps():
    """Defect 8: one RK4 step per period on the smooth friction of a light wrist chattered (h F / (v_s J) ~ 15, past
    RK4's stability bound); the plant now picks the substeps from that criterion and records them."""
    default, fine = _panda_runs([{}, {"substeps": 40}])
    c0, c1 = hc.metrics.chattering(default.tau, 1e-3), hc.metrics.chattering(fine.tau, 1e-3)
    np.testing.assert_allclose(c0, c1, rtol=0.03)
    np.testing.assert_allclose(default.summary()["L2"], fine.summary()["L2"], rtol=0.01)
    assert default.meta["substeps"] > 1 and default.meta["plant"]["substeps"] == default.meta["substeps"]
    assert "chosen" in default.meta["plant"]["substeps_rule"], default.meta["plant"]


def test_too_few_substeps_for_the_friction_are_refused_naming_the_number_needed():
    """Defect 8: substeps fixed by the user that leave the friction unconverged are refused, never run silently."""
    with pytest.raises(hc.ParameterError, match=r"substeps=1 .*substeps=\d+"):
        _panda_runs([{"substeps": 1}], T=0.01)


def test_cli_refuses_too_few_substeps_in_its_own_terms(capsys):
    code, _, err = _cli(["run", "--robot", "panda", "--controller", "ctc", "--duration", "0.01",
                         "--unmodelled", _FRICTION, "--substeps", "1"], capsys)
    assert code == 2 and "--substeps" in err and "substeps=" not in err, err
    assert len(err.strip().splitlines()[-1]) > 0 and "Traceback" not in err


def test_friction_too_stiff_for_any_sensible_substeps_is_refused_naming_the_joint(capsys):
    """Defect 8: tiago's own <dynamics> (friction 1 N·m on a wrist of ~1e-6 kg·m²) would need thousands of substeps;
    the refusal names the joint and the ways on (armature, a smaller --dt), and with an armature it runs."""
    code, _, err = _cli(["run", "--robot", "tiago_no_hand", "--controller", "ctc", "--duration", "0.01",
                         "--unmodelled", "urdf"], capsys)
    assert code == 2 and "'arm_7_joint'" in err and "armature=" in err and "--dt" in err, err
    code, _, err = _cli(["run", "--robot", "tiago_no_hand", "--controller", "ctc", "--duration", "0.01",
                         "--unmodelled", "urdf,armature=0.01"], capsys)
    assert code == 0, err


def test_without_unmodelled_dynamics_the_default_is_one_substep():
    from hybridctl.experiment import preset_reference

    robot = hc.presets["two_link"].nominal()
    r = hc.simulate(robot, hc.ComputedTorque(robot), preset_reference(hc.presets["two_link"], robot), 0.01,
                    progress=False)
    assert r.meta["substeps"] == 1


# -- defect 9: a weak joint is flagged ------------------------------------------------------------------------
def test_a_weak_joint_is_flagged_at_build_and_in_the_summary(tmp_path, capsys):
    """Defect 9: tiago_no_hand's last wrist joint has so little inertia that M0_jj·Kp_j is dwarfed by the model
    error it must reject (CTC's L2 there is ~2 rad, ~30x its next joint's): said at build and in summary.json."""
    out = tmp_path / "run"
    code, _, err = _cli(["run", "--robot", "tiago_no_hand", "--controller", "ctc", "--duration", "0.05",
                         "--out", str(out)], capsys)
    assert code == 0, err
    lines = [line for line in err.splitlines() if "weak" in line]
    assert len(lines) == 1 and "'arm_7_joint'" in lines[0], err
    weak = json.loads((out / "summary.json").read_text())["weak_joints"]
    assert [w["joint"] for w in weak] == ["arm_7_joint"], weak
    assert weak[0]["deflection"] > 1.0 and weak[0]["stiffness"] > 0 and weak[0]["torque_error"] > 0


def test_the_papers_arm_has_no_weak_joint(tmp_path, capsys):
    """Defect 9: the two-link paper case (masses x2, lengths x1.2) is not flagged: its joints' feedback stiffness
    holds the model error to a fraction of a radian."""
    from hybridctl.experiment import weak_joints

    exp = hc.Experiment.from_preset(hc.presets["two_link"], 0)
    found = weak_joints(exp, exp.controller("ctc"))
    assert found == [], found
    out = tmp_path / "run"
    code, _, err = _cli(["run", "--robot", "two_link", "--controller", "ctc", "--duration", "0.05",
                         "--out", str(out)], capsys)
    assert code == 0 and "weak" not in err, err
    assert json.loads((out / "summary.json").read_text())["weak_joints"] == []


# -- a campaign of a URDF: a record reruns alone ---------------------------------------------------------------
def test_a_record_of_a_urdf_campaign_reruns_alone(write, tmp_path, capsys):
    """A record of `sweep --urdf` could not be rerun (`rerun` and `Task.of` looked the robot up by the scenario's
    name, the URDF's stem); with the campaign's config they rebuild the same preset and give the same record."""
    from hybridctl.studies import scenarios as sc
    from hybridctl.studies.campaign import rerun
    from hybridctl.studies.tasks import Task, run_one

    path = write(_arm(d1="", d2=""))
    out = tmp_path / "camp"
    code, _, err = _cli(["sweep", "--urdf", path, "--gravity", "9.0", "--controllers", "ctc", "--samples", "2",
                         "--duration", "0.05", "--workers", "1", "--out", str(out)], capsys)
    assert code == 0, err
    line = [json.loads(x) for x in (out / "samples.jsonl").read_text().splitlines()][1]
    cfg = json.loads((out / "campaign.json").read_text())["config"]
    again = rerun(line, duration=0.05, robot=cfg)
    again.pop("wall_time"), line.pop("wall_time")
    assert again == line
    task = Task.of(line["scenario"], "ctc", line["params"], 0.05, robot=cfg)
    assert task.preset.gravity == 9.0 and isinstance(task.scenario, sc.Scenario)
    again = run_one(task)
    again.pop("wall_time")
    assert again == line
    with pytest.raises(hc.ModelNotFoundError, match=r"robot="):  # without it: what to pass, not a list of presets
        rerun(line, duration=0.05)


# -- the cross-check on an ill-conditioned arm ----------------------------------------------------------------
def _icub():
    return _load("icub", floating_base="fix", lock_joints=["neck_roll", "neck_yaw"])


def test_check_judges_forward_dynamics_by_its_backward_error_on_an_ill_conditioned_arm():
    """icub failed `check` on aba (1.04e-5 against 1e-6) though M agreed to 1.6e-9 and nle to 3e-10: the forward
    gap is M's (MuJoCo's 1e-10 kg·m² floor on icub's point-mass links) times cond(M) ~5e4. The aba row is the
    backward error of MuJoCo's q̈ in Pinocchio's equations, within tolerance; the forward gap and cond(M) are shown,
    and the M row names the links MuJoCo's floor raised."""
    pytest.importorskip("mujoco")
    from hybridctl.studies.check import cross_check

    report = cross_check(_icub(), T=0.1)
    rows = {r.quantity: r for r in report.rows}
    assert report.ok, report.table()
    assert "forward gap" in rows["aba"].detail and "cond(M)" in rows["aba"].detail, rows["aba"].detail
    forward = float(re.search(r"forward gap ([0-9.e+-]+)", rows["aba"].detail).group(1))
    assert forward > 1e-6  # the forward gap alone would have failed: the row is judged on what means something
    assert "r_hip_1" in rows["M"].detail and "boundinertia" in rows["M"].detail, rows["M"].detail


def test_check_aba_still_fails_a_model_that_differs():
    """The backward error still catches a model the engines read differently (a heavier link in Pinocchio only)."""
    pytest.importorskip("mujoco")
    import pinocchio as pin

    from hybridctl.studies.check import cross_check

    robot = hc.load_model("two_link")
    robot.model.inertias[2] = pin.Inertia(5.0, robot.model.inertias[2].lever, robot.model.inertias[2].inertia)
    rows = {r.quantity: r for r in cross_check(robot, samples=3, T=0.1).rows}
    assert not rows["aba"].ok and rows["aba"].gap > 1e-3, rows["aba"]


# -- the default mimic locking says when it locks an arm joint ------------------------------------------------
_MIMIC_ARM = f"""<?xml version="1.0"?>
<robot name="linkage">
  <link name="base"/>
  <joint name="shoulder" type="revolute"><parent link="base"/><child link="l1"/><origin xyz="0 0 0.1"/>
    <axis xyz="0 0 1"/>{_LIMIT}</joint>
  <link name="l1">{_inertial("1.0", "0.01")}</link>
  <joint name="elbow_passive" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0.2 0 0"/>
    <axis xyz="0 1 0"/>{_LIMIT}<mimic joint="shoulder" multiplier="-1"/></joint>
  <link name="l2">{_inertial("0.5", "0.005")}</link>
  <joint name="wrist" type="revolute"><parent link="l2"/><child link="l3"/><origin xyz="0.2 0 0"/>
    <axis xyz="0 1 0"/>{_LIMIT}</joint>
  <link name="l3">{_inertial("0.3", "0.003")}</link>
</robot>
"""


def test_mimic_locking_says_when_it_locks_joints_of_the_arm(write):
    """A <mimic> follower that is not a gripper's (a linkage's passive joint, with the arm beyond it) is locked with
    its leader by default; the one line says so: those are arm joints, not a gripper's."""
    with pytest.warns(ModelWarning) as caught:
        robot = hc.load_model(write(_MIMIC_ARM), load_geometry=False)
    assert robot.dof_names == ["wrist"]
    notes = [str(w.message) for w in caught if "mimic" in str(w.message)]
    assert len(notes) == 1 and "\n" not in notes[0], notes
    assert "not a gripper" in notes[0] and "'shoulder'" in notes[0] and "'wrist'" in notes[0], notes[0]


def test_mimic_locking_of_a_gripper_does_not_call_it_an_arm(write):
    with pytest.warns(ModelWarning) as caught:
        hc.load_model("panda", load_geometry=False)
    notes = [str(w.message) for w in caught if "mimic" in str(w.message)]
    assert len(notes) == 1 and "not a gripper" not in notes[0], notes


# -- icub: the refusal names every flag it needs -----------------------------------------------------------------
def test_a_floating_base_refusal_also_names_the_massless_joints_to_lock(capsys):
    """icub took two refusals to load (the floating base, then its massless neck joints): the first names both."""
    with pytest.raises(hc.UnsupportedJointError, match=r"floating_base='fix'.*lock_joints=\['neck_roll', 'neck_yaw'\]"):
        hc.load_model("icub", load_geometry=False)
    code, _, err = _cli(["check", "--robot", "icub"], capsys)
    assert code == 2 and "--floating-base fix" in err and "--lock neck_roll,neck_yaw" in err, err
    assert _icub().nv > 0  # and with those two it loads


def test_two_urdfs_of_one_name_in_one_process_get_their_own_actual_arms(tmp_path):
    """The per-process cache of perturbed arms was keyed by the preset's name: a second campaign of another
    `vendor.urdf` (or the same with other model options) in the same process got the first one's arm
    (ModelMismatchError: 'only in nominal: ['j2']')."""
    from hybridctl.robots import preset_for
    from hybridctl.studies import scenarios as sc
    from hybridctl.studies.tasks import Task, run_one

    (tmp_path / "a").mkdir(), (tmp_path / "b").mkdir()
    paths = [tmp_path / d / "vendor.urdf" for d in "ab"]
    for p in paths:
        p.write_text(_arm(d1="", d2=""))
    recs = []
    for path, lock in zip(paths, (["j2"], [])):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ModelWarning)
            preset = preset_for(str(path), lock_joints=lock)
        scen = sc.get("default", preset.name, preset=preset)
        recs.append(run_one(Task.of(scen, "ctc", scen.sample(0, 0), 0.02, robot=preset)))
    assert [r["status"] for r in recs] == ["ok", "ok"], recs
    assert [len(r["L2"]) for r in recs] == [1, 2]
