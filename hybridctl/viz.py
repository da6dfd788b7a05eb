"""Meshcat visualisation of a run: the actual arm, the desired motion as a "ghost", and both end-effector paths.

The scene (meshcat paths under ``/meshcat/hybridctl``):

* ``actual`` — the plant of Eq. (5), drawn opaque with *its own* geometry (for a
  :func:`~hybridctl.perturb`-ed arm the perturbed URDF, so ``length_scale`` scales
  the meshes and primitives), at the simulated configuration q(t);
* ``ghost`` — the nominal arm of Eq. (7) with the *nominal* geometry, translucent,
  at the desired configuration q_d(t) (by default its collision meshes when it has
  some: they are ~25x lighter than the UR5's visual meshes and look the same at
  30 % opacity);
* ``paths/actual`` and ``paths/desired`` — the end-effector paths p(q(t)) of the
  actual arm and p0(q_d(t)) of the nominal one, as line strips [m].

Usage::

    import hybridctl as hc
    viewer = hc.viz.show(result)              # rebuilds both arms from result.meta, prints the URL
    viewer.save_html("run.html")              # self-contained file, opens from disk with no server
    viewer.close()                            # or at exit: the server is stopped then

    with hc.viz.Viewer(actual, nominal) as viewer:          # live, during the simulation
        live = hc.viz.LiveViz(viewer, speed=1.0)
        result = hc.simulate(actual, ctrl, ref, T, **live.simulate_kwargs(dt=1e-3))
        live.finish(result)                   # keeps the run as a meshcat animation (play / scrub)

Server
------
One meshcat server (``meshcat.servers.zmqserver``, the ``viz`` extra) is started
per Python process, the first time a :class:`Viewer` needs it, in a child process
listening on 127.0.0.1 only (web page on port 7000 or the next free one, ZeroMQ on
6000 or the next free one). It is stopped when the last Viewer using it is closed,
at interpreter exit (``atexit``), and — through a pipe the child watches — when the
Python process dies in any other way, so no port stays open. ``port=N`` asks for
exactly port N (:class:`~hybridctl.errors.PortInUseError` when it is taken),
``port=N, next_free=True`` for the first free port from N on; a port other than the
one asked for is said in the output.

Static HTML
-----------
Every command a :class:`Viewer` sends is also recorded locally (as the server does),
so :meth:`Viewer.static_html` works with or without a server: one file with
meshcat's viewer script and the scene, replayed synchronously in order when the
page loads (``window.hybridctlReady`` is set once it is). A Viewer built with
``server=False`` opens no socket at all.

Camera
------
Pinocchio's ``setCameraPosition`` does not work with meshcat 0.3.2, and meshcat's
orbit controls always aim at the world origin. :meth:`Viewer.fit_camera` therefore
translates the whole hybridctl scene (and meshcat's grid and axes) so that the
centre of the robot's bounding sphere is at the origin, and puts the camera at the
distance where that sphere fits the vertical field of view (75°), via the meshcat
property ``/Cameras/default/rotated/<object>`` ``position`` (three.js' y-up frame).
"""

from __future__ import annotations

import argparse
import atexit
import base64
import html as _html
import json
import math
import os
import select
import subprocess
import sys
import tempfile
import threading
import time
import warnings
import webbrowser
from pathlib import Path

import numpy as np
import pinocchio as pin

from .errors import (
    FrameNotFoundError,
    HybridCtlError,
    ModelNotFoundError,
    OptionalDependencyError,
    ParameterError,
    PortInUseError,
    ResultFileError,
    ShapeError,
    VizError,
)
from .models import RobotModel, as_robot_model, build_from_urdf, check_same_joints

#: What to run when meshcat is missing.
INSTALL_HINT = 'pip install "hybridctl[viz]"'
#: First port tried for the web page (meshcat's own default).
DEFAULT_PORT = 7000
#: First port tried for meshcat's ZeroMQ socket (meshcat's own default).
DEFAULT_ZMQ_PORT = 6000
#: RGBA of the nominal "ghost" arm.
GHOST_COLOR = (0.25, 0.55, 1.0, 0.3)
#: Colours (0xRRGGBB) of the end-effector paths.
ACTUAL_PATH_COLOR = 0xD9480F
DESIRED_PATH_COLOR = 0x1971C2
#: Default camera direction: from the target towards the camera, in the world frame (z up).
CAMERA_DIRECTION = (0.35, -1.0, 0.45)
#: meshcat's default perspective camera's vertical field of view [deg].
CAMERA_FOV = 75.0
#: Root of everything hybridctl draws, under meshcat's ``/meshcat``.
ROOT = "hybridctl"
#: Default for ``out=`` arguments: ``sys.stdout`` as it is at call time (so pytest's capture sees it).
STDOUT = "stdout"
#: Seconds to wait for the server to start, and for it to answer one command.
SERVER_START_TIMEOUT = 30.0
COMMAND_TIMEOUT = 10.0


def _meshcat():
    """Import meshcat (the ``viz`` extra), or raise OptionalDependencyError saying how to install it."""
    try:
        with warnings.catch_warnings():  # meshcat imports zmq.eventloop.ioloop, deprecated since pyzmq 17
            warnings.simplefilter("ignore", DeprecationWarning)
            import meshcat
        import meshcat.animation  # noqa: F401
        import meshcat.geometry  # noqa: F401
        import meshcat.transformations  # noqa: F401
        import umsgpack  # noqa: F401
        import zmq  # noqa: F401
        from pinocchio.visualize import MeshcatVisualizer  # noqa: F401
    except ImportError as exc:
        raise OptionalDependencyError(
            f"hybridctl.viz needs the meshcat package, which is not installed ({exc}); "
            f"install it with: {INSTALL_HINT}"
        ) from exc
    return meshcat


# ================================================================================================
# The meshcat server, in a child process bound to 127.0.0.1
# ================================================================================================
# The server is hybridctl/_meshcat_server.py, run as a script (see its docstring).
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
        _meshcat()
        first = DEFAULT_PORT if port is None else _port_number(port, "port")
        search = port is None or bool(next_free)
        zmq_first = _port_number(zmq_port, "zmq_port")
        import meshcat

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


# ================================================================================================
# A meshcat "window" that records the scene and, when connected, forwards to the server
# ================================================================================================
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
        import zmq

        if self._sock is not None:
            self._sock.close(linger=0)
        self._sock = zmq.Context.instance().socket(zmq.REQ)
        self._sock.setsockopt(zmq.LINGER, 0)
        self._sock.setsockopt(zmq.RCVTIMEO, int(self.timeout * 1000))
        self._sock.setsockopt(zmq.SNDTIMEO, int(self.timeout * 1000))
        self._sock.connect(self.zmq_url)

    def _request(self, frames: list[bytes]) -> bytes:
        import zmq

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
        import umsgpack

        data = command.lower()
        packed = umsgpack.packb(data)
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
    import meshcat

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
    import umsgpack

    start = text.find("var commands = ")
    if start < 0:
        raise ResultFileError("not a hybridctl static HTML file (no embedded commands)")
    start += len("var commands = ")
    end = text.find(";\n", start)
    return [umsgpack.unpackb(base64.b64decode(c)) for c in json.loads(text[start:end])]


# ================================================================================================
# Geometry helpers
# ================================================================================================
def _with_geometry(robot: RobotModel) -> RobotModel:
    """``robot`` itself if it has visual geometry; else a copy with geometry from its URDF, or stick figures."""
    import dataclasses

    if robot.visual_model is not None and robot.visual_model.ngeoms > 0:
        return robot
    visual = collision = None
    if robot.urdf_path is not None and Path(robot.urdf_path).is_file():
        try:
            full = build_from_urdf(
                Path(robot.urdf_path),
                package_dirs=robot.package_dirs,
                name=robot.name,
                lock_joints=robot.locked_joints,
                q_lock=robot.q_lock,
                load_geometry=True,
            )
        except HybridCtlError:
            full = None
        if full is not None and full.visual_model is not None and full.model.nq == robot.model.nq:
            visual, collision = full.visual_model, full.collision_model
    if visual is None or visual.ngeoms == 0:
        visual, collision = _stick_figure(robot.model), None
    return dataclasses.replace(robot, visual_model=visual, collision_model=collision)


def _stick_figure(model: pin.Model, radius: float = 0.03) -> pin.GeometryModel:
    """Spheres at the joints and cylinders between consecutive joints, for a model without geometry."""
    import coal

    geom = pin.GeometryModel()
    grey, orange = np.array([0.6, 0.6, 0.65, 1.0]), np.array([0.95, 0.5, 0.1, 1.0])
    for j in range(1, model.njoints):
        geom.addGeometryObject(
            pin.GeometryObject(f"joint_{j}", j, pin.SE3.Identity(), coal.Sphere(1.6 * radius), "", np.ones(3),
                               False, orange)
        )
        child = model.jointPlacements[j].translation  # this joint, in its parent joint's frame
        length = float(np.linalg.norm(child))
        if length > 1e-6:
            axis = child / length
            rot = pin.Quaternion.FromTwoVectors(np.array([0.0, 0.0, 1.0]), axis).toRotationMatrix()
            placement = pin.SE3(rot, 0.5 * child)
            geom.addGeometryObject(
                pin.GeometryObject(f"link_{j}", int(model.parents[j]), placement, coal.Cylinder(radius, length),
                                   "", np.ones(3), False, grey)
            )
    # the last frame (the tool), drawn as a link from its joint
    for f in model.frames[len(model.frames) - 1 :]:
        p = f.placement.translation
        length = float(np.linalg.norm(p))
        if f.parentJoint > 0 and length > 1e-6:
            rot = pin.Quaternion.FromTwoVectors(np.array([0.0, 0.0, 1.0]), p / length).toRotationMatrix()
            geom.addGeometryObject(
                pin.GeometryObject("tool", int(f.parentJoint), pin.SE3(rot, 0.5 * p), coal.Cylinder(radius, length),
                                   "", np.ones(3), False, grey)
            )
    return geom


def _frame_id(model: pin.Model, frame) -> int:
    if frame is None:
        return len(model.frames) - 1
    if isinstance(frame, (int, np.integer)) and not isinstance(frame, bool):
        if not 0 <= int(frame) < len(model.frames):
            raise FrameNotFoundError(f"frame index {frame} out of range [0, {len(model.frames)})")
        return int(frame)
    if not model.existFrame(str(frame)):
        names = [f.name for f in model.frames]
        raise FrameNotFoundError(f"frame {frame!r} is not in model {model.name!r}; its frames are {names}")
    return model.getFrameId(str(frame))


def _frame_positions(model: pin.Model, data: pin.Data, qs: np.ndarray, fid: int | None = None) -> np.ndarray:
    """Origins [m] of frame ``fid`` (shape (N, 3)), or of every frame (shape (N * nframes, 3)) if None."""
    out = []
    for q in qs:
        pin.forwardKinematics(model, data, q)
        if fid is None:
            pin.updateFramePlacements(model, data)
            out.extend(np.array(m.translation) for m in data.oMf)
        else:
            out.append(np.array(pin.updateFramePlacement(model, data, fid).translation))
    return np.array(out).reshape(-1, 3)


def _check_q(q, nq: int, name: str) -> np.ndarray:
    from ._validate import as_vector

    return as_vector(q, nq, name)


def _check_result(result, nq: int, what: str = "the viewer's robot") -> None:
    for name in ("t", "q", "q_d"):
        if not hasattr(result, name):
            raise ResultFileError(f"expected a hybridctl SimResult, got {type(result).__name__} (no .{name})")
    q, q_d, t = np.asarray(result.q), np.asarray(result.q_d), np.asarray(result.t)
    if q.ndim != 2 or q.shape[1] != nq or q_d.shape != q.shape or t.shape != (q.shape[0],):
        raise ResultFileError(
            f"the result (q shape {q.shape}, q_d shape {q_d.shape}, t shape {t.shape}, robot "
            f"{result.meta.get('robot')!r}) does not fit {what} with nq={nq}"
        )


def _sample_indices(t: np.ndarray, speed: float, fps: float) -> np.ndarray:
    """Indices of the samples nearest to sim times t0 + j·speed/fps, j = 0, 1, … up to the end."""
    duration = float(t[-1] - t[0]) / speed  # wall-clock length of the replay [s]
    n = int(math.floor(duration * fps + 1e-9)) + 1
    times = t[0] + np.arange(n) * (speed / fps)
    idx = np.clip(np.searchsorted(t, times), 0, len(t) - 1)
    prev = np.clip(idx - 1, 0, len(t) - 1)
    take_prev = np.abs(t[prev] - times) < np.abs(t[idx] - times)
    idx = np.where(take_prev, prev, idx)
    if idx[-1] != len(t) - 1:
        idx = np.append(idx, len(t) - 1)  # always end on the last sample
    return idx


# ================================================================================================
# The viewer
# ================================================================================================
class _Arm:
    """One arm in the scene: a pinocchio MeshcatVisualizer under ``/meshcat/hybridctl/<name>``."""

    def __init__(self, vis, robot: RobotModel, geometry: pin.GeometryModel, name: str, color=None):
        from pinocchio.visualize import MeshcatVisualizer

        self.robot = robot
        self.model = robot.model
        self.geometry = geometry
        self.viz = MeshcatVisualizer(robot.model, None, geometry)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # pinocchio warns about meshcat features it does not need here
            self.viz.initViewer(viewer=vis)
            self.viz.loadViewerModel(rootNodeName=f"{ROOT}/{name}", visual_color=None if color is None else list(color))
        self.data = self.viz.data
        self.nodes = [self.viz.getViewerNodeName(g, pin.GeometryType.VISUAL) for g in geometry.geometryObjects]
        if color is not None:  # DAE meshes ignore pinocchio's material: recolour every node in the browser
            for node in self.nodes:
                vis[node].set_property("color", [float(c) for c in color])

    def display(self, q: np.ndarray) -> None:
        self.viz.display(q)

    def placements(self, q: np.ndarray) -> list[np.ndarray]:
        """Homogeneous placements (4, 4) of every geometry at q, without mesh scaling (for animations)."""
        pin.forwardKinematics(self.model, self.data, q)
        pin.updateGeometryPlacements(self.model, self.data, self.geometry, self.viz.visual_data)
        return [m.homogeneous for m in self.viz.visual_data.oMg]


class Viewer:
    """A meshcat scene with the actual arm, its nominal ghost and their end-effector paths.

    Parameters
    ----------
    actual:
        The plant (RobotModel or pinocchio.Model), drawn opaque with its own geometry at q.
        A model loaded without geometry gets it from its URDF; a model without a URDF gets
        stick figures (spheres at joints, cylinders between them).
    nominal:
        The controller's model, drawn as the translucent ghost at q_d with its own geometry
        (default: ``actual``). Must have the same joints as ``actual``.
    ghost:
        Draw the ghost at all.
    ghost_geometry:
        ``"auto"`` (the nominal's collision meshes if it has any, else its visual ones),
        ``"visual"`` or ``"collision"``.
    ghost_color:
        RGBA in [0, 1] of the ghost (alpha = opacity).
    ee_frame:
        Frame (name or index) whose origin traces the end-effector path; default the last
        frame of the nominal model (``tool`` for the two-link arm, ``tool0`` for the UR5),
        found by name in the actual one.
    server:
        Start (or reuse) this process's meshcat server. False: draw into the local record
        only, for :meth:`static_html` (no socket, no process).
    zmq_url:
        Connect to an already running meshcat server (e.g. ``meshcat-server``) instead.
    port, next_free:
        Web port of the server this starts (see the module docstring).
    open:
        Open the page in the default web browser.
    out:
        Where the URL and port notices are printed (default stdout; None: nowhere).

    Examples
    --------
    >>> v = Viewer(hc.load_model("two_link"), server=False)  # doctest: +SKIP
    >>> v.display([0.5, -0.3]); v.save_html("pose.html")  # doctest: +SKIP
    """

    def __init__(
        self,
        actual,
        nominal=None,
        *,
        ghost: bool = True,
        ghost_geometry: str = "auto",
        ghost_color=GHOST_COLOR,
        ee_frame=None,
        server: bool = True,
        zmq_url: str | None = None,
        port: int | None = None,
        next_free: bool = False,
        open: bool = False,
        out=STDOUT,
    ):
        meshcat = _meshcat()
        if ghost_geometry not in ("auto", "visual", "collision"):
            raise ParameterError(f"ghost_geometry must be 'auto', 'visual' or 'collision', got {ghost_geometry!r}")
        color = np.asarray(ghost_color, dtype=float)
        if color.shape != (4,) or not np.all((color >= 0) & (color <= 1)):
            raise ParameterError(f"ghost_color must be RGBA in [0, 1], got {ghost_color!r}")
        self.actual = _with_geometry(as_robot_model(actual))
        self.nominal = self.actual if nominal is None else _with_geometry(as_robot_model(nominal))
        if self.nominal is not self.actual:
            check_same_joints(self.nominal, self.actual)
        out = _out(out)
        self._out = out
        self._server: MeshcatServer | None = None
        self._closed = False
        if zmq_url is not None:
            window = _SceneWindow(zmq_url)
        elif server:
            self._server = _acquire_server(port, next_free, out)
            try:
                srv = self._server
                window = _SceneWindow(srv.zmq_url, srv.web_url, alive=lambda: srv.running)
            except BaseException:
                _release_server()
                raise
        else:
            window = _SceneWindow()
        self._window = window
        try:
            self._vis = meshcat.Visualizer(window=window)
            self._vis[ROOT].delete()  # whatever a previous viewer of this server drew
            self._actual = _Arm(self._vis, self.actual, self.actual.visual_model, "actual")
            self._ghost = None
            if ghost:
                geometry = self._ghost_geometry(ghost_geometry)
                self._ghost = _Arm(self._vis, self.nominal, geometry, "ghost", color=color)
            if ee_frame is None:  # the nominal's last frame, by name: a payload perturb adds frames to the actual
                ee_frame = self.nominal.model.frames[len(self.nominal.model.frames) - 1].name
            self._ee_nominal = _frame_id(self.nominal.model, ee_frame)
            self._ee_actual = _frame_id(self.actual.model, ee_frame if self.actual.model.existFrame(str(ee_frame))
                                        or not isinstance(ee_frame, str) else None)
            self.animation_info: dict | None = None
            self.display(self.actual.q_home)
            self.fit_camera(self.workspace_samples())
        except BaseException:
            self.close()
            raise
        if self.url() and out is not None:
            print(f"meshcat: open {self.url()} to watch {self.actual.name!r}", file=out, flush=True)
        if open and self.url():
            window.open()

    def _ghost_geometry(self, which: str) -> pin.GeometryModel:
        col, vis = self.nominal.collision_model, self.nominal.visual_model
        if which == "collision" or (which == "auto" and col is not None and col.ngeoms > 0):
            if col is None or col.ngeoms == 0:
                raise ParameterError(f"ghost_geometry='collision' but {self.nominal.name!r} has no collision geometry")
            return col
        return vis

    # -- basic ------------------------------------------------------------------------------------
    def url(self) -> str | None:
        """The page to open in a browser, or None for a viewer without a server."""
        return self._window.web_url

    @property
    def port(self) -> int | None:
        """The web port of the server this viewer uses (None without one it started)."""
        return None if self._server is None else self._server.port

    @property
    def zmq_url(self) -> str | None:
        return self._window.zmq_url

    def display(self, q, q_d=None) -> None:
        """Place the actual arm at ``q`` (nq,) and the ghost at ``q_d`` (nq,; default ``q``) [rad or m]."""
        self._check_open()
        q = _check_q(q, self.actual.nq, "q")
        self._actual.display(q)
        if self._ghost is not None:
            self._ghost.display(q if q_d is None else _check_q(q_d, self.nominal.nq, "q_d"))

    def workspace_samples(self, n: int = 200, seed: int = 0) -> np.ndarray:
        """``q_home`` and ``n`` random configurations within the joint limits (clipped to ±π), shape (n + 1, nq).

        The constructor fits the camera to them, so that the arm stays in view whatever it does.
        """
        model = self.actual.model
        lo = np.maximum(np.asarray(model.lowerPositionLimit, dtype=float), -np.pi)
        hi = np.minimum(np.asarray(model.upperPositionLimit, dtype=float), np.pi)
        bad = ~(np.isfinite(lo) & np.isfinite(hi) & (hi > lo))
        lo, hi = np.where(bad, -np.pi, lo), np.where(bad, np.pi, hi)
        rng = np.random.default_rng(seed)
        if model.nq == model.nv:
            qs = rng.uniform(lo, hi, size=(n, model.nq))
        else:  # continuous joints: use pinocchio's own sampler on the manifold
            pin.seed(seed)
            qs = np.array([pin.randomConfiguration(model, lo, hi) for _ in range(n)])
        return np.vstack([np.asarray(self.actual.q_home, dtype=float), qs])

    def fit_camera(self, qs=None, qs_d=None, *, points=None, direction=CAMERA_DIRECTION) -> tuple[np.ndarray, float]:
        """Aim the camera so that the robot fills the view.

        The bounding box of every frame origin of both arms at each configuration in
        ``qs`` (shape (N, nq); default: ``q_home``; the ghost at ``qs_d`` if given, shape
        (M, nq)) and of ``points`` (shape (K, 3) [m])
        is centred at meshcat's origin (the hybridctl scene, grid and axes are translated
        by −centre) and the camera put along ``direction`` (world frame, z up) at the
        smallest distance where all those points, padded by 0.1 m, are in the 75° field of
        view (:func:`_fit_distance`). Returns (centre (3,) [m], camera distance [m]).
        """
        self._check_open()
        import meshcat.transformations as tf

        qs = np.atleast_2d(np.asarray(self.actual.q_home if qs is None else qs, dtype=float))
        if qs.ndim != 2 or qs.shape[1] != self.actual.nq:
            raise ShapeError(f"qs has shape {qs.shape}, expected (N, {self.actual.nq})")
        pts = [_frame_positions(self.actual.model, self._actual.data, qs)]
        if self._ghost is not None:
            qs_g = qs if qs_d is None else np.atleast_2d(np.asarray(qs_d, dtype=float))
            if qs_g.ndim != 2 or qs_g.shape[1] != self.nominal.nq:
                raise ShapeError(f"qs_d has shape {qs_g.shape}, expected (M, {self.nominal.nq})")
            pts.append(_frame_positions(self.nominal.model, self._ghost.data, qs_g))
        if points is not None:
            pts.append(np.asarray(points, dtype=float).reshape(-1, 3))
        allp = np.concatenate(pts)
        d = np.asarray(direction, dtype=float)
        if d.shape != (3,) or not np.linalg.norm(d) > 0:
            raise ParameterError(f"direction must be a non-zero 3-vector, got {direction!r}")
        center = 0.5 * (allp.min(axis=0) + allp.max(axis=0))
        distance = _fit_distance(allp - center, d / np.linalg.norm(d))
        offset = distance * d / np.linalg.norm(d)
        shift = tf.translation_matrix(-center)
        self._vis[ROOT].set_transform(shift)
        self._vis["/Grid"].set_transform(shift)
        self._vis["/Axes"].set_transform(shift)
        self._vis["/Cameras/default"].set_transform(np.eye(4))
        # three.js is y-up: a world offset (x, y, z) is (x, z, -y) under /Cameras/default/rotated
        cam = [float(offset[0]), float(offset[2]), float(-offset[1])]
        self._vis["/Cameras/default/rotated/<object>"].set_property("position", cam)
        self.camera = {"center": center, "distance": distance, "position": center + offset}
        return center, distance

    # -- paths and animations ----------------------------------------------------------------------
    def ee_paths(self, result, max_points: int = 2000) -> tuple[np.ndarray, np.ndarray]:
        """End-effector positions [m] of the actual arm at result.q and of the nominal at result.q_d, (N, 3) each."""
        _check_result(result, self.actual.nq)
        step = max(1, int(math.ceil(len(result.t) / max_points)))
        idx = np.unique(np.append(np.arange(0, len(result.t), step), len(result.t) - 1))
        p = _frame_positions(self.actual.model, self._actual.data, np.asarray(result.q)[idx], self._ee_actual)
        data = self._ghost.data if self._ghost is not None else self.nominal.model.createData()
        p_d = _frame_positions(self.nominal.model, data, np.asarray(result.q_d)[idx], self._ee_nominal)
        return p, p_d

    def draw_paths(self, result=None, *, actual=None, desired=None, max_points: int = 2000) -> None:
        """Draw the end-effector paths as lines: from ``result``, or given point arrays (N, 3) [m]."""
        self._check_open()
        import meshcat.geometry as mg

        if result is not None:
            actual, desired = self.ee_paths(result, max_points)
        for name, pts, color in (("actual", actual, ACTUAL_PATH_COLOR), ("desired", desired, DESIRED_PATH_COLOR)):
            if pts is None:
                continue
            arr = np.asarray(pts, dtype=np.float32).reshape(-1, 3)
            if len(arr) < 2:
                continue
            line = mg.Line(mg.PointsGeometry(np.ascontiguousarray(arr.T)), mg.LineBasicMaterial(color=color))
            self._vis[f"{ROOT}/paths/{name}"].set_object(line)

    def animate(self, result, *, speed: float = 1.0, fps: float = 30, play: bool = True, repetitions: int = 1,
                paths: bool = True, fit: bool = True) -> dict:
        """Load ``result`` as a meshcat animation: play, pause, reset and the time scrubber work in the page.

        Frame j shows the sample nearest to t0 + j·speed/fps, so ``speed`` < 1 is slow motion and
        the animation lasts T/speed seconds of wall time. Also draws the paths and refits the camera
        to the whole motion. Returns ``{"frames", "fps", "speed", "duration" [s], "nodes"}``.
        """
        self._check_open()
        import meshcat.animation as ma

        speed = _positive(speed, "speed")
        fps = _positive(fps, "fps")
        _check_result(result, self.actual.nq)
        t, q, q_d = (np.asarray(result.t, dtype=float), np.asarray(result.q, dtype=float),
                     np.asarray(result.q_d, dtype=float))
        if len(t) < 1 or not np.all(np.isfinite(q)):
            raise ResultFileError(f"the result has {len(t)} samples or non-finite states: nothing to animate")
        idx = _sample_indices(t, speed, fps)
        self.display(q[idx[0]], q_d[idx[0]])  # sets the mesh scales, which animations do not carry
        if fit:
            sel = np.append(idx[:: max(1, len(idx) // 60)], idx[-1])
            self.fit_camera(q[sel], q_d[sel])
        anim = ma.Animation(default_framerate=fps)
        arms = [(self._actual, q)] + ([(self._ghost, q_d)] if self._ghost is not None else [])
        for j, i in enumerate(idx):
            with anim.at_frame(self._vis, j) as frame:
                for arm, qq in arms:
                    for node, T in zip(arm.nodes, arm.placements(qq[i])):
                        frame[node].set_transform(T)
        self._vis.set_animation(anim, play=play, repetitions=int(repetitions))
        if paths:
            self.draw_paths(result)
        self.animation_info = {
            "frames": len(idx),
            "fps": fps,
            "speed": speed,
            "duration": (len(idx) - 1) / fps,
            "nodes": sum(len(arm.nodes) for arm, _ in arms),
            "T": float(t[-1] - t[0]),
        }
        return dict(self.animation_info)

    def play_live(self, result, *, speed: float = 1.0, fps: float = 30) -> None:
        """Move the arms through ``result`` by sending poses in (scaled) real time; returns at the end."""
        self._check_open()
        speed = _positive(speed, "speed")
        fps = _positive(fps, "fps")
        _check_result(result, self.actual.nq)
        t = np.asarray(result.t, dtype=float)
        wall0 = time.perf_counter()
        for i in _sample_indices(t, speed, fps):
            delay = wall0 + (t[i] - t[0]) / speed - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            self.display(result.q[i], result.q_d[i])

    # -- export -----------------------------------------------------------------------------------
    def static_html(self, title: str | None = None) -> str:
        """The scene (and its animation, if any) as one self-contained HTML page."""
        meta = {"robot": self.actual.name, "nominal": self.nominal.name, "animation": self.animation_info,
                "camera": {k: np.asarray(v).tolist() for k, v in getattr(self, "camera", {}).items()}}
        return self._window.get_scene(title=title or f"hybridctl: {self.actual.name}", meta=meta)

    def save_html(self, path, title: str | None = None) -> Path:
        """Write :meth:`static_html` to ``path`` (UTF-8) and return the path."""
        path = Path(path).expanduser()
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(self.static_html(title), encoding="utf-8")
        return path

    # -- lifetime ---------------------------------------------------------------------------------
    def _check_open(self) -> None:
        if self._closed:
            raise VizError("this Viewer is closed")

    @property
    def closed(self) -> bool:
        return self._closed

    def close(self) -> None:
        """Disconnect, and stop the server if no other viewer uses it. Idempotent."""
        if self._closed:
            return
        self._closed = True
        window = getattr(self, "_window", None)
        if window is not None:
            window.close()
        if self._server is not None:
            self._server = None
            _release_server()

    def __enter__(self) -> Viewer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        where = self.url() or "no server"
        return f"Viewer({self.actual.name!r}, ghost={self.nominal.name!r}, {where}{', closed' if self._closed else ''})"


def _fit_distance(points: np.ndarray, d: np.ndarray, *, margin: float = 0.1, aspect: float = 1.0) -> float:
    """Camera distance [m] along the unit direction ``d`` at which ``points`` (N, 3) [m, about the target] fit.

    With forward f = −d, right r = f × z and up u = r × f, a point p is in the view of a camera at
    D·d when |p·r| ≤ (D + p·f) tan(h/2) and |p·u| ≤ (D + p·f) tan(v/2), v = 75° the vertical field
    of view and tan(h/2) = aspect·tan(v/2) (aspect 1: the width is never the short side of a
    landscape window). ``margin`` [m] pads every point for link thickness.
    """
    f = -d
    r = np.cross(f, [0.0, 0.0, 1.0])
    if np.linalg.norm(r) < 1e-6:  # looking straight down or up: any horizontal right vector
        r = np.array([1.0, 0.0, 0.0])
    r = r / np.linalg.norm(r)
    u = np.cross(r, f)
    tv = math.tan(math.radians(CAMERA_FOV) / 2)
    th = aspect * tv
    x, y, z = np.abs(points @ r) + margin, np.abs(points @ u) + margin, points @ f
    need = np.maximum(x / th, y / tv) - z + margin  # and stay `margin` in front of the nearest point
    return float(max(np.max(need), 0.2))


def _out(out):
    return sys.stdout if isinstance(out, str) and out == STDOUT else out


def _positive(value, name: str) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(x) or x <= 0:
        raise ParameterError(f"{name} must be finite and > 0, got {value!r}")
    return x


# ================================================================================================
# Live mode: a simulate() callback
# ================================================================================================
class LiveViz:
    """Show a running :func:`~hybridctl.simulate` in (scaled) real time.

    Use as ``simulate(..., **live.simulate_kwargs(dt))`` (or ``callback=live,
    callback_every=k``): every call places the actual arm at q and the ghost at q_d,
    sleeps so that simulated time runs at ``speed`` × wall time (a simulation slower
    than that is shown as fast as it runs), and redraws the end-effector paths a few
    times per second. :meth:`finish` then loads the whole run as an animation.

    Parameters
    ----------
    viewer:
        A :class:`Viewer`, or a robot to build one from (``Viewer(viewer, **viewer_kw)``).
    speed:
        Simulated seconds per wall second (1 = real time; < 1 slow motion).
    fps:
        Poses sent per wall second at most.
    reference, T:
        Optional reference ``ref(t) -> (q_d, v_d, a_d)`` and horizon [s]: the camera is fitted to
        the desired motion before the run starts.
    """

    def __init__(self, viewer, *, speed: float = 1.0, fps: float = 30, paths: bool = True, reference=None,
                 T: float | None = None, **viewer_kw):
        self.viewer = viewer if isinstance(viewer, Viewer) else Viewer(viewer, **viewer_kw)
        self.speed = _positive(speed, "speed")
        self.fps = _positive(fps, "fps")
        self.paths = paths
        self._wall0 = None
        self._t0 = 0.0
        self._last_path = 0.0
        self._p: list[np.ndarray] = []
        self._p_d: list[np.ndarray] = []
        if reference is not None and T is not None:
            ts = np.linspace(0.0, _positive(T, "T"), 60)
            self.viewer.fit_camera(np.array([np.asarray(reference(t)[0], dtype=float) for t in ts]))

    def simulate_kwargs(self, dt: float) -> dict:
        """``{"callback": self, "callback_every": k}`` with k control periods of ``dt`` [s] per shown frame."""
        dt = _positive(dt, "dt")
        return {"callback": self, "callback_every": max(1, int(round(self.speed / (self.fps * dt))))}

    def __call__(self, t, q, v, q_d) -> None:
        now = time.perf_counter()
        if self._wall0 is None:
            self._wall0, self._t0, self._last_path = now, float(t), now
        delay = self._wall0 + (float(t) - self._t0) / self.speed - now
        if delay > 0:
            time.sleep(delay)
        viewer = self.viewer
        viewer.display(q, q_d)
        if self.paths:
            a, n = viewer.actual.model, viewer.nominal.model
            self._p.append(np.array(pin.updateFramePlacement(a, viewer._actual.data, viewer._ee_actual).translation))
            if viewer._ghost is not None:
                self._p_d.append(
                    np.array(pin.updateFramePlacement(n, viewer._ghost.data, viewer._ee_nominal).translation)
                )
            if time.perf_counter() - self._last_path > 0.25:
                viewer.draw_paths(actual=self._p[-4000:], desired=self._p_d[-4000:] or None)
                self._last_path = time.perf_counter()

    def finish(self, result, *, animate: bool = True) -> None:
        """After the run: draw the full paths and (by default) load it as a meshcat animation, not auto-played."""
        if animate:
            self.viewer.animate(result, speed=self.speed, fps=self.fps, play=False, paths=self.paths, fit=False)
        elif self.paths:
            self.viewer.draw_paths(result)


def live_callback(viz, dt: float, *, callback=None, callback_every: int = 10, robot=None, nominal=None):
    """``(callback, callback_every, live)`` for :func:`~hybridctl.simulate` given its ``viz=`` argument.

    ``viz`` is a :class:`LiveViz`, a :class:`Viewer`, or True (a new Viewer of ``robot`` with ``nominal``
    as the ghost). A user ``callback`` keeps its own rate: simulate then calls every gcd of both periods
    and each is called exactly when its own period divides the step index. ``live`` is the LiveViz, for
    ``live.finish(result)`` after the run.
    """
    if viz is True:
        if robot is None:
            raise ParameterError("viz=True needs the robot to show")
        viz = LiveViz(Viewer(robot, nominal))
    elif isinstance(viz, Viewer):
        viz = LiveViz(viz)
    elif not isinstance(viz, LiveViz):
        raise ParameterError(f"viz must be True, a hybridctl.viz.Viewer or LiveViz, got {type(viz).__name__}")
    every = viz.simulate_kwargs(dt)["callback_every"]
    if callback is None:
        return viz, every, viz
    if isinstance(callback_every, bool) or not isinstance(callback_every, (int, np.integer)) or callback_every < 1:
        raise ParameterError(f"callback_every must be an integer >= 1, got {callback_every!r}")
    user_every = int(callback_every)
    step = math.gcd(every, user_every)
    counter = [0]

    def both(t, q, v, q_d):  # called at step indices k = 0, step, 2 step, ...
        k = counter[0]
        counter[0] += step
        if k % user_every == 0:
            callback(t, q, v, q_d)
        if k % every == 0:
            viz(t, q, v, q_d)

    return both, step, viz


# ================================================================================================
# Rebuilding the robots of a saved result
# ================================================================================================
def _known_robot(name) -> bool:
    from .models import BUNDLED, erd_robot_names

    if not isinstance(name, str) or not name:
        return False
    if name in BUNDLED:
        return True
    try:
        return name in erd_robot_names()
    except ImportError:  # pragma: no cover - example-robot-data is a dependency
        return False


def _load(source, meta: dict) -> RobotModel:
    from .models import load_model

    return load_model(source, lock_joints=tuple(meta.get("locked_joints") or ()), gravity=meta.get("gravity"))


def _as_result(result):
    if isinstance(result, (str, os.PathLike)):
        from .results import SimResult

        return SimResult.load(result)
    return result


def robots_from_result(result, robot=None, urdf=None) -> tuple[RobotModel, RobotModel]:
    """Rebuild the (actual, nominal) RobotModels a result was simulated with, from ``result.meta``.

    Parameters
    ----------
    result:
        A :class:`~hybridctl.results.SimResult` (or a path to a saved one).
    robot:
        Override the nominal robot: a name, a URDF path or a RobotModel. Default: the
        result's ``nominal_robot`` (a robot name), else its ``nominal_urdf``, else ``robot``.
    urdf:
        Override the actual arm's URDF. Default: the result's ``actual_urdf``; if that file
        is gone (a cleared cache) but the result records its perturbation, the same
        perturbation is applied again to the nominal (same seed: the same file).

    Both get the result's locked joints and gravity (not a custom ``q_lock``: the lock
    posture is not recorded; the SRDF's is used).

    Raises
    ------
    ResultFileError
        The result is not a hybridctl result, a robot cannot be rebuilt from it, or the
        joint count (nq, nv) of a robot differs from the result's.
    """
    from .results import SimResult

    source = None
    if isinstance(result, (str, os.PathLike)):
        source = str(result)
        result = SimResult.load(result)
    meta = getattr(result, "meta", None)
    where = f" {source!r}" if source else ""
    if not isinstance(meta, dict) or "nq" not in meta or "nv" not in meta or not hasattr(result, "q"):
        raise ResultFileError(f"the result{where} has no hybridctl metadata (meta['nq'], meta['nv'])")
    nq = int(np.asarray(result.q).shape[1]) if np.ndim(result.q) == 2 else -1
    if nq != int(meta["nq"]):
        raise ResultFileError(f"the result{where} has q of shape {np.shape(result.q)} but meta says nq={meta['nq']}")
    label = meta.get("robot")

    # -- the nominal --------------------------------------------------------------------------------
    try:
        if isinstance(robot, (RobotModel, pin.Model)):
            nominal = _with_geometry(as_robot_model(robot))
        elif robot is not None:
            nominal = _load(robot, meta)
        elif _known_robot(meta.get("nominal_robot")):
            nominal = _load(meta["nominal_robot"], meta)
        elif meta.get("nominal_urdf") and Path(meta["nominal_urdf"]).is_file():
            nominal = _load(meta["nominal_urdf"], meta)
        elif _known_robot(label):
            nominal = _load(label, meta)
        elif meta.get("actual_urdf") and Path(meta["actual_urdf"]).is_file():
            nominal = _load(meta["actual_urdf"], meta)
        else:
            raise ResultFileError(
                f"cannot tell which robot the result{where} is for (robot={label!r}, nominal_robot="
                f"{meta.get('nominal_robot')!r}, nominal_urdf={meta.get('nominal_urdf')!r} does not exist); "
                "pass robot= (--robot)"
            )
    except ModelNotFoundError as exc:
        raise ResultFileError(f"cannot rebuild the nominal robot of the result{where}: {exc}") from exc
    _check_counts(nominal, meta, where, "robot")

    # -- the actual ---------------------------------------------------------------------------------
    actual_urdf = urdf if urdf is not None else meta.get("actual_urdf")
    nominal_urdf = meta.get("nominal_urdf")
    unperturbed = urdf is None and nominal.urdf_path is not None and _same_file(actual_urdf, nominal_urdf)
    if actual_urdf is None or unperturbed:
        actual = nominal
    elif Path(actual_urdf).is_file():
        pkg = tuple(nominal.package_dirs) + (str(Path(actual_urdf).resolve().parent),)
        actual = build_from_urdf(
            Path(actual_urdf),
            package_dirs=pkg,
            name=label if urdf is None and isinstance(label, str) else None,
            lock_joints=nominal.locked_joints,
            q_lock=nominal.q_lock,
            gravity=meta.get("gravity"),
            source=str(actual_urdf),
        )
        actual.q_home = np.array(nominal.q_home, dtype=float)
    elif urdf is not None:
        raise ResultFileError(f"--urdf {str(urdf)!r} does not exist")
    else:
        actual = _reperturb(nominal, meta, where)
    _check_counts(actual, meta, where, "urdf" if urdf is not None else "robot")
    if actual is not nominal:
        try:
            check_same_joints(nominal, actual)
        except HybridCtlError as exc:
            raise ResultFileError(f"the actual and nominal arms of the result{where} differ: {exc}") from exc
    names = meta.get("dof_names")
    if names and list(names) != nominal.dof_names:
        warnings.warn(
            f"the result{where} was simulated with joints {list(names)}, but {nominal.name!r} has "
            f"{nominal.dof_names}; drawing it anyway (same count)",
            stacklevel=2,
        )
    return actual, nominal


def _same_file(a, b) -> bool:
    try:
        return a is not None and b is not None and Path(a).resolve() == Path(b).resolve()
    except OSError:
        return False


def _check_counts(robot: RobotModel, meta: dict, where: str, option: str) -> None:
    if robot.nq != int(meta["nq"]) or robot.nv != int(meta["nv"]):
        raise ResultFileError(
            f"the result{where} is for robot {meta.get('robot')!r} with nq={meta['nq']}, nv={meta['nv']}, "
            f"but {robot.name!r} has nq={robot.nq}, nv={robot.nv}; pass the matching --{option}"
        )


def _reperturb(nominal: RobotModel, meta: dict, where: str) -> RobotModel:
    """Apply the result's recorded perturbation to the nominal again (its URDF was deleted)."""
    from .perturb import _KEYWORDS, perturb

    record = meta.get("perturbation")
    if not isinstance(record, dict) or "inputs" not in record:
        raise ResultFileError(
            f"the actual arm's URDF {meta.get('actual_urdf')!r} of the result{where} no longer exists and the "
            "result records no perturbation to rebuild it from; pass urdf= (--urdf)"
        )
    kwargs = {k: v for k, v in record["inputs"].items() if k in _KEYWORDS and v is not None}
    if record.get("seed") is not None:
        kwargs["seed"] = record["seed"]
    try:
        actual = perturb(nominal, name=meta.get("robot") or None, **kwargs)
    except HybridCtlError as exc:
        raise ResultFileError(f"could not rebuild the actual arm of the result{where}: {exc}") from exc
    if record.get("hash") and actual.perturbation.get("hash") != record["hash"]:
        warnings.warn(
            f"the rebuilt actual arm of the result{where} differs from the simulated one (perturbation hash "
            f"{actual.perturbation.get('hash')} vs {record['hash']}): the nominal URDF changed since",
            stacklevel=3,
        )
    return actual


# ================================================================================================
# Python entry points
# ================================================================================================
def show(result, robot=None, nominal=None, *, speed: float = 1.0, fps: float = 30, play: bool = True,
         viewer: Viewer | None = None, **viewer_kw) -> Viewer:
    """Show ``result`` as a meshcat animation and print the URL; returns the :class:`Viewer`.

    ``robot`` is the actual arm (RobotModel) or, as a name/URDF path, the nominal to rebuild
    with (see :func:`robots_from_result`); ``nominal`` the ghost's model. Both default to the
    ones recorded in ``result.meta``. Other keywords go to :class:`Viewer`. The server keeps
    running until ``viewer.close()`` or the end of the program.
    """
    result = _as_result(result)
    if viewer is None:
        if isinstance(robot, RobotModel):
            actual = robot
            if nominal is None:
                try:
                    _, nominal = robots_from_result(result)
                except HybridCtlError:
                    nominal = robot
                if nominal.nq != actual.nq:
                    nominal = robot
        else:
            actual, rebuilt_nominal = robots_from_result(result, robot)
            nominal = rebuilt_nominal if nominal is None else nominal
        viewer = Viewer(actual, nominal, **viewer_kw)
    viewer.animate(result, speed=speed, fps=fps, play=play)
    return viewer


def export_html(result, path, robot=None, urdf=None, *, speed: float = 1.0, fps: float = 30, **viewer_kw) -> Path:
    """Write ``result`` (a SimResult or a saved ``.npz``) as a self-contained animated HTML file, no server."""
    result = _as_result(result)
    actual, nominal = robots_from_result(result, robot, urdf)
    with Viewer(actual, nominal, server=False, out=None, **viewer_kw) as viewer:
        viewer.animate(result, speed=speed, fps=fps)
        return viewer.save_html(path)


def wait(viewer: Viewer, out=STDOUT) -> None:
    """Keep serving until Ctrl-C (or until the server stops), then close the viewer."""
    out = _out(out)
    if out is not None and viewer.url():
        print(f"meshcat: serving {viewer.url()} — press Ctrl-C to stop", file=out, flush=True)
    try:
        while viewer._server is not None and viewer._server.running:
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        viewer.close()


def replay(path, *, robot=None, urdf=None, speed: float = 1.0, fps: float = 30, html=None, serve: bool | None = None,
           port: int | None = None, next_free: bool = False, open: bool = False, block: bool = True,
           out=STDOUT) -> Viewer | None:
    """Replay a saved result: what ``hybridctl replay`` does.

    Parameters
    ----------
    path:
        A ``.npz`` written by :meth:`SimResult.save`.
    robot, urdf:
        Overrides of the nominal robot and the actual URDF (:func:`robots_from_result`).
    speed, fps:
        Playback speed (simulated s per wall s) and frames per second of the animation.
    html:
        Also (or only) write a self-contained HTML file there.
    serve:
        Start the meshcat server; default: yes unless ``html`` is given.
    block:
        With a server: wait until Ctrl-C, then stop it (and return None); else return the open Viewer.
    """
    from .results import SimResult

    out = _out(out)
    result = SimResult.load(path)
    actual, nominal = robots_from_result(result, robot, urdf)
    if serve is None:
        serve = html is None
    viewer = Viewer(actual, nominal, server=bool(serve), port=port, next_free=next_free, open=open,
                    out=out if serve else None)
    try:
        info = viewer.animate(result, speed=speed, fps=fps)
        if html is not None:
            written = viewer.save_html(html, title=f"hybridctl replay: {Path(path).name}")
            if out is not None:
                print(f"wrote {written} ({info['frames']} frames, {info['duration']:.2f} s at speed {speed:g}; "
                      "opens from disk, no server needed)", file=out, flush=True)
    except BaseException:
        viewer.close()
        raise
    if not serve:
        viewer.close()
        return None
    if block:
        wait(viewer, out)
        return None
    return viewer


# ================================================================================================
# Command line: hybridctl replay
# ================================================================================================
def add_replay_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the arguments of ``hybridctl replay`` to ``parser`` (a subparser); returns it."""
    parser.add_argument("result", help="a result saved by `hybridctl run --save` / SimResult.save (.npz)")
    parser.add_argument("--robot", help="nominal robot name or URDF (default: the one recorded in the result)")
    parser.add_argument("--urdf", help="URDF of the actual arm (default: the one recorded in the result)")
    parser.add_argument("--speed", type=float, default=1.0, help="playback speed, <1 for slow motion (default 1)")
    parser.add_argument("--fps", type=float, default=30.0, help="animation frames per second (default 30)")
    parser.add_argument("--html", metavar="OUT.html", help="write a self-contained HTML file (no server) and exit")
    parser.add_argument("--serve", action="store_true", help="with --html: also serve the scene live")
    parser.add_argument("--port", type=int, help=f"web port of the meshcat server (default: {DEFAULT_PORT} or the "
                        "next free one); an explicit port that is taken is an error")
    parser.add_argument("--open", action="store_true", help="open the page in the web browser")
    parser.add_argument("--no-wait", action="store_true", help="exit right after loading (stops the server)")
    return parser


def run_replay(args: argparse.Namespace, out=STDOUT, err=None) -> int:
    """Run ``hybridctl replay`` from parsed arguments: 0 on success, 2 on a hybridctl error (message on stderr)."""
    out, err = _out(out), sys.stderr if err is None else err
    try:
        replay(
            args.result,
            robot=args.robot,
            urdf=args.urdf,
            speed=args.speed,
            fps=args.fps,
            html=args.html,
            serve=True if args.serve else None,
            port=args.port,
            open=args.open,
            block=not args.no_wait,
            out=out,
        )
    except HybridCtlError as exc:
        print(f"hybridctl replay: error: {exc}", file=err, flush=True)
        return 2
    return 0


def add_viz_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add ``--viz`` and its options to ``hybridctl run``'s parser; use with :func:`viz_from_args`."""
    group = parser.add_argument_group("meshcat viewer")
    group.add_argument("--viz", action="store_true", help="show the run live in meshcat (prints the URL)")
    group.add_argument("--viz-speed", type=float, default=1.0, help="simulated s per wall s when shown (default 1)")
    group.add_argument("--port", type=int, help=f"web port of the meshcat server (default {DEFAULT_PORT} or the next "
                       "free one)")
    group.add_argument("--open", action="store_true", help="open the page in the web browser")
    group.add_argument("--no-wait", action="store_true", help="with --viz: exit at the end instead of serving on")
    return parser


def viz_from_args(args: argparse.Namespace, actual, nominal=None, *, reference=None, T=None) -> LiveViz | None:
    """The :class:`LiveViz` that ``hybridctl run --viz`` needs (None without ``--viz``).

    ``hybridctl run`` then does::

        live = viz_from_args(args, actual, nominal, reference=ref, T=T)
        result = simulate(..., **(live.simulate_kwargs(dt) if live else {}))
        if live:
            live.finish(result)                # the whole run as an animation (play / scrub)
            if not args.no_wait:
                wait(live.viewer)              # serve until Ctrl-C, then stop the server
    """
    if not getattr(args, "viz", False):
        return None
    viewer = Viewer(actual, nominal, port=getattr(args, "port", None), open=getattr(args, "open", False))
    try:
        return LiveViz(viewer, speed=getattr(args, "viz_speed", 1.0), reference=reference, T=T)
    except BaseException:
        viewer.close()
        raise


def main(argv=None) -> int:
    """``python -m hybridctl.viz RESULT.npz [options]``: the same as ``hybridctl replay``."""
    parser = add_replay_arguments(argparse.ArgumentParser(prog="hybridctl replay", description=replay.__doc__))
    return run_replay(parser.parse_args(argv))


__all__ = [
    "Viewer",
    "LiveViz",
    "MeshcatServer",
    "show",
    "replay",
    "export_html",
    "robots_from_result",
    "live_callback",
    "wait",
    "stop_server",
    "server",
    "decode_static_html",
    "add_replay_arguments",
    "run_replay",
    "add_viz_arguments",
    "viz_from_args",
    "INSTALL_HINT",
]

if __name__ == "__main__":
    sys.exit(main())
