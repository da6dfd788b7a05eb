"""Ctrl-C inside a compiled loop is an interrupt, never a failed run.

Found by ``test_tune.py``'s Ctrl-C test failing 1 time in 6: a SIGINT that lands while numba's compiled loop runs
comes out of the call as ``SystemError: CPUDispatcher(...) returned a result with an exception set`` (the
KeyboardInterrupt is its ``__cause__``), which the campaign's and tune's "one odd run is recorded" handlers took for
a run's error: the run was scored as failed and the Ctrl-C was lost (tune ran on to the end, exit 1).
"""

from __future__ import annotations

import os
import signal
import threading
import time

import pytest

import hybridctl as hc
from hybridctl.errors import raise_if_interrupted
from hybridctl.studies.tasks import Task, run_one


def _interrupted(call, after: float):
    """``call()`` with a real SIGINT sent to this process ``after`` seconds in; what it returned or raised."""
    timer = threading.Timer(after, os.kill, (os.getpid(), signal.SIGINT))
    timer.start()
    try:
        return call()
    finally:
        timer.cancel()
        timer.join()


def test_a_sigint_in_the_compiled_loop_stops_the_run():
    scen = hc.scenarios.get("panda/default")
    task = Task.of(scen, "ctc", scen.sample(0, 0), 30.0, 1e-3)
    run_one(Task.of(scen, "ctc", scen.sample(0, 0), 0.2, 1e-3))  # compiled and warm
    t0 = time.perf_counter()
    assert run_one(task)["status"] == "ok"
    wall = time.perf_counter() - t0
    for fraction in (0.3, 0.5, 0.7):
        with pytest.raises(KeyboardInterrupt):
            rec = _interrupted(lambda: run_one(task), fraction * wall)
            pytest.fail(f"SIGINT at {fraction:.0%} of the run was recorded as {rec['status']}: {rec.get('error')}")


def test_the_chain_is_read():
    try:
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as ki:
            raise SystemError("returned a result with an exception set") from ki
    except SystemError as exc:
        with pytest.raises(KeyboardInterrupt):
            raise_if_interrupted(exc)
    raise_if_interrupted(ValueError("a run's own error"))  # returns: not an interrupt
