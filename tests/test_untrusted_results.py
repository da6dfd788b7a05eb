"""``replay`` of a crafted run.npz (issue 24, defects 3 and 4): typed header fields, a sane time vector, no bomb.

Old outcomes (measured on 0.2.0): ``meta.nq = "abc"``, ``gravity = "abc"``, ``dof_names = 5``, ``locked_joints = 5``,
``nv = [2]``, time backwards or all infinite, perturbation scales of 1e300 with the URDF gone, and 100 000 nested
brackets in the header each printed a traceback (exit 1); a 3.1 MB file declaring a (2e8, 2) ``q`` made replay
allocate 3.3 GB for 17 s before refusing it. Now each is one ResultFileError line, the bomb refused from the
member's .npy header before anything is decompressed.
"""

from __future__ import annotations

import copy
import io
import json
import tracemalloc
import zipfile

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import hybridctl as hc
from hybridctl.errors import HybridCtlError, ResultFileError
from hybridctl.results import SimResult, robots_from_result


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    exp = hc.Experiment.from_preset(hc.presets["two_link"])
    path = tmp_path_factory.mktemp("npz") / "run.npz"
    exp.run(exp.controller("ctc"), T=0.05).save(path)
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    return path, arrays, json.loads(str(arrays["header"][()]))


def _write(tmp_path, arrays, header, name="c.npz"):
    a = dict(arrays)
    a["header"] = np.array(header if isinstance(header, str) else json.dumps(header))
    path = tmp_path / name
    np.savez_compressed(path, **a)
    return path


def _meta(key, value):
    def f(h):
        h["meta"][key] = value
    return f


def _gone_with(scale):
    def f(h):
        h["meta"]["actual_urdf"] = "/nonexistent/x.urdf"
        h["meta"]["perturbation"]["inputs"].update(mass_scale=scale, length_scale=scale)
    return f


HEADER_CASES = {
    "nq = 'abc'": _meta("nq", "abc"), "nv = [2]": _meta("nv", [2]), "nq = true": _meta("nq", True),
    "gravity = 'abc'": _meta("gravity", "abc"), "gravity of 2": _meta("gravity", [0, 0]),
    "dof_names = 5": _meta("dof_names", 5), "locked_joints = 5": _meta("locked_joints", 5),
    "robot = 5": _meta("robot", 5), "dt = -1": _meta("dt", -1), "T = 'x'": _meta("T", "x"),
    "perturbation scales 1e300, URDF gone": _gone_with(1e300), "perturbation seed 'x'": lambda h: h["meta"][
        "perturbation"].__setitem__("seed", "x"),
}


@pytest.mark.parametrize("name", sorted(HEADER_CASES))
def test_crafted_header_fields_are_one_line_errors(name, saved, tmp_path):
    _, arrays, header = saved
    h = copy.deepcopy(header)
    HEADER_CASES[name](h)
    path = _write(tmp_path, arrays, h)
    with pytest.raises(ResultFileError) as info:
        robots_from_result(SimResult.load(path))
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("how", ["backwards", "inf", "nan", "constant"])
def test_time_must_be_finite_and_increasing(how, saved, tmp_path):
    _, arrays, header = saved
    t = arrays["t"].copy()
    t = {"backwards": t[::-1].copy(), "inf": np.full_like(t, np.inf), "nan": np.where(t > 0.02, np.nan, t),
         "constant": np.zeros_like(t)}[how]
    with pytest.raises(ResultFileError, match="time vector"):
        SimResult.load(_write(tmp_path, {**arrays, "t": t}, header))


def test_a_deeply_nested_header_is_one_line(saved, tmp_path):
    _, arrays, header = saved
    text = json.dumps(header)[:-1] + ', "x": ' + "[" * 100_000 + "]" * 100_000 + "}"
    with pytest.raises(ResultFileError, match="nested too deeply"):
        SimResult.load(_write(tmp_path, arrays, text))


def _bomb(tmp_path, arrays, member="q", shape=(200_000_000, 2)):
    """An .npz whose ``member`` declares ``shape`` and holds its zeros compressed (a few MB for 3.2 GB)."""
    path = tmp_path / "bomb.npz"
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for k, v in arrays.items():
            if k != member:
                buf = io.BytesIO()
                np.lib.format.write_array(buf, v)
                zf.writestr(k + ".npy", buf.getvalue())
        with zf.open(member + ".npy", "w", force_zip64=True) as f:
            np.lib.format.write_array_header_1_0(f, {"descr": "<f8", "fortran_order": False, "shape": shape})
            f.write(bytes(2**20))  # the rest is never read
    return path


@pytest.mark.parametrize("member,shape", [("q", (200_000_000, 2)), ("t", (400_000_000,)), ("part/tau0", (50, 10**8)),
                                          ("signal/x", (10**9,)), ("q", (51, 2, 10**7))])
def test_a_decompression_bomb_is_refused_from_its_declared_shape(member, shape, saved, tmp_path):
    _, arrays, _ = saved
    path = _bomb(tmp_path, arrays, member, shape)
    tracemalloc.start()
    try:
        with pytest.raises(ResultFileError, match="declares"):
            SimResult.load(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 50 * 2**20, peak


def test_the_valid_file_still_loads_and_rebuilds(saved):
    path, _, _ = saved
    r = SimResult.load(path)
    actual, nominal = robots_from_result(r)
    assert r.q.shape == (51, 2) and nominal.nq == 2


# -- property: mutations of a valid run.npz, then the rebuild replay does: one-line errors, bounded memory ---------
_LEAF = st.one_of(st.none(), st.booleans(), st.integers(-10**20, 10**20), st.floats(allow_nan=False),
                  st.sampled_from([1e300, -1e300, 0, -1, 1e-300]), st.text(max_size=6),
                  st.lists(st.floats(-10, 10), max_size=4), st.lists(st.text(max_size=3), max_size=3),
                  st.dictionaries(st.text(max_size=3), st.integers(), max_size=2))
_META_KEYS = ["nq", "nv", "T", "dt", "gravity", "dof_names", "locked_joints", "robot", "nominal_robot", "nominal_urdf",
              "actual_urdf", "perturbation", "q0"]


@pytest.mark.filterwarnings("ignore:the rebuilt actual arm")
@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_property_crafted_results_give_one_line_errors(saved, tmp_path, data):
    _, arrays, header = saved
    arrays, h = dict(arrays), copy.deepcopy(header)
    for _ in range(data.draw(st.integers(1, 3))):
        kind = data.draw(st.sampled_from(["meta", "drop_meta", "perturb_input", "array", "shape"]))
        if kind == "meta":
            h["meta"][data.draw(st.sampled_from(_META_KEYS))] = data.draw(_LEAF)
        elif kind == "drop_meta":
            h["meta"].pop(data.draw(st.sampled_from(_META_KEYS)), None)
        elif kind == "perturb_input" and isinstance(h["meta"].get("perturbation"), dict):
            h["meta"]["actual_urdf"] = "/nonexistent/x.urdf"
            inputs = h["meta"]["perturbation"].setdefault("inputs", {})
            if isinstance(inputs, dict):
                inputs[data.draw(st.sampled_from(["mass_scale", "length_scale", "inertia_scale", "payload",
                                                  "mass_spread", "com_spread", "seed"]))] = data.draw(_LEAF)
        elif kind == "array":  # a value of a non-empty array (an empty one has no element to spoil)
            key = data.draw(st.sampled_from(sorted(k for k in arrays if k != "header" and arrays[k].size)))
            a = arrays[key].astype(float)
            a.flat[data.draw(st.integers(0, a.size - 1))] = data.draw(st.sampled_from([np.nan, np.inf, -1e300, 0.0]))
            arrays[key] = a
        else:
            key = data.draw(st.sampled_from(sorted(k for k in arrays if k != "header")))
            arrays[key] = np.zeros(data.draw(st.sampled_from([(0,), (52,), (51, 3), (51,), (50, 2, 1)])))
    path = _write(tmp_path, arrays, h)
    tracemalloc.start()
    try:
        r = SimResult.load(path)
        robots_from_result(r)
    except HybridCtlError as exc:
        assert str(exc) and "\n" not in str(exc).strip(), str(exc)
    finally:
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    assert peak < 200 * 2**20


def test_a_run_shorter_than_its_arm_has_joints_loads_again(tmp_path):
    """A per-joint vector (the saturation counts, (nv,)) is not a time series: a 1-period UR5 run (2 samples, 6
    joints) saves and loads (the header check refused it, which lost the record of a live run stopped at once)."""
    import hybridctl as hc

    exp = hc.Experiment.from_preset(hc.presets["ur5"], 0, T=1e-3)
    r = exp.run(exp.controller("ctc"), progress=False)
    r.save(tmp_path / "run.npz")
    back = hc.SimResult.load(tmp_path / "run.npz")
    assert len(back.t) == 2 and back.saturation["count"].shape == (6,)


def test_a_fifo_or_folder_is_named_for_what_it_is(tmp_path):
    """A FIFO or a folder where a result should be is not "no such result file" (it exists): the error says
    what it is, and a FIFO is never opened (no hang)."""
    import os

    fifo = tmp_path / "f.npz"
    os.mkfifo(fifo)
    with pytest.raises(ResultFileError, match=r"not a regular file \(a device, FIFO or socket\)"):
        SimResult.load(fifo)
    (tmp_path / "d.npz").mkdir()
    with pytest.raises(ResultFileError, match="is a folder"):
        SimResult.load(tmp_path / "d.npz")
    with pytest.raises(ResultFileError, match="no such result file"):
        SimResult.load(tmp_path / "missing.npz")
