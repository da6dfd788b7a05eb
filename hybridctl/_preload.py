"""The preload of the local campaign workers' forkserver (:mod:`hybridctl._worker`; issue 12, target (c)).

Imported by that forkserver only (``multiprocessing.forkserver.main`` imports it before it saves the
signal handlers that every forked worker starts with): SIGINT is ignored first, then the worker side of a
campaign of the paper's controllers ((3)-(5), (10)-(13), LMI (17)) is imported and its compiled kernels
loaded (:func:`hybridctl._worker.warm`). Imported anywhere else, it does nothing.
"""

from __future__ import annotations

import signal
import sys


def _in_forkserver() -> bool:
    """True in the process ``multiprocessing.forkserver`` runs (``python -c "from multiprocessing.forkserver
    import main; main(...)"``)."""
    return sys.argv[:1] == ["-c"] and "multiprocessing.forkserver" in sys.modules


if _in_forkserver():
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # restored in each forked worker: no KeyboardInterrupt there
    try:
        from . import _worker

        _worker.warm()
    except Exception:  # noqa: BLE001 - the workers import what they need anyway
        pass

__all__: list = []
