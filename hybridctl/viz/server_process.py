"""The meshcat server of a Python process: a child process bound to 127.0.0.1, and its ports.

The viewer draws the simulated configuration q(t) of the plant of Eq. (5) and the desired q_d(t)
of the nominal model of Eq. (7); this module only serves that scene to a browser.

One meshcat server (``meshcat.servers.zmqserver``, the ``viz`` extra) is started per Python
process, the first time a :class:`~hybridctl.viz.Viewer` needs it, in a child process listening
on 127.0.0.1 only (web page on port 7000 or the next free one, ZeroMQ on 6000 or the next free
one). It is stopped when the last Viewer using it is closed, at interpreter exit (``atexit``), and
— through a pipe the child watches — when the Python process dies in any other way, so no port
stays open. ``port=N`` asks for exactly port N (:class:`~hybridctl.errors.PortInUseError` when it
is taken), ``port=N, next_free=True`` for the first free port from N on; a port other than the
one asked for is said in the output.
"""

from __future__ import annotations

import atexit
import os
import select
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from ..errors import ParameterError, PortInUseError, VizError
from ._common import _meshcat

#: First port tried for the web page (meshcat's own default).
DEFAULT_PORT = 7000
#: First port tried for meshcat's ZeroMQ socket (meshcat's own default).
DEFAULT_ZMQ_PORT = 6000
#: Seconds to wait for the server to start.
SERVER_START_TIMEOUT = 30.0

# The server is _meshcat_server.py, next to this file, run as a script (see its docstring).
_SERVER_SCRIPT = Path(__file__).resolve().parent / "_meshcat_server.py"

class MeshcatServer:
    """A meshcat server in a child process, listening on 127.0.0.1 only.

    Parameters
    ----------
    port:
        Web port [TCP port number]; None: the first free one from :data:`DEFAULT_PORT`.
    next_free:
        With ``port=N``: take the first free port from N on instead of raising when N is taken.
    zmq_port:
        First port tried for the ZeroMQ socket (the first free one from there is used).

    Attributes
    ----------
    web_url, zmq_url, port:
        Where the page is served, where commands go, and the web port actually used.
    skipped:
        The web ports that were found taken before ``port``.

    Raises
    ------
    PortInUseError
        ``port=N`` (without ``next_free``) is taken, or no port was free.
    VizError
        The server did not start within :data:`SERVER_START_TIMEOUT` seconds or exited.
    """

    def __init__(self, port: int | None = None, *, next_free: bool = False, zmq_port: int = DEFAULT_ZMQ_PORT):
        meshcat = _meshcat().meshcat
        first = DEFAULT_PORT if port is None else _port_number(port, "port")
        search = port is None or bool(next_free)
        zmq_first = _port_number(zmq_port, "zmq_port")
        env = dict(os.environ)
        meshcat_root = str(Path(meshcat.__file__).resolve().parent.parent)
        env["PYTHONPATH"] = os.pathsep.join([meshcat_root, *filter(None, [env.get("PYTHONPATH")])])
        self._log = tempfile.TemporaryFile()
        self.proc = subprocess.Popen(
            [sys.executable, "-u", str(_SERVER_SCRIPT), str(first), str(zmq_first), "1" if search else "0"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self._log,
            env=env,
            start_new_session=True,  # a Ctrl-C in the terminal reaches us, and we stop the server ourselves
        )
        try:
            info = self._read_startup(SERVER_START_TIMEOUT)
        except BaseException:
            self.stop()
            raise
        self.zmq_url = info["zmq_url"]
        self.web_url = info["web_url"]
        self.port = int(info["web_port"])
        self.requested_port = first
        self.skipped = [int(p) for p in info.get("skipped_web", "").split(",") if p]

    def _read_startup(self, timeout: float) -> dict:
        info: dict[str, str] = {}
        fd = self.proc.stdout.fileno()
        deadline = time.monotonic() + timeout
        buf = b""
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise VizError(f"the meshcat server did not start within {timeout:g} s{self._log_tail()}")
            ready, _, _ = select.select([fd], [], [], min(left, 0.5))
            if not ready:
                if self.proc.poll() is not None:
                    raise VizError(
                        f"the meshcat server exited with code {self.proc.returncode} while starting{self._log_tail()}"
                    )
                continue
            chunk = os.read(fd, 4096)
            if not chunk:
                self.proc.wait(timeout=5)
                raise VizError(
                    f"the meshcat server exited with code {self.proc.returncode} while starting{self._log_tail()}"
                )
            buf += chunk
            while b"\n" in buf:
                raw, buf = buf.split(b"\n", 1)
                line = raw.decode("utf-8", "replace").strip()
                if line == "ready":
                    return info
                key, sep, value = line.partition("=")
                if key == "error" and sep:
                    _, errno, port, message = value.split(":", 3)
                    if errno == "98":  # EADDRINUSE
                        raise PortInUseError(_port_in_use_message(int(port), message))
                    raise VizError(f"the meshcat server could not start: {message}")
                if sep:
                    info[key] = value

    def _log_tail(self) -> str:
        try:
            self._log.seek(0)
            text = self._log.read().decode("utf-8", "replace").strip()
        except (OSError, ValueError):
            return ""
        return f"; its output ends with:\n{text[-2000:]}" if text else ""

    @property
    def running(self) -> bool:
        """True while the child process is alive."""
        return self.proc.poll() is None

    def stop(self) -> None:
        """Stop the child process (terminate, then kill after 3 s) and close its pipes. Idempotent."""
        proc = self.proc
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=3)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=3)
        for stream in (proc.stdin, proc.stdout):
            try:
                if stream is not None:
                    stream.close()
            except OSError:
                pass
        try:
            self._log.close()
        except OSError:
            pass

    def __repr__(self) -> str:
        state = "running" if self.running else "stopped"
        return f"MeshcatServer({getattr(self, 'web_url', '?')!r}, pid={self.proc.pid}, {state})"


def _port_in_use_message(port: int, detail: str) -> str:
    return (
        f"port {port} is already in use ({detail.strip()}): another program or meshcat server listens there; "
        "choose another port, or leave the port out to take the next free one"
    )


def _port_number(value, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 1 <= int(value) <= 65535:
        raise ParameterError(f"{name} must be an integer TCP port in [1, 65535], got {value!r}")
    return int(value)


_server: MeshcatServer | None = None
_server_users = 0
_server_lock = threading.Lock()


def _acquire_server(port, next_free: bool, out) -> MeshcatServer:
    """The process-wide server (started on first use); counts its users."""
    global _server, _server_users
    with _server_lock:
        if _server is not None and not _server.running:
            _server.stop()
            _server, _server_users = None, 0
        if _server is None:
            _server = MeshcatServer(port, next_free=next_free)
            _server_users = 0
            if _server.port != _server.requested_port and out is not None:
                print(
                    f"meshcat: port {_server.requested_port} is in use; serving on port {_server.port} instead",
                    file=out,
                    flush=True,
                )
        elif port is not None and _server.port != port and not next_free:
            raise ParameterError(
                f"a meshcat server of this process already serves on port {_server.port}, not {port}; "
                "close its viewers first (hybridctl.viz.stop_server()) or leave port out"
            )
        _server_users += 1
        return _server


def _release_server() -> None:
    global _server, _server_users
    with _server_lock:
        _server_users = max(0, _server_users - 1)
        if _server_users == 0 and _server is not None:
            _server.stop()
            _server = None


def stop_server() -> None:
    """Stop this process's meshcat server, if one runs (also done at exit). Open viewers stop updating."""
    global _server, _server_users
    with _server_lock:
        if _server is not None:
            _server.stop()
        _server, _server_users = None, 0


def server() -> MeshcatServer | None:
    """This process's running meshcat server, or None."""
    return _server if _server is not None and _server.running else None


atexit.register(stop_server)


__all__ = ["MeshcatServer", "stop_server", "server", "DEFAULT_PORT", "DEFAULT_ZMQ_PORT", "SERVER_START_TIMEOUT"]
