"""Models: the bundled two-link URDF against the paper's formulas; loading and bad input."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from conftest import G, lagrange_Cv, paper_G, paper_M

import hybridctl as hc


def _M(model, q):
    d = model.createData()
    M = pin.crba(model, d, q)
    return np.triu(M) + np.triu(M, 1).T


def test_two_link_matches_paper_M_G(two_link, rng):
    """M(q) and G(q) of urdf/two_link.urdf equal the paper's Sect. 4 formulas to 1e-9 for random q."""
    m = two_link.model
    d = m.createData()
    for _ in range(200):
        q = rng.uniform(-2 * np.pi, 2 * np.pi, 2)
        np.testing.assert_allclose(_M(m, q), paper_M(q, 4, 4, 1, 1), atol=1e-9, rtol=0)
        np.testing.assert_allclose(pin.computeGeneralizedGravity(m, d, q), paper_G(q, 4, 4, 1, 1), atol=1e-9)


def test_two_link_coriolis_is_lagrangian(two_link, rng):
    """C(q, v) v = rnea(q, v, 0) − rnea(q, 0, 0) equals the correct Lagrangian vector (not the printed C)."""
    m = two_link.model
    d = m.createData()
    for _ in range(100):
        q, v = rng.uniform(-3, 3, 2), rng.uniform(-5, 5, 2)
        cv = pin.rnea(m, d, q, v, np.zeros(2)) - pin.rnea(m, d, q, np.zeros(2), np.zeros(2))
        np.testing.assert_allclose(cv, lagrange_Cv(q, v, 4, 1, 1), atol=1e-9)


def test_printed_coriolis_matrix_is_wrong(two_link):
    """The paper's printed C(q, q̇) does not give the Coriolis vector.

    A typo (docs/design.md#21-coriolis-matrix-typo)."""
    q, v = np.array([0.3, 0.9]), np.array([1.0, -2.0])
    m2, l1, l2 = 4, 1, 1
    s2 = np.sin(q[1])
    C_printed = np.array([[-2 * m2 * l1 * l2 * s2 * v[1], m2 * l1 * l2 * s2 * v[1]], [m2 * l1 * l2 * s2 * v[1], 0]])
    assert np.linalg.norm(C_printed @ v - lagrange_Cv(q, v, m2, l1, l2)) > 1.0


def test_gravity_setting():
    """gravity= sets the magnitude along −z; the default for URDF paths is Pinocchio's 9.81."""
    a = hc.load_model("urdf/two_link.urdf", load_geometry=False)
    b = hc.load_model("urdf/two_link.urdf", gravity=9.8, load_geometry=False)
    c = hc.load_model("two_link", load_geometry=False)
    assert np.isclose(a.gravity[2], -9.81)
    assert np.allclose(b.gravity, [0, 0, -G]) and np.allclose(c.gravity, [0, 0, -G])
    d = hc.load_model("two_link", gravity=[0, 0, 0], load_geometry=False)
    assert np.allclose(pin.computeGeneralizedGravity(d.model, d.create_data(), np.zeros(2)), 0)


def test_model_object_carries_everything(two_link):
    """The model object carries the Pinocchio model, a data factory, the URDF path and geometry."""
    assert isinstance(two_link.model, pin.Model)
    assert isinstance(two_link.create_data(), pin.Data)
    assert two_link.urdf_path.is_file() and two_link.urdf_path.suffix == ".urdf"
    assert two_link.visual_model is not None and two_link.visual_model.ngeoms >= 4
    assert two_link.joint_names == ["joint1", "joint2"]


def test_example_robot_data_and_locking():
    """An example-robot-data name loads; locking the Panda's fingers leaves its 7 arm joints."""
    panda = hc.load_model("panda", lock_joints=["panda_finger_joint1", "panda_finger_joint2"], load_geometry=False)
    assert panda.nv == 7 and "panda_finger_joint1" not in panda.joint_names
    assert panda.locked_joints == ("panda_finger_joint1", "panda_finger_joint2")
    kinova = hc.load_model("kinova", load_geometry=False)
    assert (kinova.nq, kinova.nv) == (9, 6) and kinova.has_continuous_joints()


def test_missing_path_names_it(tmp_path):
    """A URDF path that does not exist raises ModelNotFoundError naming the path (also a FileNotFoundError)."""
    p = tmp_path / "nope.urdf"
    with pytest.raises(hc.ModelNotFoundError, match="nope.urdf"):
        hc.load_model(p)
    with pytest.raises(FileNotFoundError):
        hc.load_model(str(p))


def test_unknown_name_lists_valid():
    """An unknown robot name raises an error listing the valid names."""
    with pytest.raises(hc.ModelNotFoundError, match=r"ur5.*") as exc:
        hc.load_model("ur55")
    assert "panda" in str(exc.value) and "two_link" in str(exc.value)


def test_malformed_urdf(tmp_path):
    """A malformed URDF raises URDFError (a ValueError) naming the file."""
    p = tmp_path / "bad.urdf"
    p.write_text("<robot name='x'><link name='a'><joint></robot")
    with pytest.raises(hc.URDFError, match="bad.urdf"):
        hc.load_model(p)
    with pytest.raises(ValueError):
        hc.load_model(p)


def test_lock_unknown_joint():
    """Locking a joint that does not exist names it and lists the joints."""
    with pytest.raises(hc.ModelNotFoundError, match="no_such_joint"):
        hc.load_model("two_link", lock_joints=["no_such_joint"])


def test_bad_gravity():
    """A gravity of the wrong shape raises ShapeError."""
    with pytest.raises(hc.ShapeError, match="gravity"):
        hc.load_model("two_link", gravity=[0, 9.8])
