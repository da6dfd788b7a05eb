"""A disk cache of the H∞ designs of :func:`hybridctl.design.design_hinf`: P of (17), found once per inputs.

Solving the LMI (17) for a 7-joint arm takes a second or two, and importing cvxpy to do it as long
again; a campaign (``hybridctl sweep``) starts by designing each controller it runs, the same designs
every time it is run on the same preset. Inside :func:`use` (the campaign's check before it starts
uses it), :func:`~hybridctl.design.design_hinf` first looks for a design of the very same inputs:

* the key is a SHA-256 of every input of the design (n, Kp, Kv, Q, R, D, E_a, E_b, γ, ξ, μ, ζ, the
  objective, solver, margin fraction θ, rtol and Λ, as float64 bytes with their shapes), the design
  module's own source and knobs, and the versions of hybridctl, numpy, scipy, cvxpy, Clarabel and SCS:
  any change to any of them is another key;
* the file holds P and what the solve reported (status, solver, t*), written atomically as a ``.npz``
  read without pickle;
* a cached P is verified again against (17) in numpy (the design's own check) before it is
  returned, and its margin recomputed, so an entry that no longer satisfies (17) is never used (it is
  solved again, and overwritten). Its ``status`` says ``"P from the design cache"``; ``solve_time`` is
  the time of the lookup.

The folder is ``$HYBRIDCTL_DESIGN_CACHE`` if set, else ``$XDG_CACHE_HOME/hybridctl/designs``, else
``~/.cache/hybridctl/designs``; ``HYBRIDCTL_DESIGN_CACHE=off`` turns the cache off everywhere.
Outside :func:`use` nothing is read or written: a design is solved as before.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import io
import os
from pathlib import Path

import numpy as np

from ._io import atomic_write
from ._version import __version__
from .errors import OutputFileError

FORMAT = "hybridctl-design-cache-1"
_PACKAGES = ("numpy", "scipy", "cvxpy", "clarabel", "scs")
_ACTIVE = [0]  # depth of use() blocks


def folder() -> Path:
    """Where the designs go (module docstring)."""
    env = os.environ.get("HYBRIDCTL_DESIGN_CACHE")
    if env and env.lower() != "off":
        return Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    root = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return root / "hybridctl" / "designs"


def enabled() -> bool:
    """True inside :func:`use`, unless ``HYBRIDCTL_DESIGN_CACHE=off``."""
    return _ACTIVE[0] > 0 and os.environ.get("HYBRIDCTL_DESIGN_CACHE", "").lower() != "off"


@contextlib.contextmanager
def use():
    """Within this block, :func:`~hybridctl.design.design_hinf` reads and writes the disk cache."""
    _ACTIVE[0] += 1
    try:
        yield
    finally:
        _ACTIVE[0] -= 1


def _versions() -> str:
    from importlib import metadata

    out = [f"hybridctl={__version__}"]
    for name in _PACKAGES:
        try:
            out.append(f"{name}={metadata.version(name)}")
        except metadata.PackageNotFoundError:
            out.append(f"{name}=none")
    return ";".join(out)


def _array(h, name: str, value) -> None:
    a = np.ascontiguousarray(value, dtype=np.float64)
    h.update(f"{name}{a.shape}".encode())
    h.update(a.tobytes())


def key(req, salt: bytes) -> str:
    """The cache key of a validated design request (``hybridctl.design._Request``); ``salt``: the design
    module's source and knobs."""
    s = req.s
    h = hashlib.sha256(FORMAT.encode())
    h.update(_versions().encode())
    h.update(salt)
    h.update(repr((s.n, s.xi, s.mu, s.zeta, req.gamma, req.objective, req.solver, req.theta, req.rtol)).encode())
    for name in ("Kp", "Kv", "Q", "R", "D", "Ea", "Eb", "A0", "B0"):
        _array(h, name, getattr(s, name))
    if req.surface is None:
        h.update(b"surface=None")
    else:
        _array(h, "surface", req.surface)
    return h.hexdigest()[:32]


def _path(req, salt: bytes) -> Path:
    return folder() / f"{key(req, salt)}.npz"


def load(req, salt: bytes, check, result):
    """The cached design of ``req`` verified again, or None (absent, unreadable, or failing (17)).

    ``check(s, P, gamma, rtol) -> (ok, residual, reason)`` verifies P against (17) and
    ``result(req, P, residual, status, solver, t_max)`` builds the design (``hybridctl.design``'s own).
    """
    path = _path(req, salt)
    try:
        with np.load(path, allow_pickle=False) as f:
            P, status, solver, t_max = f["P"], str(f["status"]), str(f["solver"]), float(f["max_margin"])
    except (OSError, ValueError, KeyError):
        return None
    if P.shape != (2 * req.s.n, 2 * req.s.n):
        return None
    ok, residual, _ = check(req.s, P, req.gamma, req.rtol)
    if not ok:
        return None
    d = result(req, P, residual, status, solver, t_max)
    return dataclasses.replace(d, status=f"{d.status}; P from the design cache")


def store(req, salt: bytes, d) -> None:
    """Write design ``d`` of ``req`` (best effort: a cache that cannot be written is skipped)."""
    buf = io.BytesIO()
    status = d.status.split("; residual ")[0]  # _result adds the residual note again on load
    np.savez(buf, P=np.asarray(d.P, dtype=np.float64), status=np.array(status), solver=np.array(d.solver),
             max_margin=np.array(d.max_margin, dtype=np.float64))
    try:
        atomic_write(_path(req, salt), buf.getvalue(), what="the design cache")
    except OutputFileError:
        pass


__all__ = ["folder", "enabled", "use", "key", "load", "store", "FORMAT"]
