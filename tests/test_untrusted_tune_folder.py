"""A tuning study's folder is untrusted too (issue 24): ``hybridctl tune --resume`` reads tune.json and
evaluations.jsonl that anyone may have edited. A malformed record is dropped and its run done again, a malformed
tune.json is a one-line refusal, never a traceback. Before: a record whose ``chattering`` was a string or missing,
or whose ``design`` was a list, crashed the resumed study with a TypeError / KeyError / AttributeError; tune.json
was read whole, whatever its size or kind (a FIFO blocked for ever)."""

from __future__ import annotations

import copy
import json
import os
import shutil

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hybridctl.cli import main
from hybridctl.errors import HybridCtlError

ARGS = ["tune", "--robot", "two_link", "--controllers", "smc", "--trials", "2", "--train-plants", "1",
        "--test-plants", "1", "--sampler-seeds", "1", "--duration", "0.1", "--workers", "1"]


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """A finished tiny study: its records (parsed) and tune.json (text)."""
    out = tmp_path_factory.mktemp("tune") / "s"
    assert main(ARGS + ["--out", str(out)]) == 0
    recs = [json.loads(line) for line in (out / "evaluations.jsonl").read_text().splitlines()]
    return out, recs, (out / "tune.json").read_text()


def _resume(folder, capsys):
    try:
        rc = main(ARGS + ["--out", str(folder), "--resume"])
    except HybridCtlError as exc:  # main() prints library errors; one escaping it must still be one line
        rc, err = 1, str(exc)
    else:
        err = capsys.readouterr().err
    return rc, err


def _copy(study, tmp_path, recs=None, meta=None):
    out, good, text = study
    folder = tmp_path / "s"
    shutil.rmtree(folder, ignore_errors=True)
    shutil.copytree(out, folder)
    if recs is not None:
        (folder / "evaluations.jsonl").write_bytes(b"".join(r if isinstance(r, bytes) else
                                                             (json.dumps(r) + "\n").encode() for r in recs))
    if meta is not None:
        (folder / "tune.json").write_bytes(meta)
    return folder


@pytest.mark.parametrize("mutation", ["chattering a string", "chattering missing", "design a list",
                                      "L2w a list", "plant another index", "status a list"])
def test_a_malformed_record_is_run_again(mutation, study, tmp_path, capsys):
    recs = copy.deepcopy(study[1])
    r = recs[0]  # the default CTC's training run: its chattering is every trial's cap
    {"chattering a string": lambda: r.update(chattering="abc"), "chattering missing": lambda: r.pop("chattering"),
     "design a list": lambda: r.update(design=[1]), "L2w a list": lambda: r.update(L2w=[1.0]),
     "plant another index": lambda: r.update(plant=99), "status a list": lambda: r.update(status=[1])}[mutation]()
    folder = _copy(study, tmp_path, recs)
    capsys.readouterr()
    rc, err = _resume(folder, capsys)
    assert rc == 0 and "Traceback" not in err, err
    results = json.loads((folder / "results.json").read_text())
    assert results["runs"] == len(study[1])
    again = [json.loads(line) for line in (folder / "evaluations.jsonl").read_text().splitlines()]
    assert again[-1]["key"] == r["key"] and isinstance(again[-1]["chattering"], float)  # run again, recorded anew


@pytest.mark.parametrize("kind", ["fifo", "huge", "dev_zero"])
def test_tune_json_is_read_bounded(kind, study, tmp_path, capsys):
    folder = _copy(study, tmp_path)
    meta = folder / "tune.json"
    meta.unlink()
    if kind == "fifo":
        os.mkfifo(meta)
    elif kind == "dev_zero":
        meta.symlink_to("/dev/zero")
    else:
        meta.write_bytes(b" " * (2**20 * 65) + study[2].encode())
    rc, err = _resume(folder, capsys)
    assert rc in (1, 2) and "Traceback" not in err and "tune.json" in err and len(err.strip().splitlines()) == 1, err


# -- property: mutated folders see only one-line errors, never a traceback ----------------------------------------
_LEAVES = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6), st.sampled_from([0, -1, 1e300, 99]),
                    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=5), st.just({}), st.just([]),
                    st.lists(st.floats(-10, 10), max_size=3), st.just([[1.0], "x"]))
_BYTES = st.one_of(st.binary(max_size=30), st.just(b"\xff\xfe{}"), st.just(b"[" * 50_000 + b"]" * 50_000),
                   st.just(b'{"key": "default|ctc|None|None|train|0"'))


@st.composite
def _folders(draw, good, text):
    recs = copy.deepcopy(good)
    for _ in range(draw(st.integers(0, 3))):
        i = draw(st.integers(0, len(recs) - 1))
        if not isinstance(recs[i], dict):
            continue
        key = draw(st.sampled_from(sorted(recs[i])))
        how = draw(st.sampled_from(["set", "delete", "bytes", "repeat"]))
        if how == "set":
            recs[i][key] = draw(_LEAVES)
        elif how == "delete":
            recs[i].pop(key)
        elif how == "bytes":
            recs[i] = draw(_BYTES) + b"\n"
        else:
            recs.insert(draw(st.integers(0, len(recs))), copy.deepcopy(recs[i]))
    meta = None
    if draw(st.booleans()):
        d = json.loads(text)
        which = draw(st.sampled_from(["status", "config", "config.trials", "config.spaces", "bytes", "cut"]))
        if which == "bytes":
            meta = draw(_BYTES)
        elif which == "cut":
            meta = text.encode()[: draw(st.integers(0, len(text)))]
        else:
            parent, leaf = (d["config"], which.split(".")[1]) if "." in which else (d, which)
            parent[leaf] = draw(_LEAVES)
            meta = json.dumps(d).encode()
    return recs, meta


_PEAK = {}


def _peak_rise(name: str) -> int:
    """How far this test has raised the process's peak RSS [kB] since its first example began (the peak is the
    whole pytest process's: an absolute bound would judge the tests that ran before this one)."""
    import resource

    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak - _PEAK.setdefault(name, peak)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                   HealthCheck.too_slow, HealthCheck.data_too_large])
@given(data=st.data())
def test_property_mutated_tune_folders_resume_or_refuse_in_one_line(study, tmp_path, capsys, data):
    import signal

    recs, meta = data.draw(_folders(study[1], study[2]))
    folder = _copy(study, tmp_path, recs, meta)
    capsys.readouterr()
    _peak_rise("tune")

    def hang(*_):
        raise TimeoutError("tune --resume hung on a mutated folder")

    old = signal.signal(signal.SIGALRM, hang)
    signal.alarm(120)
    try:
        rc, err = _resume(folder, capsys)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    assert _peak_rise("tune") < 2**20  # kB: no example raises the peak by a GiB
    assert "Traceback" not in err, err
    if rc == 0:
        results = json.loads((folder / "results.json").read_text())
        assert results["runs"] == len(study[1])  # every run recorded once: the malformed ones were done again
    else:
        assert rc in (1, 2) and len(err.strip().splitlines()) == 1, err
