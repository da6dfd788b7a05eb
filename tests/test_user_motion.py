"""The user's own motion: joint waypoints timed under the arm's limits, recorded trajectories from a file,
Cartesian targets, and ``--trajectory`` / ``hybridctl trajectory`` on the command line."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import hybridctl as hc
from hybridctl import experiment as ex
from hybridctl.errors import TrajectoryError
from hybridctl.metrics import chattering

ROOT = Path(__file__).resolve().parent.parent


def _five_points(preset):
    """A home posture and four points around it (±0.4 rad, seeded), inside the limits."""
    nom = preset.nominal()
    home = np.array([0.0, 0.0]) if preset.paper else ex.preset_home(preset, nom)
    rng = np.random.default_rng(1)
    return nom, [home] + [pin.integrate(nom.model, home, rng.uniform(-0.4, 0.4, nom.nv)) for _ in range(4)]


def _dense_peaks(ref, nom, step=2.5e-4):
    ts = np.arange(0.0, ref.end_time + step, step)
    Q, V, A = ref.table(ts)
    J = np.diff(A, axis=0) / step
    data = nom.model.createData()
    tau = np.array([pin.rnea(nom.model, data, q, v, a) for q, v, a in zip(Q[::8], V[::8], A[::8])])
    return Q, V, A, J, tau


@pytest.mark.parametrize("name", sorted(hc.presets))
def test_waypoints_stay_within_every_limit_sampled_densely(name):
    """On every preset, a 5-waypoint path passes through its points at rest at both ends, and velocity,
    acceleration, jerk (differences of the exact acceleration) and nominal torque stay within the limits at a
    sampling far denser than the one that timed it."""
    p = hc.presets[name]
    nom, pts = _five_points(p)
    ref = hc.trajectories.waypoints(nom, pts, velocity_limit=2.0 if p.paper else None)
    Q, V, A, J, tau = _dense_peaks(ref, nom)
    assert np.all(np.abs(V) <= ref.velocity_limit * (1 + 1e-9))
    assert np.all(np.abs(A) <= ref.acceleration_limit * (1 + 1e-9))
    assert np.all(np.abs(J) <= ref.jerk_limit * (1 + 1e-3))  # a difference quotient of the exact acceleration
    assert np.all(np.abs(tau) <= ref.torque_limit * (1 + 1e-9))
    for k, t in enumerate(ref.knots):  # through every waypoint
        np.testing.assert_allclose(pin.difference(nom.model, ref(t)[0], pts[k]), 0.0, atol=1e-9)
    np.testing.assert_array_equal(ref(0.0)[1], 0.0)
    np.testing.assert_array_equal(ref(ref.end_time + 1.0)[1], 0.0)
    assert ref.binding in ("velocity", "acceleration", "jerk", "torque")


def test_waypoint_acceleration_is_continuous():
    """Assumption 3: no step in q̈_d (a trapezoidal or time-optimal timing would put one into the feed-forward)."""
    nom, pts = _five_points(hc.presets["panda"])
    ref = hc.trajectories.waypoints(nom, pts)
    ts = np.linspace(0.0, ref.end_time, 40001)
    _, _, A = ref.table(ts)
    assert np.max(np.abs(np.diff(A, axis=0))) <= ref.jerk_limit.max() * (ts[1] - ts[0]) * 1.01


def test_a_torque_limit_stretches_the_timing_and_gravity_alone_is_refused():
    p = hc.presets["ur5"]
    nom, pts = _five_points(p)
    free = hc.trajectories.waypoints(nom, pts, torque_limit=False, jerk_limit=1e6, acceleration_limit=1e6)
    data = nom.model.createData()
    g = max(np.max(np.abs(pin.computeGeneralizedGravity(nom.model, data, q))) for q in pts)
    tight = hc.trajectories.waypoints(nom, pts, torque_limit=1.02 * g, jerk_limit=1e6, acceleration_limit=1e6)
    assert tight.binding == "torque" and tight.duration > free.duration
    _, _, _, _, tau = _dense_peaks(tight, nom)
    assert np.max(np.abs(tau)) <= 1.02 * g * (1 + 1e-9)
    with pytest.raises(TrajectoryError, match="against gravity alone needs .* no timing can help"):
        hc.trajectories.waypoints(nom, pts, torque_limit=0.5 * g)


@pytest.mark.parametrize("name", ["panda", "ur5", "kinova", "two_link"])
def test_the_default_hybrid_tracks_waypoints_at_least_as_well_as_ctc(name):
    """The issue's target on a 5-waypoint path: worst-joint L2 ≤ CTC's, chattering ≤ 3× CTC's, no clamped period."""
    p = hc.presets[name]
    nom, pts = _five_points(p)
    ref = hc.trajectories.waypoints(nom, pts, velocity_limit=2.0 if p.paper else None)
    exp = hc.Experiment.from_preset(p, 0, reference=ref)
    assert exp.T == pytest.approx(ref.end_time + ex.SETTLE, abs=1e-3)
    np.testing.assert_allclose(exp.q0, pts[0])
    runs = {c: exp.run(exp.controller(c), progress=False) for c in ("ctc", "hybrid")}
    l2 = {c: max(r.l2()) for c, r in runs.items()}
    chat = {c: float(np.sum(chattering(r.tau, exp.dt))) for c, r in runs.items()}
    assert l2["hybrid"] <= l2["ctc"], l2
    assert chat["hybrid"] <= 3 * chat["ctc"], chat
    assert all(r.saturation["count"].sum() == 0 for r in runs.values())


def _csv(path, header, rows):
    path.write_text(",".join(header) + "\n" + "".join(",".join(repr(float(x)) for x in r) + "\n" for r in rows))
    return path


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """The Panda's default reference sampled at 100 Hz for 3 s, as a CSV with columns by joint name."""
    p = hc.presets["panda"]
    nom = p.nominal()
    ref = ex.preset_reference(p, nom)
    ts = np.arange(0.0, 3.0 + 1e-9, 0.01)
    names = [nom.model.names[j] for j in range(1, nom.model.njoints)]
    rows = [[t, *ref(t)[0]] for t in ts]
    path = _csv(tmp_path_factory.mktemp("rec") / "panda.csv", ["t", *names], rows)
    return nom, names, rows, path


def test_a_recorded_csv_has_exact_derivatives(recording):
    """v_d and a_d match central differences of the reference's own positions to 1e-6 (relative), inside the
    samples; the positions go through every sample."""
    nom, names, rows, path = recording
    r = hc.trajectories.from_file(path, nom)
    h = 1e-4
    for t in np.linspace(0.05, 2.95, 60):
        qm, q0, qp = r(t - h)[0], r(t), r(t + h)[0]
        v_fd, a_fd = (qp - qm) / (2 * h), (qp - 2 * q0[0] + qm) / h**2
        assert np.max(np.abs(v_fd - q0[1])) <= 1e-6 * np.max(np.abs(q0[1]))
        assert np.max(np.abs(a_fd - q0[2])) <= 1e-6 * max(np.max(np.abs(q0[2])), 1.0)
    np.testing.assert_allclose([r(row[0])[0] for row in rows[::10]], [row[1:] for row in rows[::10]], atol=1e-12)


def test_the_same_recording_as_npz_and_columns_by_name(recording, tmp_path):
    nom, names, rows, path = recording
    a = np.array(rows)
    np.savez(tmp_path / "panda.npz", t=a[:, 0], **{n: a[:, 1 + k] for k, n in enumerate(names)})
    shuffled = [names[-1], *names[:-1]]  # columns matched by name, not by position
    _csv(tmp_path / "shuffled.csv", ["t", *shuffled], [[r[0], r[-1], *r[1:-1]] for r in rows])
    ref = hc.trajectories.from_file(path, nom)
    for other in (tmp_path / "panda.npz", tmp_path / "shuffled.csv"):
        got = hc.trajectories.from_file(other, nom)
        for t in (0.0, 1.234, 2.9):
            np.testing.assert_allclose(got(t)[0], ref(t)[0], atol=1e-12)


def _malformed(tmp_path, names, rows):
    """The issue's table of bad files: (file, what its one-line error names)."""
    header = ["t", *names]
    bad = {}
    swapped = [list(r) for r in rows]
    swapped[5][0], swapped[6][0] = swapped[6][0], swapped[5][0]
    bad["unsorted"] = (_csv(tmp_path / "unsorted.csv", header, swapped), "times must increase")
    dup = [list(r) for r in rows]
    dup[7][0] = dup[6][0]
    bad["duplicate"] = (_csv(tmp_path / "dup.csv", header, dup), "repeats")
    bad["missing joint"] = (_csv(tmp_path / "missing.csv", header[:-1], [r[:-1] for r in rows]),
                            f"no column for joints \\['{names[-1]}'\\]")
    bad["extra joint"] = (_csv(tmp_path / "extra.csv", [*header, "elbow_x"], [[*r, 0.0] for r in rows]),
                          "columns \\['elbow_x'\\] name no joint")
    nan = [list(r) for r in rows]
    nan[9][3] = float("nan")
    bad["nan"] = (_csv(tmp_path / "nan.csv", header, nan), f"column '{names[2]}' is not finite at sample 9")
    far = [list(r) for r in rows]
    far[20][4] = 5.0
    bad["outside limits"] = (_csv(tmp_path / "far.csv", header, far), f"joint '{names[3]}' .* outside its limits")
    (tmp_path / "empty.csv").write_text("")
    bad["empty"] = (tmp_path / "empty.csv", "empty file")
    (tmp_path / "header.csv").write_text(",".join(header) + "\n")
    bad["header only"] = (tmp_path / "header.csv", "a header and no samples")
    (tmp_path / "semicolon.csv").write_text(";".join(header) + "\n" + "".join(
        ";".join(repr(float(x)) for x in r) + "\n" for r in rows[:10]))
    bad["wrong delimiter"] = (tmp_path / "semicolon.csv", "separated by commas")
    return bad


def test_every_malformed_recording_is_one_line_from_python_and_the_cli(recording, tmp_path):
    nom, names, rows, _ = recording
    for what, (path, pattern) in _malformed(tmp_path, names, rows[:60]).items():
        with pytest.raises(TrajectoryError, match=pattern) as exc:
            hc.trajectories.from_file(path, nom)
        assert "\n" not in str(exc.value), what
        proc = subprocess.run([sys.executable, "-m", "hybridctl.cli", "trajectory", str(path), "--robot", "panda"],
                              capture_output=True, text=True, timeout=120, cwd=ROOT)
        assert proc.returncode in (1, 2), (what, proc.returncode, proc.stderr)
        # one line of refusal (the robot's own model warnings, e.g. the Panda's <dynamics>, are lines of their own)
        refusal = [x for x in proc.stderr.strip().splitlines() if ": warning: " not in x]
        assert "Traceback" not in proc.stderr and len(refusal) == 1, (what, proc.stderr)
        assert str(path) in proc.stderr, (what, proc.stderr)


def test_cartesian_poses_are_reached_and_an_unreachable_one_is_refused_by_index():
    p = hc.presets["panda"]
    nom = p.nominal()
    home = ex.preset_home(p, nom)
    m, data = nom.model, nom.model.createData()
    pin.framesForwardKinematics(m, data, home)
    fid = m.getFrameId(p.ee_frame)
    x0, R0 = data.oMf[fid].translation.copy(), data.oMf[fid].rotation.copy()
    quat = pin.Quaternion(R0).coeffs()  # x, y, z, w
    poses = [x0 + [0.1, 0.0, 0.0], [*(x0 + [0.1, 0.1, -0.05]), *quat], x0 + [0.0, 0.1, 0.0]]
    ref = hc.trajectories.cartesian(nom, p.ee_frame, poses, q_start=home)
    for k, t in enumerate(ref.knots[1:]):
        pin.framesForwardKinematics(m, data, ref(t)[0])
        np.testing.assert_allclose(data.oMf[fid].translation, np.asarray(poses[k])[:3], atol=1e-4)
    pin.framesForwardKinematics(m, data, ref(ref.knots[2])[0])
    np.testing.assert_allclose(data.oMf[fid].rotation, R0, atol=1e-4)  # the oriented pose keeps the orientation
    with pytest.raises(TrajectoryError, match="pose 1 of 'panda_hand' is not reachable: .* misses it by"):
        hc.trajectories.cartesian(nom, p.ee_frame, [poses[0], x0 + [3.0, 0.0, 0.0]], q_start=home)


def test_waypoint_files_and_the_commands_that_take_them(tmp_path):
    """A JSON waypoint file: checked by `hybridctl trajectory` (exit 0, a plot), run by `hybridctl run
    --trajectory` (the arm starts on its first point, the record names the reference), refused by name when a
    key or a joint is wrong."""
    nom = hc.presets["panda"].nominal()
    names = [nom.model.names[j] for j in range(1, nom.model.njoints)]
    home = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
    spec = {"joints": names, "waypoints": [home, [0.5, -0.3, 0, -2.0, 0, 1.8, 0.785], home], "hold": 0.2}
    path = tmp_path / "pick.json"
    path.write_text(json.dumps(spec))
    ref = hc.trajectories.load(path, nom)
    assert isinstance(ref, hc.trajectories.Waypoints) and ref.hold == 0.2
    cli = [sys.executable, "-m", "hybridctl.cli"]
    proc = subprocess.run([*cli, "trajectory", str(path), "--robot", "panda", "--plot", str(tmp_path / "p.png"),
                           "--json", str(tmp_path / "report.json")], capture_output=True, text=True, timeout=120,
                          cwd=ROOT, env={"MPLBACKEND": "Agg", "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "p.png").stat().st_size > 0
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["worst_ratio"] <= 1.0 and set(report["joints"]) == set(names)
    proc = subprocess.run([*cli, "run", "--robot", "panda", "--controller", "ctc", "--trajectory", str(path), "--out",
                           str(tmp_path / "run")], capture_output=True, text=True, timeout=300, cwd=ROOT,
                          env={"MPLBACKEND": "Agg", "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["reference"]["kind"] == "waypoints"
    assert summary["duration"] == pytest.approx(ref.end_time + ex.SETTLE, abs=1e-3)
    r = hc.SimResult.load(tmp_path / "run" / "run.npz")
    np.testing.assert_allclose(r.q[0], home, atol=1e-12)
    for broken, pattern in ((dict(spec, speed=2), "unknown keys \\['speed'\\]"),
                            (dict(spec, joints=names[:-1]), "missing \\['panda_joint7'\\]"),
                            (dict(spec, waypoints=[home]), "K >= 2 configurations"),
                            (dict(spec, limits={"velocity": -1.0}), "velocity_limit must be > 0")):
        path.write_text(json.dumps(broken))
        with pytest.raises(hc.HybridCtlError, match=pattern):
            hc.trajectories.load(path, nom)


@pytest.fixture(scope="module")
def two_link_motion(tmp_path_factory):
    """A short two-link waypoint file (the paper's arm has no URDF velocity limit: the file gives one)."""
    path = tmp_path_factory.mktemp("motion") / "two_link.json"
    path.write_text(json.dumps({"joints": ["joint1", "joint2"], "waypoints": [[0.0, 0.0], [0.4, -0.3], [0.1, 0.2]],
                                "limits": {"velocity": 3.0}}))
    return path


def test_a_campaign_runs_every_sample_on_the_users_motion(tmp_path, two_link_motion):
    """sweep(trajectory=): each record's run tracks the file (its reference starts where the file does), the
    config names the file so --resume runs the same campaign, and the resume command carries it."""
    from hybridctl.studies.campaign import resume_command, sweep

    nom = hc.presets["two_link"].nominal()
    ref = hc.trajectories.load(two_link_motion, nom)
    out = tmp_path / "c"
    summary = sweep(out, robot="two_link", controllers=("ctc", "hybrid"), samples=2, duration=0.3, workers=1,
                    trajectory=two_link_motion, progress=False, log=lambda *a: None)
    assert summary["runs"] == 4 and summary["errors"] == 0
    cfg = json.loads((out / "campaign.json").read_text())["config"]
    assert cfg["trajectory"] == str(two_link_motion.resolve())
    assert f"--trajectory {two_link_motion.resolve()}" in resume_command(cfg, out)
    from hybridctl.studies.tasks import Task, run_one

    task = Task.of("two_link/default", "ctc", hc.scenarios.get("two_link/default").sample(0, 0), 0.3,
                   trajectory=str(two_link_motion))
    plain = Task.of("two_link/default", "ctc", hc.scenarios.get("two_link/default").sample(0, 0), 0.3)
    assert run_one(task)["L2"] != run_one(plain)["L2"]  # the motion, not the preset's reference
    del ref


def test_certify_and_tune_take_the_users_motion(tmp_path, two_link_motion):
    """certify --trajectory covers the whole reference (its horizon is the motion's end); tune(trajectory=) runs
    its trials on it and records the file in its config."""
    from hybridctl.studies.tune import tune

    proc = subprocess.run([sys.executable, "-m", "hybridctl.cli", "certify", "--robot", "two_link", "--trajectory",
                           str(two_link_motion), "--spread", "mass=0.05,com=0.002", "--out",
                           str(tmp_path / "cert.json"), "--states", "8"],
                          capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode in (0, 1), proc.stderr  # 1: certified nothing, still a certificate
    cert = json.loads((tmp_path / "cert.json").read_text())
    ref = hc.trajectories.load(two_link_motion, hc.presets["two_link"].nominal())
    assert cert["horizon"] == pytest.approx(ref.end_time)
    res = tune(tmp_path / "t", robot="two_link", controllers=("smc",), trials=1, train_plants=1, test_plants=1,
               sampler_seeds=1, duration=0.1, workers=1, trajectory=two_link_motion, log=lambda *a: None)
    assert res["errors"] == 0
    assert json.loads((tmp_path / "t" / "tune.json").read_text())["config"]["trajectory"] == str(
        two_link_motion.resolve())


def test_run_starts_on_the_reference_unless_told_otherwise(tmp_path, two_link_motion):
    from hybridctl.studies.run import run

    r, _ = run(robot="two_link", controller="ctc", trajectory=two_link_motion, duration=0.05, log=lambda *a: None)
    np.testing.assert_allclose(r.q[0], [0.0, 0.0])
    r, _ = run(robot="two_link", controller="ctc", trajectory=two_link_motion, duration=0.05, q0="0.3,-0.2",
               log=lambda *a: None)
    np.testing.assert_allclose(r.q[0], [0.3, -0.2]) and np.testing.assert_allclose(r.v[0], 0.0)
    with pytest.raises(hc.ParameterError, match="q0 'a,b': expected 2 numbers"):
        run(robot="two_link", controller="ctc", q0="a,b", duration=0.05, log=lambda *a: None)
