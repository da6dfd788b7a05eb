"""A Ctrl-C while `hybridctl tune`'s workers start (issue 24): the terminal's SIGINT reaches every process of the
group, the workers included while they are still importing hybridctl. Before, each spawned worker then printed a
KeyboardInterrupt traceback (the parent's "interrupted" line under several of them); now the workers start with
SIGINT blocked and ignore it, the parent alone handles it: exit 130, one message, no traceback, no worker left."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
ARGS = ["--robot", "two_link", "--controllers", "smc", "--trials", "3", "--train-plants", "2", "--test-plants", "2",
        "--sampler-seeds", "1", "--duration", "0.2", "--workers", "2"]


def _children(pid: int) -> list[int]:
    """The pids whose parent is ``pid`` (from /proc)."""
    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat", "rb") as fh:
                    if int(fh.read().rsplit(b")", 1)[1].split()[1]) == pid:
                        out.append(int(entry))
            except (OSError, ValueError, IndexError):
                continue
    return out


@pytest.mark.parametrize("delay", [0.0, 0.2, 0.5, 0.9])
def test_ctrl_c_to_the_group_while_the_workers_start_prints_no_traceback(tmp_path, delay):
    out = tmp_path / "t"
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "PYTHONPATH": str(REPO)}
    p = subprocess.Popen([sys.executable, "-m", "hybridctl.cli", "tune", *ARGS, "--out", str(out)], cwd=REPO, env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not (out / "tune.json").is_file() and p.poll() is None:
        time.sleep(0.01)  # tune.json is written just before the pool starts its workers
    time.sleep(delay)
    workers = _children(p.pid)
    try:
        os.killpg(p.pid, signal.SIGINT)  # a terminal's Ctrl-C: the parent and every worker
    except ProcessLookupError:
        pass
    try:
        _, err = p.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        pytest.fail(f"tune hung after SIGINT at {delay} s")
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert p.returncode in (0, 130), err
    if p.returncode == 130:
        assert "--resume" in err, err
    time.sleep(0.5)
    assert not [w for w in workers if os.path.exists(f"/proc/{w}") and open(f"/proc/{w}/stat").read().split()[2]
                not in "ZX"], "a worker outlived the study"
