"""Tests of hybridctl.design: the matrix inequality (17), its LMI form, and the feasibility helpers.

Every residual is recomputed in numpy here, and at least once with (17) written out by hand in this
file, so the module's formula is checked against an independent one.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

import hybridctl as hc
from hybridctl import design as hd
from hybridctl.errors import HybridCtlError, InfeasibleDesign, ParameterError, ShapeError

# The paper's Sect. 4.1, Step 1–2 (the second "E_a" is E_b).
PAPER = dict(n=2, Kp=100, Kv=50, Q=20, R=10, D=[0, 0, 5, 5], Ea=[0, 0, 10, 10], Eb=[1, 1], xi=1, mu=1, zeta=1)
PAPER_GAMMA = 0.4
PAPER_P = np.array(
    [
        [12.7806, -12.3229, 0.0124, -0.0874],
        [-12.3229, 12.7806, -0.0874, 0.0124],
        [0.0124, -0.0874, 0.1495, -0.0508],
        [-0.0874, 0.0124, -0.0508, 0.1495],
    ]
)
# The paper's structure with a feasible uncertainty size.
SMALL = dict(PAPER, D=[0, 0, 1, 1], Ea=[0, 0, 2, 2])


def hand_lhs(P, A0, B0, Q, R, D, Ea, Eb, gamma, xi, mu, zeta):
    """(17) with the corrected last term, typed term by term from the paper (independent of the module)."""
    n = B0.shape[1]
    Ri = np.linalg.inv(R)
    return (
        P @ A0
        + A0.T @ P
        + Q
        + P @ B0 @ (np.eye(n) / gamma**2 - 2 * Ri) @ B0.T @ P
        + (1 / xi**2 + mu**2) * P @ D @ D.T @ P
        + Ea.T @ Ea / mu**2
        + zeta**2 * P @ B0 @ Ri @ Eb.T @ Eb @ Ri @ B0.T @ P
        + P @ D @ D.T @ P / zeta**2
    )


def a0b0(Kp, Kv):
    n = Kp.shape[0]
    return np.block([[np.zeros((n, n)), np.eye(n)], [-Kp, -Kv]]), np.vstack([np.zeros((n, n)), np.eye(n)])


def paper_arrays(params):
    """Dense arrays of a parameter dict of the paper's form (scalars times identity, 1-D rows/columns)."""
    n = params["n"]
    Kp, Kv = params["Kp"] * np.eye(n), params["Kv"] * np.eye(n)
    A0, B0 = a0b0(Kp, Kv)
    return dict(
        A0=A0,
        B0=B0,
        Q=params["Q"] * np.eye(2 * n),
        R=params["R"] * np.eye(n),
        D=np.reshape(params["D"], (2 * n, 1)),
        Ea=np.reshape(params["Ea"], (1, 2 * n)),
        Eb=np.reshape(params["Eb"], (1, n)),
    )


def generic(n, seed=0):
    """n-joint structure D = [0; d I], Ea = [εp I, εv I], Eb = εb I, with per-joint gains and a coupled Q."""
    rng = np.random.default_rng(seed)
    I = np.eye(n)
    M = rng.normal(size=(2 * n, 2 * n))
    Q = 20 * np.eye(2 * n) + 2 * (M @ M.T) / (2 * n)  # SPD, not diagonal
    return dict(
        n=n,
        Kp=np.linspace(80, 120, n),
        Kv=np.linspace(40, 60, n),
        Q=Q,
        R=10,
        D=np.vstack([0 * I, 1.0 * I]),
        Ea=np.hstack([1.0 * I, 2.0 * I]),
        Eb=1.0 * I,
    )


# -- (17) in numpy ------------------------------------------------------------------------------------


def test_lmi_lhs_matches_hand_formula():
    """lmi_lhs equals (17) typed by hand, for a random symmetric P and a random k = 2 structure."""
    rng = np.random.default_rng(1)
    n, k = 3, 2
    Kp = np.diag([50.0, 80.0, 120.0]) + 5 * np.eye(n, k=1)
    Kv = np.diag([30.0, 40.0, 50.0])
    A0, B0 = a0b0(Kp, Kv)
    M = rng.normal(size=(2 * n, 2 * n))
    Q = M @ M.T + np.eye(2 * n)
    N = rng.normal(size=(n, n))
    R = N @ N.T + np.eye(n)
    D, Ea, Eb = rng.normal(size=(2 * n, k)), rng.normal(size=(k, 2 * n)), rng.normal(size=(k, n))
    S = rng.normal(size=(2 * n, 2 * n))
    P = S + S.T
    args = dict(gamma=0.7, xi=1.3, mu=0.8, zeta=1.7)
    got = hd.lmi_lhs(P, Kp=Kp, Kv=Kv, Q=Q, R=R, D=D, Ea=Ea, Eb=Eb, **args)
    want = hand_lhs(P, A0, B0, Q, R, D, Ea, Eb, **args)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-9 * np.abs(want).max())
    res = hd.lmi_residual(P, Kp=Kp, Kv=Kv, Q=Q, R=R, D=D, Ea=Ea, Eb=Eb, **args)
    assert res == pytest.approx(np.linalg.eigvalsh(0.5 * (want + want.T)).max(), rel=1e-10)


def test_printed_P_violates_17():
    """The paper's printed P has a (17) residual far above 0 and is not even a Lyapunov matrix for A0."""
    res = hd.lmi_residual(PAPER_P, **{k: v for k, v in PAPER.items() if k != "n"}, gamma=PAPER_GAMMA)
    arr = paper_arrays(PAPER)
    hand = hand_lhs(PAPER_P, **arr, gamma=PAPER_GAMMA, xi=1, mu=1, zeta=1)
    assert res == pytest.approx(np.linalg.eigvalsh(hand).max(), rel=1e-10)
    assert res == pytest.approx(211.7646, abs=1e-3)
    A0 = arr["A0"]
    assert np.linalg.eigvalsh(PAPER_P).min() > 0
    assert np.linalg.eigvalsh(PAPER_P @ A0 + A0.T @ PAPER_P).max() == pytest.approx(16.2218, abs=1e-3)


# -- the paper's parameters are infeasible ------------------------------------------------------------


def test_paper_uncertainty_destabilises_A0():
    """With F = 1, A0 + D E_a of the paper has an eigenvalue with positive real part (≈ +47.9)."""
    arr = paper_arrays(PAPER)
    eig = np.linalg.eigvals(arr["A0"] + arr["D"] @ arr["Ea"])
    assert eig.real.max() == pytest.approx(25 + np.sqrt(25**2 - 100), rel=1e-9)  # s² − 50 s + 100 in [1, 1]


@pytest.mark.parametrize("objective", hd.OBJECTIVES)
def test_paper_parameters_raise_infeasible(objective):
    """The printed parameters raise InfeasibleDesign whose message gives both helpers' numbers."""
    with pytest.raises(InfeasibleDesign) as info:
        hd.design_hinf(**PAPER, gamma=PAPER_GAMMA, objective=objective)
    msg = str(info.value)
    assert "(17) is infeasible" in msg and "gamma=0.4" in msg
    assert "No gamma makes (17) feasible" in msg
    assert "s = 0.18767" in msg  # max_uncertainty_scale, cross-checked below
    assert "real part 47.91" in msg  # the A0 + D F E_a diagnosis


@pytest.mark.parametrize("method", ["lmi", "riccati"])
def test_paper_structure_helpers(method):
    """No γ makes the paper's structure feasible; the uncertainty can be at most 0.18767 × the printed one."""
    assert hd.min_feasible_gamma(**PAPER, method=method) == np.inf
    s = hd.max_uncertainty_scale(**PAPER, gamma=PAPER_GAMMA, method=method)
    assert s == pytest.approx(0.187674469, rel=1e-6)


def test_max_uncertainty_scale_brackets_feasibility():
    """D → 0.98 s_max D is feasible and D → 1.02 s_max D is not (scale="D"); same for scale="both"."""
    base = {k: v for k, v in PAPER.items()}
    s = hd.max_uncertainty_scale(**base, gamma=PAPER_GAMMA)
    D = np.asarray(PAPER["D"], dtype=float)
    Ea = np.asarray(PAPER["Ea"], dtype=float)
    ok = hd.design_hinf(**dict(base, D=0.98 * s * D), gamma=PAPER_GAMMA)
    assert ok.residual <= 0 and np.linalg.eigvalsh(ok.P).min() > 0
    with pytest.raises(InfeasibleDesign):
        hd.design_hinf(**dict(base, D=1.02 * s * D), gamma=PAPER_GAMMA)
    s2 = hd.max_uncertainty_scale(**base, gamma=PAPER_GAMMA, scale="both", method="riccati")
    assert s2 == pytest.approx(0.46852434, rel=1e-6)
    hd.design_hinf(**dict(base, D=0.98 * s2 * D, Ea=0.98 * s2 * Ea), gamma=PAPER_GAMMA, objective="boundary")
    with pytest.raises(InfeasibleDesign):
        hd.design_hinf(
            **dict(base, D=1.02 * s2 * D, Ea=1.02 * s2 * Ea), gamma=PAPER_GAMMA, objective="boundary"
        )


# -- a feasible two-link design -----------------------------------------------------------------------


@pytest.mark.parametrize("objective", hd.OBJECTIVES)
def test_small_uncertainty_design_is_verified(objective):
    """D = [0,0,1,1], E_a = [0,0,2,2]: P ≻ 0 and (17) holds, recomputed here by hand; ρ² = 2.16."""
    d = hd.design_hinf(**SMALL, gamma=PAPER_GAMMA, objective=objective)
    hand = hand_lhs(d.P, **paper_arrays(SMALL), gamma=PAPER_GAMMA, xi=1, mu=1, zeta=1)
    res = np.linalg.eigvalsh(0.5 * (hand + hand.T)).max()
    assert res <= 1e-7 * 20
    assert res == pytest.approx(d.residual, abs=1e-9) and d.recompute_residual() == pytest.approx(d.residual)
    assert np.linalg.eigvalsh(d.P).min() > 0 and np.allclose(d.P, d.P.T)
    assert d.rho**2 == pytest.approx(2.16, rel=1e-12)
    assert d.objective == objective and d.solve_time > 0
    if objective == "margin":
        assert d.residual < -1.0  # well inside, not merely on the boundary
        assert 0.5 * d.max_margin * (1 - 1e-6) <= d.margin < d.max_margin


def test_boundary_is_stabilising_riccati_solution():
    """'boundary' solves 𝓛(P) = 0 with A0 + C P Hurwitz, C = B0(γ⁻²I − 2R⁻¹ + ζ²R⁻¹EbᵀEbR⁻¹)B0ᵀ + 3DDᵀ."""
    d = hd.design_hinf(**SMALL, gamma=PAPER_GAMMA, objective="boundary")
    arr = paper_arrays(SMALL)
    B0, D, Eb, Ri = arr["B0"], arr["D"], arr["Eb"], np.linalg.inv(arr["R"])
    C = B0 @ (np.eye(2) / PAPER_GAMMA**2 - 2 * Ri + Ri @ Eb.T @ Eb @ Ri) @ B0.T + 3 * D @ D.T
    assert np.abs(d.lhs()).max() <= 1e-9 * np.abs(d.P).max() ** 2
    assert np.linalg.eigvals(arr["A0"] + C @ d.P).real.max() < 0


def test_boundary_is_the_minimal_P():
    """The boundary P is the least feasible P: P_margin ⪰ P_boundary, and min trace P (LMI) = P_boundary."""
    import cvxpy as cp

    pb = hd.design_hinf(**SMALL, gamma=PAPER_GAMMA, objective="boundary").P
    pm = hd.design_hinf(**SMALL, gamma=PAPER_GAMMA).P
    assert np.linalg.eigvalsh(pm - pb).min() >= -1e-9
    # min tr(P) over the LMI in X = P⁻¹, via the epigraph [[Z, I], [I, X]] ⪰ 0 (Z ⪰ X⁻¹), written out here
    arr = paper_arrays(SMALL)
    A0, B0, Q, D, Ea, Eb = (arr[k] for k in ("A0", "B0", "Q", "D", "Ea", "Eb"))
    Ri = np.linalg.inv(arr["R"])
    C = B0 @ (np.eye(2) / PAPER_GAMMA**2 - 2 * Ri + Ri @ Eb.T @ Eb @ Ri) @ B0.T + 3 * D @ D.T
    L = np.vstack([np.sqrt(Q), Ea])  # Q = 20 I: Q^{1/2} = sqrt(20) I; μ = 1
    X, Z = cp.Variable((4, 4), symmetric=True), cp.Variable((4, 4), symmetric=True)
    M = cp.bmat([[A0 @ X + X @ A0.T + C, X @ L.T], [L @ X, -np.eye(5)]])
    E = cp.bmat([[Z, np.eye(4)], [np.eye(4), X]])
    cp.Problem(cp.Minimize(cp.trace(Z)), [0.5 * (M + M.T) << 0, 0.5 * (E + E.T) >> 0]).solve(
        solver="CLARABEL"
    )
    np.testing.assert_allclose(np.linalg.inv(X.value), pb, rtol=1e-4, atol=1e-4 * np.abs(pb).max())


def test_margin_design_is_the_analytic_centre():
    """'margin' P is the analytic centre of {X ⪰ 0 : X𝓛X ⪯ −½t* I}, as cvxpy's log-det maximiser finds it."""
    import cvxpy as cp

    d = hd.design_hinf(**SMALL, gamma=PAPER_GAMMA)
    arr = paper_arrays(SMALL)
    A0, B0, Q, D, Ea, Eb = (arr[k] for k in ("A0", "B0", "Q", "D", "Ea", "Eb"))
    Ri = np.linalg.inv(arr["R"])
    C = B0 @ (np.eye(2) / PAPER_GAMMA**2 - 2 * Ri + Ri @ Eb.T @ Eb @ Ri) @ B0.T + 3 * D @ D.T
    L = np.vstack([np.sqrt(Q), Ea])
    X = cp.Variable((4, 4), symmetric=True)
    M = cp.bmat([[A0 @ X + X @ A0.T + C + 0.5 * d.max_margin * np.eye(4), X @ L.T], [L @ X, -np.eye(5)]])
    cp.Problem(cp.Maximize(cp.log_det(-0.5 * (M + M.T)) + cp.log_det(X))).solve(solver="CLARABEL")
    np.testing.assert_allclose(np.linalg.inv(d.P), X.value, rtol=1e-4, atol=1e-4 * np.abs(X.value).max())


def test_margin_design_is_solver_independent():
    """Clarabel and SCS give the same 'margin' P (the analytic centre is unique), both verified."""
    a = hd.design_hinf(**SMALL, gamma=PAPER_GAMMA, solver="CLARABEL")
    b = hd.design_hinf(**SMALL, gamma=PAPER_GAMMA, solver="scs")
    assert (a.solver, b.solver) == ("CLARABEL", "SCS")
    np.testing.assert_allclose(a.P, b.P, rtol=1e-5, atol=1e-6 * np.abs(a.P).max())


def test_design_meets_the_hinf_bound_of_the_proof():
    """With P from (17), V = ½xᵀPx obeys V̇ ≤ ½(ρ²‖τ̄‖² − xᵀQx) on ẋ = A_F x + B_F(−R⁻¹B0ᵀPx + τ̄), |F| ≤ 1.

    For fixed F the worst τ̄ is B_FᵀPx/ρ², so the claim is the matrix inequality
    sym(P(A_F − B_F R⁻¹ B0ᵀ P)) + P B_F B_Fᵀ P / (2ρ²) + Q/2 ⪯ 0 with A_F = A0 + D F E_a, B_F = B0 + D F E_b.
    This checks (17), its corrected last term and ρ of (31) against the proof, independently of the LMI.
    """
    for objective in hd.OBJECTIVES:
        d = hd.design_hinf(**SMALL, gamma=PAPER_GAMMA, objective=objective)
        arr = paper_arrays(SMALL)
        A0, B0, Q, D, Ea, Eb = (arr[k] for k in ("A0", "B0", "Q", "D", "Ea", "Eb"))
        Ri = np.linalg.inv(arr["R"])
        P = d.P
        for F in np.linspace(-1, 1, 21):
            AF, BF = A0 + F * D @ Ea, B0 + F * D @ Eb
            K = P @ (AF - BF @ Ri @ B0.T @ P)
            W = 0.5 * (K + K.T) + P @ BF @ BF.T @ P / (2 * d.rho**2) + 0.5 * Q
            assert np.linalg.eigvalsh(W).max() <= 1e-8 * np.abs(P).max() ** 2, (objective, F)


# -- min_feasible_gamma -------------------------------------------------------------------------------


def test_min_feasible_gamma_brackets_feasibility():
    """Design is verified at 1.02 γ_min and raises InfeasibleDesign at 0.98 γ_min; LMI and Riccati agree."""
    g_lmi = hd.min_feasible_gamma(**SMALL)
    g_ric = hd.min_feasible_gamma(**SMALL, method="riccati")
    assert g_lmi == pytest.approx(g_ric, rel=1e-6)
    assert g_lmi == pytest.approx(0.1098955, rel=1e-5)
    d = hd.design_hinf(**SMALL, gamma=1.02 * g_lmi)
    hand = hand_lhs(d.P, **paper_arrays(SMALL), gamma=1.02 * g_lmi, xi=1, mu=1, zeta=1)
    assert np.linalg.eigvalsh(hand).max() <= 0 and np.linalg.eigvalsh(d.P).min() > 0
    for objective in hd.OBJECTIVES:
        with pytest.raises(InfeasibleDesign):
            hd.design_hinf(**SMALL, gamma=0.98 * g_lmi, objective=objective)


@pytest.mark.parametrize("gamma_factor", [0.5, 0.9, 0.99])
def test_infeasible_never_returns_P(gamma_factor):
    """Below γ_min, design_hinf raises for every objective instead of returning any P."""
    gamma = gamma_factor * hd.min_feasible_gamma(**SMALL, method="riccati")
    for objective in hd.OBJECTIVES:
        with pytest.raises(InfeasibleDesign, match="infeasible"):
            hd.design_hinf(**SMALL, gamma=gamma, objective=objective)


@settings(max_examples=25, deadline=None, derandomize=True)
@given(
    scale=st.floats(0.05, 3.0),
    gamma=st.floats(0.05, 5.0),
    mu=st.floats(0.3, 3.0),
    objective=st.sampled_from(hd.OBJECTIVES),
)
@example(scale=1.0, gamma=3.0, mu=1.0, objective="surface")  # 'surface' refuses: C has eigenvalue −0.089
def test_design_returns_verified_P_or_raises(scale, gamma, mu, objective):
    """For random uncertainty size, γ and μ: a returned P satisfies (17) by hand; otherwise it raises.

    It raises InfeasibleDesign only where no γ that small is feasible, and 'surface' raises ParameterError
    only where its own premise C ⪰ 0 fails (C recomputed here by hand).
    """
    params = dict(SMALL, D=scale * np.asarray(SMALL["D"], dtype=float), mu=mu)
    arr = paper_arrays(params)
    try:
        d = hd.design_hinf(**params, gamma=gamma, objective=objective)
    except InfeasibleDesign:
        assert hd.min_feasible_gamma(**params, method="riccati") >= gamma * (1 - 1e-6)
        return
    except ParameterError:
        assert objective == "surface"
        Rinv = np.linalg.inv(arr["R"])
        n = arr["R"].shape[0]
        inner = gamma**-2 * np.eye(n) - 2 * Rinv + Rinv @ arr["Eb"].T @ arr["Eb"] @ Rinv  # ζ = 1
        C = arr["B0"] @ inner @ arr["B0"].T + (1 + mu**2 + 1) * arr["D"] @ arr["D"].T  # ξ = ζ = 1
        assert np.linalg.eigvalsh(C).min() < 0
        return
    hand = hand_lhs(d.P, **arr, gamma=gamma, xi=1, mu=mu, zeta=1)
    assert np.linalg.eigvalsh(hand).max() <= 1e-7 * 20
    assert np.linalg.eigvalsh(d.P).min() > 0


# -- generic n ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("n", [6, 7])
def test_generic_n_design(n, capsys):
    """n = 6, 7, D = [0; I], E_a = [I, 2I], E_b = I, coupled Q: both objectives verified (the solve time is printed;
    it is measured in benchmarks/bench_design.py, not asserted: a timing bound flaked on the loaded CI machine)."""
    params = generic(n)
    for objective in hd.OBJECTIVES:
        t0 = time.perf_counter()
        d = hd.design_hinf(**params, gamma=PAPER_GAMMA, objective=objective)
        wall = time.perf_counter() - t0
        with capsys.disabled():
            print(f"\n  n={n} {objective}: solve_time {d.solve_time:.3f} s (wall {wall:.3f} s), "
                  f"residual {d.residual:.3g}")
        Kp, Kv = np.diag(params["Kp"]), np.diag(params["Kv"])
        A0, B0 = a0b0(Kp, Kv)
        hand = hand_lhs(
            d.P,
            A0,
            B0,
            params["Q"],
            10 * np.eye(n),
            params["D"],
            params["Ea"],
            params["Eb"],
            PAPER_GAMMA,
            1,
            1,
            1,
        )
        assert np.linalg.eigvalsh(hand).max() <= 1e-7 * np.linalg.norm(params["Q"], 2)
        assert np.linalg.eigvalsh(d.P).min() > 0
        assert d.P.shape == (2 * n, 2 * n) and d.sliding_gain.shape == (n, 2 * n)


def test_generic_n_helpers_agree():
    """For n = 6, min_feasible_gamma and max_uncertainty_scale agree between the LMI and the Riccati test."""
    params = generic(6)
    assert hd.min_feasible_gamma(**params) == pytest.approx(
        hd.min_feasible_gamma(**params, method="riccati"), rel=1e-6
    )
    assert hd.max_uncertainty_scale(**params, gamma=PAPER_GAMMA) == pytest.approx(
        hd.max_uncertainty_scale(**params, gamma=PAPER_GAMMA, method="riccati"), rel=1e-6
    )


# -- the result object --------------------------------------------------------------------------------


def test_result_is_frozen_and_consistent():
    """HinfDesign is immutable (fields and arrays), stores 2-D shapes, and B0ᵀP is its sliding gain."""
    d = hd.design_hinf(**SMALL, gamma=PAPER_GAMMA, objective="boundary")
    with pytest.raises(AttributeError):
        d.gamma = 1.0
    with pytest.raises(ValueError):
        d.P[0, 0] = 0.0
    assert (d.D.shape, d.Ea.shape, d.Eb.shape, d.Q.shape, d.R.shape) == (
        (4, 1),
        (1, 4),
        (1, 2),
        (4, 4),
        (2, 2),
    )
    np.testing.assert_array_equal(d.sliding_gain, d.B0.T @ d.P)
    np.testing.assert_array_equal(d.A0, paper_arrays(SMALL)["A0"])
    assert "HinfDesign(n=2" in repr(d)


def test_attenuation_level_uses_spectral_norm():
    """ρ² = γ² + ξ²‖E_b‖₂²: 2.16 for the paper's E_b = [1, 1]; spectral (not Frobenius) norm for a matrix."""
    assert hd.attenuation_level(0.4, 1, [1, 1]) ** 2 == pytest.approx(2.16)
    Eb = np.array([[3.0, 0.0], [0.0, 4.0]])
    assert hd.attenuation_level(1, 2, Eb) ** 2 == pytest.approx(1 + 4 * 16)


# -- bad inputs raise the library's own errors ---------------------------------------------------------


@pytest.mark.parametrize(
    "change",
    [
        dict(Kp=-1),
        dict(Kp=0),
        dict(Kv=-5),
        dict(Kp=[100, -1]),
    ],
    ids=["Kp=-1", "Kp=0", "Kv=-5", "Kp=diag(100,-1)"],
)
def test_non_hurwitz_gains_raise(change):
    """A non-Hurwitz A0 raises ParameterError quoting its eigenvalues."""
    with pytest.raises(ParameterError, match="Hurwitz.*eigenvalues"):
        hd.design_hinf(**dict(SMALL, **change), gamma=PAPER_GAMMA)


@pytest.mark.parametrize(
    "change, match",
    [
        (dict(Q=np.triu(np.ones((4, 4))) + 4 * np.eye(4)), "Q must be symmetric"),
        (dict(Q=np.diag([1.0, 1.0, -1.0, 1.0])), "Q must be positive definite"),
        (dict(Q=0), "Q must be positive definite"),
        (dict(R=np.array([[10.0, 1.0], [0.0, 10.0]])), "R must be symmetric"),
        (dict(R=np.array([[1.0, 2.0], [2.0, 1.0]])), "R must be positive definite"),
        (dict(R=-10), "R must be positive definite"),
    ],
    ids=["Q-nonsym", "Q-indefinite", "Q=0", "R-nonsym", "R-indefinite", "R=-10"],
)
def test_bad_weights_raise(change, match):
    """Q or R not symmetric positive definite raises ParameterError naming the matrix."""
    with pytest.raises(ParameterError, match=match):
        hd.design_hinf(**dict(SMALL, **change), gamma=PAPER_GAMMA)


@pytest.mark.parametrize(
    "change, match",
    [
        (dict(D=[0, 0, 1]), r"D has shape \(3,\), expected \(4,\)"),
        (dict(D=np.zeros((3, 1))), r"D has shape \(3, 1\)"),
        (dict(Ea=[0, 0, 2]), r"Ea has shape \(3,\), expected \(1, 4\)"),
        (dict(Ea=np.zeros((4, 1))), r"Ea has shape \(4, 1\), expected \(1, 4\)"),
        (dict(Eb=[1, 1, 1]), r"Eb has shape \(3,\), expected \(1, 2\)"),
        (dict(D=np.zeros((4, 2))), r"Ea has shape \(1, 4\), expected \(2, 4\)"),
        (dict(D=np.zeros((4, 2)), Ea=np.zeros((2, 4))), r"Eb has shape \(1, 2\), expected \(2, 2\)"),
        (dict(Q=np.eye(3)), r"Q has shape \(3, 3\)"),
        (dict(Kp=np.eye(3)), r"Kp has shape \(3, 3\)"),
    ],
    ids=[
        "D-1d",
        "D-2d",
        "Ea-1d",
        "Ea-column",
        "Eb-1d",
        "k-mismatch-Ea",
        "k-mismatch-Eb",
        "Q-size",
        "Kp-size",
    ],
)
def test_wrong_shapes_raise(change, match):
    """Wrong shapes of D, Ea, Eb (or inconsistent k, Q or Kp size) raise ShapeError: expected vs actual."""
    with pytest.raises(ShapeError, match=match):
        hd.design_hinf(**dict(SMALL, **change), gamma=PAPER_GAMMA)


@pytest.mark.parametrize("name", ["gamma", "xi", "mu", "zeta"])
@pytest.mark.parametrize("value", [0, -1.0, np.inf, "a"])
def test_non_positive_scalars_raise(name, value):
    """γ, ξ, μ, ζ must be finite and > 0; anything else raises ParameterError naming it."""
    args = dict(SMALL, gamma=PAPER_GAMMA)
    args[name] = value
    with pytest.raises(ParameterError, match=name):
        hd.design_hinf(**args)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(objective="feasp"), "objective must be one of"),
        (dict(solver="MOSEK"), "solver must be None or one of"),
        (dict(objective="boundary", solver="SCS"), "applies to objective='margin' only"),
        (dict(margin_fraction=1.0), "margin_fraction"),
        (dict(n=0), "n .* integer >= 1"),
    ],
    ids=["objective", "solver", "boundary+solver", "fraction", "n=0"],
)
def test_bad_options_raise(kwargs, match):
    """Unknown objective or solver, solver with 'boundary', θ ∉ (0, 1) and n < 1 raise ParameterError."""
    with pytest.raises(ParameterError, match=match):
        hd.design_hinf(**dict(SMALL, gamma=PAPER_GAMMA, **kwargs))


def test_bad_P_and_helper_options_raise():
    """lmi_residual rejects a non-square / non-symmetric P; helpers reject unknown method and scale."""
    args = {k: v for k, v in SMALL.items() if k != "n"}
    with pytest.raises(ShapeError, match=r"P has shape \(4, 3\)"):
        hd.lmi_residual(np.zeros((4, 3)), **args, gamma=PAPER_GAMMA)
    with pytest.raises(ParameterError, match="P must be symmetric"):
        hd.lmi_residual(np.triu(np.ones((4, 4))), **args, gamma=PAPER_GAMMA)
    with pytest.raises(ParameterError, match="method"):
        hd.min_feasible_gamma(**SMALL, method="bisect")
    with pytest.raises(ParameterError, match="scale"):
        hd.max_uncertainty_scale(**SMALL, gamma=PAPER_GAMMA, scale="Ea")
    with pytest.raises(TypeError):
        hd.design_hinf(**SMALL, gamma=PAPER_GAMMA, Gamma=1)  # unknown keywords are errors
    assert issubclass(InfeasibleDesign, HybridCtlError) and issubclass(InfeasibleDesign, ValueError)


def test_surface_objective_fixes_sliding_dynamics():
    """objective='surface' returns a verified P whose sliding dynamics are the given Λ (n = 2, 7)."""
    from hybridctl.design import design_hinf, lmi_residual

    for n in (2, 7):
        D = np.vstack([np.zeros((n, n)), np.eye(n)])
        kw = dict(Kp=100, Kv=50, Q=20, R=10, D=D, Ea=0.1 * np.hstack([100 * np.eye(n), 50 * np.eye(n)]),
                  Eb=0.1 * np.eye(n), gamma=0.4)
        d = design_hinf(n=n, objective="surface", **kw)
        S = d.P[n:]
        lam = np.linalg.eigvals(np.linalg.solve(S[:, n:], S[:, :n]))
        np.testing.assert_allclose(lam.real, (50 - np.sqrt(2100)) / 2, rtol=1e-6)
        assert lmi_residual(d.P, **kw) < 0 and np.linalg.eigvalsh(d.P).min() > 0
        d3 = design_hinf(n=n, objective="surface", surface=3.0, **kw)
        S = d3.P[n:]
        np.testing.assert_allclose(np.linalg.eigvals(np.linalg.solve(S[:, n:], S[:, :n])).real, 3.0, rtol=1e-6)


def _surface_case(n: int) -> dict:
    D = np.vstack([np.zeros((n, n)), np.eye(n)])
    return dict(Kp=100, Kv=50, Q=20, R=10, D=D, Ea=0.1 * np.hstack([100 * np.eye(n), 50 * np.eye(n)]),
                Eb=0.1 * np.eye(n), gamma=0.4)


@pytest.mark.parametrize("n", [2, 3])
def test_surface_design_is_the_analytic_centre(n):
    """'surface' P minimises the barrier φ(P) = −log det(−½t* I − 𝓛(P)) − log det P on the surface's subspace
    {P_ve = P_vv Λ}: its directional derivatives there, by central differences on 𝓛 recomputed in numpy, vanish,
    every step along them raises φ, and cvxpy's log-det maximiser (the former stage 2) lands on it."""
    import cvxpy as cp

    from hybridctl.design import design_hinf, lmi_lhs

    kw = _surface_case(n)
    d = design_hinf(n=n, objective="surface", **kw)
    tau = 0.5 * d.max_margin
    lam = (50 - np.sqrt(2100)) / 2 * np.eye(n)

    def phi(P):
        s1, l1 = np.linalg.slogdet(-tau * np.eye(2 * n) - lmi_lhs(P, **kw))
        s2, l2 = np.linalg.slogdet(P)
        return -l1 - l2 if s1 > 0 and s2 > 0 else np.inf

    def along(Pee, Pvv):  # a direction in the subspace
        return np.block([[Pee, lam @ Pvv], [Pvv @ lam, Pvv]])

    rng = np.random.default_rng(0)
    h, base, scale = 1e-3, phi(d.P), np.abs(d.P).max()
    for _ in range(6):
        a, b = rng.standard_normal((2, n, n))
        E = along(a + a.T, b + b.T)
        E /= np.abs(E).max()
        up, down = phi(d.P + h * E), phi(d.P - h * E)
        slope, curvature = (up - down) / (2 * h), (up + down - 2 * base) / h**2
        # the minimum along E is within 1e-6 of P (entries up to ~600); cvxpy's log-det centre was ~1e-5 off
        assert curvature > 0 and abs(slope) <= 1e-6 * curvature
        assert up > base and down > base
    S = d.P[n:]
    assert np.abs(S[:, :n] - S[:, n:] @ lam).max() <= 1e-12 * scale  # on the subspace, exactly

    P = cp.Variable((2 * n, 2 * n), symmetric=True)
    A0 = np.block([[np.zeros((n, n)), np.eye(n)], [-100 * np.eye(n), -50 * np.eye(n)]])
    lhs_const = lmi_lhs(np.zeros((2 * n, 2 * n)), **kw)  # Q̄
    C = (lmi_lhs(np.eye(2 * n), **kw) - lhs_const - A0 - A0.T)  # 𝓛(I) = A0 + A0ᵀ + Q̄ + C
    w, V = np.linalg.eigh(0.5 * (C + C.T))
    Ch = V[:, w > 1e-9] * np.sqrt(w[w > 1e-9])
    top = P @ A0 + A0.T @ P + lhs_const + tau * np.eye(2 * n)
    M = cp.bmat([[top, P @ Ch], [Ch.T @ P, -np.eye(Ch.shape[1])]])
    cp.Problem(cp.Maximize(cp.log_det(-0.5 * (M + M.T)) + cp.log_det(P)),
               [P[n:, :n] == P[n:, n:] @ lam]).solve(solver="CLARABEL")
    np.testing.assert_allclose(d.P, P.value, rtol=0, atol=2e-4 * scale)  # cvxpy's log-det: P to ~1e-4
    assert phi(d.P) <= phi(0.5 * (P.value + P.value.T)) + 1e-9


@pytest.mark.parametrize("n", [2, 7])
def test_surface_largest_margin_matches_cvxpy(n):
    """Stage 1 of 'surface', posed to Clarabel directly (no cvxpy), finds the t* that cvxpy's own formulation of
    max t s.t. [[P A0 + A0ᵀ P + Q̄ + t I, P C_h], [C_hᵀ P, −I]] ⪯ 0, P_ve = P_vv Λ, P ⪰ 0 finds."""
    import cvxpy as cp

    from hybridctl.design import design_hinf, lmi_lhs

    kw = _surface_case(n)
    d = design_hinf(n=n, objective="surface", solver="CLARABEL", **kw)
    m, lam = 2 * n, (50 - np.sqrt(2100)) / 2 * np.eye(n)
    A0 = np.block([[np.zeros((n, n)), np.eye(n)], [-100 * np.eye(n), -50 * np.eye(n)]])
    Qbar = lmi_lhs(np.zeros((m, m)), **kw)
    C = lmi_lhs(np.eye(m), **kw) - Qbar - A0 - A0.T
    w, V = np.linalg.eigh(0.5 * (C + C.T))
    Ch = V[:, w > 1e-9] * np.sqrt(w[w > 1e-9])
    P, t = cp.Variable((m, m), symmetric=True), cp.Variable()
    M = cp.bmat([[P @ A0 + A0.T @ P + Qbar + t * np.eye(m), P @ Ch], [Ch.T @ P, -np.eye(Ch.shape[1])]])
    cp.Problem(cp.Maximize(t), [0.5 * (M + M.T) << 0, P[n:, :n] == P[n:, n:] @ lam, P >> 0]).solve(solver="CLARABEL")
    assert d.max_margin == pytest.approx(t.value, rel=1e-6)
    assert -np.linalg.eigvalsh(lmi_lhs(P.value, **kw)).max() == pytest.approx(t.value, rel=1e-5)  # t* is the margin


def test_surface_stage1_margin_is_certified_in_numpy():
    """An inaccurate stage 1 cannot overstate t*: on this structure SCS reports t = 309 (optimal_inaccurate) where
    the largest margin is 188.6 (Clarabel, and cvxpy's own formulation); the t kept is the margin of SCS's P,
    recomputed in numpy, so stage 2 starts strictly inside even with θ = 0.6 and the design is verified."""
    from hybridctl.design import design_hinf

    rng = np.random.default_rng(0)
    n = 2
    D = np.vstack([np.zeros((n, n)), np.eye(n)]) * (1 + 0.2 * rng.random())
    kw = dict(Kp=100 * (1 + 0.3 * rng.random(n)), Kv=50 * (1 + 0.3 * rng.random(n)), Q=20, R=10, D=D,
              Ea=0.1 * np.hstack([100 * np.eye(n), 50 * np.eye(n)]), Eb=0.1 * np.eye(n), gamma=0.4)
    best = design_hinf(n=n, objective="surface", solver="CLARABEL", **kw).max_margin
    for theta in (0.5, 0.6):
        d = design_hinf(n=n, objective="surface", solver="scs", margin_fraction=theta, **kw)
        assert 0 < d.max_margin <= best * (1 + 1e-6)
        assert d.residual <= 0 and np.linalg.eigvalsh(d.P).min() > 0


def test_surface_with_a_coupled_sliding_matrix():
    """A non-diagonal Λ (joints coupled on the surface) gives P_vv⁻¹ P_ve = Λ exactly, a verified P, and an
    InfeasibleDesign message quoting the whole Λ."""
    from hybridctl.design import design_hinf

    kw = _surface_case(2)
    Lam = np.array([[2.0, 0.3], [0.1, 2.5]])
    d = design_hinf(n=2, objective="surface", surface=Lam, **kw)
    S = d.P[2:]
    np.testing.assert_allclose(np.linalg.solve(S[:, 2:], S[:, :2]), Lam, rtol=1e-9, atol=1e-12)
    assert d.residual <= 0 and np.linalg.eigvalsh(d.P).min() > 0
    with pytest.raises(InfeasibleDesign, match=r"Λ = \[\[-2.0, -0.3\], \[-0.1, -2.5\]\]"):
        design_hinf(n=2, objective="surface", surface=-Lam, **kw)  # an unstable surface: t* ≤ 0


def test_the_default_hybrid_design_imports_no_cvxpy(tmp_path):
    """Designing the hybrid's default ('surface') P for Panda neither imports cvxpy nor scipy.stats (which cvxpy
    pulls in: 0.6–1 s per process)."""
    import os
    import subprocess
    import sys

    code = ("import sys, warnings, hybridctl as hc\n"
            "warnings.simplefilter('ignore')\n"
            "c = hc.Experiment.from_preset(hc.presets['panda'], T=0.01).controller('hybrid')\n"
            "print(c.design.solver, 'cvxpy' in sys.modules, 'scipy.stats' in sys.modules)\n")
    env = {**os.environ, "HYBRIDCTL_DESIGN_CACHE": "off", "HYBRIDCTL_CACHE": str(tmp_path)}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["CLARABEL", "False", "False"]


def test_surface_design_is_solver_independent():
    """Clarabel and SCS give the same 'surface' P (stage 1's t* to solver tolerance, then the same Newton
    centre), both verified; before its centre was solved by Newton, the two differed at the 1e-4 level."""
    from hybridctl.design import design_hinf

    kw = _surface_case(7)
    a = design_hinf(n=7, objective="surface", solver="CLARABEL", **kw)
    b = design_hinf(n=7, objective="surface", solver="scs", **kw)
    assert (a.solver, b.solver) == ("CLARABEL", "SCS")
    np.testing.assert_allclose(a.P, b.P, rtol=0, atol=1e-6 * np.abs(a.P).max())
    assert "Newton" in a.status


def test_surface_objective_infeasible_is_an_error():
    """With the printed (infeasible) structure, objective='surface' raises InfeasibleDesign too."""
    from hybridctl.design import design_hinf

    with pytest.raises(hc.InfeasibleDesign):
        design_hinf(n=2, Kp=100, Kv=50, Q=20, R=10, D=[0, 0, 5, 5], Ea=[0, 0, 10, 10], Eb=[1, 1], gamma=0.4,
                    objective="surface")


# -- decoupled joints (diagonal gains): blocks solved apart, nothing lost ---------------------------


def designed_structure(n, kp=None, kv=None):
    """The inputs HybridController's designed configuration passes to design_hinf (designed_defaults)."""
    Kp = np.diag(np.linspace(60.0, 140.0, n) if kp is None else kp)
    Kv = np.diag(np.linspace(30.0, 70.0, n) if kv is None else kv)
    return dict(n=n, Kp=Kp, Kv=Kv, Q=20.0, R=10.0, D=np.vstack([np.zeros((n, n)), np.eye(n)]),
                Ea=0.1 * np.hstack([Kp, Kv]), Eb=0.1 * np.eye(n), gamma=0.4)


@pytest.mark.parametrize("objective", hd.OBJECTIVES)
def test_decoupled_blocks_lose_nothing(objective, monkeypatch):
    """n = 8 with per-joint gains: the block-by-block design equals the full 2n×2n one (to solver tolerance).

    The full problem is solved with the decoupling switched off: its P is block diagonal by itself
    (cross-joint entries at solver-tolerance level), and its largest margin t* equals the smallest
    block margin, i.e. restricting P to the block-diagonal form loses nothing.
    """
    n = 8
    kw = designed_structure(n)
    split = hd.design_hinf(**kw, objective=objective)
    assert "8 decoupled blocks, 8 distinct" in split.status
    monkeypatch.setattr(hd, "_DENSE_MAX_N", 100)
    full = hd.design_hinf(**kw, objective=objective)
    assert "decoupled" not in full.status
    scale = np.abs(full.P).max()
    joint = np.r_[np.arange(n), np.arange(n)]  # joint of each state coordinate
    cross = joint[:, None] != joint[None, :]
    # "margin" and "surface" centres come from Newton at θ t*, t* from the solver (to ~1e-8)
    tol = {"boundary": 1e-9, "margin": 1e-5, "surface": 1e-5}[objective]
    assert np.abs(full.P[cross]).max() <= 1e-5 * scale
    assert np.all(split.P[cross] == 0)
    np.testing.assert_allclose(split.P, full.P, rtol=0, atol=tol * scale)
    if objective != "boundary":
        assert split.max_margin == pytest.approx(full.max_margin, rel=1e-5)

    def lhs(P):
        A0, B0 = a0b0(kw["Kp"], kw["Kv"])
        return hand_lhs(P, A0, B0, 20 * np.eye(2 * n), 10 * np.eye(n), kw["D"], kw["Ea"], kw["Eb"], 0.4, 1, 1, 1)

    assert np.linalg.eigvalsh(lhs(split.P)).max() <= 1e-7 * 20 and np.linalg.eigvalsh(split.P).min() > 0
    if objective == "surface":  # the block centre is at least as central: barrier −log det(−𝓛 − τI) − log det P
        tau = 0.5 * full.max_margin

        def barrier(P):
            return -np.linalg.slogdet(-lhs(P) - tau * np.eye(2 * n))[1] - np.linalg.slogdet(P)[1]

        assert barrier(split.P) <= barrier(full.P) + 1e-6


def test_split_finds_the_coupled_groups():
    """Joints coupled through Q (here 0–3 and 5–6) form one block; identical blocks share one solve."""
    n = 9
    kw = designed_structure(n, kp=np.full(n, 100.0), kv=np.full(n, 50.0))
    Q = 20.0 * np.eye(2 * n)
    Q[0, 3] = Q[3, 0] = Q[n + 5, 6] = Q[6, n + 5] = 1.0
    s = hd._structure(**{k: v for k, v in dict(kw, Q=Q).items() if k != "gamma"}, xi=1.0, mu=1.0, zeta=1.0)
    split = hd._split(s, 0.4**-2)
    groups = sorted(sorted(int(i) for i in idx if i < n) for idx in split.index)
    assert groups == [[0, 3], [1], [2], [4], [5, 6], [7], [8]]
    assert len(split.subs) == 3  # the single joints are identical; {0, 3} and {5, 6} differ in where Q couples
    assert {sub.D.shape for sub in split.subs} == {(2, 1), (4, 2)}  # channels of other joints dropped
    d = hd.design_hinf(**dict(kw, Q=Q), objective="margin")
    assert "7 decoupled blocks, 3 distinct" in d.status and d.residual < 0
    coupled = hd.design_hinf(**dict(generic(8), gamma=0.4), objective="boundary")  # dense Q: one block
    assert "decoupled" not in coupled.status


# -- scale: feasibility does not depend on the units of Q, R ------------------------------------------


def _hand_residual(P, kw):
    """λ_max of (17) typed by hand for a parameter dict of the form of SMALL / designed_structure(2)."""
    n = kw["n"]
    Kp, Kv = (np.asarray(kw[k], dtype=float) for k in ("Kp", "Kv"))
    A0, B0 = a0b0(Kp if Kp.ndim == 2 else Kp * np.eye(n), Kv if Kv.ndim == 2 else Kv * np.eye(n))
    D, Ea, Eb = (np.asarray(kw[k], dtype=float) for k in ("D", "Ea", "Eb"))
    D, Ea, Eb = D.reshape(2 * n, -1), Ea.reshape(-1, 2 * n), Eb.reshape(-1, n)
    L = hand_lhs(P, A0, B0, kw["Q"] * np.eye(2 * n), kw["R"] * np.eye(n), D, Ea, Eb, kw["gamma"], 1, 1, 1)
    return np.linalg.eigvalsh(0.5 * (L + L.T)).max(), np.linalg.norm(kw["Q"] * np.eye(2 * n) + Ea.T @ Ea, 2)


SCALE_CASES = {"small": dict(SMALL, Q=20.0, R=10.0, gamma=0.4), "designed": designed_structure(2, [100, 100], [50, 50])}


@pytest.mark.parametrize("c", [1e-12, 1e-9, 1e-6, 1e-3, 1e3, 1e6])
@pytest.mark.parametrize("case", sorted(SCALE_CASES))
def test_design_is_scale_invariant(case, c):
    """(17) in other units — Q, R → cQ, cR; E_a, E_b, γ → √c·; D → D/√c — has the certificate c·P₂₀
    (𝓛 → c𝓛). A design is found and verified by hand for every objective; 'margin' returns c·P₂₀."""
    base = SCALE_CASES[case]
    P20 = hd.design_hinf(**base).P
    r = np.sqrt(c)
    kw = dict(base, Q=c * base["Q"], R=c * base["R"], D=np.asarray(base["D"], float) / r,
              Ea=np.asarray(base["Ea"], float) * r, Eb=np.asarray(base["Eb"], float) * r, gamma=base["gamma"] * r)
    cert, qbar = _hand_residual(c * P20, kw)
    assert cert < 0  # the independent certificate: (17) is feasible in these units
    for objective in hd.OBJECTIVES:
        d = hd.design_hinf(**kw, objective=objective)
        res, _ = _hand_residual(d.P, kw)
        assert res <= 1e-7 * qbar and res == pytest.approx(d.residual, abs=1e-9 * qbar)
        assert np.linalg.eigvalsh(d.P).min() > 0
        if objective == "margin":
            np.testing.assert_allclose(d.P / c, P20, rtol=0, atol=1e-5 * np.abs(P20).max())


@pytest.mark.parametrize("q", [1e-12, 1e-9, 1e-6, 1e-3, 1.0])
@pytest.mark.parametrize("case", sorted(SCALE_CASES))
def test_small_Q_is_never_infeasible(case, q):
    """P₂₀ (designed at Q = 20) satisfies (17) for every smaller Q, so no objective may raise InfeasibleDesign.

    Every objective returns a verified P: 'margin' (the X = P⁻¹ centre, which moves off to X → ∞ as
    Q̄ = Q + E_aᵀE_a becomes singular) falls back to a verified stabilising Riccati point (it raised SolverError
    saying (17) is feasible before issue 24).
    """
    base = SCALE_CASES[case]
    P20 = hd.design_hinf(**base).P
    kw = dict(base, Q=q)
    cert, qbar = _hand_residual(P20, kw)
    assert cert < 0
    for objective in hd.OBJECTIVES:
        d = hd.design_hinf(**kw, objective=objective)
        res, _ = _hand_residual(d.P, kw)
        assert res <= 1e-7 * qbar and np.linalg.eigvalsh(d.P).min() > 0


def test_feasible_but_failed_falls_back_and_says_so():
    """Q = 1e-12 with E_a = [0, 0, 2, 2]: 'margin' cannot centre in X; it returns the verified P its error used to
    quote (issue 24: it raised SolverError "(17) is feasible (P with 𝓛(P) = −0.8·I ...)"), and says so."""
    kw = dict(SMALL, Q=1e-12)
    d = hd.design_hinf(**kw, gamma=PAPER_GAMMA)
    assert "fell back to the verified stabilising solution of 𝓛(P) = −" in d.status and d.solver == "hamiltonian"
    res, _ = _hand_residual(d.P, dict(kw, gamma=PAPER_GAMMA))
    assert res < 0 and np.linalg.eigvalsh(d.P).min() > 0


@pytest.mark.parametrize("R", [0.01, 0.1, 1.0, 100.0, 1e4, 1e6])
def test_R_over_decades(R):
    """The designed structure, R from 0.01 to 1e6: P₁₀ (designed at R = 10) certifies (17), and 'margin'
    and 'boundary' find a verified P ('surface' too wherever its C ⪰ 0 requirement holds)."""
    base = SCALE_CASES["designed"]
    P10 = hd.design_hinf(**base).P
    kw = dict(base, R=R)
    cert, qbar = _hand_residual(P10, kw)
    assert cert < 0
    for objective in hd.OBJECTIVES:
        try:
            d = hd.design_hinf(**kw, objective=objective)
        except ParameterError as exc:
            assert objective == "surface" and "C = B0" in str(exc) and 0.4**-2 - 2 / R < 0
            continue
        res, _ = _hand_residual(d.P, kw)
        assert res <= 1e-7 * qbar and np.linalg.eigvalsh(d.P).min() > 0


@pytest.mark.parametrize("Q", [1e-6, 1e-9, 1e-12])
@pytest.mark.parametrize("size", [2.0, 0.01])
def test_the_default_objective_returns_a_verified_P_where_17_is_feasible_at_a_tiny_Q(Q, size):
    """Issue 24: at Q = 1e-6 and 1e-12 the margin design raised SolverError although its own message said a P
    verified in numpy exists ((17) feasible); now that P is returned, its status says the margin design fell back."""
    from hybridctl.certificate import lmi17_residual

    D, Ea, Eb = [0, 0, 1, 1], [0, 0, size, size], [size, size]
    d = hd.design_hinf(n=2, Kp=100, Kv=50, Q=Q, R=10, D=D, Ea=Ea, Eb=Eb, gamma=0.4)
    residual = lmi17_residual(d.P, Kp=100 * np.eye(2), Kv=50 * np.eye(2), Q=Q * np.eye(4), R=10 * np.eye(2),
                              D=np.array(D, float).reshape(4, 1), Ea=np.array(Ea, float).reshape(1, 4),
                              Eb=np.array(Eb, float).reshape(1, 2), gamma=0.4, xi=1.0, mu=1.0, zeta=1.0)
    assert np.linalg.eigvalsh(d.P).min() > 0 and residual < 0, (residual, d.status)
