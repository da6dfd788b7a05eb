"""Every user error of the CLI is one line on stderr and exit code 2, with nothing written (issue 14, item 7)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from hybridctl.cli import main

REPO = Path(__file__).resolve().parents[1]


def _cli(argv, capsys):
    """Run ``hybridctl argv`` in-process; returns (exit code, stdout, stderr)."""
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


def _setup_file(tmp):
    (tmp / "afile").write_text("x")


def _setup_corrupt_campaign(tmp):
    (tmp / "camp").mkdir()
    (tmp / "camp" / "campaign.json").write_text('{"config": {"robot": "two_lin')
    (tmp / "camp" / "samples.jsonl").write_text("")


def _setup_garbage_result(tmp):
    (tmp / "bad.npz").write_bytes(b"PK\x03\x04 not really a zip")


SWEEP = ["sweep", "--robot", "two_link", "--controllers", "ctc", "--samples", "2"]

#: (id, argv with {tmp}, setup, expected words in the message)
CASES = [
    ("run --out is a file", ["run", "--robot", "two_link", "--duration", "0.01", "--out", "{tmp}/afile"],
     _setup_file, "is not a folder"),
    ("run --out under a file", ["run", "--robot", "two_link", "--duration", "0.01", "--out", "{tmp}/afile/sub"],
     _setup_file, "is a file, not a folder"),
    ("run --perturb seed=abc", ["run", "--robot", "two_link", "--perturb", "seed=abc"], None, "seed"),
    ("run --perturb mass=heavy", ["run", "--robot", "two_link", "--perturb", "mass=heavy"], None, "number"),
    ("run --seed -1", ["run", "--robot", "two_link", "--seed", "-1"], None, "--seed"),
    ("run --duration 1e9", ["run", "--robot", "two_link", "--duration", "1e9"], None, "memory"),
    ("run --duration inf", ["run", "--robot", "two_link", "--duration", "inf"], None, "finite"),
    ("run --dt 0", ["run", "--robot", "two_link", "--dt", "0"], None, "--dt"),
    ("run --dt not dividing", ["run", "--robot", "two_link", "--duration", "0.1", "--dt", "0.003"], None,
     "whole number of control periods"),
    ("run two-DoF controller on six DoF", ["run", "--robot", "ur5", "--controller", "hybrid_paper",
                                           "--duration", "0.01"], None, "two-link"),
    ("run unknown robot", ["run", "--robot", "ur55"], None, "valid presets"),
    ("sweep unknown robot", ["sweep", "--robot", "ur55", "--out", "{tmp}/s"], None, "any example-robot-data name"),
    ("sweep missing URDF", ["sweep", "--urdf", "{tmp}/no.urdf", "--out", "{tmp}/s"], None, "URDF file not found"),
    ("certify unknown robot", ["certify", "--robot", "ur55"], None, "any example-robot-data name"),
    ("tune unknown robot", ["tune", "--robot", "ur55", "--out", "{tmp}/t"], None, "any example-robot-data name"),
    ("sweep --dt 0", [*SWEEP, "--dt", "0", "--out", "{tmp}/s"], None, "--dt"),
    ("sweep --dt not dividing", [*SWEEP, "--duration", "0.1", "--dt", "0.003", "--out", "{tmp}/s"], None,
     "whole number of control periods"),
    ("sweep --duration inf", [*SWEEP, "--duration", "inf", "--out", "{tmp}/s"], None, "finite"),
    ("sweep --duration 1e9", [*SWEEP, "--duration", "1e9", "--out", "{tmp}/s"], None, "memory"),
    ("sweep two-DoF controller on six DoF", ["sweep", "--robot", "ur5", "--controllers", "ctc,hybrid_paper",
                                             "--samples", "2", "--duration", "0.1", "--out", "{tmp}/s"], None,
     "cannot drive 'ur5'"),
    ("sweep --seed -1", [*SWEEP, "--seed", "-1", "--out", "{tmp}/s"], None, "--seed"),
    ("sweep --samples 0", [*SWEEP[:-1], "0", "--out", "{tmp}/s"], None, "--samples"),
    ("sweep --workers 0", [*SWEEP, "--workers", "0", "--out", "{tmp}/s"], None, "--workers"),
    ("sweep --address without Ray", [*SWEEP, "--address", "127.0.0.1:9", "--out", "{tmp}/s"], None,
     "--backend ray"),
    ("sweep unknown controller", ["sweep", "--robot", "two_link", "--controllers", "ctc,pid", "--out", "{tmp}/s"],
     None, "unknown controllers"),
    ("sweep a controller twice", ["sweep", "--robot", "two_link", "--controllers", "ctc,ctc", "--out", "{tmp}/s"],
     None, "twice"),
    ("sweep --out is a file", [*SWEEP, "--duration", "0.01", "--out", "{tmp}/afile"], _setup_file,
     "not a folder"),
    ("sweep --resume with a corrupt campaign.json", [*SWEEP, "--duration", "0.01", "--out", "{tmp}/camp",
                                                     "--resume"], _setup_corrupt_campaign, "cannot be read"),
    ("sweep --resume on nothing", [*SWEEP, "--duration", "0.01", "--out", "{tmp}/none", "--resume"], None,
     "no campaign to resume"),
    ("reproduce --duration inf", ["reproduce", "--duration", "inf", "--out", "{tmp}/r"], None, "finite"),
    ("reproduce --workers 0", ["reproduce", "--workers", "0", "--out", "{tmp}/r"], None, "--workers"),
    ("reproduce --seeds 0", ["reproduce", "--seeds", "0", "--out", "{tmp}/r"], None, "--seeds"),
    ("reproduce --duration 1e9", ["reproduce", "--duration", "1e9", "--out", "{tmp}/r"], None, "memory"),
    ("reproduce --out is a file", ["reproduce", "--out", "{tmp}/afile"], _setup_file, "not a folder"),
    ("reproduce unknown case", ["reproduce", "--cases", "ctc,nope", "--out", "{tmp}/r"], None, "nope"),
    ("replay a garbage file", ["replay", "{tmp}/bad.npz", "--no-wait"], _setup_garbage_result,
     "not a hybridctl result"),
    ("unknown subcommand option", ["run", "--robot", "two_link", "--sped", "2"], None, "unrecognized"),
]


@pytest.mark.parametrize("argv, setup, words", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_user_error_is_one_line_exit_2_nothing_written(argv, setup, words, tmp_path, capsys):
    if setup is not None:
        setup(tmp_path)
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    code, out, err = _cli([a.format(tmp=tmp_path) for a in argv], capsys)
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1 and "Traceback" not in err, err
    assert "error:" in lines[0] and words in lines[0], lines[0]
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before  # nothing written


def test_read_only_files_are_replaced_not_failed(tmp_path, capsys):
    """An existing read-only summary.json / run.npz is replaced atomically (the folder is writable)."""
    out = tmp_path / "r"
    out.mkdir()
    for name in ("summary.json", "run.npz", "plot.png"):
        (out / name).write_text("old")
        os.chmod(out / name, 0o444)
    code, _, err = _cli(["run", "--robot", "two_link", "--controller", "ctc", "--duration", "0.02", "--out",
                         str(out)], capsys)
    assert code == 0, err
    assert json.loads((out / "summary.json").read_text())["controller"] == "ctc"
    assert sorted(p.name for p in out.iterdir()) == ["plot.png", "run.npz", "summary.json"]  # no temporary files


def test_broken_pipe_exits_quietly():
    """`hybridctl ... | head -c 10`: the reader leaves early; no traceback, no 'Exception ignored' noise."""
    code = ("import sys, hybridctl.cli as c; sys.argv = ['hybridctl', 'run', '--robot', 'two_link', '--controller', "
            "'ctc', '--duration', '0.02']; sys.exit(c.main())")
    p = subprocess.Popen([sys.executable, "-c", code], cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    p.stdout.close()  # the reader is gone before anything is printed
    _, err = p.communicate(timeout=120)
    assert p.returncode == 0, err.decode()
    assert err.decode().strip() == "", err.decode()



def test_python_dash_m_hybridctl_is_the_command_line():
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-m", "hybridctl", "--help"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0 and "serve-robot" in done.stdout, done.stderr
