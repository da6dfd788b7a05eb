"""Unmodelled joint dynamics (damping, armature, Coulomb friction) in the actual plant only."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import hybridctl as hc
from hybridctl import experiment as ex
from hybridctl.plants import parse_unmodelled, unmodelled_spec
from hybridctl.plants.unmodelled import smooth_friction
from hybridctl.robots import unmodelled_defaults, unmodelled_source


def test_aba_accounts_for_armature():
    """Pinocchio's aba uses model.armature: it equals solve(crba(rigid) + diag(armature), tau - nle)."""
    robot = hc.presets["panda"].nominal()
    m = pin.Model(robot.model)
    m.armature = np.linspace(0.05, 0.3, m.nv)
    rigid = robot.model
    d, d0 = m.createData(), rigid.createData()
    rng = np.random.default_rng(1)
    for _ in range(5):
        q = pin.randomConfiguration(rigid)
        v, tau = rng.normal(size=m.nv), rng.normal(size=m.nv)
        M0 = pin.crba(rigid, d0, q)
        M0 = np.triu(M0) + np.triu(M0, 1).T
        expected = np.linalg.solve(M0 + np.diag(m.armature), tau - pin.nonLinearEffects(rigid, d0, q, v))
        np.testing.assert_allclose(pin.aba(m, d, q, v, tau), expected, rtol=1e-10, atol=1e-10)
        assert np.abs(pin.aba(rigid, d0, q, v, tau) - expected).max() > 1e-3  # armature matters here


def test_nominal_never_sees_them():
    nominal = hc.presets["ur5"].nominal()
    before = np.array(nominal.model.armature)
    plant = hc.PinocchioPlant(nominal, unmodelled={"armature": 0.2, "damping": 1.0, "friction": 2.0})
    np.testing.assert_array_equal(nominal.model.armature, before)
    np.testing.assert_allclose(plant.model.armature, before + 0.2)
    assert plant.robot is nominal and plant.model is not nominal.model


def test_zero_spec_is_bit_identical_to_none():
    p = hc.presets["two_link"]
    nom, act = p.nominal(), ex.preset_actual(p)
    ref, (q0, v0) = ex.preset_reference(p, nom), ex.preset_initial_state(p, nom)
    runs = [hc.simulate(hc.PinocchioPlant(act, unmodelled=u), hc.ComputedTorque(nom), ref, 0.3, q0=q0, v0=v0,
                        progress=False) for u in (None, {"damping": 0.0, "friction": [0.0, 0.0]})]
    np.testing.assert_array_equal(runs[0].q, runs[1].q)


def _energy(robot, arm, q, v):
    m, d = robot.model, robot.create_data()
    M = pin.crba(m, d, q)
    M = np.triu(M) + np.triu(M, 1).T + np.diag(arm)
    return 0.5 * v @ M @ v + pin.computePotentialEnergy(m, d, q)


def test_energy_balance_with_damping_and_friction():
    """Free motion (tau = 0): E(T) - E(0) = -∫ (b v² + F v tanh(v / v_s)) dt, E with the armature's kinetic energy."""
    robot = hc.presets["two_link"].nominal()
    b, arm, F, vs = np.array([0.8, 0.3]), np.array([0.02, 0.05]), np.array([1.5, 0.7]), 0.01
    plant = hc.PinocchioPlant(robot, substeps=4, friction_velocity=vs,
                              unmodelled={"damping": b, "armature": arm, "friction": F})
    plant.reset(np.array([0.3, -0.2]), np.array([1.0, -2.0]))
    E0 = _energy(robot, arm, plant.q, plant.v)
    dt, work, power = 1e-3, 0.0, lambda v: float(np.sum(b * v * v + F * v * np.tanh(v / vs)))
    p_prev = power(plant.v)
    for k in range(1000):
        plant.step(np.zeros(2), k * dt, dt)
        p_now = power(plant.v)
        work += 0.5 * dt * (p_prev + p_now)  # trapezoid
        p_prev = p_now
    E1 = _energy(robot, arm, plant.q, plant.v)
    assert work > 1.0  # the dissipation is substantial
    assert abs((E1 - E0) + work) < 2e-3 * work


@pytest.mark.parametrize("name", ["two_link", "panda"])
def test_friction_changes_the_result_and_the_gap_is_reported(name, record_property, capsys):
    """Coulomb friction moves q on both plants by far more than the plants differ; the gap between
    MuJoCo's frictionloss and the smooth tanh law is measured and reported; so is the hybrid's L2."""
    pytest.importorskip("mujoco")
    p = hc.presets[name]
    nom, act = p.nominal(), ex.preset_actual(p)
    ref, (q0, v0) = ex.preset_reference(p, nom), ex.preset_initial_state(p, nom)
    um = unmodelled_defaults(name)
    out = {}
    for cname in ("ctc", "hybrid"):
        kw = dict(q0=q0, v0=v0, progress=False)
        rigid = hc.simulate(hc.MujocoPlant(act), ex.preset_controller(p, cname, nom), ref, 1.0, **kw)
        mj = hc.simulate(hc.MujocoPlant(act, unmodelled=um), ex.preset_controller(p, cname, nom), ref, 1.0, **kw)
        pn = hc.simulate(hc.PinocchioPlant(act, substeps=10, unmodelled=um), ex.preset_controller(p, cname, nom),
                         ref, 1.0,
                         **kw)
        effect = np.abs(mj.q - rigid.q).max()
        gap = np.abs(mj.q - pn.q).max()
        out[cname] = (effect, gap, np.sqrt(np.mean(mj.e ** 2, axis=0)))
        # the hybrid compensates part of the friction (two_link, 1 s: 9.2e-4 rad with the period-limited
        # defaults, CTC 1.1e-2): its floor is lower, the models' gap below stays 4000x smaller
        floor = 5e-4 if cname == "hybrid" else 1e-3
        assert effect > floor, f"{name}/{cname}: friction moved q by only {effect:.2e} rad"
        assert gap < 0.2 * effect, f"{name}/{cname}: the two friction models differ by {gap:.2e} rad"
        # no lower bound: the models differ mostly at velocity reversals (two_link CTC, 1 s: none, 4e-7 rad)
        record_property(f"{cname}_friction_gap_rad", gap)
    with capsys.disabled():
        for cname, (effect, gap, l2) in out.items():
            print(f"\n[{name}] {cname}: friction effect {effect:.3e} rad, MuJoCo vs tanh gap {gap:.3e} rad, "
                  f"L2 under friction {np.round(l2, 5).tolist()}")


def test_smooth_friction_law():
    v = np.array([-1.0, -0.03, 0.0, 0.005, 0.03, 1.0])
    F = np.full(6, 2.0)
    tf = smooth_friction(v, F, 0.01)
    assert np.all(np.abs(tf) <= 2.0) and tf[2] == 0.0
    assert np.all(np.sign(tf[v != 0]) == -np.sign(v[v != 0]))  # opposes motion
    big = np.abs(v) >= 0.03
    assert np.all(np.abs(np.abs(tf[big]) - 2.0) <= 2.0 * (1 - np.tanh(3.0)) + 1e-15)


# -- the spec and its parser ---------------------------------------------------------------------------
NAMES = ["j1", "j2", "j3"]


def test_spec_scalars_and_per_joint():
    um = unmodelled_spec({"damping": 0.5, "friction": [1.0, 2.0, 3.0]}, NAMES)
    np.testing.assert_array_equal(um.damping, [0.5] * 3)
    np.testing.assert_array_equal(um.armature, [0.0] * 3)
    np.testing.assert_array_equal(um.friction, [1.0, 2.0, 3.0])
    assert unmodelled_spec(None, NAMES) is None and unmodelled_spec({}, NAMES) is None


def test_spec_errors():
    with pytest.raises(hc.ParameterError, match=r"'friction' must be finite and >= 0.*-1.0 for joint 'j2'"):
        unmodelled_spec({"friction": [1.0, -1.0, 0.0]}, NAMES)
    with pytest.raises(hc.UnknownKeywordError, match=r"\['stiction'\].*\['armature', 'damping', 'friction', 'urdf'\]"):
        unmodelled_spec({"stiction": 1.0}, NAMES)
    with pytest.raises(hc.ShapeError, match=r"'damping' has shape \(2,\), expected a scalar or \(3,\)"):
        unmodelled_spec({"damping": [1.0, 2.0]}, NAMES)
    with pytest.raises(hc.ParameterError, match="must be finite"):
        unmodelled_spec({"armature": float("nan")}, NAMES)
    with pytest.raises(hc.ParameterError, match="must be a dict"):
        unmodelled_spec(3.0, NAMES)
    with pytest.raises(hc.ParameterError, match="friction"):
        hc.PinocchioPlant(hc.presets["two_link"].nominal(), unmodelled={"friction": -0.1})


def test_parse_cli_form():
    assert parse_unmodelled("damping=0.5,armature=0.01,friction=1.0") == \
        {"damping": 0.5, "armature": 0.01, "friction": 1.0}
    assert parse_unmodelled("friction=0.1:0.2:0.3") == {"friction": [0.1, 0.2, 0.3]}
    assert parse_unmodelled("") == {}
    um = unmodelled_spec("damping=0.5, friction=0.1:0.2:0.3", NAMES)  # text accepted directly
    np.testing.assert_array_equal(um.friction, [0.1, 0.2, 0.3])
    with pytest.raises(hc.ParameterError, match="is not KEY=VALUE"):
        parse_unmodelled("damping")
    with pytest.raises(hc.ParameterError, match="is not a number"):
        parse_unmodelled("damping=lots")
    with pytest.raises(hc.ParameterError, match="given twice"):
        parse_unmodelled("damping=1,damping=2")
    with pytest.raises(hc.UnknownKeywordError, match="viscosity"):
        parse_unmodelled("viscosity=1")


@pytest.mark.parametrize("name", list(hc.presets))
def test_defaults_for_every_preset(name):
    d = unmodelled_defaults(name)
    robot = hc.presets[name].nominal()
    um = unmodelled_spec(d, robot.dof_names)  # valid for its robot
    assert um.any and np.all(um.friction > 0) and np.all(um.armature > 0)
    assert unmodelled_source(name)
    if name == "panda":  # Gaz et al. 2019: F_c = phi1 / 2
        np.testing.assert_allclose(um.friction, np.array([0.54615, 0.87224, 0.64068, 1.2794, 0.83904, 0.30301,
                                                          0.56489]) / 2)
        assert "Gaz" in unmodelled_source(name)
    elif name != "two_link":  # scaled from the effort limits, which they are below
        assert np.all(um.friction < 0.05 * robot.effort_limit)


def test_describe_records_them():
    robot = hc.presets["two_link"].nominal()
    desc = hc.PinocchioPlant(robot, unmodelled={"friction": 1.0}).describe()
    assert desc["unmodelled"]["friction"] == [1.0, 1.0] and "tanh" in desc["friction_model"]
    assert "unmodelled" not in hc.PinocchioPlant(robot).describe()


# -- wiring: scenarios, experiments and the command line ---------------------------------------------
def test_every_preset_has_an_unmodelled_scenario():
    import hybridctl.studies.scenarios as sc

    for name in hc.presets:
        scen = sc.get("unmodelled", name)
        assert scen.unmodelled is not None and scen.notes, name
        assert len(scen.unmodelled["friction"]) == hc.presets[name].nominal().nv


def test_experiment_plant_options_reach_the_plant():
    exp = hc.Experiment.from_preset(hc.presets["two_link"], unmodelled={"damping": 0.5}, substeps=2)
    plant = exp.make_plant()
    assert isinstance(plant, hc.PinocchioPlant) and plant.substeps == 2
    assert plant.describe()["unmodelled"]["damping"] == [0.5, 0.5]
    rigid = hc.Experiment.from_preset(hc.presets["two_link"])
    a, b = (e.run(e.controller("ctc"), T=0.2) for e in (exp, rigid))
    assert not np.allclose(a.q, b.q)  # the damping acts on the plant ...
    assert a.meta["controller"] == b.meta["controller"]  # ... and the controller never sees it


def test_cli_run_with_mujoco_and_unmodelled(tmp_path):
    from hybridctl.cli import main

    out = tmp_path / "run"
    assert main(["run", "--robot", "two_link", "--controller", "ctc", "--duration", "0.1", "--plant", "mujoco",
                 "--unmodelled", "damping=0.5,friction=0.2", "--out", str(out)]) == 0
    r = hc.SimResult.load(out / "run.npz")
    assert r.meta["plant"]["plant"] == "mujoco" and r.meta["plant"]["unmodelled"]["friction"] == [0.2, 0.2]


def test_cli_unknown_unmodelled_key_is_a_one_line_error(capsys):
    from hybridctl.cli import main

    assert main(["run", "--robot", "two_link", "--duration", "0.1", "--unmodelled", "dampin=0.5"]) == 2
    assert "unrecognized keywords ['dampin']" in capsys.readouterr().err


def test_sweep_over_the_unmodelled_scenario(tmp_path):
    from hybridctl.studies.campaign import sweep

    summary = sweep(tmp_path / "s", robot="two_link", scenario="unmodelled", controllers=("ctc",), samples=2,
                    duration=0.2, workers=1, log=lambda *a: None)
    stats = summary["controllers"]["ctc"]
    assert stats["runs"] == 2 and stats["error_fraction"] == 0 and summary["complete"]
