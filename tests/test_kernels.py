"""The compiled per-step kernels against their numpy reference and against the textbook update.

* on random states (W inside and outside its ball, every switch, every subset of terms, scalar and
  per-joint laws, diagonal and full gains): numba loops, the same loops in plain Python and the
  vectorised numpy reference agree to 1e-12;
* HybridController.update by the kernel equals the reference update (crba + nle, each term in numpy),
  parts included, to 1e-12 relative, and whole closed-loop runs agree to 1e-9 rad;
* CTC as one rnea equals M0 a + H0;
* without numba the numpy reference runs (a subprocess with numba hidden).
"""

from __future__ import annotations

import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import hybridctl as hc
from hybridctl.controllers import _kernels as K
from hybridctl.controllers.hybrid import HybridController

ROOT = Path(__file__).resolve().parents[1]
numba_only = pytest.mark.skipif(K.BACKEND != "numba", reason="numba is not installed")


@pytest.fixture(scope="module")
def panda():
    return hc.load_model("panda", lock_joints=["panda_finger_joint1", "panda_finger_joint2"], load_geometry=False)


def _ctrl(robot, **kw) -> HybridController:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return HybridController(robot, **kw)


def _random_inputs(robot, rng):
    m, n = robot.model, robot.nv
    q = pin.integrate(m, pin.neutral(m), rng.uniform(-2.0, 2.0, n))  # seeded (randomConfiguration is not)
    q_d = pin.integrate(m, q, 0.2 * rng.normal(size=n))
    return q, rng.normal(size=n), q_d, rng.normal(size=n), 3 * rng.normal(size=n)


CONFIGS = {
    "designed": {},
    "sat": {"switch": "sat"},
    "tanh": {"switch": "tanh"},
    "nn_only": {"terms": ("nn",)},
    "hinf_only": {"terms": ("hinf",)},
    "vsc_only": {"terms": ("vsc",)},
    "scalar_law": {"eta": 0.5, "M_W": 4.0, "delta": 0.4},
    "full_gains": {"Kp": [[100.0, 5.0], [5.0, 90.0]], "Kv": [[50.0, 1.0], [1.0, 45.0]], "objective": "margin"},
}


@pytest.mark.parametrize("config", sorted(CONFIGS))
def test_kernel_implementations_agree(config, two_link, panda):
    """numba loops, plain-Python loops and the numpy reference: the same rows and state, to 1e-12."""
    robots = [two_link] if config == "full_gains" else [two_link, panda]
    rng = np.random.default_rng(11)
    for robot in robots:
        ctrl = _ctrl(robot, **CONFIGS[config])
        C = ctrl._C
        p, n = ctrl.network.p, robot.nv
        M_W = np.broadcast_to(ctrl.law.M_W, (n,))
        for trial in range(6):
            # W inside every ball, on the edge, and outside some (projection active, then the clip)
            W = rng.normal(size=(p, n))
            W *= np.sqrt(M_W) * (0.3, 0.999, 1.05, 1.5, 3.0, 0.0)[trial] / np.linalg.norm(W, axis=0)
            states = []
            loops = getattr(K.hybrid_step_loops, "py_func", K.hybrid_step_loops)  # the loops run by Python
            for impl in (K.hybrid_step, loops, K.hybrid_step_numpy):
                ST = K.new_state(C, W)
                rows = []
                for k in range(3):  # three updates: the second and third apply the pending W step
                    q, v, q_d, v_d, a_d = _random_inputs(robot, np.random.default_rng(100 * trial + k))
                    K.error_slot(C, ST)[:] = pin.difference(robot.model, q_d, q)
                    d = robot.model.createData()
                    M, H = pin.crba(robot.model, d, q), pin.nonLinearEffects(robot.model, d, q, v)
                    rows.append(impl(1e-3 * k, q, v, q_d, v_d, a_d, M, H, C, ST))
                states.append((np.array(rows), ST.copy()))
            (r0, s0) = states[2]
            scale = max(1.0, float(np.abs(r0).max()))
            for r, s in states[:2]:
                np.testing.assert_allclose(r, r0, rtol=0, atol=1e-12 * scale)
                np.testing.assert_allclose(s, s0, rtol=0, atol=1e-12 * max(1.0, float(np.abs(s0).max())))


def test_weights_outside_the_ball_are_projected_and_clipped(two_link):
    """A step from far outside the ball ends on ‖w_j‖² = M_W,j + δ_j (the radial clip), in both forms."""
    ctrl = _ctrl(two_link)
    C, p, n = ctrl._C, ctrl.network.p, 2
    bound = K.block(C, "bound")
    W = np.ones((p, n)) * 10 * np.sqrt(bound.max())
    for impl in (K.hybrid_step, K.hybrid_step_numpy):
        ST = K.new_state(C, W)
        args = (np.array([0.1, 0.2]), np.array([1.0, -1.0]), np.zeros(2), np.zeros(2), np.zeros(2),
                np.eye(2), np.zeros(2))
        impl(0.0, *args, C, ST)
        impl(1e-3, *args, C, ST)
        Wn = K.weights(C, ST)
        np.testing.assert_allclose(np.einsum("ij,ij->j", Wn, Wn), bound, rtol=1e-12)
        assert K.norm(ST) == pytest.approx(np.linalg.norm(Wn), rel=1e-12)


@pytest.mark.parametrize("robot_name", ["two_link", "panda", "kinova"])
@pytest.mark.parametrize("kernel", ["numba", "numpy"])
def test_update_equals_reference(robot_name, kernel, two_link, panda):
    """The kernel update and the textbook update: torque and every part, over a few consecutive calls."""
    if kernel == "numba" and K.BACKEND != "numba":
        pytest.skip("numba is not installed")
    robot = {"two_link": two_link, "panda": panda}.get(robot_name) or hc.presets["kinova"].nominal()
    fast, ref = _ctrl(robot).use_kernel(kernel), _ctrl(robot).use_kernel("reference")
    assert fast.kernel == kernel and ref.kernel == "reference"
    rng = np.random.default_rng(3)
    for k in range(5):
        x = _random_inputs(robot, rng)
        tau_f, tau_r = fast.update(1e-3 * k, *x), ref.update(1e-3 * k, *x)
        scale = float(np.abs(tau_r).max())
        np.testing.assert_allclose(tau_f, tau_r, rtol=0, atol=1e-12 * scale)
        pf, pr = fast.parts(), ref.parts()
        assert set(pf) == set(pr)
        for name in pr:
            np.testing.assert_allclose(pf[name], pr[name], rtol=0, atol=1e-12 * max(scale, 1.0), err_msg=name)
    np.testing.assert_allclose(fast.W, ref.W, rtol=0, atol=1e-12 * max(1.0, float(np.abs(ref.W).max())))
    assert fast.law.norm == pytest.approx(ref.law.norm, rel=1e-12)


def _paper_run(controller, two_link, T=2.0):
    actual = hc.perturb(two_link, mass_scale=2.0, length_scale=1.2)
    return hc.simulate(actual, controller, hc.trajectories.paper_two_link(), T=T,
                       disturbance=hc.disturbances.paper_two_link(), progress=False)


@pytest.mark.parametrize("kernel", ["numba", "numpy"])
def test_whole_runs_agree(kernel, two_link):
    """5 s of the paper's perturbed two-link case (designed and paper configurations): ≤ 1e-9 rad."""
    if kernel == "numba" and K.BACKEND != "numba":
        pytest.skip("numba is not installed")
    for make in (lambda: _ctrl(two_link), lambda: hc.controllers.make("hybrid_paper", two_link)):
        a = _paper_run(make().use_kernel(kernel), two_link, T=5.0)
        b = _paper_run(make().use_kernel("reference"), two_link, T=5.0)
        assert np.abs(a.q - b.q).max() <= 1e-9
        assert np.abs(a.e - b.e).max() <= 1e-9
        np.testing.assert_allclose(a.tau, b.tau, rtol=0, atol=1e-7 * np.abs(b.tau).max())


def test_whole_run_panda_preset():
    """The Panda preset's hybrid experiment (disturbance, limits, sat layer): kernel vs reference ≤ 1e-9 rad."""
    exp = hc.presets["panda"].experiment(T=1.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a = exp.run(exp.controller("hybrid"), progress=False)
        b = exp.run(exp.controller("hybrid").use_kernel("reference"), progress=False)
    assert np.abs(a.q - b.q).max() <= 1e-9


def test_switching_kernels_mid_run_keeps_the_pending_step(two_link):
    """reference → kernel → reference within one run: the W step left pending crosses over."""
    rng = np.random.default_rng(5)
    xs = [_random_inputs(two_link, rng) for _ in range(6)]
    mixed, ref = _ctrl(two_link), _ctrl(two_link).use_kernel("reference")
    for k, x in enumerate(xs):
        mixed.use_kernel(("reference", "auto", "numpy", "reference", "auto", "reference")[k])
        np.testing.assert_allclose(mixed.update(1e-3 * k, *x), ref.update(1e-3 * k, *x), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(mixed.W, ref.W, rtol=1e-12, atol=1e-14)


def test_weights_set_from_outside_are_used(two_link):
    """``ctrl.law.W = W`` (as tests and users do) is taken in by the kernel update."""
    fast, ref = _ctrl(two_link), _ctrl(two_link).use_kernel("reference")
    W = np.random.default_rng(2).normal(size=fast.W.shape) * 0.1
    fast.law.W, ref.law.W = W.copy(), W.copy()
    x = _random_inputs(two_link, np.random.default_rng(9))
    np.testing.assert_allclose(fast.update(0.0, *x), ref.update(0.0, *x), rtol=1e-12)
    fast.reset()
    assert not np.any(fast.W) and fast.parts() == {}


def test_general_kappa_uses_the_reference(two_link):
    ctrl = _ctrl(two_link, kappa=lambda x: 1.0 + float(x @ x))
    assert ctrl.kernel == "reference"
    with pytest.raises(hc.errors.ParameterError, match="general callable"):
        ctrl.use_kernel("numpy")
    with pytest.raises(hc.errors.ParameterError, match="one of"):
        ctrl.use_kernel("fortran")


@pytest.mark.parametrize("robot_name", ["two_link", "panda", "kinova"])
def test_ctc_single_rnea_equals_mass_matrix_form(robot_name, two_link, panda):
    robot = {"two_link": two_link, "panda": panda}.get(robot_name) or hc.presets["kinova"].nominal()
    ctc = hc.ComputedTorque(robot)
    rng = np.random.default_rng(4)
    for _ in range(5):
        q, v, q_d, v_d, a_d = _random_inputs(robot, rng)
        tau0, *_ = ctc.compute(q, v, q_d, v_d, a_d)  # M0 (a_d − Kv ė − Kp e) + H0
        np.testing.assert_allclose(ctc.update(0.0, q, v, q_d, v_d, a_d), tau0, rtol=0,
                                   atol=1e-12 * np.abs(tau0).max())


def test_vector_space_detection(two_link, panda):
    from hybridctl.controllers._common import is_vector_space

    assert is_vector_space(two_link.model) and is_vector_space(panda.model)
    assert not is_vector_space(hc.presets["kinova"].nominal().model)  # continuous joints: (cos, sin)


def test_numpy_fallback_without_numba(tmp_path):
    """With numba hidden the numpy reference is the backend and a run matches the reference update."""
    code = """
import sys, warnings
sys.modules["numba"] = None
import numpy as np, hybridctl as hc
from hybridctl.controllers import _kernels
assert _kernels.BACKEND == "numpy", _kernels.BACKEND
rob = hc.load_model("two_link", load_geometry=False)
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    fast, ref = hc.HybridController(rob), hc.HybridController(rob).use_kernel("reference")
assert fast.kernel == "numpy"
try:
    fast.use_kernel("numba")
except hc.errors.OptionalDependencyError as exc:
    assert "hybridctl[fast]" in str(exc)
else:
    raise AssertionError("use_kernel('numba') without numba")
ref_traj = hc.trajectories.paper_two_link()
a = hc.simulate(rob, fast, ref_traj, T=0.5, progress=False)
b = hc.simulate(rob, ref, ref_traj, T=0.5, progress=False)
assert np.abs(a.q - b.q).max() <= 1e-9
print("fallback ok")
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert "fallback ok" in out.stdout


def test_kernel_env_choice(tmp_path):
    code = "import hybridctl.controllers._kernels as K; print(K.BACKEND)"
    env = {**os.environ, "HYBRIDCTL_KERNELS": "numpy"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300, cwd=ROOT)
    assert out.stdout.strip() == "numpy", out.stderr
    env["HYBRIDCTL_KERNELS"] = "cuda"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300, cwd=ROOT)
    assert out.returncode != 0 and "HYBRIDCTL_KERNELS must be" in out.stderr


@numba_only
def test_numba_backend_is_compiled():
    assert K.BACKEND == "numba"
    assert hasattr(K.hybrid_step, "signatures") and hasattr(K.ctc_accel, "signatures")


@pytest.mark.parametrize("name", ["two_link", "panda"])
def test_lean_plant_step_is_identical(name):
    """The compiled RK4 arithmetic, clamp and divergence check give bit-identical runs to the numpy step."""
    from hybridctl.plants import PinocchioPlant

    exp = hc.presets[name].experiment(T=1.0)
    runs = []
    for lean in (False, True):
        plant = PinocchioPlant(exp.actual, lean=lean, substeps=2)
        assert plant._lean == (lean and K.PLANT_KERNELS is not None)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            runs.append(exp.run(exp.controller("hybrid"), plant=plant, progress=False))
    a, b = runs
    for field in ("q", "v", "tau", "tau_cmd", "e"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)
    np.testing.assert_array_equal(a.saturation["count"], b.saturation["count"])
    np.testing.assert_array_equal(a.saturation["max_excess"], b.saturation["max_excess"])


@numba_only
def test_lean_clamp_and_divergence(two_link):
    """NaN torque goes through the clamp (as with numpy), and the lean step reports the divergence."""
    from hybridctl.plants import PinocchioPlant

    lean, ref = (PinocchioPlant(two_link, torque_limits=5.0, lean=x, max_velocity=10.0) for x in (True, False))
    for tau in ([1.0, -7.0], [np.nan, 9.0], [6.0, np.inf]):
        np.testing.assert_array_equal(lean.limit(np.array(tau)), ref.limit(np.array(tau)))
    np.testing.assert_array_equal(lean.saturation_count, ref.saturation_count)
    np.testing.assert_array_equal(lean.saturation_excess, ref.saturation_excess)
    for plant in (lean, ref):
        plant.reset(np.zeros(2), np.array([0.0, 9.99]))
        plant.step(np.array([0.0, 1e6]), 0.0, 1e-3)
        assert plant.diverged()
        plant.reset(np.zeros(2), np.zeros(2))
        assert not plant.diverged()
        plant.step(np.array([np.nan, 0.0]), 0.0, 1e-3)
        assert plant.diverged()
    assert lean.divergence() == ref.divergence()


def test_copied_and_pickled_controllers_run_alike(two_link):
    """deepcopy and pickle keep the kernel's views on the copy's own state (batches copy one controller)."""
    import copy
    import pickle

    ctrl = _ctrl(two_link)
    rng = np.random.default_rng(8)
    xs = [_random_inputs(two_link, rng) for _ in range(4)]
    ctrl.update(0.0, *xs[0])
    clones = [copy.deepcopy(ctrl), pickle.loads(pickle.dumps(ctrl))]
    for c in clones:
        assert c.law.W is c._W_view and np.shares_memory(c._W_view, c._ST) and not np.shares_memory(c._ST, ctrl._ST)
    for k, x in enumerate(xs[1:], start=1):
        tau = ctrl.update(1e-3 * k, *x)
        for c in clones:
            np.testing.assert_array_equal(c.update(1e-3 * k, *x), tau)
    for c in clones:
        np.testing.assert_array_equal(c.W, ctrl.W)


def test_paper_configuration_runs_the_bit_identical_numpy_kernel(two_link):
    """The paper's chaotic sign-switched loop keeps the textbook update's exact bits (10 s, every record)."""
    paper = hc.controllers.make("hybrid_paper", two_link)
    assert paper.kernel == "numpy" and _ctrl(two_link).kernel == K.BACKEND
    assert paper.use_kernel("auto").kernel == "numpy"
    a = _paper_run(paper, two_link, T=10.0)
    b = _paper_run(hc.controllers.make("hybrid_paper", two_link).use_kernel("reference"), two_link, T=10.0)
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.tau, b.tau)
