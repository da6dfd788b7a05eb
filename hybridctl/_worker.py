"""The local campaign workers' start-up: a forkserver preloaded with the worker side (issue 12, target (c)).

A ``hybridctl sweep`` on the local backend (:mod:`hybridctl.campaign`) runs its batches of the Monte Carlo
runs of the paper's controllers (the CTC of (3)-(5), the hybrid law of (10)-(13) with the H∞ term of LMI
(17)) in a process pool. Started by ``spawn``, each worker imports hybridctl (about 1 s) and loads the
compiled kernels from numba's on-disk cache (about 0.5 s) before its first run. Here the pool's processes
are forked from a *forkserver* that did that once, while the campaign's own process checks the settings
and designs the controllers (:func:`start`, called as soon as the settings are valid).

Ctrl-C: the forkserver is started with SIGINT blocked (a blocked signal stays blocked across exec, and in
every process forked from it), and its preload (:mod:`hybridctl._preload`, which imports the worker side
and calls :func:`load_cached_kernels`) sets SIGINT to ``SIG_IGN`` before CPython's forkserver saves the
handlers it restores in each child: a worker never sees a KeyboardInterrupt;
:func:`hybridctl.campaign._worker_init` then unblocks SIGINT, still ignored. In the campaign's process a
Ctrl-C is deferred while the workers start (:func:`deferred_sigint`). The forkserver is a child of the
campaign's process but closes every inherited file descriptor, so neither it nor the workers forked from
it hold the folder lock (an ``flock`` on ``<out>/.lock``).

A forkserver keeps the environment, working directory and ``sys.path`` it was started with; when they
differ from the current ones (a library caller changed ``HYBRIDCTL_CACHE``, say) it is started again, so
that the workers see what ``spawn`` workers would. Where there is no forkserver (not POSIX), or with
``HYBRIDCTL_START_METHOD=spawn``, the workers are spawned.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading

#: The module the forkserver imports before it forks any worker.
PRELOAD = "hybridctl._preload"

_started: tuple | None = None  # (environment, cwd, sys.path) of the forkserver this process started


def _conditions() -> tuple:
    return dict(os.environ), os.getcwd(), tuple(sys.path)


def start_method() -> str:
    """``"forkserver"`` where available (POSIX), else ``"spawn"``; ``HYBRIDCTL_START_METHOD`` chooses.

    Raises
    ------
    ParameterError
        ``HYBRIDCTL_START_METHOD`` is neither ``forkserver`` nor ``spawn``.
    """
    import multiprocessing as mp

    choice = os.environ.get("HYBRIDCTL_START_METHOD", "forkserver").strip().lower()
    if choice not in ("forkserver", "spawn"):
        from .errors import ParameterError

        raise ParameterError(f"HYBRIDCTL_START_METHOD must be 'forkserver' or 'spawn', got {choice!r}")
    return choice if choice in mp.get_all_start_methods() else "spawn"


@contextlib.contextmanager
def deferred_sigint():
    """Hold a Ctrl-C back while processes start: SIGINT blocked in this thread (so the processes it forks or
    execs start with it blocked) and, in the main thread, a handler that only notes it, re-raised at the exit
    under the handler it found (a KeyboardInterrupt by default).

    Blocking alone is not enough: a signal sent to the process goes to any thread that does not block it
    (numba's, a BLAS pool's, ...), whose C handler makes the main thread raise KeyboardInterrupt all the same.
    """
    noted = []
    old_handler = signal.getsignal(signal.SIGINT)  # None: a handler not set from Python, left alone
    main = threading.current_thread() is threading.main_thread() and old_handler is not None
    if main:
        signal.signal(signal.SIGINT, lambda *_: noted.append(True))
    old_mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)
        if main:
            signal.signal(signal.SIGINT, old_handler)
            if noted:
                signal.raise_signal(signal.SIGINT)


def _ensure_tracker() -> None:
    """Start multiprocessing's resource tracker, keeping this thread's signal mask (CPython's
    ``resource_tracker.ensure_running`` unblocks SIGINT and SIGTERM after it starts the tracker, which
    would undo the block that covers the workers' start)."""
    from multiprocessing import resource_tracker

    mask = signal.pthread_sigmask(signal.SIG_BLOCK, set())
    try:
        resource_tracker.ensure_running()
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)


#: Imported by the forkserver after :data:`PRELOAD` when the workers will write perturbed URDFs (``perturb``'s
#: URDF reader and writer: about 1 s, once there instead of in each worker).
URDF_WRITER = "yourdfpy"


def start(urdf_writer: bool = False) -> None:
    """Start the preloaded forkserver now (its imports then overlap the caller's own work), SIGINT blocked;
    ``urdf_writer``: it also imports :data:`URDF_WRITER`.

    Idempotent: a running forkserver started under the same conditions is kept (whatever it preloaded: a
    worker imports what is missing). A no-op under ``spawn``.
    """
    global _started
    if start_method() != "forkserver":
        return
    from multiprocessing import forkserver

    now = _conditions()
    if _started is not None and _started != now:
        stop()  # its workers would not see what spawned ones see: a new one
    with deferred_sigint():
        _ensure_tracker()  # first: started by the forkserver's launch, it would unblock SIGINT here
        forkserver.set_forkserver_preload([PRELOAD, URDF_WRITER] if urdf_writer else [PRELOAD])
        _started = now  # (before the launch: a Ctrl-C cannot come in between, it is deferred)
        forkserver.ensure_running()


def stop() -> None:
    """End the forkserver this process started (:func:`start`), at once, and reap it; a no-op otherwise.
    After a Ctrl-C: a forkserver still importing its preload would outlive the campaign by seconds."""
    global _started
    if _started is None:
        return
    from multiprocessing import forkserver

    server = forkserver._forkserver
    pid = getattr(server, "_forkserver_pid", None)
    _started = None
    if pid is None:
        return
    try:
        os.kill(pid, signal.SIGTERM)
    except ProcessLookupError:
        pass
    server._stop()  # closes its pipe and waits for it


def context():
    """The multiprocessing context of the local workers (:func:`start_method`; the forkserver started)."""
    import multiprocessing as mp

    method = start_method()
    _ensure_tracker()  # else started (unblocking SIGINT) in the middle of the pool's start
    if method == "forkserver":
        start()
    return mp.get_context(method)


def _dispatchers() -> list:
    """Every numba dispatcher of hybridctl's loaded modules (the compiled kernels)."""
    try:
        from numba.core.dispatcher import Dispatcher
    except ImportError:
        return []
    found = []
    for name, mod in list(sys.modules.items()):
        if not name.startswith("hybridctl") or mod is None:
            continue
        values = list(vars(mod).values())
        values += [v for d in values if isinstance(d, dict) for v in d.values()]  # e.g. BATCH_KERNELS
        found += [v for v in values if isinstance(v, Dispatcher) and all(v is not f for f in found)]
    return found


def load_cached_kernels() -> int:
    """Load every overload of hybridctl's kernels that numba's on-disk cache holds for this machine and
    source (never compiling one: a kernel not cached is compiled by its first call, as before); returns
    how many were loaded. Uses numba's cache index (not public API): any failure just loads nothing."""
    loaded = 0
    for disp in _dispatchers():
        try:
            cache = disp._cache
            codegen = disp.targetctx.codegen()
            for key in cache._cache_file._load_index():
                if cache._index_key(key[0], codegen) == key:  # this machine, this source: a load, not a compile
                    disp.compile(key[0])
                    loaded += 1
        except Exception:  # noqa: BLE001 - a warm-up only: the worker's first call does the same
            continue
    return loaded


__all__ = ["PRELOAD", "URDF_WRITER", "start_method", "start", "stop", "context", "deferred_sigint",
           "load_cached_kernels"]
