"""The meshcat server that :class:`hybridctl.viz.MeshcatServer` runs as a child process.

Run as a script (``python _meshcat_server.py WEB_PORT ZMQ_PORT SEARCH``, not imported: it must not import
hybridctl, which would load Pinocchio for nothing). It is meshcat's ZMQ-websocket bridge with three changes:

* the web server listens on 127.0.0.1 only (meshcat's own listens on every interface);
* the port search (SEARCH = 1: the first free port from WEB_PORT on; 0: exactly WEB_PORT) is quiet and
  reported on stdout (``skipped_web=...``), and a taken port is reported as ``error=OSError:98:PORT:...``;
* it exits as soon as its stdin — a pipe from the parent — closes, i.e. whenever the parent process ends,
  however it ends (even SIGKILL, when no ``atexit`` runs), so no port stays open.

On success it prints ``zmq_url=``, ``web_url=``, ``web_port=``, ``skipped_web=`` and ``ready`` lines.
"""

from __future__ import annotations

import os
import sys

# Run as a script, Python puts this folder (hybridctl/viz/) first on sys.path: drop it, or the modules here
# (server.py, scene.py, geometry.py, ...) would shadow modules that tornado, zmq or meshcat import.
_HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [p for p in sys.path if os.path.abspath(p or os.curdir) != _HERE]

import threading  # noqa: E402


def _watch_parent() -> None:
    """Exit as soon as stdin (a pipe the parent holds open) reaches end of file."""
    try:
        while sys.stdin.buffer.read(1024):
            pass
    finally:
        os._exit(0)


def main(argv: list[str]) -> int:
    threading.Thread(target=_watch_parent, daemon=True).start()  # before the slow imports

    import tornado.web
    import zmq
    from meshcat.servers import zmqserver as zs

    web_port, zmq_port, search = int(argv[0]), int(argv[1]), argv[2] == "1"
    skipped: dict[int, list[int]] = {}

    def find_available_port(func, default_port, max_attempts=200, **kwargs):
        for port in range(default_port, default_port + max_attempts):
            try:
                return func(port, **kwargs), port
            except (OSError, zmq.error.ZMQError):
                skipped.setdefault(default_port, []).append(port)
        raise OSError(98, f"no free port in [{default_port}, {default_port + max_attempts})")

    zs.find_available_port = find_available_port  # meshcat's prints every taken port to stderr
    zs.DEFAULT_ZMQ_PORT = zmq_port
    zs.DEFAULT_FILESERVER_PORT = web_port

    class App(tornado.web.Application):
        def listen(self, port, address="127.0.0.1", **kwargs):
            return super().listen(port, address=address, **kwargs)

    class Bridge(zs.ZMQWebSocketBridge):
        def make_app(self):
            static = {"path": zs.VIEWER_ROOT, "default_filename": zs.VIEWER_HTML}
            return App([
                (r"/static/(.*)", zs.StaticFileHandlerNoCache, static),
                (r"/", zs.WebSocketHandler, {"bridge": self}),
            ])

    try:
        bridge = Bridge(port=None if search else web_port)
    except OSError as exc:
        print(f"error=OSError:{exc.errno}:{web_port}:{exc}", flush=True)
        return 3
    print("zmq_url=" + bridge.zmq_url)
    print("web_url=" + bridge.web_url)
    print(f"web_port={bridge.fileserver_port}")
    print("skipped_web=" + ",".join(map(str, skipped.get(web_port, []))))
    print("ready", flush=True)
    try:
        bridge.run()
    except KeyboardInterrupt:
        pass
    return 0


__all__ = ["main"]

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
