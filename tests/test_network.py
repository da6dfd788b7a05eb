"""Network (1)–(3) and the projection learning law (4), (19)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

import hybridctl as hc
from hybridctl.controllers.network import Network, ProjectionLaw, bipolar_sigmoid, projection


def test_bipolar_sigmoid_is_eq2():
    """φ(z) = (1 − e^{−z}) / (1 + e^{−z}) (Eq. 2), including large |z| without overflow."""
    z = np.linspace(-30, 30, 121)
    np.testing.assert_allclose(bipolar_sigmoid(z), (1 - np.exp(-z)) / (1 + np.exp(-z)), atol=1e-14)
    assert np.all(np.isfinite(bipolar_sigmoid(np.array([-1e4, 1e4]))))


def test_network_is_seeded_and_matches_hand_formula():
    """Same seed, same V and θ; hidden() = φ(V (x − c)/s + θ) by hand."""
    a = Network(8, 12, 2, seed=3, input_scale=np.arange(1, 9), input_center=0.5)
    b = Network(8, 12, 2, seed=3, input_scale=np.arange(1, 9), input_center=0.5)
    c = Network(8, 12, 2, seed=4)
    np.testing.assert_array_equal(a.V, b.V)
    assert not np.allclose(a.V, c.V)
    x = np.random.default_rng(0).normal(size=8)
    z = a.V @ ((x - 0.5) / np.arange(1, 9)) + a.theta
    np.testing.assert_allclose(a.hidden(x), (1 - np.exp(-z)) / (1 + np.exp(-z)), atol=1e-14)


@settings(max_examples=60, deadline=None)
@given(
    p=st.integers(1, 12),
    n=st.integers(1, 7),
    M_W=st.floats(0.1, 1e4),
    delta_frac=st.floats(0.01, 2.0),
    eta=st.floats(1e-3, 1e3),
    seed=st.integers(0, 2**31 - 1),
)
def test_projection_keeps_weights_bounded(p, n, M_W, delta_frac, eta, seed):
    """Along a long run of updates with adversarial E, ‖W‖²_F never exceeds M_W + δ."""
    delta = delta_frac * M_W
    rng = np.random.default_rng(seed)
    law = ProjectionLaw((p, n), eta, M_W, delta)
    bound = M_W + delta
    for _ in range(300):
        phi = rng.uniform(-1, 1, p)
        s = rng.normal(scale=10 ** rng.uniform(-3, 3), size=n)
        law.step(phi, s, 1e-3)
        assert np.vdot(law.W, law.W) <= bound * (1 + 1e-12)


@settings(max_examples=80, deadline=None)
@given(p=st.integers(1, 12), n=st.integers(1, 7), M_W=st.floats(0.1, 1e4), delta=st.floats(0.01, 1e3),
       radius_frac=st.floats(0.0, 0.999), seed=st.integers(0, 2**31 - 1))
def test_projection_is_identity_inside_ball(p, n, M_W, delta, radius_frac, seed):
    """Inside ‖W‖²_F ≤ M_W the law is exactly Ẇ = −η E (E = φ sᵀ)."""
    rng = np.random.default_rng(seed)
    W = rng.normal(size=(p, n))
    W *= np.sqrt(radius_frac * M_W) / max(np.linalg.norm(W), 1e-300)
    E = rng.normal(size=(p, n))
    np.testing.assert_array_equal(projection(W, E, M_W, delta), E)
    law = ProjectionLaw((p, n), 0.7, M_W, delta, W0=W)
    phi, s = rng.normal(size=p), rng.normal(size=n)
    np.testing.assert_array_equal(law.rate(phi, s), -0.7 * np.outer(phi, s))


def test_projection_removes_outward_component_on_boundary():
    """At ‖W‖²_F = M_W + δ an outward E is projected onto the tangent plane (⟨W, Proj⟩ = 0)."""
    rng = np.random.default_rng(1)
    W = rng.normal(size=(5, 3))
    M_W, delta = 10.0, 2.0
    W *= np.sqrt(M_W + delta) / np.linalg.norm(W)
    E = -W + 0.1 * rng.normal(size=W.shape)  # −ηE points outward
    assert np.vdot(W, E) < 0
    assert abs(np.vdot(W, projection(W, E, M_W, delta))) < 1e-12


def test_network_alone_reduces_tracking_error(two_link, monkeypatch):
    """Sign of (19): with robust terms off, CTC + NN reduces the tracking error over time; −(19) grows it.

    Started on the reference, the RMS error of CTC + NN relative to CTC's falls from 0.53 in the
    first second to 0.37, 0.28 and 0.22 on [1, 2], [2, 5] and [5, 10] s (measured): the network
    learns the model error. With the sign of (19) flipped the error is 2.3–5.3× CTC's instead.
    """
    actual = hc.perturb(two_link, mass_scale=2.0, length_scale=1.2)
    ref, dist = hc.trajectories.paper_two_link(), hc.disturbances.paper_two_link()
    q0, v0, _ = ref(0.0)

    def run(ctrl):
        return hc.simulate(actual, ctrl, ref, T=10.0, q0=q0, v0=v0, disturbance=dist, on_divergence="return")

    def rms(r, a, b):
        return float(np.sqrt(np.mean(np.sum(r.e[(r.t >= a) & (r.t < b)] ** 2, axis=1))))

    windows = ((0, 1), (1, 2), (2, 5), (5, 10))
    nn, ctc = run(hc.HybridController(two_link, terms=("nn",))), run(hc.ComputedTorque(two_link))
    ratios = [rms(nn, a, b) / rms(ctc, a, b) for a, b in windows]
    assert all(x > y for x, y in zip(ratios, ratios[1:])), ratios
    assert ratios[-1] < 0.3 and nn.signals["W_norm"][-1] > 1.0, ratios
    step = ProjectionLaw.step  # Ẇ = +η Proj[W, −φ sᵀ]: the opposite sign of (19)
    monkeypatch.setattr(ProjectionLaw, "step", lambda self, phi, s, dt: step(self, phi, -s, dt))
    # the patched law is ProjectionLaw's, which the reference update steps (the kernel equals it: test_kernels)
    flipped = run(hc.HybridController(two_link, terms=("nn",)).use_kernel("reference"))
    assert all(rms(flipped, a, b) > 1.5 * rms(ctc, a, b) for a, b in windows[1:])
