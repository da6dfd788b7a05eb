"""Shared fixtures: models are loaded once per session (loading is the slow part)."""

from __future__ import annotations

import numpy as np
import pytest

import hybridctl as hc

PAPER_M = 4.0  # [kg] nominal point masses (Sect. 4.2)
PAPER_L = 1.0  # [m] nominal link lengths
G = 9.8  # [m/s²] the paper's gravity


def paper_M(q, m1, m2, l1, l2):
    """The paper's closed-form inertia matrix (Sect. 4)."""
    c2 = np.cos(q[1])
    m12 = m2 * l2**2 + m2 * l1 * l2 * c2
    return np.array([[m1 * l1**2 + m2 * (l1**2 + l2**2 + 2 * l1 * l2 * c2), m12], [m12, m2 * l2**2]])


def paper_G(q, m1, m2, l1, l2, g=G):
    """The paper's closed-form gravity vector (Sect. 4)."""
    c1, c12 = np.cos(q[0]), np.cos(q[0] + q[1])
    return np.array([m2 * l2 * g * c12 + (m1 + m2) * l1 * g * c1, m2 * l2 * g * c12])


def lagrange_Cv(q, v, m2, l1, l2):
    """Correct Coriolis/centrifugal vector C(q, q̇) q̇ of the point-mass two-link arm (Lagrange)."""
    h = m2 * l1 * l2 * np.sin(q[1])
    return np.array([-h * (2 * v[0] * v[1] + v[1] ** 2), h * v[0] ** 2])


@pytest.fixture(scope="session")
def two_link():
    return hc.load_model("two_link")


@pytest.fixture(scope="session")
def ur5():
    return hc.load_model("ur5", load_geometry=False)


@pytest.fixture(scope="session")
def rng():
    return np.random.default_rng(12345)


@pytest.fixture
def write(tmp_path):
    """A URDF text written to a file of the test's own folder; its path."""
    def _write(text, name="vendor.urdf"):
        p = tmp_path / name
        p.write_text(text)
        return str(p)

    return _write
