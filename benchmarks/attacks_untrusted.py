"""The untrusted-input attacks of the security issue (certificates, params, run.npz, URDFs, meshes, workers, Ray,
output paths), each re-run against the code as it is now: a real ``hybridctl`` command in a fresh subprocess on an
input crafted in a temporary folder.

    python benchmarks/attacks_untrusted.py [--timeout 120] [--only 1,4,9] [--write docs/results/attacks_untrusted.json]

Per attack: the exit code, the wall time, the last line the command printed (stderr, else stdout) and whether a
Python traceback was printed; a command still running after ``--timeout`` seconds is killed (its process group)
and recorded as timed out. Each command's peak memory is its own ``ru_maxrss`` (``os.wait4`` on that child alone),
shown where memory is the attack (the decompression bomb, /dev/zero, 100 000 brackets, 300 000 links). The
"before" column quotes the issue's words for the old outcome (where item 9 gives one phrase for several, the
words the tests' docstrings quote for each); rows 0a-0c are controls (valid inputs, and the mesh detector of
item 8 on a mesh that is embedded). Inputs: a two_link run.npz (``hybridctl run --duration 0.2``) and
certificate (``hybridctl certify --out``) made first, then mutated; every run is short (a few minutes in all).
"""

from __future__ import annotations

import argparse
import copy
import importlib.util
import io
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _results  # noqa: E402

CLI = [sys.executable, "-m", "hybridctl"]
ROOT = Path(__file__).resolve().parents[1]
TWO_LINK = (ROOT / "urdf" / "two_link.urdf").read_text()
SPHERE = '<geometry><sphere radius="0.08"/></geometry>'
TRACEBACK = "Traceback (most recent call last)"
NESTED = "[" * 100_000 + "]" * 100_000
MEMORY_ROWS = ("2i", "2j", "3h", "4a", "9j")  # rows whose peak memory is shown in the table
TIMEOUT = 120.0


# -- one command in a fresh child -------------------------------------------------------------------------------
def _cli(args: list, timeout: float | None = None, env: dict | None = None) -> dict:
    """One ``hybridctl`` command: rc (negative: the signal that ended it), wall [s], stdout, stderr, peak RSS [MiB]
    of that child alone (``os.wait4``), timed_out. Its own session, so that a timeout kills it and its workers."""
    timeout = TIMEOUT if timeout is None else timeout
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        t0 = time.monotonic()
        p = subprocess.Popen([*CLI, *map(str, args)], stdin=subprocess.DEVNULL, stdout=out, stderr=err, env=env,
                             start_new_session=True)
        timed_out = False
        while True:
            pid, status, usage = os.wait4(p.pid, os.WNOHANG)
            if pid:
                break
            if time.monotonic() - t0 > timeout:
                timed_out = True
                os.killpg(p.pid, signal.SIGKILL)
                _, status, usage = os.wait4(p.pid, 0)
                break
            time.sleep(0.01)
        wall = time.monotonic() - t0
        p.returncode = os.waitstatus_to_exitcode(status)  # reaped here: Popen must not wait for it again
        out.seek(0)
        err.seek(0)
        stdout, stderr = (f.read().decode("utf-8", "replace") for f in (out, err))
    return {"rc": p.returncode, "wall": wall, "stdout": stdout, "stderr": stderr, "timed_out": timed_out,
            "peak_rss_mib": usage.ru_maxrss / 1024}


def _last(text: str) -> str:
    lines = [x for x in text.strip().splitlines() if x.strip()]
    return lines[-1].strip() if lines else ""


def _outcome(r: dict, note: str = "") -> dict:
    """The row's fields of a command's result (the full stdout/stderr are not kept: some are megabytes)."""
    return {"rc": r["rc"], "wall": round(r["wall"], 2), "timed_out": r["timed_out"],
            "last": _last(r["stderr"]) or _last(r["stdout"]), "traceback": TRACEBACK in r["stdout"] + r["stderr"],
            "peak_rss_mib": round(r["peak_rss_mib"], 1), "note": note,
            "warnings": sum(": warning:" in x for x in (r["stdout"] + r["stderr"]).splitlines())}


# -- inputs -------------------------------------------------------------------------------------------------------
def _base(d: Path) -> dict:
    """A valid two_link run.npz and certificate, to mutate."""
    r = _cli(["run", "--robot", "two_link", "--controller", "ctc", "--duration", "0.2", "--out", d / "base"])
    c = _cli(["certify", "--robot", "two_link", "--spread", "mass=0.05,com=0.002", "--horizon", "2", "--states", "12",
              "--out", d / "cert.json"])
    if r["rc"] != 0 or c["rc"] != 0:
        sys.exit(f"could not make the valid inputs: run {_last(r['stderr'])!r}, certify {_last(c['stderr'])!r}")
    with np.load(d / "base" / "run.npz") as z:
        arrays = {k: z[k] for k in z.files if k != "header"}
        header = json.loads(str(z["header"][()]))
    return {"run": d / "base" / "run.npz", "arrays": arrays, "header": header, "cert_path": d / "cert.json",
            "cert": json.loads((d / "cert.json").read_text())}


def _npz(path: Path, arrays: dict, header) -> Path:
    np.savez_compressed(path, **arrays, header=np.array(header if isinstance(header, str) else json.dumps(header)))
    return path


def _bomb(path: Path, arrays: dict, header: dict, shape=(200_000_000, 2)) -> Path:
    """A run.npz whose ``q`` really holds ``shape`` zeros (3.2 GB), deflated to about 3 MB."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for k, v in {**arrays, "header": np.array(json.dumps(header))}.items():
            if k != "q":
                buf = io.BytesIO()
                np.lib.format.write_array(buf, v)
                zf.writestr(k + ".npy", buf.getvalue())
        with zf.open("q.npy", "w", force_zip64=True) as f:
            np.lib.format.write_array_header_1_0(f, {"descr": "<f8", "fortran_order": False, "shape": shape})
            left, chunk = int(np.prod(shape)) * 8, bytes(2**24)
            while left > 0:
                f.write(chunk[:left])
                left -= len(chunk)
    return path


def _joint(name, parent, child, kind="revolute") -> str:
    return (f'  <joint name="{name}" type="{kind}">\n    <parent link="{parent}"/>\n    <child link="{child}"/>\n'
            '    <axis xyz="0 0 1"/>\n    <limit lower="-3" upper="3" effort="100" velocity="10"/>\n  </joint>\n')


def _chain(links: int) -> str:
    parts = ['<?xml version="1.0"?>\n<robot name="long">\n<link name="l0"/>\n']
    for i in range(1, links):
        parts.append(f'<link name="l{i}"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" '
                     f'ixy="0" ixz="0" iyz="0"/></inertial></link>\n<joint name="j{i}" type="revolute"><parent '
                     f'link="l{i - 1}"/><child link="l{i}"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" '
                     'effort="10" velocity="1"/></joint>\n')
    parts.append("</robot>\n")
    return "".join(parts)


def _write(path: Path, content) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    (path.write_bytes if isinstance(content, bytes) else path.write_text)(content)
    return path


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# -- 1 and 3: certificates ----------------------------------------------------------------------------------------
def _sweep_cert(d: Path, cert_file: Path) -> dict:
    r = _cli(["sweep", "--robot", "two_link", "--controllers", "hybrid", "--samples", "2", "--duration", "0.3",
              "--workers", "1", "--out", d / "o", "--certificate", cert_file])
    note = "campaign folder written" if (d / "o").exists() else "no campaign folder written"
    if (d / "o" / "summary.json").exists():
        note += "; summary.json written"
    return _outcome(r, note)


def _cert_case(mutate):
    def attack(d: Path, base: dict) -> dict:
        c = copy.deepcopy(base["cert"])
        text = mutate(c)
        return _sweep_cert(d, _write(d / "c.json", text if isinstance(text, str) else json.dumps(c)))
    return attack


def _set(key, value):
    def f(c):
        c[key] = value
    return f


def _scale_P(c):
    c["P"] = (np.array(c["P"]) * 1e-6).tolist()


def _nan_P(c):
    c["P"][0][0] = float("nan")  # json.dumps writes the token NaN


def _rho_infinity_token(c):
    c["rho"] = float("inf")  # json.dumps writes the token Infinity


def _nested_cert(c):
    return json.dumps(c)[:-1] + ', "x": ' + NESTED + "}"


def _valid_cert(d: Path, base: dict) -> dict:
    return _sweep_cert(d, base["cert_path"])


# -- 2: run --params ------------------------------------------------------------------------------------------------
def _params(content):
    def attack(d: Path, base: dict) -> dict:
        path = content if isinstance(content, str) and content.startswith("/dev/") else _write(d / "p.json", content)
        r = _cli(["run", "--robot", "two_link", "--controller", "hybrid", "--duration", "0.05", "--params", path,
                  "--out", d / "o"])
        return _outcome(r)
    return attack


# -- 3, 4: replay of a crafted run.npz ------------------------------------------------------------------------------
def _replay(d: Path, path: Path, timeout: float | None = None, html: Path | None = None) -> dict:
    html = d / "v.html" if html is None else html
    r = _cli(["replay", path, "--html", html], timeout=timeout)
    return _outcome(r, "HTML written" if html.is_file() else "no HTML written")


def _meta(mutate):
    def attack(d: Path, base: dict) -> dict:
        h = copy.deepcopy(base["header"])
        mutate(h["meta"])
        return _replay(d, _npz(d / "c.npz", base["arrays"], h))
    return attack


def _time(how):
    def attack(d: Path, base: dict) -> dict:
        t = base["arrays"]["t"]
        t = t[::-1].copy() if how == "backwards" else np.full_like(t, np.inf)
        return _replay(d, _npz(d / "c.npz", {**base["arrays"], "t": t}, base["header"]))
    return attack


def _gone_with_1e300(m):
    m["actual_urdf"] = "/nonexistent/x.urdf"
    m["perturbation"]["inputs"].update(mass_scale=1e300, length_scale=1e300)


def _nested_header(d: Path, base: dict) -> dict:
    text = json.dumps(base["header"])[:-1] + ', "x": ' + NESTED + "}"
    return _replay(d, _npz(d / "c.npz", base["arrays"], text))


def _decompression_bomb(d: Path, base: dict) -> dict:
    path = _bomb(d / "bomb.npz", base["arrays"], base["header"])
    out = _replay(d, path)
    out["note"] = f"file {path.stat().st_size / 1e6:.1f} MB, q holds 3.2 GB of zeros; " + out["note"]
    return out


def _valid_replay(d: Path, base: dict) -> dict:
    return _replay(d, base["run"])


# -- 5: a URDF with a kinematic cycle -------------------------------------------------------------------------------
CYCLE = TWO_LINK.replace("</robot>", _joint("j3", "tool", "link1", "fixed") + "</robot>")


def _cycle(command: list):
    def attack(d: Path, base: dict) -> dict:
        return _outcome(_cli([*command, "--urdf", _write(d / "r.urdf", CYCLE)]))
    return attack


# -- 6: workers orphaned by a SIGKILLed sweep -----------------------------------------------------------------------
def _ppid(pid: int) -> int | None:
    try:
        with open(f"/proc/{pid}/stat", "rb") as fh:
            return int(fh.read().rsplit(b")", 1)[1].split()[1])
    except (OSError, ValueError, IndexError):
        return None


def _descendants(pid: int) -> list[int]:
    parent = {p: _ppid(p) for p in (int(x) for x in os.listdir("/proc") if x.isdigit())}
    found, stack = [], [pid]
    while stack:
        cur = stack.pop()
        kids = [p for p, pp in parent.items() if pp == cur]
        found += kids
        stack += kids
    return found


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat", "rb") as fh:
            return fh.read().rsplit(b")", 1)[1].split()[0] != b"Z"
    except OSError:
        return False


def _orphan_trial(out: Path, wait: float) -> dict:
    p = subprocess.Popen([*CLI, "sweep", "--robot", "two_link", "--controllers", "ctc", "--samples", "400",
                          "--duration", "3", "--workers", "2", "--out", str(out)], stdin=subprocess.DEVNULL,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    kids: list[int] = []
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and p.poll() is None and not (
                (out / "samples.jsonl").exists() and len(kids := _descendants(p.pid)) >= 2):
            time.sleep(0.2)
        if p.poll() is None:
            time.sleep(0.5)  # the workers under way
            kids = _descendants(p.pid)
    finally:
        if p.poll() is None:
            os.kill(p.pid, signal.SIGKILL)
        p.wait()
    t0 = time.monotonic()
    while time.monotonic() - t0 < wait and any(_alive(k) for k in kids):
        time.sleep(0.05)
    gone_after = time.monotonic() - t0
    left = [k for k in kids if _alive(k)]
    for k in left:  # ours: do not leave them running
        os.kill(k, signal.SIGKILL)
    return {"descendants": len(kids), "alive_after_wait": len(left), "all_gone_after_s": round(gone_after, 2)}


def _orphans(d: Path, base: dict, trials: int = 3, wait: float = 5.0) -> dict:
    t0 = time.monotonic()
    runs = [_orphan_trial(d / f"c{i}", wait) for i in range(trials)]
    alive = sum(1 for r in runs if r["alive_after_wait"])
    last = (f"trials with a descendant alive {wait:g} s after SIGKILL of the main pid: {alive} of {trials} ("
            + ", ".join(f"{r['alive_after_wait']}/{r['descendants']} alive, all gone after {r['all_gone_after_s']} s"
                        for r in runs) + ")")
    return {"rc": -signal.SIGKILL, "wall": round(time.monotonic() - t0, 2), "timed_out": False, "last": last,
            "traceback": False, "peak_rss_mib": None, "note": "the SIGKILL is ours; counted via /proc",
            "trials": runs}


# -- 7: a stale Ray cluster -----------------------------------------------------------------------------------------
def _ray(address: str, env_extra: dict | None = None, drop=("RAY_ADDRESS",), cluster_file: str | None = None):
    def attack(d: Path, base: dict) -> dict:
        if importlib.util.find_spec("ray") is None:
            return {"rc": None, "wall": 0.0, "timed_out": False, "last": "skipped: ray is not importable",
                    "traceback": False, "peak_rss_mib": None, "note": "skipped"}
        env = {k: v for k, v in os.environ.items() if k not in drop}
        dead = f"127.0.0.1:{_free_port()}"
        extra = {k: v.format(dead=dead, tmp=d) for k, v in (env_extra or {}).items()}
        if cluster_file is not None:  # Ray's record of the last `ray start`, in a private RAY_TMPDIR
            _write(d / "raytmp" / "ray" / "ray_current_cluster", cluster_file.format(dead=dead))
        r = _cli(["sweep", "--robot", "two_link", "--controllers", "ctc", "--samples", "2", "--duration", "0.3",
                  "--backend", "ray", "--address", address.format(dead=dead), "--out", d / "o"],
                 env={**env, **extra})
        return _outcome(r, f"the dead address: {dead}" if address == "auto" else "")
    return attack


# -- 8: a mesh outside the package ---------------------------------------------------------------------------------
MARKER = b"hybridctl-attack-marker-6d1f0c"


def _embedded(html: Path, secret: bytes) -> str:
    """Whether ``secret`` is in the page, raw or in its decoded meshcat commands (the mesh files' bytes), and how
    many mesh-file geometries the page holds (0: primitives or a stick figure only)."""
    if not html.is_file():
        return "no HTML written"
    text = html.read_text(encoding="utf-8", errors="replace")
    start = text.find("var commands = ") + len("var commands = ")
    import base64

    blobs = [base64.b64decode(c) for c in json.loads(text[start:text.find(";\n", start)])]
    found = secret in text.encode() or any(secret in b for b in blobs)
    from hybridctl.viz.scene import decode_static_html

    meshes = sum(1 for c in decode_static_html(text) if isinstance(c, dict) and isinstance(c.get("object"), dict)
                 for g in c["object"].get("geometries", []) if g.get("type") == "_meshfile")
    return f"the file's bytes {'ARE' if found else 'are not'} in the page; mesh-file geometries in it: {meshes}"


def _mesh(target):
    def attack(d: Path, base: dict) -> dict:
        urdf = d / "robot" / "urdf" / "r.urdf"
        (d / "robot" / "meshes").mkdir(parents=True)
        mesh = path = Path(target)
        if target in ("marker", "symlink", "inside"):
            stl = (b"solid " + MARKER + b"\n facet normal 0 0 1\n  outer loop\n   vertex 0 0 0\n   vertex 0.1 0 0\n"
                   b"   vertex 0 0.1 0\n  endloop\n endfacet\nendsolid " + MARKER + b"\n")
            path = _write(d / ("robot/meshes" if target == "inside" else "secret") / "private.stl", stl)
            mesh = Path("../meshes/private.stl") if target == "inside" else path  # inside: as vendors write it
        if target == "symlink":  # a mesh inside the package that is a link to the file outside
            mesh = d / "robot" / "meshes" / "link1.stl"
            mesh.symlink_to(path)
        _write(urdf, TWO_LINK.replace(SPHERE, f'<geometry><mesh filename="{mesh}"/></geometry>', 1))
        run = _cli(["run", "--urdf", urdf, "--controller", "ctc", "--duration", "0.05", "--out", d / "o"])
        if run["rc"] != 0 or not (d / "o" / "run.npz").is_file():
            return _outcome(run, "the run from the URDF failed: nothing to replay")
        out = _replay(d, d / "o" / "run.npz")
        secret = path.read_bytes()
        out["note"] = (f"{path} ({len(secret)} bytes): " + _embedded(d / "v.html", secret)
                       + f"; warning lines printed: {out['warnings']}")
        return out
    return attack


# -- 9: smaller ones ------------------------------------------------------------------------------------------------
CHECK = ["check", "--robot", "two_link", "--samples", "1", "--duration", "0.05"]


def _check_json(where: str):
    def attack(d: Path, base: dict) -> dict:
        if where == "read-only":
            if os.geteuid() == 0:  # root writes into a folder of mode 555: /sys is read-only to root too
                target, note = Path("/sys/hybridctl-attack.json"), "as root: /sys (a mode-555 folder binds no root)"
            else:
                (d / "ro").mkdir()
                os.chmod(d / "ro", 0o555)
                target, note = d / "ro" / "r.json", "a mode-555 folder"
        elif where == "missing":
            target, note = d / "missing" / "sub" / "r.json", ""
        else:
            target, note = d, "the output path is a folder"
        r = _cli([*CHECK, "--json", target])
        if where != "folder":
            note += ("; " if note else "") + ("the JSON was written" if target.is_file() else "no JSON written")
        return _outcome(r, note)
    return attack


def _html_onto_folder(d: Path, base: dict) -> dict:
    (d / "folder.html").mkdir()
    return _replay(d, base["run"], html=d / "folder.html")


def _fifo(command: str):
    def attack(d: Path, base: dict) -> dict:
        fifo = d / ("f.npz" if command == "replay" else "f.json")
        os.mkfifo(fifo)
        if command == "replay":
            return _replay(d, fifo, timeout=60)
        return _outcome(_cli(["run", "--robot", "two_link", "--controller", "ctc", "--duration", "0.05", "--params",
                              fifo, "--out", d / "o"], timeout=60))
    return attack


def _run_flags(*flags: str, timeout: float | None = None):
    def attack(d: Path, base: dict) -> dict:
        r = _cli(["run", "--robot", "two_link", "--controller", "ctc", "--duration", "0.2", *flags, "--out", d / "o"],
                 timeout=timeout)
        return _outcome(r)
    return attack


def _long_urdf(d: Path, base: dict) -> dict:
    path = _write(d / "long.urdf", _chain(300_000))
    out = _outcome(_cli(["check", "--urdf", path, "--samples", "1", "--duration", "0.05"]))
    out["note"] = f"{path.stat().st_size / 1e6:.0f} MB URDF"
    return out


# -- the attacks ----------------------------------------------------------------------------------------------------
B_COVERED = 'exit 0, every sample reported "covered"'
B_RECORDS = "one error record per run"
B_TB = "a Python traceback"
B_INF = 'crash after all runs in plot_certificate, campaign "incomplete"'
ATTACKS = [  # (id, attack, before: the words, the function (tmp folder, base inputs) -> outcome)
    ("0a", "control: `sweep --certificate` of the valid certificate", "(control)", _valid_cert),
    ("0b", "control: `replay --html` of the valid run.npz", "(control)", _valid_replay),
    ("0c", "control: `replay --html`, the marker STL inside the package (`../meshes/`; the detector of 8)", "(control)",
     _mesh("inside")),
    ("1a", "`sweep --certificate`: P scaled by 1e-6", B_COVERED, _cert_case(_scale_P)),
    ("1b", "`sweep --certificate`: rho = 1e6", "same (" + B_COVERED + ")", _cert_case(_set("rho", 1e6))),
    ("1c", "`sweep --certificate`: rho = -1", "same (" + B_COVERED + ")", _cert_case(_set("rho", -1.0))),
    ("1d", '`sweep --certificate`: rho = +inf as the format writes it (`{"float": "inf"}`)', B_INF,
     _cert_case(_set("rho", {"float": "inf"}))),
    ("1e", "`sweep --certificate`: rho = +inf as the bare JSON token `Infinity`", B_INF,
     _cert_case(_rho_infinity_token)),
    ("1f", "`sweep --certificate`: P of the wrong shape (3x3)", B_RECORDS, _cert_case(_set("P", np.eye(3).tolist()))),
    ("1g", "`sweep --certificate`: a NaN in P", B_RECORDS, _cert_case(_nan_P)),
    ("1h", "`sweep --certificate`: a bad Kp (-I)", B_RECORDS, _cert_case(_set("Kp", [[-1.0, 0.0], [0.0, -1.0]]))),
    ("1i", "`sweep --certificate`: a negative gamma", B_RECORDS,
     _cert_case(lambda c: c.__setitem__("gamma", -c["gamma"]))),
    ("2a", '`run --params`: `{"seed": -1}`', B_TB, _params('{"seed": -1}')),
    ("2b", '`run --params`: `{"seed": "abc"}`', B_TB, _params('{"seed": "abc"}')),
    ("2c", '`run --params`: `{"seed": 1.5}`', B_TB, _params('{"seed": 1.5}')),
    ("2d", '`run --params`: `{"seed": 1e30}`', B_TB, _params('{"seed": 1e30}')),
    ("2e", '`run --params`: `{"robot": "ur5"}`', B_TB, _params('{"robot": "ur5"}')),
    ("2f", '`run --params`: `{"Kp": "abc"}`', B_TB, _params('{"Kp": "abc"}')),
    ("2g", '`run --params`: `{"Kp": {}}`', B_TB, _params('{"Kp": {}}')),
    ("2h", "`run --params`: a non-UTF-8 file", B_TB, _params(b'{"Kp": "\xff\xfe"}')),
    ("2i", "`run --params`: 100 000 nested brackets", B_TB, _params(NESTED)),
    ("2j", "`run --params /dev/zero`", "reads until memory runs out", _params("/dev/zero")),
    ("3a", '`replay` of a run.npz with `meta.nq = "abc"`', B_TB, _meta(lambda m: m.__setitem__("nq", "abc"))),
    ("3b", '`replay`: `meta.gravity = "abc"`', B_TB, _meta(lambda m: m.__setitem__("gravity", "abc"))),
    ("3c", "`replay`: `meta.dof_names = 5`", B_TB, _meta(lambda m: m.__setitem__("dof_names", 5))),
    ("3d", "`replay`: time running backwards", B_TB, _time("backwards")),
    ("3e", "`replay`: time all infinite", B_TB, _time("inf")),
    ("3f", "`replay`: perturbation scales of 1e300 with the URDF gone", B_TB, _meta(_gone_with_1e300)),
    ("3g", "`replay`: 100 000 nested brackets in the header JSON", B_TB, _nested_header),
    ("3h", "`sweep --certificate`: 100 000 nested brackets in the certificate", B_TB, _cert_case(_nested_cert)),
    ("4a", "`replay` of a decompression bomb (q: 2e8 x 2 zeros, deflated)", "allocated 3.3 GB, 12.8 s before "
     "rejecting", _decompression_bomb),
    ("5a", "`run --urdf` of a URDF with a kinematic cycle (link1 child of two joints)", "segfault, exit 139, "
     "no message", _cycle(["run", "--controller", "ctc", "--duration", "0.05"])),
    ("5b", "`check --urdf` of the same URDF", "segfault, exit 139, no message",
     _cycle(["check", "--samples", "1", "--duration", "0.05"])),
    ("6a", "SIGKILL of `sweep --workers 2`'s main pid (3 trials)", "workers lived on in 3 of 11 trials", _orphans),
    ("7a", "`sweep --backend ray --address 127.0.0.1:1` (nothing listening)", "waited >120 s",
     _ray("127.0.0.1:1")),
    ("7b", "`--backend ray --address auto`, RAY_ADDRESS naming a dead cluster", "waited >120 s",
     _ray("auto", {"RAY_ADDRESS": "{dead}"}, drop=())),
    ("7c", "`--address auto`, Ray's ray_current_cluster file naming a dead cluster", "waited >120 s",
     _ray("auto", {"RAY_TMPDIR": "{tmp}/raytmp"}, cluster_file="{dead}")),
    ("8a", "`replay --html` of a run whose URDF's mesh is /etc/hostname", "its bytes embedded in the page",
     _mesh("/etc/hostname")),
    ("8b", "`replay --html`, mesh an ASCII STL outside the package (a marker in it, absolute path)",
     "its bytes embedded in the page", _mesh("marker")),
    ("8c", "`replay --html`, mesh a symlink inside the package to that STL outside", "its bytes embedded in the page",
     _mesh("symlink")),
    ("9a", "`check --json` into a read-only folder", "a traceback", _check_json("read-only")),
    ("9b", "`check --json` into a missing folder", "a traceback (FileNotFoundError) after the simulations",
     _check_json("missing")),
    ("9c", "`check --json DIR` (the output path a folder)", "a traceback (IsADirectoryError) after the simulations",
     _check_json("folder")),
    ("9d", "`replay --html DIR` (the output path a folder)", "failed after the scene was built", _html_onto_folder),
    ("9e", "`run --params FIFO`", "wrong messages", _fifo("run")),
    ("9f", "`replay FIFO.npz`", "wrong messages", _fifo("replay")),
    ("9g", "`run --viz --viz-speed 0 --no-wait`", "refused only after the viewer had started",
     _run_flags("--viz", "--viz-speed", "0", "--no-wait", timeout=60)),
    ("9h", "`run --perturb length=1e30`", "ran to the end (exit 0, the arm barely moved)",
     _run_flags("--perturb", "length=1e30")),
    ("9i", "`run --unmodelled armature=1e30`", "ran to the end (exit 0, the arm barely moved)",
     _run_flags("--unmodelled", "armature=1e30")),
    ("9j", "`check --urdf` of a URDF with 300 000 links (a chain)", "ran for minutes", _long_urdf),
]


def _now(r: dict, row_id: str) -> str:
    if r["rc"] is None:
        return r["last"]
    if r["timed_out"]:
        code = f"TIMED OUT (killed after {r['wall']:.0f} s)"
    elif r["rc"] < 0:
        code = f"killed by {signal.Signals(-r['rc']).name}"
    else:
        code = f"exit {r['rc']}"
    mem = f", peak RSS {r['peak_rss_mib']:.0f} MiB" if row_id in MEMORY_ROWS and r["peak_rss_mib"] else ""
    last = r["last"] if len(r["last"]) <= 300 else r["last"][:300] + " …"
    note = f" [{r['note']}]" if r.get("note") else ""
    return f"{code}, {r['wall']:.1f} s{mem}: `{last}`{note}".replace("|", "\\|")


def table(rows: list[dict]) -> str:
    out = ["| # | attack | before (the issue's words) | now: exit code, wall time, the last line printed "
           "(stderr, or stdout) | traceback? |", "|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['id']} | {r['attack']} | {r['before']} | {_now(r, r['id'])} | "
                   f"{'YES' if r['traceback'] else 'no'} |")
    return "\n".join(out)


def main() -> int:
    global TIMEOUT
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--timeout", type=float, default=TIMEOUT, help="seconds per command (default 120)")
    ap.add_argument("--only", default="", help="comma-separated issue items or row ids, e.g. 1,4 or 3g")
    ap.add_argument("--write", default=None, metavar="JSON")
    args = ap.parse_args()
    TIMEOUT = args.timeout
    only = [x for x in args.only.split(",") if x]
    prov = _results.provenance(_results.command_line())
    t0 = time.monotonic()
    rows = []
    with tempfile.TemporaryDirectory(prefix="attacks-") as tmp:
        base = _base(Path(tmp))
        for i, (row_id, attack, before, fn) in enumerate(ATTACKS):
            if only and not any(row_id == x or row_id.rstrip("abcdefghij") == x for x in only):
                continue
            d = Path(tmp) / f"a{i}"
            d.mkdir()
            try:
                outcome = fn(d, base)
            except Exception as exc:  # noqa: BLE001 - this script's own failure to craft: said in the row
                outcome = {"rc": None, "wall": 0.0, "timed_out": False, "traceback": False, "peak_rss_mib": None,
                           "last": f"NOT RUN: crafting the input failed: {type(exc).__name__}: {exc}", "note": ""}
            row = {"id": row_id, "attack": attack, "before": before, **outcome}
            for key in ("last", "note"):  # the temporary folder's name says nothing
                row[key] = row[key].replace(tmp, "$TMP")
            rows.append(row)
            print(table(rows[-1:]).splitlines()[-1], flush=True)
    total = time.monotonic() - t0
    print()
    print(table(rows))
    print(f"\n{len(rows)} attacks in {total:.0f} s")
    if args.write:
        _results.write(args.write, "attacks_untrusted", {"timeout": TIMEOUT, "total_s": round(total, 1), "rows": rows},
                       prov)
    return 0


if __name__ == "__main__":
    sys.exit(main())
