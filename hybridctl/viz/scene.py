"""The scene as meshcat commands: a ZeroMQ client that records them, and their static HTML export.

Everything the viewer draws — the plant of Eq. (5) at q(t), the nominal of Eq. (7) as a ghost at
q_d(t), their end-effector paths — reaches meshcat as msgpack commands. :class:`_SceneWindow`
stands in for ``meshcat.visualizer.ViewerWindow``: it keeps the scene tree the way meshcat's server
keeps it and, when connected, forwards every command to the server with a timeout. So
:meth:`Viewer.static_html <hybridctl.viz.Viewer.static_html>` works with or without a server: one
file with meshcat's viewer script and the scene, replayed synchronously in order when the page loads
(``window.hybridctlReady`` is set once it is).
"""

from __future__ import annotations

import base64
import html as _html
import json
import webbrowser
from pathlib import Path

from .._io import atomic_write
from ..errors import ResultFileError, VizError
from ._common import INSTALL_HINT, _meshcat

#: Seconds to wait for the server to answer one command.
COMMAND_TIMEOUT = 10.0


class _Node(dict):
    __slots__ = ("object", "transform", "properties", "animation")

    def __init__(self):
        super().__init__()
        self.object = None
        self.transform = None
        self.properties: dict[str, bytes] = {}
        self.animation = None

    def find(self, path: list[str]) -> _Node:
        node = self
        for name in path:
            node = node.setdefault(name, _Node())
        return node

    def walk(self):
        yield self
        for child in self.values():
            yield from child.walk()


class _SceneWindow:
    """Stands in for ``meshcat.visualizer.ViewerWindow``.

    Keeps the scene tree the way meshcat's server keeps it (so a static HTML file can
    be written without a server) and, given ``zmq_url``, sends every command to that
    server with a timeout instead of waiting forever. When the server has stopped, the
    next command raises VizError and later ones are only recorded.
    """

    def __init__(self, zmq_url: str | None = None, web_url: str | None = None, timeout: float = COMMAND_TIMEOUT,
                 alive=None):
        self._mc = _meshcat()
        self.tree = _Node()
        self.zmq_url = zmq_url
        self.web_url = web_url
        self.timeout = timeout
        self._alive = alive  # a callable: False once the server process has exited (no need to time out)
        self._sock = None
        if zmq_url is not None:
            self._connect()
            if web_url is None:
                self.web_url = self._request([b"url"]).decode("utf-8")
                self._connect()  # as meshcat does: the url request confuses the server's receiver otherwise

    def _connect(self) -> None:
        zmq = self._mc.zmq
        if self._sock is not None:
            self._sock.close(linger=0)
        self._sock = zmq.Context.instance().socket(zmq.REQ)
        self._sock.setsockopt(zmq.LINGER, 0)
        self._sock.setsockopt(zmq.RCVTIMEO, int(self.timeout * 1000))
        self._sock.setsockopt(zmq.SNDTIMEO, int(self.timeout * 1000))
        self._sock.connect(self.zmq_url)

    def _request(self, frames: list[bytes]) -> bytes:
        zmq = self._mc.zmq
        try:
            self._sock.send_multipart(frames)
            return self._sock.recv()
        except zmq.ZMQError as exc:
            self._sock.close(linger=0)
            self._sock = None
            raise VizError(
                f"the meshcat server at {self.zmq_url} did not answer within {self.timeout:g} s ({exc}); "
                "it may have been stopped"
            ) from exc

    @property
    def connected(self) -> bool:
        return self._sock is not None

    def send(self, command) -> None:
        data = command.lower()
        packed = self._mc.umsgpack.packb(data)
        self._record(data, packed)
        if self._sock is not None:
            if self._alive is not None and not self._alive():
                self.close()
                raise VizError(f"the meshcat server at {self.zmq_url} has stopped; this viewer only records now")
            reply = self._request([data["type"].encode("utf-8"), data["path"].encode("utf-8"), packed])
            if reply != b"ok":
                raise VizError(f"the meshcat server refused a {data['type']!r} command: {reply[:200]!r}")

    def _record(self, data: dict, packed: bytes) -> None:
        kind = data["type"]
        path = [p for p in data.get("path", "").split("/") if p]
        if kind == "delete":
            if not path:
                self.tree = _Node()
            else:
                self.tree.find(path[:-1]).pop(path[-1], None)
            return
        node = self.tree.find(path)
        if kind == "set_object":
            node.object = packed
            node.properties = {}
        elif kind == "set_transform":
            node.transform = packed
        elif kind == "set_property":
            node.properties.pop(data["property"], None)  # keep the latest value, in the order last set
            node.properties[data["property"]] = packed
        elif kind == "set_animation":
            node.animation = packed

    def commands(self) -> list[bytes]:
        """The msgpack commands that rebuild the scene: objects, properties, transforms, then animations."""
        out, animations = [], []
        for node in self.tree.walk():
            if node.object is not None:
                out.append(node.object)
            out.extend(node.properties.values())
            if node.transform is not None:
                out.append(node.transform)
            if node.animation is not None:
                animations.append(node.animation)
        return out + animations

    def get_scene(self, title: str = "hybridctl", meta: dict | None = None) -> str:
        return _static_html(self.commands(), title=title, meta=meta)

    def open(self) -> None:
        if self.web_url:
            webbrowser.open(self.web_url, new=2)

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close(linger=0)
            self._sock = None


def _viewer_js() -> str:
    meshcat = _meshcat().meshcat
    path = Path(meshcat.__file__).resolve().parent / "viewer" / "dist" / "main.min.js"
    if not path.is_file():
        raise VizError(f"meshcat's viewer script is missing: {str(path)!r}; reinstall it with {INSTALL_HINT}")
    return path.read_text(encoding="utf-8")


_HTML_TEMPLATE = """<!DOCTYPE html>
<html>
<head>
<meta charset="utf-8">
<title>{title}</title>
<style>
body {{ margin: 0; }}
#meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
</style>
</head>
<body>
<div id="meshcat-pane"></div>
<script type="application/json" id="hybridctl-meta">{meta}</script>
<script>
{viewer_js}
</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
(function () {{
  var commands = {commands};
  for (var i = 0; i < commands.length; i++) {{
    var bin = atob(commands[i]);
    var bytes = new Uint8Array(bin.length);
    for (var k = 0; k < bin.length; k++) bytes[k] = bin.charCodeAt(k);
    viewer.handle_command_bytearray(bytes);
  }}
  window.hybridctlCommands = commands.length;
  window.hybridctlReady = true;
}})();
</script>
</body>
</html>
"""


def _static_html(commands: list[bytes], *, title: str, meta: dict | None) -> str:
    encoded = json.dumps([base64.b64encode(c).decode("ascii") for c in commands])
    meta_json = json.dumps(meta or {}, default=str).replace("</", "<\\/")
    return _HTML_TEMPLATE.format(
        title=_html.escape(title), meta=meta_json, viewer_js=_viewer_js(), commands=encoded
    )


def decode_static_html(text: str) -> list[dict]:
    """The meshcat commands embedded in a file written by :meth:`Viewer.save_html` (for tests and inspection)."""
    umsgpack = _meshcat().umsgpack
    start = text.find("var commands = ")
    if start < 0:
        raise ResultFileError("not a hybridctl static HTML file (no embedded commands)")
    start += len("var commands = ")
    end = text.find(";\n", start)
    return [umsgpack.unpackb(base64.b64decode(c)) for c in json.loads(text[start:end])]




def _write_text_atomic(path: Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically (:func:`hybridctl._io.atomic_write`).

    A reader never sees a half-written file, and an error leaves no partial file behind; an
    OSError becomes :class:`~hybridctl.errors.OutputFileError` naming the path.
    """
    return atomic_write(path, text, what="the HTML page")


__all__ = ["decode_static_html", "COMMAND_TIMEOUT"]
