"""A certificate file is untrusted (issue 24, defect 1): verified before it is believed.

Each mutation below was accepted by the old loader: scaled P, ρ = 10⁶ or −1 gave a campaign that exited 0 with
every sample "covered"; ρ = +inf crashed it after all its runs; a NaN, a wrong P shape, a negative γ or a bad Kp
surfaced only as one error record per run. Now each is refused before a run starts, naming the field.
"""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import hybridctl as hc
from hybridctl import experiment as ex
from hybridctl.certificate import Certificate, Spread, certify, check_run, load_certificate, verify_certificate
from hybridctl.cli import main
from hybridctl.errors import HybridCtlError, ModelMismatchError, ParameterError

TWO = hc.presets["two_link"]


@pytest.fixture(scope="module")
def nominal():
    return TWO.nominal()


@pytest.fixture(scope="module")
def good(nominal, tmp_path_factory):
    cert = certify(nominal, Spread(mass=0.05, com=0.002), ex.preset_reference(TWO, nominal), gains=(TWO.Kp, TWO.Kv),
                   horizon=2.0, states=12, plants=20, try_gains=())
    path = cert.save(tmp_path_factory.mktemp("cert") / "good.json")
    return json.loads(path.read_text())


def _scale_P(d):
    d["P"] = (np.array(d["P"]) * 1e-6).tolist()


def _set(key, value):
    def f(d):
        d[key] = value
    return f


def _P00(value):
    def f(d):
        d["P"][0][0] = value
    return f


MUTATIONS = {  # name: (mutation, the field the refusal names)
    "P scaled by 1e-6": (_scale_P, "'P'"),
    "rho = 1e6": (_set("rho", 1e6), "'rho'"),
    "rho = -1": (_set("rho", -1.0), "'rho'"),
    "rho = +inf": (_set("rho", {"float": "inf"}), "'rho'"),
    "gamma NaN": (_set("gamma", {"float": "nan"}), "'gamma'"),
    "P NaN": (_P00(float("nan")), "'P'"),
    "P of the wrong shape": (_set("P", np.eye(3).tolist()), "'P'"),
    "P not symmetric": (lambda d: d["P"][0].__setitem__(1, d["P"][0][1] + 1.0), "'P'"),
    "P not positive definite": (lambda d: d.__setitem__("P", (-np.array(d["P"])).tolist()), "'P'"),
    "negative gamma": (lambda d: d.__setitem__("gamma", -d["gamma"]), "'gamma'"),
    "bad Kp": (_set("Kp", [[-1.0, 0.0], [0.0, -1.0]]), "'Kp'"),
    "fraction 2": (_set("fraction", 2.0), "'fraction'"),
    "certified with fraction 0.5": (_set("fraction", 0.5), "'certified'"),
    "a smaller b in the cover": (lambda d: d["cover"].__setitem__("b", d["cover"]["b"] / 10), "'Ea'"),
    "residual lies": (_set("residual", -100.0), "'residual'"),
    "certified spread inflated": (lambda d: d["certified_spread"].__setitem__("mass", 0.5), "'certified_spread'"),
    "nv a string": (_set("nv", "abc"), "nv"),
}


@pytest.mark.parametrize("name", sorted(MUTATIONS))
def test_a_mutated_certificate_is_refused_naming_the_field(name, good, nominal, tmp_path):
    mutate, field = MUTATIONS[name]
    d = copy.deepcopy(good)
    mutate(d)
    path = tmp_path / "c.json"
    path.write_text(json.dumps(d))
    with pytest.raises(ParameterError) as info:
        load_certificate(path, nominal)
    msg = str(info.value)
    assert field in msg and "\n" not in msg, msg
    with pytest.raises(ParameterError):
        Certificate.from_dict(d)  # the worker's path verifies too


def test_the_valid_certificate_loads_and_records_its_nominal_model(good, nominal, tmp_path):
    path = tmp_path / "c.json"
    path.write_text(json.dumps(good))
    cert = load_certificate(path, nominal)
    assert good["nominal_model"] == hc.certificate.nominal_fingerprint(nominal)
    assert verify_certificate(cert) is cert
    other = copy.deepcopy(good)
    other["nominal_model"] = "0" * 16
    path.write_text(json.dumps(other))
    with pytest.raises(ModelMismatchError, match="nominal_model"):
        load_certificate(path, nominal)


def test_a_certificate_changed_in_memory_is_never_reported_covered(good, nominal):
    import dataclasses

    cert = Certificate.from_dict(good, nominal)
    bad = dataclasses.replace(cert, P=cert.P * 1e-6)
    with pytest.raises(ParameterError, match="'P'"):
        check_run(bad, None)


@pytest.mark.parametrize("name", ["P scaled by 1e-6", "rho = 1e6", "rho = -1", "rho = +inf", "bad Kp"])
def test_sweep_refuses_the_certificate_before_any_run(name, good, tmp_path, capsys):
    mutate, field = MUTATIONS[name]
    d = copy.deepcopy(good)
    mutate(d)
    (tmp_path / "c.json").write_text(json.dumps(d))
    rc, err = _sweep(tmp_path, capsys, tmp_path / "c.json")
    assert rc == 2 and field in err and "Traceback" not in err and "\n" not in err, err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("content", [b"\xff\xfe\x00", b"[" * 100_000 + b"]" * 100_000, b"{" * 10, b""])
def test_unreadable_certificate_files_are_one_line_errors(content, tmp_path, nominal):
    (tmp_path / "c.json").write_bytes(content)
    with pytest.raises(ParameterError) as info:
        load_certificate(tmp_path / "c.json", nominal)
    assert "\n" not in str(info.value)


def test_a_device_or_folder_is_not_read(tmp_path):
    for path in ("/dev/zero", tmp_path):
        with pytest.raises(ParameterError, match="regular file|folder"):
            load_certificate(path)


# -- property: mutations of a valid certificate see only one-line hybridctl errors -------------------------------
_LEAVES = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6), st.sampled_from([0, -1, 1e300, -1e-300]),
                    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=5),
                    st.just({"float": "inf"}), st.just({"float": "nan"}), st.just({"float": "abc"}),
                    st.lists(st.floats(-10, 10), max_size=4), st.just([[1.0, 2.0], [3.0]]), st.just({}))


def _paths(d, prefix=()):
    yield prefix
    if isinstance(d, dict):
        for k, v in d.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(d, list) and d and not isinstance(d[0], (int, float)):
        for i, v in enumerate(d[:3]):
            yield from _paths(v, prefix + (i,))
    elif isinstance(d, list):
        for i in range(min(len(d), 3)):
            yield prefix + (i,)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_property_mutated_certificates_raise_only_one_line_hybridctl_errors(good, nominal, data):
    paths = [p for p in _paths(good) if p]
    d = copy.deepcopy(good)
    for _ in range(data.draw(st.integers(1, 3))):
        path = data.draw(st.sampled_from(paths))
        parent = d
        try:
            for k in path[:-1]:
                parent = parent[k]
            how = data.draw(st.sampled_from(["set", "delete", "scale"]))
            if how == "delete" and isinstance(parent, dict):
                parent.pop(path[-1], None)
            elif how == "scale" and isinstance(parent[path[-1]], float):
                parent[path[-1]] *= data.draw(st.sampled_from([1e-6, 1 + 1e-6, -1.0, 1e6]))
            else:
                parent[path[-1]] = data.draw(_LEAVES)
        except (KeyError, IndexError, TypeError):
            continue
    try:
        cert = Certificate.from_dict(d, nominal)
    except HybridCtlError as exc:
        assert str(exc) and "\n" not in str(exc)
        return
    # accepted: then every claim the campaign uses is what numpy recomputes
    assert verify_certificate(cert) is cert
    if cert.P is not None:
        assert np.linalg.eigvalsh(cert.P).min() > 0 and np.isfinite(cert.rho) and cert.rho > 0


# -- the cover's bounds are recomputed, never believed (issue 24: "a certificate that does not verify can never be
# reported as covered"): before, a spread edited upward with b, c left as they were verified and its sweep reported
# every sample covered, although b, c bound the model error of the smaller spread only.
def _spread_times(factor):
    def f(d):
        for key in ("spread", "certified_spread"):
            for k in ("mass", "com"):
                d[key][k] *= factor
        for key in ("cover", "full_cover"):
            for k in ("mass", "com"):
                d[key]["spread"][k] *= factor
    return f


def test_a_spread_edited_upward_is_refused_at_load(good, nominal, tmp_path):
    for factor in (2.0, 1.5, 10.0):
        d = copy.deepcopy(good)
        _spread_times(factor)(d)
        path = tmp_path / "c.json"
        path.write_text(json.dumps(d))
        with pytest.raises(ParameterError) as info:
            load_certificate(path, nominal)
        msg = str(info.value)
        assert "'cover.b'" in msg or "'cover.c'" in msg, msg
        assert "\n" not in msg
        with pytest.raises(ParameterError, match="cover"):
            Certificate.from_dict(d, nominal)  # the worker's path too


def test_a_spread_edited_downward_still_verifies(good, nominal):
    """A smaller spread than the bounds were computed for is covered by them (b, c only over-approximate)."""
    d = copy.deepcopy(good)
    _spread_times(0.5)(d)
    assert Certificate.from_dict(d, nominal).certified_spread.mass == good["certified_spread"]["mass"] * 0.5


def _sweep(tmp_path, capsys, certificate) -> tuple[int, str]:
    """`hybridctl sweep` of the two-link arm under ``certificate``: its exit code and what it printed on stderr."""
    rc = main(["sweep", "--robot", "two_link", "--controllers", "hybrid", "--samples", "2", "--duration", "0.3",
               "--workers", "1", "--out", str(tmp_path / "o"), "--certificate", str(certificate)])
    return rc, capsys.readouterr().err.strip()


def test_the_cover_states_edited_are_refused_by_the_sweep(good, tmp_path, capsys):
    """States moved off the campaign's reference (here: all at the first one) with the spread inflated."""
    d = copy.deepcopy(good)
    d["cover"]["q"] = [d["cover"]["q"][0]] * len(d["cover"]["q"])
    (tmp_path / "c.json").write_text(json.dumps(d))
    rc, err = _sweep(tmp_path, capsys, tmp_path / "c.json")
    assert rc == 2 and "'cover." in err and "Traceback" not in err and "\n" not in err, err
    assert not (tmp_path / "o").exists()


def test_a_certificate_along_another_reference_is_refused_by_the_sweep(nominal, tmp_path, capsys):
    """Certified along a still arm, swept along the preset's moving reference: its states cover nothing run."""
    q0 = np.asarray(ex.preset_reference(TWO, nominal)(0.0)[0], float)

    def still(t):
        return q0, np.zeros(2), np.zeros(2)

    cert = certify(nominal, Spread(mass=0.05, com=0.002), still, gains=(TWO.Kp, TWO.Kv), horizon=2.0, states=12,
                   plants=20, try_gains=())
    f = cert.save(tmp_path / "still.json")
    rc, err = _sweep(tmp_path, capsys, f)
    assert rc == 2 and "reference" in err and "Traceback" not in err and "\n" not in err, err


def test_sweep_refuses_a_spread_edited_upward_before_any_run(good, tmp_path, capsys):
    d = copy.deepcopy(good)
    _spread_times(2.0)(d)
    (tmp_path / "c.json").write_text(json.dumps(d))
    rc, err = _sweep(tmp_path, capsys, tmp_path / "c.json")
    assert rc == 2 and "'cover." in err and "Traceback" not in err and "\n" not in err, err
    assert not (tmp_path / "o").exists()


def test_the_nominal_model_fingerprint_is_required(good, nominal, tmp_path):
    d = copy.deepcopy(good)
    del d["nominal_model"]
    with pytest.raises(ParameterError, match="'nominal_model'") as info:
        Certificate.from_dict(d, nominal)
    assert "\n" not in str(info.value)
    with pytest.raises(ParameterError, match="'nominal_model'"):
        Certificate.from_dict(d)


def test_an_older_certificate_format_says_how_to_recertify(good, nominal):
    d = copy.deepcopy(good)
    d["format"] = "hybridctl-certificate-1"
    with pytest.raises(ParameterError) as info:
        Certificate.from_dict(d, nominal)
    msg = str(info.value)
    assert "hybridctl certify" in msg and "--out" in msg and "\n" not in msg, msg


def test_a_spread_inflated_in_memory_is_never_reported_covered(good, nominal):
    import dataclasses

    cert = Certificate.from_dict(good, nominal)
    big = dataclasses.replace(cert.certified_spread, mass=2 * cert.certified_spread.mass)
    bad = dataclasses.replace(cert, spread=big, certified_spread=big, cover=dataclasses.replace(cert.cover, spread=big))
    with pytest.raises(ParameterError, match="'cover.b'|'cover.c'"):
        check_run(bad, None)


def test_check_run_refuses_a_certificate_sampled_along_another_motion(nominal):
    """check_run (the library's path, no campaign to check the states against): a certificate whose cover was
    sampled along a still arm says nothing about a run along the preset's moving reference (before: reported)."""
    ref = ex.preset_reference(TWO, nominal)
    q0, v0, _ = ref(0.0)

    def still(t):
        return np.asarray(q0, float), np.zeros(2), np.zeros(2)

    kw = dict(gains=(TWO.Kp, TWO.Kv), horizon=2.0, states=12, plants=20, try_gains=())
    along = certify(nominal, Spread(mass=0.05, com=0.002), ref, **kw)
    other = certify(nominal, Spread(mass=0.05, com=0.002), still, **kw)
    r = hc.simulate(nominal, hc.HybridController(nominal, **along.controller_keywords()), ref, 1.0, q0=q0, v0=v0)
    assert check_run(along, r, actual=nominal)["in_box"]  # its own reference: checked as before
    with pytest.raises(ParameterError, match="'cover.q'|'cover.v'") as info:
        check_run(other, r, actual=nominal)
    assert "\n" not in str(info.value)


def test_a_sampled_cover_is_recomputed_too(nominal, tmp_path):
    """cover='sampled': the plants are redrawn from the cover's seed after its states; a genuine file verifies,
    its spread doubled does not."""
    cert = certify(nominal, Spread(mass=0.05, com=0.002), ex.preset_reference(TWO, nominal), gains=(TWO.Kp, TWO.Kv),
                   horizon=2.0, states=12, plants=20, try_gains=(), cover="sampled", seed=7)
    d = json.loads(cert.save(tmp_path / "s.json").read_text())
    assert Certificate.from_dict(d, nominal).cover.mode == "sampled"
    _spread_times(2.0)(d)
    with pytest.raises(ParameterError, match="'cover.b'|'cover.c'"):
        Certificate.from_dict(d, nominal)
